// Binding of the reachability engine (conversions only): problem JSON in, result JSON out, plus
// the hulls as NumPy arrays.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <future>
#include <optional>
#include <utility>
#include <string>

#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"

namespace py = pybind11;

namespace {
// Runs run(&cancel) on a worker thread; this thread (Python's main thread, where signal handlers
// run) waits without the GIL and takes it every 50 ms only to poll for signals. Ctrl-C sets the
// engine's cancel flag, the engine stops within a step, and the KeyboardInterrupt is raised.
template <class Run>
auto cancellable(Run run) {
  std::atomic<bool> cancel{false};
  auto done = std::async(std::launch::async, [&] { return run(&cancel); });
  bool interrupted = false;
  {
    py::gil_scoped_release release;
    while (done.wait_for(std::chrono::milliseconds(50)) != std::future_status::ready) {
      if (interrupted) continue;
      py::gil_scoped_acquire acquire;
      if (PyErr_CheckSignals() != 0) interrupted = cancel = true;
    }
  }
  if (interrupted) {
    try { done.get(); } catch (...) {}  // Cancelled (or finished anyway): the signal's exception wins
    throw py::error_already_set();
  }
  return done.get();
}

std::string verify(const std::string& problem_json, const std::string& base_dir, int threads) {
  return cancellable([&](const std::atomic<bool>* cancel) {
    const sdcp::Problem p = sdcp::parse_problem(problem_json, base_dir);
    return sdcp::result_json(p, sdcp::reach(p, threads, cancel));
  });
}

// Result JSON plus arrays: hull (T+1, n, 2) over all subsets, subset_hull (K, T+1, n, 2) and
// branches (K, T+1); NaN where a subset failed. subsets = (first, count): only that block.
py::dict verify_arrays(const std::string& problem_json, const std::string& base_dir, int threads,
                       std::optional<std::pair<std::size_t, std::size_t>> subsets) {
  const sdcp::Problem p = sdcp::parse_problem(problem_json, base_dir);
  const auto [first, count] = subsets.value_or(std::pair<std::size_t, std::size_t>{0, static_cast<std::size_t>(-1)});
  const sdcp::ReachResult r = cancellable([&](const std::atomic<bool>* cancel) { return sdcp::reach(p, threads, cancel, first, count); });
  const std::string text = sdcp::result_json(p, r);
  const auto K = static_cast<py::ssize_t>(r.subsets.size());
  const auto T = static_cast<py::ssize_t>(p.steps) + 1;
  const auto n = static_cast<py::ssize_t>(p.state_size());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  py::array_t<double> sub({K, T, n, static_cast<py::ssize_t>(2)});
  py::array_t<double> all({T, n, static_cast<py::ssize_t>(2)});
  py::array_t<long> branches({K, T});
  auto s = sub.mutable_unchecked<4>();
  auto a = all.mutable_unchecked<3>();
  auto b = branches.mutable_unchecked<2>();
  for (py::ssize_t k = 0; k < T; ++k)
    for (py::ssize_t v = 0; v < n; ++v) { a(k, v, 0) = std::numeric_limits<double>::infinity(); a(k, v, 1) = -a(k, v, 0); }
  for (py::ssize_t i = 0; i < K; ++i) {
    const auto& res = r.subsets[static_cast<std::size_t>(i)];
    for (py::ssize_t k = 0; k < T; ++k) {
      const bool have = k < static_cast<py::ssize_t>(res.steps.size()) && !res.steps[static_cast<std::size_t>(k)].empty();
      b(i, k) = have ? static_cast<long>(res.steps[static_cast<std::size_t>(k)].size()) : 0;
      for (py::ssize_t v = 0; v < n; ++v) {
        double lo = nan, hi = nan;
        if (have) {
          lo = std::numeric_limits<double>::infinity();
          hi = -lo;
          for (const auto& br : res.steps[static_cast<std::size_t>(k)]) {
            lo = std::fmin(lo, br.box[static_cast<std::size_t>(v)].lo());
            hi = std::fmax(hi, br.box[static_cast<std::size_t>(v)].hi());
          }
        }
        s(i, k, v, 0) = lo;
        s(i, k, v, 1) = hi;
        a(k, v, 0) = std::isnan(lo) || std::isnan(a(k, v, 0)) ? nan : std::fmin(a(k, v, 0), lo);
        a(k, v, 1) = std::isnan(hi) || std::isnan(a(k, v, 1)) ? nan : std::fmax(a(k, v, 1), hi);
      }
    }
  }
  py::dict d;
  d["result"] = text;
  d["hull"] = all;
  d["subset_hull"] = sub;
  d["branches"] = branches;
  return d;
}
}  // namespace

void bind_reach(py::module_& m) {
  py::register_exception<sdcp::ProblemError>(m, "ProblemError", PyExc_ValueError);
  m.def("verify", &verify, py::arg("problem_json"), py::arg("base_dir") = ".", py::arg("threads") = 0,
        "Reachability of a problem (docs/problem-format.md); returns the result JSON text.");
  m.def("verify_arrays", &verify_arrays, py::arg("problem_json"), py::arg("base_dir") = ".", py::arg("threads") = 0,
        py::arg("subsets") = py::none(),
        "Like verify, plus NumPy arrays: hull (T+1, n, 2), subset_hull (K, T+1, n, 2), branches (K, T+1); "
        "subsets=(first, count) runs only that block of the initial subsets.");
}
