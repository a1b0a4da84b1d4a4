// The discrete-time hybrid automaton of a problem file (format: docs/problem-format.md).
//
// What:   parse_problem(json text, base dir) -> Problem, with every name resolved and every
//         consistency rule checked (unknown variables, shapes, edges, NaN, reading a local before it
//         is assigned, ...). Errors are ProblemError with a message "problem.<field>: <what>".
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "sdcp/expression.hpp"
#include "sdcp/interval.hpp"
#include "sdcp/flow.hpp"
#include "sdcp/network.hpp"

namespace sdcp {

struct ProblemError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// A perception bound: the measured value is expr + w, |w| <= e, with e by box of a partition of
// the state space, by time or constant. A 1-D `region` bound is the partition with one variable.
struct Bound {
  enum class Kind { partition, time, constant };
  Kind kind = Kind::constant;
  // partition: the state variables the boxes are over (k of them) and per box and axis the
  // enclosures of its edges as written. Box b is lo < x <= hi on every axis (closed at the
  // domain's lower edge); the engine treats it as [lower.lo, upper.hi], so neighbours overlap by
  // the rounding (a point there gets both bounds) and the boxes cover the real domain.
  std::vector<int> variables;
  std::vector<std::vector<Interval>> lower, upper;  // [box][axis]
  std::vector<Interval> floor;                      // per axis: the lowest edge's enclosure
  std::vector<Decimal> floor_written, ceiling_written;  // per axis: the domain's edges as written
  // per axis, inward: [floor.hi, the highest edge's enclosure's lo]; a set must lie in it (a state
  // just outside a written edge that is not a double must not pass as inside)
  std::vector<Interval> domain;
  // partition: one per box (+inf: no bound there, a set meeting it stops); time: e_0..;
  // constant: one. Each is rounded up from the number written.
  std::vector<double> eta;
  bool at_domain_floor(std::size_t box, std::size_t axis) const { return lower[box][axis].lo() <= floor[axis].lo(); }
};

// sum coeff[i] x_i + constant <= 0 (a closed half-space; strict guards are over-approximated by it).
struct Guard {
  std::vector<Interval> coeff;
  Interval constant{0.0};
  bool strict = false;  // < or >: the guard holds where the form is < 0
  std::string text;
};

struct Item {
  enum class Kind { assign, measure, jump, flow };
  Kind kind = Kind::assign;
  int variable = -1;  // assign / measure: the variable written (assign: the first of targets)
  std::vector<int> targets;  // assign: the variables written (several: every output of one network call)
  Expr expr;          // assign / measure
  Bound bound;        // measure
  // measure, per bound axis: at step 0 the variable still holds its initial value here (initial
  // mode, not assigned before this item) and the initial box as written lies in the bound's
  // domain as written, so the set is inside the domain although its enclosure reaches over an
  // edge that is no double.
  std::vector<bool> initial_in_domain;
  Guard guard;        // jump
  std::vector<std::pair<int, Expr>> resets;  // jump
  int target_mode = -1;                      // jump: -1 = stay in the mode
  FlowOde ode;                               // flow: x' = f(x) over the named state variables,
  FlowSettings flow;                         // every other value held
  std::string path;                          // "problem.modes.run.update[3]" for messages
};

struct Mode {
  std::string name;
  std::vector<Item> update;  // empty: the state is frozen (absorbing)
};

enum class Model { tight, verisig };
enum class Merge { none, opp, greedy, join, max };
const char* name_of(Model m);
const char* name_of(Merge m);

struct Options {
  Model model = Model::tight;
  int order = 1;
  NeuronSlope neuron_slope = NeuronSlope::min_range;
  int max_symbols = 96;
  // tight model, order >= 2: the per-step symbols (noise, neurons, linearisation errors) stay
  // linear; the initial set's symbols and a flow's time get the full order (LinearSymbols)
  bool linear_step_symbols = true;
  double shrink_wrap_abs = 1e-6;
  double shrink_wrap_rel = 0.01;
  Merge merge = Merge::opp;
  int max_branches = 4096;
  bool record_branches = true;
  int threads = 0;
};

// sum coeff[i] x_i <= rhs over the state variables (coefficients and rhs as written, enclosed).
struct Halfspace {
  std::vector<Interval> coeff;  // per state variable (0 where not named)
  Interval rhs{0.0};
};

// What the reach sets must show. Times are sample instants k * period (period: the flow items'
// duration; 1, the step count, when no mode flows); the flowpipe of step k covers
// [(k - 1) period, k period].
struct Property {
  enum class Kind { none, reach, stay, avoid };
  Kind kind = Kind::none;
  int mode = -1;  // reach: every branch in this mode at the last step (when no box is given)
  // stay / reach: the set lies in the box (per state variable; unconstrained where not named)
  // and in the half-space; avoid: the set never meets them (box outward, all named variables).
  std::vector<std::optional<Interval>> box;
  std::optional<Halfspace> halfspace;
  // stay / avoid: checked at the sampling instants only, or also over every flowpipe (all times;
  // the default when a mode has a flow item).
  bool over_flowpipe = false;
  double from = 0.0, to = rounding::kInf;  // stay / avoid: the time window
  // stay / avoid: the sample k with k periods == from (to) exactly as reals, when there is one; the
  // flowpipe into sample k (out of sample k) then meets the window only at that sample
  std::optional<std::size_t> from_sample, to_sample;
  // reach at a time: the sample there when the time is exactly k periods (as reals), else the
  // flowpipes of the steps that may hold it (both neighbours when it is within rounding of a sample)
  std::optional<std::size_t> at_sample;
  std::vector<std::size_t> at_flowpipes;
  std::string text;                        // for messages
};

struct Problem {
  std::vector<std::string> variables;  // state variables (indices 0..n-1)
  std::vector<std::string> locals;     // indices n..n+m-1 in a branch's value vector
  std::vector<Interval> initial_box;   // per state variable
  std::vector<int> split;              // per state variable (1 = not split)
  std::vector<int> split_order;        // split variables in the order listed
  int initial_mode = 0;
  int steps = 0;
  double period = 1.0;  // time per step: the flow items' duration, or 1 (steps) without flows
  std::optional<Decimal> period_written;  // that duration as written (none: several differ)
  std::vector<std::string> network_names;
  std::vector<Network> networks;
  std::vector<Mode> modes;
  Property property;
  Options options;
  std::vector<std::string> input_files;  // files the problem read (network YAML), for callers' checks

  std::size_t state_size() const { return variables.size(); }
  bool has_flow() const {
    for (const Mode& m : modes)
      for (const Item& it : m.update) if (it.kind == Item::Kind::flow) return true;
    return false;
  }
  std::size_t value_size() const { return variables.size() + locals.size(); }
  // The initial subsets (each a box), in the documented order.
  std::vector<std::vector<Interval>> subsets() const;
};

Problem parse_problem(const std::string& json_text, const std::string& base_dir);

}  // namespace sdcp
