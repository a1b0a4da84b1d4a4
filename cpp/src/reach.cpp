// The reachability engine's entry points: one initial subset (reach_subset), all of them over a
// thread pool (reach; each subset independent and deterministic, so results do not depend on the
// thread count). The engine itself: reach_engine.hpp; the verdict: property.cpp.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>

#include "reach_engine.hpp"

namespace sdcp {

using engine::LeftRegions;
using engine::NoBound;
using engine::SubsetEngine;
using engine::verdict_of;

SubsetResult reach_subset(const Problem& problem, const std::vector<Interval>& initial, int index, const std::atomic<bool>* cancel) {
  SubsetResult out;
  out.index = index;
  out.initial = initial;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    SubsetEngine(problem, out, cancel).run(initial);
  } catch (const Cancelled&) {
    throw;
  } catch (const LeftRegions& e) {
    out.status = "left_regions";
    out.error = e.what();
  } catch (const NoBound& e) {
    out.status = "no_bound";
    out.error = e.what();
  } catch (const engine::FlowNotValidated& e) {
    out.status = "flow_not_validated";
    out.error = e.what();
  } catch (const std::domain_error& e) {
    out.status = "domain_error";
    out.error = e.what();
  } catch (const std::exception& e) {
    out.status = "error";
    out.error = e.what();
  }
  out.verdict = verdict_of(problem, out);
  out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

ReachResult reach(const Problem& problem, int threads, const std::atomic<bool>* cancel, std::size_t first, std::size_t count) {
  const auto t0 = std::chrono::steady_clock::now();
  auto subsets = problem.subsets();
  if (first >= subsets.size()) throw ProblemError("subsets: first subset " + std::to_string(first) + " is past the last (" + std::to_string(subsets.size()) + " subsets)");
  subsets.erase(subsets.begin(), subsets.begin() + static_cast<std::ptrdiff_t>(first));
  subsets.resize(std::min(count, subsets.size()));
  if (threads <= 0) threads = problem.options.threads;
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::max(1, std::min(threads, static_cast<int>(subsets.size())));
  ReachResult r;
  r.threads = threads;
  r.subsets.resize(subsets.size());
  std::atomic<std::size_t> next{0};
  std::atomic<bool> cancelled{false};
  auto worker = [&] {
    try {
      for (std::size_t i = next++; i < subsets.size() && !cancelled; i = next++) {
        if (cancel && cancel->load()) throw Cancelled();
        r.subsets[i] = reach_subset(problem, subsets[i], static_cast<int>(first + i), cancel);
      }
    } catch (const Cancelled&) {
      cancelled = true;
    }
  };
  if (threads == 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
    for (auto& t : pool) t.join();
  }
  if (cancelled) throw Cancelled();
  r.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace sdcp
