// The two engine models: "tight" (noise and nonlinear errors as fresh symbols, order reduction)
// and "verisig" (noise in the remainder, shrink-wrapping).
#include "reach_engine.hpp"

#include <algorithm>
#include <cmath>

namespace sdcp::engine {

TMEnv SubsetEngine::env(Branch& b, std::size_t item) const {
  TMEnv e;
  e.vars = &b.values;
  e.networks = &p_.networks;
  e.ctx.order = o_.order;
  e.ctx.slope = o_.neuron_slope;
  if (tight()) {
    // Two pointers fit std::function's local buffer: no allocation per item (the item is in b).
    b.item = item;
    e.ctx.new_symbol = [&b, this] { return b.add_symbol(symbol_id(step_, b.item, b.seq++)); };
    e.symbol_count = [&b] { return static_cast<std::uint32_t>(b.ids.size()); };
    e.release_symbols_from = [&b](std::uint32_t first) { b.ids.resize(first); };
  }
  return e;
}

// Adds the noise w in [-e, e] to y: a new symbol (tight; `id` shared by siblings) or remainder.
void SubsetEngine::add_noise(Branch& b, TaylorModel& y, double e, std::uint64_t id) const {
  if (e == 0.0) return;
  if (tight()) y += TaylorModel::symbol(b.add_symbol(id), 0.0, e);
  else y.add_to_remainder(Interval::symmetric(e));
}

void SubsetEngine::shrink_wrap(Branch& b) {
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

// Tight model: keep at most max_symbols symbols; the least important ones (by coefficient
// magnitude relative to each variable's width) are bounded into the remainders, which then
// become one new symbol per state variable (the box of the dropped part: Girard-style reduction).
void SubsetEngine::reduce(Branch& b) {
  const std::size_t n = p_.state_size();
  const std::size_t cap = static_cast<std::size_t>(o_.max_symbols);
  if (b.ids.size() <= cap) return;
  thread_local std::vector<double> score;  // per thread, reused: no allocation once warm
  thread_local std::vector<std::uint32_t> order;
  score.assign(b.ids.size(), 0.0);
  for (std::size_t v = 0; v < n; ++v) {
    const TaylorModel& t = b.values[v];
    const double w = std::fmax(t.range().width(), 1e-300);
    for (std::size_t j = 0; j < t.linear().size(); ++j) score[j] += std::fabs(t.linear()[j]) / w;
    for (const auto& [m, c] : t.high())
      for (int q = 0; q < m.degree; ++q) score[m.sym[static_cast<std::size_t>(q)]] += std::fabs(c) / w;
  }
  // The `drop` lowest scores, ties by index, in that order (the order of a stable sort: the
  // remainders sum the dropped terms in it), found by a partial sort.
  order.resize(b.ids.size());
  for (std::uint32_t j = 0; j < order.size(); ++j) order[j] = j;
  const std::size_t drop = b.ids.size() - (cap > n ? cap - n : 1);
  std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(drop), order.end(),
                    [&](std::uint32_t x, std::uint32_t y) { return score[x] < score[y] || (score[x] == score[y] && x < y); });
  for (std::size_t k = 0; k < drop; ++k)
    for (std::size_t v = 0; v < n; ++v) b.values[v].drop_symbol(order[k]);
  compact(b);
  for (std::size_t v = 0; v < n; ++v) b.values[v].symbolize_remainder(b.add_symbol(symbol_id(step_, kTagReduce, v)));
}

}  // namespace sdcp::engine
