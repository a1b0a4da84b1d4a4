// Guards and contraction: a branch restricted to a guard or a region keeps every true point that
// satisfies it (domain contraction of its symbols, plus the interval known for a variable).
#include "reach_engine.hpp"

#include <cmath>

namespace sdcp::engine {

TaylorModel SubsetEngine::guard_model(const Branch& b, const Guard& g) const {
  TaylorModel t(g.constant);
  for (std::size_t v = 0; v < g.coeff.size(); ++v) {
    if (g.coeff[v] == Interval(0.0)) continue;
    TaylorModel x = b.values[v];
    t += x.scale(g.coeff[v]);
  }
  return t;
}

// An enclosure of the guard's form over the branch: a x_v + c from x_v's range for a guard over one
// variable (the common case, a limit; no model is built: most guards hold everywhere or nowhere),
// else the range of guard_model.
Interval SubsetEngine::guard_range(const Branch& b, const Guard& g) const {
  std::optional<std::size_t> one;
  for (std::size_t v = 0; v < g.coeff.size(); ++v) {
    if (g.coeff[v] == Interval(0.0)) continue;
    if (one) return guard_model(b, g).range();
    one = v;
  }
  if (!one) return g.constant;
  return guard_over(g, *one, b.values[*one].range());
}

// Domain contraction to {g <= 0}. Soundness: write g = a_j s_j + rest(s) (+ remainder). A point
// with g <= 0 has a_j s_j <= -rest(s) - r <= -L_j, L_j a lower bound of rest + remainder over the
// whole box; so s_j <= -L_j / a_j (a_j > 0) or s_j >= -L_j / a_j (a_j < 0), rounded outward.
// Re-parametrising s_j over that sub-interval (substitute, applied to every value of the branch
// so the dependence stays consistent) keeps all such points. Returns false when the contracted
// set is provably empty (some s_j interval empty, or min g > 0).
bool SubsetEngine::contract(Branch& b, TaylorModel g) const {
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
bool SubsetEngine::contract_to(Branch& b, std::size_t v, double lo, double hi) const {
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
bool SubsetEngine::restrict(Branch& b, std::size_t v, const Interval& allowed) {
  const auto x = value_box(b, v);
  if (!x || !overlaps(*x, allowed)) return false;
  b.known[v] = intersect(b.known[v], allowed);
  if (!tight() && !allowed.contains(b.values[v].range())) shrink_wrap(b);
  return true;
}

// The half-line of x a one-variable guard a x + c <= 0 allows (complement: its closure's
// complement, closed); nullopt for a guard over several variables.
std::optional<std::pair<std::size_t, Interval>> SubsetEngine::half_line(const Guard& g, bool complement) {
  std::optional<std::size_t> v;
  for (std::size_t i = 0; i < g.coeff.size(); ++i) {
    if (g.coeff[i] == Interval(0.0)) continue;
    if (v || g.coeff[i].contains_zero()) return std::nullopt;
    v = i;
  }
  if (!v) return std::nullopt;
  const Interval& a = g.coeff[*v];  // (+-1 for a limit: no division, the same interval)
  const Interval limit = a == Interval(1.0) ? -g.constant : a == Interval(-1.0) ? g.constant : -g.constant / a;
  const bool below = (g.coeff[*v].lo() > 0) != complement;  // x <= limit
  return std::make_pair(*v, below ? Interval(-rounding::kInf, limit.hi()) : Interval(limit.lo(), rounding::kInf));
}

bool SubsetEngine::restrict_guard(Branch& b, const Guard& g, bool complement) {
  const auto h = half_line(g, complement);
  return !h || restrict(b, h->first, h->second);
}

}  // namespace sdcp::engine
