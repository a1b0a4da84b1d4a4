// Throughput of sdcp::Interval operations against plain double arithmetic.
//
// For each operation: N random inputs (seeded), the loop is run `reps` times over them and the best
// of 5 timings is kept, for the interval version (inputs [x, x + |x| 1e-6], the kind of narrow box a
// reachability step produces) and for the double version (libm for the elementary functions).
// Output: one JSON object per line: {"op", "interval_mops", "double_mops", "ratio"} where ratio =
// double throughput / interval throughput (how many times slower the interval version is).
//
// Usage: bench_interval [--n N] [--reps R]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "sdcp/interval.hpp"

using sdcp::Interval;

namespace {

struct Inputs {
  std::vector<double> a, b;
  std::vector<Interval> ia, ib;
};

Inputs make_inputs(std::size_t n, double lo, double hi, bool log_uniform, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(log_uniform ? std::log(lo) : lo, log_uniform ? std::log(hi) : hi);
  Inputs in;
  for (std::size_t i = 0; i < n; ++i) {
    const double x = log_uniform ? std::exp(u(rng)) : u(rng);
    const double y = log_uniform ? std::exp(u(rng)) : u(rng);
    in.a.push_back(x);
    in.b.push_back(y);
    in.ia.emplace_back(x, x + std::fabs(x) * 1e-6);
    in.ib.emplace_back(y, y + std::fabs(y) * 1e-6);
  }
  return in;
}

// Best-of-5 time in seconds of `reps` passes of f.
double best_time(int reps, const std::function<void()>& f) {
  double best = 1e300;
  for (int t = 0; t < 5; ++t) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int r = 0; r < reps; ++r) f();
    const auto t1 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double>(t1 - t0).count());
  }
  return best;
}

volatile double g_sink = 0;  // keeps the results observable

template <class FI, class FD>
void bench(const char* op, const Inputs& in, int reps, FI fi, FD fd) {
  const std::size_t n = in.a.size();
  std::vector<Interval> iout(n);
  std::vector<double> dout(n);
  const double ti = best_time(reps, [&] {
    for (std::size_t i = 0; i < n; ++i) iout[i] = fi(in.ia[i], in.ib[i]);
    g_sink = g_sink + iout[n / 2].hi();
  });
  const double td = best_time(reps, [&] {
    for (std::size_t i = 0; i < n; ++i) dout[i] = fd(in.a[i], in.b[i]);
    g_sink = g_sink + dout[n / 2];
  });
  const double ops = static_cast<double>(n) * reps;
  std::printf("{\"op\": \"%s\", \"interval_mops\": %.3f, \"double_mops\": %.3f, \"ratio\": %.2f}\n", op,
              ops / ti / 1e6, ops / td / 1e6, ti / td);
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t n = 1 << 14;
  int reps = 20;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--n" || a == "--reps") && i + 1 < argc) {
      char* end = nullptr;
      const long v = std::strtol(argv[++i], &end, 10);
      if (*end != '\0' || v <= 0) {
        std::fprintf(stderr, "bench_interval: %s needs a positive integer, got '%s'\n", a.c_str(), argv[i]);
        return 2;
      }
      if (a == "--n") n = static_cast<std::size_t>(v);
      else reps = static_cast<int>(v);
    } else {
      std::fprintf(stderr, "usage: bench_interval [--n N] [--reps R]\n");
      return a == "--help" || a == "-h" ? 0 : 2;
    }
  }
  const Inputs arith = make_inputs(n, -10.0, 10.0, false, 1);
  const Inputs pos = make_inputs(n, 1e-3, 1e3, true, 2);
  const Inputs wide = make_inputs(n, -20.0, 20.0, false, 3);
  bench("add", arith, reps, [](const Interval& x, const Interval& y) { return x + y; },
        [](double x, double y) { return x + y; });
  bench("mul", arith, reps, [](const Interval& x, const Interval& y) { return x * y; },
        [](double x, double y) { return x * y; });
  bench("div", pos, reps, [](const Interval& x, const Interval& y) { return x / y; },
        [](double x, double y) { return x / y; });
  bench("sqrt", pos, reps, [](const Interval& x, const Interval&) { return sdcp::sqrt(x); },
        [](double x, double) { return std::sqrt(x); });
  bench("exp", wide, reps, [](const Interval& x, const Interval&) { return sdcp::exp(x); },
        [](double x, double) { return std::exp(x); });
  bench("log", pos, reps, [](const Interval& x, const Interval&) { return sdcp::log(x); },
        [](double x, double) { return std::log(x); });
  bench("sin", arith, reps, [](const Interval& x, const Interval&) { return sdcp::sin(x); },
        [](double x, double) { return std::sin(x); });
  bench("cos", arith, reps, [](const Interval& x, const Interval&) { return sdcp::cos(x); },
        [](double x, double) { return std::cos(x); });
  bench("tanh", arith, reps, [](const Interval& x, const Interval&) { return sdcp::tanh(x); },
        [](double x, double) { return std::tanh(x); });
  bench("sigmoid", arith, reps, [](const Interval& x, const Interval&) { return sdcp::sigmoid(x); },
        [](double x, double) { return 1.0 / (1.0 + std::exp(-x)); });
  return g_sink == 12345.678 ? 1 : 0;  // never true; uses the sink
}
