// The reachability engine's internals (private to cpp/src): a branch, and the engine that runs one
// initial subset through the steps. The methods live in one file per concept:
//   reach_step.cpp         a step breadth-first: each item's outcomes, jumps, the record of boxes
//   reach_contraction.cpp  guards, regions and boxes by domain contraction
//   reach_models.cpp       the tight and verisig models (noise, shrink-wrap, order reduction)
//   reach_merge.cpp        end of step: merge policies (opp, greedy, join), the branch cap
//   reach_branch.cpp       boxes of a branch, symbol bookkeeping
//   property.cpp           a subset's verdict from its boxes and flowpipes
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <utility>
#include <vector>

#include "sdcp/reach.hpp"

namespace sdcp::engine {

// Thrown when a region-bounded measurement leaves the regions' range, or meets a region that has
// no bound (no calibration data there): no bound holds, so the subset stops.
struct LeftRegions : std::runtime_error {
  using std::runtime_error::runtime_error;
};
struct NoBound : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// Thrown when a flow item's remainder does not validate (flow.hpp): no enclosure, the subset stops.
struct FlowNotValidated : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Symbol ids: unique within a branch; siblings that do the same operation get the same id, so a
// join can line up their coefficients (any alignment is sound, see join()). Layout: step (24 bits),
// tag = update item or a special tag (16 bits), sequence number within the item (24 bits).
constexpr std::uint64_t kTagWrap = 0xFFFF, kTagJoin = 0xFFFE, kTagReduce = 0xFFFD;
std::uint64_t symbol_id(long step, std::uint64_t tag, std::uint64_t seq);
// The step a symbol id was made in (symbol_id's step; -1: the initial set's symbols).
inline long step_of(std::uint64_t id) { return static_cast<long>(id >> 40) - 1; }

struct Branch {
  int mode = 0;
  std::vector<TaylorModel> values;  // state variables then locals
  std::vector<std::uint64_t> ids;   // symbol index -> id
  // Interval every TRUE value of each variable is known to lie in (from guards and regions the
  // branch satisfied since the variable was last assigned): the reported box is range ∩ known.
  std::vector<Interval> known;
  std::uint64_t seq = 0;            // next sequence number in the current item
  std::uint64_t item = 0;           // the item being evaluated (env(); its symbols' tag)
  int family = -1;                  // greedy: the set this branch was split from in this step
  // The outcomes it took at the splits of this step (its index first): finished branches sorted by
  // it are in depth-first order, the order the merges see whatever order the items ran in.
  std::vector<std::uint32_t> path;
  bool wrapped = false;             // shrink-wrapped since the current item began (its box is its set)
  std::vector<Interval> flowpipe;   // the flows it went through in this step (per state variable)

  std::uint32_t add_symbol(std::uint64_t id) {
    ids.push_back(id);
    return static_cast<std::uint32_t>(ids.size() - 1);
  }
};

// The box of variable v: its Taylor model's range intersected with what is known; nullopt when
// they do not meet (no true point: the branch is infeasible).
std::optional<Interval> value_box(const Branch& b, std::size_t v);
std::optional<std::vector<Interval>> box_of(const Branch& b, std::size_t n);

// [c - r, c + r] containing [lo, hi] (c, r doubles).
std::pair<double, double> center_radius(const Interval& x);

class SubsetEngine {
 public:
  SubsetEngine(const Problem& p, SubsetResult& out, const std::atomic<bool>* cancel)
      : p_(p), o_(p.options), out_(out), cancel_(cancel) {}
  void run(const std::vector<Interval>& initial);

 private:
  const std::vector<Item>& items(const Branch& b) const { return p_.modes[static_cast<std::size_t>(b.mode)].update; }
  bool tight() const { return o_.model == Model::tight; }

  // reach_step.cpp. Branch `branch` of a step at an outcome of item i: its region (a measurement),
  // in or out (a jump), 0 (an assignment); with what finishing the item needs.
  struct Arrival {
    int mode;
    std::uint32_t outcome;
    std::size_t branch;
    double eta = 0.0;            // a measurement: its noise bound
    std::uint64_t noise_id = 0;  // a partition measurement: the noise symbol's id (shared by siblings)
  };
  enum class Fate : char { gone, next, done };  // after an item: dropped or infeasible, on, step over
  std::vector<Branch> step(std::vector<Branch> bs);
  void route(std::vector<Branch>& bs, std::size_t k, std::size_t i, std::vector<Arrival>& out);
  Fate finish_item(Branch& b, const Arrival& a, std::size_t i);
  bool apply_jump(Branch& b, const Item& it, std::size_t i);
  void apply_flow(Branch& b, const Item& it, std::size_t i);
  void record(const std::vector<Branch>& bs);

  // reach_models.cpp
  TMEnv env(Branch& b, std::size_t item) const;
  void add_noise(Branch& b, TaylorModel& y, double e, std::uint64_t id) const;
  void shrink_wrap(Branch& b);
  void merge_parallel(Branch& b);
  void reduce(Branch& b);

  // reach_contraction.cpp
  TaylorModel guard_model(const Branch& b, const Guard& g) const;
  Interval guard_range(const Branch& b, const Guard& g) const;
  // A guard that reads one variable v (the others' coefficients 0), over a range x of v.
  // (A limit x > c or x < c has the coefficient +-1: then no product, the same interval.)
  static Interval guard_over(const Guard& g, std::size_t v, const Interval& x) {
    const Interval& a = g.coeff[v];
    if (a == Interval(1.0)) return x + g.constant;
    if (a == Interval(-1.0)) return g.constant - x;
    return a * x + g.constant;
  }
  bool contract(Branch& b, TaylorModel g) const;
  bool contract_to(Branch& b, std::size_t v, double lo, double hi) const;
  bool restrict(Branch& b, std::size_t v, const Interval& allowed);
  static std::optional<std::pair<std::size_t, Interval>> half_line(const Guard& g, bool complement);
  bool restrict_guard(Branch& b, const Guard& g, bool complement);

  // reach_merge.cpp
  static void compact(Branch& b);
  Branch join(std::vector<Branch>& group);
  std::vector<Branch> join_by_mode(std::vector<Branch> bs, bool by_family);
  static bool box_contains(const std::vector<Interval>& outer, const std::vector<Interval>& inner);
  std::optional<std::vector<Interval>> wrapped_set(const Branch& b) const;
  std::vector<bool> inside_wrapped(const std::vector<const Branch*>& bs) const;
  std::vector<Branch> finish_step(std::vector<Branch> bs);

  const Problem& p_;
  const Options& o_;
  SubsetResult& out_;
  const std::atomic<bool>* cancel_;
  long step_ = -1;
  std::uint32_t full_order_symbols_ = 0;  // the initial set's symbols (LinearSymbols)
  int next_family_ = 0;
  std::vector<Arrival> at_;  // step()'s buffers, kept between items and steps
  std::vector<Fate> fate_;
  std::vector<Interval> box_buffer_;     // route(): a measurement's box on the partition's axes
  std::vector<std::size_t> met_buffer_;  // and the boxes it meets
  std::vector<char> keep_;               // finish_step(): the branches that stay
  std::vector<Interval> flowpipe_;       // the flows of this step, all branches: per state variable
};

std::string verdict_of(const Problem& p, const SubsetResult& s);

}  // namespace sdcp::engine
