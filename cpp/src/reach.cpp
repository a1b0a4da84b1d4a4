// The reachability engine: branches of Taylor models through a hybrid automaton's steps.
#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <thread>
#include <unordered_map>

namespace sdcp {

namespace {

using rounding::sub_up;

// Thrown when a region-bounded measurement leaves the regions' range, or meets a region that has
// no bound (no calibration data there): no bound holds, so the subset stops.
struct LeftRegions : std::runtime_error {
  using std::runtime_error::runtime_error;
};
struct NoBound : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Symbol ids: unique within a branch; siblings that do the same operation get the same id, so a
// join can line up their coefficients (any alignment is sound, see join()). Layout: step (24 bits),
// tag = update item or a special tag (16 bits), sequence number within the item (24 bits).
constexpr std::uint64_t kTagWrap = 0xFFFF, kTagJoin = 0xFFFE, kTagReduce = 0xFFFD;
std::uint64_t symbol_id(long step, std::uint64_t tag, std::uint64_t seq) {
  if (seq >= (1u << 24)) throw std::runtime_error("more than 2^24 symbols created by one update item");
  return (static_cast<std::uint64_t>(step + 1) << 40) | (tag << 24) | seq;
}

struct Branch {
  int mode = 0;
  std::vector<TaylorModel> values;  // state variables then locals
  std::vector<std::uint64_t> ids;   // symbol index -> id
  // Interval every TRUE value of each variable is known to lie in (from guards and regions the
  // branch satisfied since the variable was last assigned): the reported box is range ∩ known.
  std::vector<Interval> known;
  std::uint64_t seq = 0;            // next sequence number in the current item
  int family = -1;                  // greedy: the set this branch was split from in this step

  std::uint32_t add_symbol(std::uint64_t id) {
    ids.push_back(id);
    return static_cast<std::uint32_t>(ids.size() - 1);
  }
};

// The box of variable v: its Taylor model's range intersected with what is known; nullopt when
// they do not meet (no true point: the branch is infeasible).
std::optional<Interval> value_box(const Branch& b, std::size_t v) {
  const Interval r = b.values[v].range();
  if (!overlaps(r, b.known[v])) return std::nullopt;
  return intersect(r, b.known[v]);
}
std::optional<std::vector<Interval>> box_of(const Branch& b, std::size_t n) {
  std::vector<Interval> box;
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = value_box(b, i);
    if (!x) return std::nullopt;
    box.push_back(*x);
  }
  return box;
}

// [c - r, c + r] containing [lo, hi] (c, r doubles).
std::pair<double, double> center_radius(const Interval& x) {
  const double c = x.mid();
  return {c, std::fmax(sub_up(x.hi(), c), sub_up(c, x.lo()))};
}

class SubsetEngine {
 public:
  SubsetEngine(const Problem& p, SubsetResult& out, const std::atomic<bool>* cancel)
      : p_(p), o_(p.options), out_(out), cancel_(cancel) {}

  void run(const std::vector<Interval>& initial) {
    Branch b;
    b.mode = p_.initial_mode;
    b.values.assign(p_.value_size(), TaylorModel());
    b.known.assign(p_.value_size(), Interval::entire());
    for (std::size_t i = 0; i < p_.state_size(); ++i) {
      b.known[i] = initial[i];  // the model's range rounds outward; the true points are in the subset
      const auto [c, r] = center_radius(initial[i]);
      if (r == 0.0) b.values[i] = TaylorModel(Interval(c));
      else b.values[i] = TaylorModel::symbol(b.add_symbol(i), c, r);
    }
    std::vector<Branch> branches{std::move(b)};
    record(branches);
    for (step_ = 0; step_ < p_.steps; ++step_) {
      std::vector<Branch> done;
      if (cancel_ && cancel_->load()) throw Cancelled();
      for (Branch& br : branches) {
        br.family = -1;
        if (p_.modes[static_cast<std::size_t>(br.mode)].update.empty()) done.push_back(std::move(br));
        else process(std::move(br), 0, done);
      }
      branches = finish_step(std::move(done));
      record(branches);
    }
  }

 private:
  const std::vector<Item>& items(const Branch& b) const { return p_.modes[static_cast<std::size_t>(b.mode)].update; }
  bool tight() const { return o_.model == Model::tight; }

  TMEnv env(Branch& b, std::size_t item) const {
    TMEnv e;
    e.vars = &b.values;
    e.networks = &p_.networks;
    e.ctx.order = o_.order;
    if (tight()) {
      e.ctx.new_symbol = [&b, item, this] { return b.add_symbol(symbol_id(step_, item, b.seq++)); };
      e.symbol_count = [&b] { return static_cast<std::uint32_t>(b.ids.size()); };
      e.release_symbols_from = [&b](std::uint32_t first) { b.ids.resize(first); };
    }
    return e;
  }

  // Adds the noise w in [-e, e] to y: a new symbol (tight; `id` shared by siblings) or remainder.
  void add_noise(Branch& b, TaylorModel& y, double e, std::uint64_t id) const {
    if (e == 0.0) return;
    if (tight()) y += TaylorModel::symbol(b.add_symbol(id), 0.0, e);
    else y.add_to_remainder(Interval::symmetric(e));
  }

  TaylorModel guard_model(const Branch& b, const Guard& g) const {
    TaylorModel t(g.constant);
    for (std::size_t v = 0; v < g.coeff.size(); ++v) {
      if (g.coeff[v] == Interval(0.0)) continue;
      TaylorModel x = b.values[v];
      t += x.scale(g.coeff[v]);
    }
    return t;
  }

  // Domain contraction to {g <= 0}. Soundness: write g = a_j s_j + rest(s) (+ remainder). A point
  // with g <= 0 has a_j s_j <= -rest(s) - r <= -L_j, L_j a lower bound of rest + remainder over the
  // whole box; so s_j <= -L_j / a_j (a_j > 0) or s_j >= -L_j / a_j (a_j < 0), rounded outward.
  // Re-parametrising s_j over that sub-interval (substitute, applied to every value of the branch
  // so the dependence stays consistent) keeps all such points. Returns false when the contracted
  // set is provably empty (some s_j interval empty, or min g > 0).
  bool contract(Branch& b, TaylorModel g) const {
    for (int pass = 0; pass < 2; ++pass) {
      if (g.range().lo() > 0) return false;
      const std::uint32_t n = static_cast<std::uint32_t>(b.ids.size());
      for (std::uint32_t j = 0; j < n; ++j) {
        const double a = g.linear(j);
        if (a == 0.0) continue;
        const double bound_lo = g.without_linear(j).range().lo();  // terms mixing s_j stay bounded
        const double slack = -bound_lo;  // a_j s_j <= slack
        double lo = -1.0, hi = 1.0;
        if (a > 0) hi = std::fmin(1.0, rounding::div_up(slack, a));
        else lo = std::fmax(-1.0, rounding::div_down(slack, a));
        if (lo > hi) return false;
        if (hi - lo >= 2.0 * (1.0 - 1e-9)) continue;  // not worth a substitution
        const auto [m, r] = center_radius(Interval(lo, hi));
        for (TaylorModel& v : b.values) if (v.depends_on(j)) v.substitute(j, m, r);
        g.substitute(j, m, r);
      }
    }
    return g.range().lo() <= 0;
  }

  // Contraction to lo <= x_v <= hi (a closed region).
  bool contract_to(Branch& b, std::size_t v, double lo, double hi) const {
    TaylorModel below = -b.values[v];  // lo - x <= 0
    below.add_constant(Interval(lo));
    if (!contract(b, below)) return false;
    TaylorModel above = b.values[v];  // x - hi <= 0 (x re-read: the contraction changed it)
    above.add_constant(Interval(-hi));
    return contract(b, above);
  }

  // Records that every true point of b has x_v in `allowed` (a guard or region it satisfies);
  // false when that contradicts the set (the branch is infeasible). Verisig model: domain
  // contraction is weak when the remainder dominates, so a branch whose range still crosses the
  // limit is shrink-wrapped to its (restricted) box, which is sound because the true points lie in
  // it; the tight model keeps its dependencies and only records the restriction.
  bool restrict(Branch& b, std::size_t v, const Interval& allowed) {
    const auto x = value_box(b, v);
    if (!x || !overlaps(*x, allowed)) return false;
    b.known[v] = intersect(b.known[v], allowed);
    if (!tight() && !allowed.contains(b.values[v].range())) shrink_wrap(b);
    return true;
  }
  // The half-line of x a one-variable guard a x + c <= 0 allows (complement: its closure's
  // complement, closed); nullopt for a guard over several variables.
  static std::optional<std::pair<std::size_t, Interval>> half_line(const Guard& g, bool complement) {
    std::optional<std::size_t> v;
    for (std::size_t i = 0; i < g.coeff.size(); ++i) {
      if (g.coeff[i] == Interval(0.0)) continue;
      if (v || g.coeff[i].contains_zero()) return std::nullopt;
      v = i;
    }
    if (!v) return std::nullopt;
    const Interval limit = -g.constant / g.coeff[*v];
    const bool below = (g.coeff[*v].lo() > 0) != complement;  // x <= limit
    return std::make_pair(*v, below ? Interval(-rounding::kInf, limit.hi()) : Interval(limit.lo(), rounding::kInf));
  }
  bool restrict_guard(Branch& b, const Guard& g, bool complement) {
    const auto h = half_line(g, complement);
    return !h || restrict(b, h->first, h->second);
  }

  void shrink_wrap(Branch& b) {
    b.ids.clear();
    for (std::size_t i = 0; i < b.values.size(); ++i) {
      const auto xb = value_box(b, i);
      const Interval x = xb ? *xb : b.values[i].range();  // an infeasible branch is dropped later
      if (!x.is_finite()) throw std::domain_error("the set became unbounded");
      const auto [c, r] = center_radius(x);
      b.values[i] = r == 0.0 ? TaylorModel(Interval(c)) : TaylorModel::symbol(b.add_symbol(symbol_id(step_, kTagWrap, i)), c, r);
    }
    ++out_.shrink_wraps;
  }

  // Runs items[i..] on b; finished branches go to `done`.
  void process(Branch b, std::size_t i, std::vector<Branch>& done) {
    const std::vector<Item>& list = items(b);
    for (; i < list.size(); ++i) {
      const Item& it = list[i];
      b.seq = 0;
      const auto var = static_cast<std::size_t>(it.variable);
      switch (it.kind) {
        case Item::Kind::assign: {
          b.values[var] = evaluate(it.expr, env(b, i));
          b.known[var] = Interval::entire();
          break;
        }
        case Item::Kind::measure: {
          const Bound& bd = it.bound;
          if (bd.kind != Bound::Kind::partition) {
            const double e = bd.kind == Bound::Kind::time ? bd.eta[static_cast<std::size_t>(step_)] : bd.eta[0];
            if (!std::isfinite(e)) throw NoBound("step " + std::to_string(step_) + " has no bound");
            TaylorModel y = evaluate(it.expr, env(b, i));
            add_noise(b, y, e, symbol_id(step_, i, b.seq++));
            b.values[var] = std::move(y);
            b.known[var] = Interval::entire();
            break;
          }
          // The set's box on the partition's axes; it must lie in the domain (else no bound holds).
          const std::size_t k = bd.variables.size();
          std::vector<Interval> x;
          for (std::size_t a = 0; a < k; ++a) {
            const auto xa = value_box(b, static_cast<std::size_t>(bd.variables[a]));
            if (!xa) return;  // infeasible branch
            x.push_back(*xa);
          }
          auto describe = [&] {
            std::string d;
            for (std::size_t a = 0; a < k; ++a) d += (a ? ", " : "") + p_.variables[static_cast<std::size_t>(bd.variables[a])] + " range " + to_string(x[a]);
            return "step " + std::to_string(step_) + ": " + d;
          };
          for (std::size_t a = 0; a < k; ++a)
            if (!bd.domain[a].contains(x[a]))
              throw LeftRegions(describe() + " leaves the " + (k == 1 ? "regions' range " : "partition's domain on that axis ") + to_string(bd.domain[a]));
          // Box r is lower < x <= upper on every axis (closed at the domain's lower edge); with
          // inexact edges a box reaches over the rounding of both of its edges.
          std::vector<std::size_t> met;
          for (std::size_t r = 0; r < bd.eta.size(); ++r) {
            bool meets = true;
            for (std::size_t a = 0; a < k && meets; ++a) {
              const double lo = bd.lower[r][a].lo();
              meets = (bd.at_domain_floor(r, a) ? x[a].hi() >= lo : x[a].hi() > lo) && x[a].lo() <= bd.upper[r][a].hi();
            }
            if (meets) met.push_back(r);
          }
          auto box_eta = [&](std::size_t r) {
            if (std::isfinite(bd.eta[r])) return bd.eta[r];
            std::string box;
            for (std::size_t a = 0; a < k; ++a) box += (a ? " x " : "") + to_string(Interval(bd.lower[r][a].lo(), bd.upper[r][a].hi()));
            throw NoBound(describe() + " meets " + (k == 1 ? "region " : "box ") + std::to_string(r) + " (" + box + "), which has no bound");
          };
          const std::uint64_t noise_id = symbol_id(step_, i, b.seq++);
          if (met.size() == 1 || o_.merge == Merge::max) {
            double e = 0.0;
            for (std::size_t r : met) e = std::fmax(e, box_eta(r));
            TaylorModel y = evaluate(it.expr, env(b, i));
            add_noise(b, y, e, noise_id);
            b.values[var] = std::move(y);
            b.known[var] = Interval::entire();
            break;
          }
          if (o_.merge == Merge::greedy) {
            shrink_wrap(b);
            if (b.family < 0) b.family = next_family_++;
          }
          const std::uint64_t seq_after = b.seq;
          for (std::size_t r : met) {
            Branch child = b;
            bool feasible = true;  // contracted to the box on every axis
            for (std::size_t a = 0; a < k && feasible; ++a) {
              const auto v = static_cast<std::size_t>(bd.variables[a]);
              const double lo = bd.lower[r][a].lo(), hi = bd.upper[r][a].hi();
              feasible = contract_to(child, v, lo, hi) && restrict(child, v, Interval(lo, hi));
            }
            if (!feasible) continue;
            child.seq = seq_after;
            TaylorModel y = evaluate(it.expr, env(child, i));
            add_noise(child, y, box_eta(r), noise_id);
            child.values[var] = std::move(y);
            child.known[var] = Interval::entire();
            process(std::move(child), i + 1, done);
          }
          return;
        }
        case Item::Kind::jump: {
          const TaylorModel g = guard_model(b, it.guard);
          Interval gr = g.range();
          if (const auto h = half_line(it.guard, false)) {  // what is known about the variable bounds g too
            const auto xb = value_box(b, h->first);
            if (!xb) return;
            const Interval gk = it.guard.coeff[h->first] * *xb + it.guard.constant;
            if (overlaps(gr, gk)) gr = intersect(gr, gk);
          }
          // The guard holds where g <= 0 (g < 0 for a strict guard).
          const bool none = it.guard.strict ? gr.lo() >= 0 : gr.lo() > 0;
          const bool all = it.guard.strict ? gr.hi() < 0 : gr.hi() <= 0;
          if (none) break;
          if (all) {
            if (apply_jump(b, it, i)) { done.push_back(std::move(b)); return; }
            break;
          }
          if (o_.merge == Merge::greedy) {  // the paper's greedy: shrink-wrap whenever a branch would split
            shrink_wrap(b);
            if (b.family < 0) b.family = next_family_++;
          }
          const TaylorModel gs = o_.merge == Merge::greedy ? guard_model(b, it.guard) : g;
          Branch in = b;
          if (contract(in, gs) && restrict_guard(in, it.guard, false)) {
            if (apply_jump(in, it, i)) done.push_back(std::move(in));
            else process(std::move(in), i + 1, done);
          }
          if (!contract(b, -gs) || !restrict_guard(b, it.guard, true)) return;
          break;
        }
      }
    }
    done.push_back(std::move(b));
  }

  // Applies the resets (simultaneously) and the mode change; true when the step ends here.
  bool apply_jump(Branch& b, const Item& it, std::size_t i) {
    std::vector<TaylorModel> next;
    for (const auto& [v, e] : it.resets) next.push_back(evaluate(e, env(b, i)));
    for (std::size_t k = 0; k < next.size(); ++k) {
      const auto v = static_cast<std::size_t>(it.resets[k].first);
      b.values[v] = std::move(next[k]);
      b.known[v] = Interval::entire();
    }
    if (it.target_mode >= 0 && it.target_mode != b.mode) {
      b.mode = it.target_mode;
      return true;
    }
    return it.target_mode >= 0;
  }

  // Removes unused symbols and renumbers the rest.
  static void compact(Branch& b) {
    std::vector<bool> used(b.ids.size(), false);
    for (const TaylorModel& v : b.values) {
      for (std::uint32_t j = 0; j < std::min<std::uint32_t>(v.symbol_span(), static_cast<std::uint32_t>(used.size())); ++j)
        if (!used[j] && v.depends_on(j)) used[j] = true;
    }
    std::vector<std::uint32_t> map(b.ids.size(), 0);
    std::vector<std::uint64_t> ids;
    for (std::size_t j = 0; j < used.size(); ++j) {
      if (!used[j]) continue;
      map[j] = static_cast<std::uint32_t>(ids.size());
      ids.push_back(b.ids[j]);
    }
    if (ids.size() == b.ids.size()) return;
    for (TaylorModel& v : b.values) v.renumber(map);
    b.ids = std::move(ids);
  }

  // Tight model: keep at most max_symbols symbols; the least important ones (by coefficient
  // magnitude relative to each variable's width) are bounded into the remainders, which then
  // become one new symbol per state variable (the box of the dropped part: Girard-style reduction).
  void reduce(Branch& b) {
    const std::size_t n = p_.state_size();
    const std::size_t cap = static_cast<std::size_t>(o_.max_symbols);
    if (b.ids.size() <= cap) return;
    std::vector<double> score(b.ids.size(), 0.0);
    for (std::size_t v = 0; v < n; ++v) {
      const TaylorModel& t = b.values[v];
      const double w = std::fmax(t.range().width(), 1e-300);
      for (std::size_t j = 0; j < t.linear().size(); ++j) score[j] += std::fabs(t.linear()[j]) / w;
      for (const auto& [m, c] : t.high())
        for (int q = 0; q < m.degree; ++q) score[m.sym[static_cast<std::size_t>(q)]] += std::fabs(c) / w;
    }
    std::vector<std::uint32_t> order(b.ids.size());
    for (std::uint32_t j = 0; j < order.size(); ++j) order[j] = j;
    std::stable_sort(order.begin(), order.end(), [&](std::uint32_t x, std::uint32_t y) { return score[x] < score[y]; });
    const std::size_t drop = b.ids.size() - (cap > n ? cap - n : 1);
    for (std::size_t k = 0; k < drop; ++k)
      for (std::size_t v = 0; v < n; ++v) b.values[v].drop_symbol(order[k]);
    compact(b);
    for (std::size_t v = 0; v < n; ++v) b.values[v].symbolize_remainder(b.add_symbol(symbol_id(step_, kTagReduce, v)));
  }

  // Join of branches (same mode) into one. For each variable, the coefficients of the symbols all
  // branches share (by id) that agree in sign are kept at their smallest magnitude c_j; the rest
  // r_b = x_b - sum c_j s_j of each branch is bounded, and the hull H of the r_b becomes a new
  // symbol. Sound for any alignment: a point x = x_b(s) of branch b is reproduced by the joined
  // model with the same shared symbol values and the new symbol chosen so that its term equals
  // r_b(s), which lies in H.
  Branch join(std::vector<Branch>& group) {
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

  std::vector<Branch> join_by_mode(std::vector<Branch> bs, bool by_family) {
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

  static bool box_contains(const std::vector<Interval>& outer, const std::vector<Interval>& inner) {
    for (std::size_t i = 0; i < outer.size(); ++i) if (!outer[i].contains(inner[i])) return false;
    return true;
  }

  // The set a branch shrink-wrapped at the end of the step stands for, exactly: per variable the
  // real interval [c - r, c + r] of its identity model (taken inward to doubles) within what is
  // known. Only such a branch may drop others (opp): a branch wrapped earlier in the step was
  // transformed after the wrap, so its box no longer describes its set.
  // nullopt when that set cannot be shown to hold a box (then the branch drops nothing).
  std::optional<std::vector<Interval>> wrapped_set(const Branch& b) const {
    using rounding::add_down;
    using rounding::add_up;
    std::vector<Interval> set;
    for (std::size_t v = 0; v < p_.state_size(); ++v) {
      const TaylorModel& t = b.values[v];
      if (!t.high().empty() || !t.remainder().contains(0.0)) return std::nullopt;
      double a = 0.0;  // the one linear coefficient of the identity model
      for (double c : t.linear()) {
        if (c == 0.0) continue;
        if (a != 0.0) return std::nullopt;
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

  std::vector<Branch> finish_step(std::vector<Branch> bs) {
    const std::size_t n = p_.state_size();
    std::vector<bool> wrapped;  // shrink-wrapped here, after every item of the step (opp)
    for (Branch& b : bs) {
      for (std::size_t v = n; v < b.values.size(); ++v) {  // locals end with the step
        b.values[v] = TaylorModel();
        b.known[v] = Interval::entire();
      }
      compact(b);
      if (tight()) reduce(b);
      bool wrap = false;
      for (std::size_t v = 0; v < n; ++v) {
        const double rw = b.values[v].remainder().width();
        if (rw > o_.shrink_wrap_abs && rw > o_.shrink_wrap_rel * b.values[v].range().width()) wrap = true;
      }
      if (wrap) shrink_wrap(b);
      wrapped.push_back(wrap);
    }
    {  // infeasible branches (no true point) go; checked last, as reduce() may narrow a range
      std::vector<Branch> feasible;
      std::vector<bool> w;
      for (std::size_t a = 0; a < bs.size(); ++a) {
        if (!box_of(bs[a], n)) continue;
        feasible.push_back(std::move(bs[a]));
        w.push_back(wrapped[a]);
      }
      bs = std::move(feasible);
      wrapped = std::move(w);
    }
    if (o_.merge == Merge::opp) {
      std::vector<std::vector<Interval>> boxes;
      std::vector<std::optional<std::vector<Interval>>> sets(bs.size());
      for (std::size_t a = 0; a < bs.size(); ++a) {
        boxes.push_back(*box_of(bs[a], n));
        if (wrapped[a]) sets[a] = wrapped_set(bs[a]);
      }
      std::vector<bool> alive(bs.size(), true);
      for (std::size_t a = 0; a < bs.size(); ++a) {
        if (!alive[a] || !sets[a]) continue;
        for (std::size_t c = 0; c < bs.size(); ++c)
          if (c != a && alive[c] && bs[c].mode == bs[a].mode && box_contains(*sets[a], boxes[c])) alive[c] = false;
      }
      std::vector<Branch> kept;
      for (std::size_t a = 0; a < bs.size(); ++a) if (alive[a]) kept.push_back(std::move(bs[a]));
      bs = std::move(kept);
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

  void record(const std::vector<Branch>& bs) {
    std::vector<BranchBox> boxes;
    for (const Branch& b : bs) {
      const auto box = box_of(b, p_.state_size());
      if (box) boxes.push_back(BranchBox{b.mode, *box});
    }
    out_.max_branches = std::max(out_.max_branches, static_cast<int>(bs.size()));
    out_.steps.push_back(std::move(boxes));
  }

  const Problem& p_;
  const Options& o_;
  SubsetResult& out_;
  const std::atomic<bool>* cancel_;
  long step_ = -1;
  int next_family_ = 0;
};

std::string verdict_of(const Problem& p, const SubsetResult& s) {
  if (p.property.kind == Property::Kind::none) return "none";
  if (s.status != "ok") return "unknown";
  if (p.property.kind == Property::Kind::reach) {
    for (const BranchBox& b : s.steps.back()) if (b.mode != p.property.mode) return "unknown";
    return "proved";
  }
  for (const auto& step : s.steps)
    for (const BranchBox& b : step)
      for (std::size_t v = 0; v < p.state_size(); ++v)
        if (p.property.box[v] && !p.property.box[v]->contains(b.box[v])) return "unknown";
  return "proved";
}

}  // namespace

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

namespace {
nlohmann::json box_json(const std::vector<Interval>& box) {
  nlohmann::json a = nlohmann::json::array();
  for (const Interval& x : box) a.push_back({x.lo(), x.hi()});
  return a;
}
}  // namespace

std::string result_json(const Problem& p, const ReachResult& r) {
  using nlohmann::json;
  const Options& o = p.options;
  json out;
  out["format"] = "sdcp-result/1";
  out["sdcp_version"] = version;
  out["model"] = name_of(o.model);
  out["options"] = {{"model", name_of(o.model)}, {"order", o.order}, {"max_symbols", o.max_symbols},
                    {"shrink_wrap", {{"remainder_abs", o.shrink_wrap_abs}, {"remainder_rel", o.shrink_wrap_rel}}},
                    {"merge", name_of(o.merge)}, {"max_branches", o.max_branches}, {"record_branches", o.record_branches}};
  out["variables"] = p.variables;
  out["modes"] = json::array();
  for (const Mode& m : p.modes) out["modes"].push_back(m.name);
  out["steps_count"] = p.steps;
  out["subset_count"] = r.subsets.size();
  std::string status = "ok", verdict = p.property.kind == Property::Kind::none ? "none" : "proved";
  int max_branches = 0, cap_hits = 0, wraps = 0;
  json subsets = json::array();
  const std::size_t K = static_cast<std::size_t>(p.steps) + 1;
  std::vector<std::optional<std::vector<Interval>>> hull_all(K);
  std::vector<bool> complete(K, true);
  std::vector<long> branch_count(K, 0);
  for (const SubsetResult& s : r.subsets) {
    if (status == "ok" && s.status != "ok") status = s.status;
    if (s.verdict != "proved" && verdict == "proved") verdict = "unknown";
    max_branches = std::max(max_branches, s.max_branches);
    cap_hits += s.branch_cap_hits;
    wraps += s.shrink_wraps;
    json js;
    js["index"] = s.index;
    js["initial"] = box_json(s.initial);
    js["status"] = s.status;
    js["error"] = s.error.empty() ? json(nullptr) : json(s.error);
    js["verdict"] = s.verdict;
    js["time_s"] = s.time_s;
    js["max_branches"] = s.max_branches;
    js["branch_cap_hits"] = s.branch_cap_hits;
    js["shrink_wraps"] = s.shrink_wraps;
    json steps = json::array();
    for (std::size_t k = 0; k < K; ++k) {
      json st;
      st["k"] = k;
      if (k >= s.steps.size() || (s.steps[k].empty() && s.status != "ok")) {
        st["hull"] = nullptr;
        complete[k] = false;
        steps.push_back(st);
        continue;
      }
      std::optional<std::vector<Interval>> h;
      json brs = json::array();
      for (const BranchBox& b : s.steps[k]) {
        if (!h) h = b.box;
        else for (std::size_t v = 0; v < b.box.size(); ++v) (*h)[v] = hull((*h)[v], b.box[v]);
        if (o.record_branches) brs.push_back({{"mode", p.modes[static_cast<std::size_t>(b.mode)].name}, {"box", box_json(b.box)}});
      }
      branch_count[k] += static_cast<long>(s.steps[k].size());
      st["hull"] = h ? box_json(*h) : json(nullptr);
      st["branch_count"] = s.steps[k].size();
      if (o.record_branches) st["branches"] = brs;
      if (h) {
        if (!hull_all[k]) hull_all[k] = h;
        else for (std::size_t v = 0; v < h->size(); ++v) (*hull_all[k])[v] = hull((*hull_all[k])[v], (*h)[v]);
      }
      steps.push_back(st);
    }
    js["steps"] = steps;
    subsets.push_back(js);
  }
  json steps = json::array();
  for (std::size_t k = 0; k < K; ++k) {
    json st;
    st["k"] = k;
    st["hull"] = complete[k] && hull_all[k] ? box_json(*hull_all[k]) : json(nullptr);
    st["branches"] = branch_count[k];
    steps.push_back(st);
  }
  out["steps"] = steps;
  out["max_branches"] = max_branches;
  out["branch_cap_hits"] = cap_hits;
  out["shrink_wraps"] = wraps;
  out["time_s"] = r.time_s;
  out["threads"] = r.threads;
  out["verdict"] = status == "ok" ? verdict : "unknown";
  out["status"] = status;
  out["subsets"] = subsets;
  return out.dump();
}

std::string verify_json(const std::string& problem_json, const std::string& base_dir, int threads) {
  const Problem p = parse_problem(problem_json, base_dir);
  return result_json(p, reach(p, threads));
}

}  // namespace sdcp
