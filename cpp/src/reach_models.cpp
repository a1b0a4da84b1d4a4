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

// Tight model, end of a step: symbols whose columns over the state are parallel are one direction of
// the set (parallel generators of a zonotope: their sum is one generator as long as all of them),
// so each such group becomes one symbol (TaylorModel::merge_symbols). The set is the same up to
// rounding, and so is the range of every combination of the state that later steps take; only
// domain contraction, which narrows one symbol at a time, sees the merged symbol instead of its
// parts. The candidates are the symbols made in this step: they all enter the state through the
// same updates (Mountain Car: the noise, the network's output and the cos remainder, through the
// velocity), so a step adds one symbol instead of three and the cap below is reached later or not
// at all. Older symbols were merged when they were made, and later linear maps keep distinct
// directions apart (a reset that makes them parallel again is not looked for). Symbols in a higher
// term stay. Columns are grouped by direction (scaled so that the largest entry is 1, rounded to
// 2^-36, hashed); a member joins when it is that multiple of the group's first column to 2^-40 of
// its size, and the residuals go into the remainders, bounded.
void SubsetEngine::merge_parallel(Branch& b) {
  const std::size_t n = p_.state_size();
  const std::size_t S = b.ids.size();
  if (S < 2) return;
  struct Column {
    std::uint64_t key;  // a hash of the largest entry's row and the direction
    double size;        // |largest entry|
    std::uint32_t j;
    std::uint32_t p;    // the largest entry's row
  };
  thread_local std::vector<std::uint32_t> fresh;  // the symbols made in this step
  thread_local std::vector<char> high;  // symbol in a term of degree >= 2
  thread_local std::vector<double> col;  // column j: the coefficients of s_j over the state, n each
  thread_local std::vector<Column> cols;
  thread_local std::vector<std::uint32_t> group;
  thread_local std::vector<double> lambda;
  fresh.clear();
  for (std::uint32_t j = 0; j < S; ++j) if (b.ids[j] >> 40 == static_cast<std::uint64_t>(step_ + 1)) fresh.push_back(j);
  if (fresh.size() < 2) return;
  high.assign(S, 0);
  for (const TaylorModel& t : b.values)  // the locals are empty at the end of a step
    for (const auto& term : t.high())
      for (int q = 0; q < term.first.degree; ++q) high[term.first.sym[static_cast<std::size_t>(q)]] = 1;
  col.resize(S * n);
  cols.clear();
  for (std::uint32_t j : fresh) {
    if (high[j]) continue;
    double* g = &col[j * n];
    for (std::size_t v = 0; v < n; ++v) g[v] = b.values[v].linear(j);
    std::size_t p = 0;
    bool finite = true;
    for (std::size_t v = 0; v < n; ++v) {
      finite = finite && std::isfinite(g[v]);
      if (std::fabs(g[v]) > std::fabs(g[p])) p = v;
    }
    if (!finite || g[p] == 0.0) continue;
    const double scale = 0x1p36 / g[p];
    std::uint64_t key = p;
    for (std::size_t v = 0; v < n; ++v) {  // |g_v / g_p| <= 1: the entry fits; rounded to nearest, so
      if (v == p) continue;                // the common ratios (+-1, 0) are far from a rounding boundary
      const double q = g[v] * scale;
      key = (key ^ static_cast<std::uint64_t>(static_cast<std::int64_t>(q + (q < 0 ? -0.5 : 0.5)))) * 0x9E3779B97F4A7C15ull;
    }
    cols.push_back({key, std::fabs(g[p]), j, static_cast<std::uint32_t>(p)});
  }
  // By key, the largest column first within a key (the group's reference), then by index.
  std::sort(cols.begin(), cols.end(), [](const Column& x, const Column& y) {
    if (x.key != y.key) return x.key < y.key;
    return x.size > y.size || (x.size == y.size && x.j < y.j);
  });
  for (std::size_t a = 0; a < cols.size();) {
    std::size_t e = a + 1;
    while (e < cols.size() && cols[e].key == cols[a].key) ++e;
    if (e - a >= 2) {
      const std::uint32_t k = cols[a].j, p = cols[a].p;
      const double* gk = &col[k * n];
      group.assign(1, k);
      lambda.assign(1, 1.0);
      double Lambda = 1.0;
      for (std::size_t m = a + 1; m < e; ++m) {
        const double* gj = &col[cols[m].j * n];
        const double l = gj[p] / gk[p];
        bool parallel = cols[m].p == p;  // (a hash collision fails here or below: not merged)
        for (std::size_t v = 0; v < n && parallel; ++v) parallel = std::fabs(gj[v] - l * gk[v]) <= 0x1p-40 * cols[m].size;
        if (!parallel) continue;
        group.push_back(cols[m].j);
        lambda.push_back(l);
        Lambda = rounding::add_up(Lambda, std::fabs(l));
      }
      if (group.size() >= 2) {
        for (TaylorModel& t : b.values) t.merge_symbols(group.data(), lambda.data(), group.size(), Lambda);
      }
    }
    a = e;
  }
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
