// Branch merge policies: opp (drop branches inside a set shrink-wrapped at the same point of the
// step), greedy (hull of a family), join (sound join of Taylor models), the branch cap.
#include "reach_engine.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <unordered_map>

namespace sdcp::engine {

namespace {
// Keeps the branches bs[a] for which kept(a) holds, in order, in place.
template <class Kept>
void keep_if(std::vector<Branch>& bs, Kept&& kept) {
  std::size_t w = 0;
  for (std::size_t a = 0; a < bs.size(); ++a) {
    if (!kept(a)) continue;
    if (w != a) bs[w] = std::move(bs[a]);
    ++w;
  }
  bs.resize(w);
}
}  // namespace

// Removes unused symbols and renumbers the rest (one marking pass per value; the ids are
// renumbered in place, and the buffers are per thread: warm calls allocate nothing).
void SubsetEngine::compact(Branch& b) {
  thread_local std::vector<char> used;
  thread_local std::vector<std::uint32_t> map;
  used.assign(b.ids.size(), 0);
  for (const TaylorModel& v : b.values) v.mark_symbols(used);
  map.assign(b.ids.size(), 0);
  std::size_t kept = 0;
  for (std::size_t j = 0; j < used.size(); ++j) {
    if (!used[j]) continue;
    map[j] = static_cast<std::uint32_t>(kept);
    b.ids[kept++] = b.ids[j];  // kept <= j: an id moves down or stays
  }
  if (kept == b.ids.size()) return;
  for (TaylorModel& v : b.values) v.renumber(map);
  b.ids.resize(kept);
}

// Join of branches (same mode) into one. For each variable, the coefficients of the symbols all
// branches share (by id) that agree in sign are kept at their smallest magnitude c_j; the rest
// r_b = x_b - sum c_j s_j of each branch is bounded, and the hull H of the r_b becomes a new
// symbol. Sound for any alignment: a point x = x_b(s) of branch b is reproduced by the joined
// model with the same shared symbol values and the new symbol chosen so that its term equals
// r_b(s), which lies in H.
Branch SubsetEngine::join(std::vector<Branch>& group) {
  const std::size_t n = p_.state_size();
  std::vector<std::unordered_map<std::uint64_t, std::uint32_t>> index(group.size());
  for (std::size_t g = 0; g < group.size(); ++g)
    for (std::uint32_t j = 0; j < group[g].ids.size(); ++j) index[g].emplace(group[g].ids[j], j);
  std::vector<std::uint64_t> shared;
  for (std::uint64_t id : group[0].ids) {
    bool all = true;
    for (std::size_t g = 1; g < group.size() && all; ++g) all = index[g].count(id) > 0;
    if (all) shared.push_back(id);
  }
  Branch out;
  out.mode = group[0].mode;
  for (const Branch& b : group)  // the flows of all it joins
    for (std::size_t v = 0; v < b.flowpipe.size(); ++v) {
      if (out.flowpipe.empty()) out.flowpipe = b.flowpipe;
      out.flowpipe[v] = hull(out.flowpipe[v], b.flowpipe[v]);
    }
  out.ids = shared;
  out.values.assign(p_.value_size(), TaylorModel());
  out.known.assign(p_.value_size(), Interval::entire());
  for (std::size_t v = 0; v < n; ++v) {  // true values of branch b lie in its box (none: infeasible)
    std::optional<Interval> k;
    for (const Branch& b : group)
      if (const auto x = value_box(b, v)) k = k ? hull(*k, *x) : *x;
    out.known[v] = k ? *k : Interval::entire();
  }
  for (std::size_t v = 0; v < n; ++v) {
    TaylorModel common;
    std::vector<double> c(shared.size(), 0.0);
    for (std::size_t k = 0; k < shared.size(); ++k) {
      double mag = rounding::kInf;
      int sign = 0;
      for (std::size_t g = 0; g < group.size(); ++g) {
        const double a = group[g].values[v].linear(index[g].at(shared[k]));
        const int s = a > 0 ? 1 : (a < 0 ? -1 : 0);
        if (g == 0) sign = s;
        else if (s != sign) sign = 0;
        mag = std::fmin(mag, std::fabs(a));
      }
      c[k] = sign * mag;
    }
    Interval h;
    for (std::size_t g = 0; g < group.size(); ++g) {
      TaylorModel r = group[g].values[v];
      for (std::size_t k = 0; k < shared.size(); ++k)
        if (c[k] != 0.0) r -= TaylorModel::symbol(index[g].at(shared[k]), 0.0, c[k]);
      const Interval rr = r.range();
      h = g == 0 ? rr : hull(h, rr);
    }
    TaylorModel x(h);
    x.symbolize_remainder(out.add_symbol(symbol_id(step_, kTagJoin, v)));
    for (std::size_t k = 0; k < shared.size(); ++k)
      if (c[k] != 0.0) x += TaylorModel::symbol(static_cast<std::uint32_t>(k), 0.0, c[k]);
    out.values[v] = std::move(x);
  }
  compact(out);
  return out;
}

std::vector<Branch> SubsetEngine::join_by_mode(std::vector<Branch> bs, bool by_family) {
  std::map<std::pair<int, int>, std::vector<Branch>> groups;
  std::vector<std::pair<int, int>> order;
  for (Branch& b : bs) {
    const std::pair<int, int> key{b.mode, by_family ? b.family : 0};
    if (!groups.count(key)) order.push_back(key);
    groups[key].push_back(std::move(b));
  }
  std::vector<Branch> out;
  for (const auto& key : order) {
    auto& g = groups[key];
    if (by_family && key.second < 0) {
      for (Branch& b : g) out.push_back(std::move(b));
    } else if (g.size() == 1) {
      out.push_back(std::move(g[0]));
    } else if (by_family) {
      // greedy: the identity model of the hull of the family's boxes
      Branch m = g[0];
      for (std::size_t v = 0; v < p_.state_size(); ++v) {
        std::optional<Interval> h;
        for (const Branch& b : g)
          if (const auto x = value_box(b, v)) h = h ? hull(*h, *x) : *x;  // finish_step dropped infeasible ones
        m.values[v] = h ? TaylorModel(*h) : m.values[v];
        m.known[v] = Interval::entire();
      }
      shrink_wrap(m);
      out.push_back(std::move(m));
    } else {
      out.push_back(join(g));
    }
  }
  return out;
}

bool SubsetEngine::box_contains(const std::vector<Interval>& outer, const std::vector<Interval>& inner) {
  for (std::size_t i = 0; i < outer.size(); ++i) if (!outer[i].contains(inner[i])) return false;
  return true;
}

// The set a shrink-wrapped branch stands for, exactly: per value the real interval [c - r, c + r]
// of its identity model (taken inward to doubles) within what is known; each value on a symbol of
// its own, so the set is the product of those intervals. nullopt when it cannot be shown to hold a
// box (then the branch drops nothing).
std::optional<std::vector<Interval>> SubsetEngine::wrapped_set(const Branch& b) const {
  using rounding::add_down;
  using rounding::add_up;
  thread_local std::vector<char> used;
  used.assign(b.ids.size(), 0);
  std::vector<Interval> set;
  for (std::size_t v = 0; v < b.values.size(); ++v) {
    const TaylorModel& t = b.values[v];
    if (!t.high().empty() || !t.remainder().contains(0.0)) return std::nullopt;
    double a = 0.0;  // the one linear coefficient of the identity model
    for (std::size_t j = 0; j < t.linear().size(); ++j) {
      const double c = t.linear()[j];
      if (c == 0.0) continue;
      if (j >= used.size()) used.resize(j + 1, 0);
      if (a != 0.0 || used[j]) return std::nullopt;
      used[j] = 1;
      a = std::fabs(c);
    }
    // c + a s + R over s in [-1, 1] holds [c - a + R.lo, c + a + R.hi], rounded inward.
    const double lo = add_up(add_up(t.constant(), -a), t.remainder().lo());
    const double hi = add_down(add_down(t.constant(), a), t.remainder().hi());
    if (lo > hi || !overlaps(Interval(lo, hi), b.known[v])) return std::nullopt;
    set.push_back(intersect(Interval(lo, hi), b.known[v]));
  }
  return set;
}

// opp: which of the branches lie in the set of another one of the same mode that was shrink-wrapped
// since the current item began (then its box is its set) and is not itself dropped. All are at the
// same point of the step (one outcome of an item, or its end), so all go on the same way from there:
// a dropped branch's true points are points of that set, whose branch covers what follows from them.
std::vector<bool> SubsetEngine::inside_wrapped(const std::vector<const Branch*>& bs) const {
  std::vector<bool> dropped(bs.size(), false);
  std::vector<std::optional<std::vector<Interval>>> sets, boxes;
  bool any = false;
  for (const Branch* b : bs) {
    sets.push_back(b->wrapped ? wrapped_set(*b) : std::nullopt);
    any = any || sets.back().has_value();
  }
  if (!any) return dropped;
  for (const Branch* b : bs) boxes.push_back(box_of(*b, b->values.size()));
  for (std::size_t a = 0; a < bs.size(); ++a) {
    if (dropped[a] || !sets[a]) continue;
    for (std::size_t c = 0; c < bs.size(); ++c)
      if (c != a && !dropped[c] && boxes[c] && bs[c]->mode == bs[a]->mode && box_contains(*sets[a], *boxes[c])) dropped[c] = true;
  }
  return dropped;
}

std::vector<Branch> SubsetEngine::finish_step(std::vector<Branch> bs) {
  const std::size_t n = p_.state_size();
  keep_.clear();  // has a true point (checked last, as reduce() may narrow a range)
  for (Branch& b : bs) {
    b.wrapped = false;  // opp: shrink-wrapped here, after every item of the step
    for (std::size_t v = n; v < b.values.size(); ++v) {  // locals end with the step
      b.values[v] = TaylorModel();
      b.known[v] = Interval::entire();
    }
    if (tight()) merge_parallel(b);  // its merged symbols go with the unused ones
    compact(b);
    if (tight()) reduce(b);
    bool wrap = false, meets = true;
    for (std::size_t v = 0; v < n; ++v) {
      const Interval r = b.values[v].range();
      const double rw = b.values[v].remainder().width();
      if (rw > o_.shrink_wrap_abs && rw > o_.shrink_wrap_rel * r.width()) wrap = true;
      meets = meets && overlaps(r, b.known[v]);  // box_of(b, n) exists, from the same ranges
    }
    if (wrap) {
      shrink_wrap(b);
      meets = box_of(b, n).has_value();
    }
    keep_.push_back(meets);
  }
  keep_if(bs, [&](std::size_t a) { return keep_[a] != 0; });  // infeasible branches (no true point) go
  if (o_.merge == Merge::opp) {
    std::vector<const Branch*> all;
    for (const Branch& b : bs) all.push_back(&b);
    const std::vector<bool> dropped = inside_wrapped(all);
    keep_if(bs, [&](std::size_t a) { return !dropped[a]; });
  } else if (o_.merge == Merge::greedy) {
    bs = join_by_mode(std::move(bs), true);
  } else if (o_.merge == Merge::join) {
    bs = join_by_mode(std::move(bs), false);
  }
  if (static_cast<int>(bs.size()) > o_.max_branches) {
    bs = join_by_mode(std::move(bs), false);
    ++out_.branch_cap_hits;
  }
  for (Branch& b : bs) {
    for (std::size_t v = 0; v < n; ++v)
      if (!b.values[v].range().is_finite()) throw std::domain_error("the set became unbounded at step " + std::to_string(step_ + 1));
  }
  return bs;
}

}  // namespace sdcp::engine
