// Reachability of a Problem: per step, per branch, an interval box of every state variable.
//
// What:   reach(problem) runs every initial subset (in parallel over a thread pool; each subset is
//         computed independently and deterministically, so results do not depend on the thread
//         count) through `steps` steps of its hybrid automaton, with branching on region guards
//         and jumps, shrink-wrapping and the chosen merge policy. result_json() writes the
//         documented result (docs/problem-format.md).
// Models: "tight": noise and nonlinear errors are fresh symbols (linear dependence kept), order
//         reduction boxes the smallest symbols beyond max_symbols. "verisig": Taylor models over
//         the initial-set symbols, noise and errors in the interval remainder, shrink-wrapping.
// Sound:  every operation encloses the exact real result (taylor_model.hpp); guards are applied by
//         domain contraction, which keeps every point that satisfies the guard (reach_contraction.cpp;
//         the engine: cpp/src/reach_engine.hpp, one file per concept).
#pragma once

#include <atomic>
#include <stdexcept>
#include <string>
#include <vector>

#include "sdcp/interval.hpp"
#include "sdcp/problem.hpp"

namespace sdcp {

struct BranchBox {
  int mode = 0;
  std::vector<Interval> box;  // per state variable
  // The flows this branch went through in the step into this sample (empty: none); a branch a
  // merge policy dropped is in the subset's flowpipe of the step, not in a branch's.
  std::vector<Interval> flowpipe;
};

struct SubsetResult {
  int index = 0;
  std::vector<Interval> initial;
  std::string status = "ok";  // ok | left_regions | no_bound | domain_error | error
  std::string error;
  std::string verdict = "none";
  double time_s = 0.0;
  int max_branches = 0;
  int branch_cap_hits = 0;
  int shrink_wraps = 0;
  std::vector<std::vector<BranchBox>> steps;  // steps[k] for k = 0..(last computed)
  // flowpipes[k]: per state variable, a box of every state the flows of the step into sample k
  // passed through (all branches; empty when that step has no flow item). Same length as steps.
  std::vector<std::vector<Interval>> flowpipes;
};

struct ReachResult {
  std::vector<SubsetResult> subsets;
  double time_s = 0.0;
  int threads = 1;
};

// Thrown by reach() when *cancel became true (checked between steps and subsets: within about
// one step's time); no partial result is returned.
struct Cancelled : std::runtime_error {
  Cancelled() : std::runtime_error("cancelled") {}
};

// threads: 0 = the problem's option (0 there = hardware concurrency). first, count: only the
// initial subsets first .. first + count - 1, indexed as in the whole problem (a block of it, so a
// problem can be shared out; the count stops at the last subset; first past the end is refused).
ReachResult reach(const Problem& problem, int threads = 0, const std::atomic<bool>* cancel = nullptr,
                  std::size_t first = 0, std::size_t count = static_cast<std::size_t>(-1));
SubsetResult reach_subset(const Problem& problem, const std::vector<Interval>& initial, int index,
                          const std::atomic<bool>* cancel = nullptr);
std::string result_json(const Problem& problem, const ReachResult& result);
// parse + reach + result_json; throws ProblemError for a bad problem.
std::string verify_json(const std::string& problem_json, const std::string& base_dir, int threads);

}  // namespace sdcp
