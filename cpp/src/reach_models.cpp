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
  b.wrapped = true;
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
// term stay. A member of a group is a multiple of the group's first column to 2^-40 of its size,
// and the residuals go into the remainders, bounded.
void SubsetEngine::merge_parallel(Branch& b) {
  const std::size_t n = p_.state_size();
  const std::size_t S = b.ids.size();
  thread_local std::vector<std::uint32_t> fresh;  // candidates: made in this step, linear only, a finite nonzero column
  thread_local std::vector<char> high;            // symbol in a term of degree >= 2
  thread_local std::vector<double> col, size;     // candidate m's column (coefficients over the state) and its largest |entry|
  thread_local std::vector<std::size_t> row;      // where that entry is
  // Candidate indices with their ratio lambda to the group's first (its reference, lambda 1).
  thread_local std::vector<std::vector<std::pair<std::uint32_t, double>>> groups;
  thread_local std::vector<std::uint32_t> group;
  thread_local std::vector<double> lambda;
  fresh.clear();
  for (std::uint32_t j = 0; j < S; ++j) if (step_of(b.ids[j]) == step_) fresh.push_back(j);
  if (fresh.size() < 2) return;
  high.assign(S, 0);
  for (const TaylorModel& t : b.values)  // the locals are empty at the end of a step
    for (const auto& term : t.high())
      for (int q = 0; q < term.first.degree; ++q) high[term.first.sym[static_cast<std::size_t>(q)]] = 1;
  col.clear();
  size.clear();
  row.clear();
  std::size_t kept = 0;
  for (std::uint32_t j : fresh) {
    if (high[j]) continue;
    double largest = 0.0;
    std::size_t at = 0;
    bool finite = true;
    for (std::size_t v = 0; v < n; ++v) {
      const double g = b.values[v].linear(j);
      finite = finite && std::isfinite(g);
      if (std::fabs(g) > largest) { largest = std::fabs(g); at = v; }
      col.push_back(g);
    }
    if (!finite || largest == 0.0) { col.resize(col.size() - n); continue; }
    size.push_back(largest);
    row.push_back(at);
    fresh[kept++] = j;
  }
  fresh.resize(kept);
  // Each candidate joins the first group whose reference column k it is a multiple of (the ratio
  // taken at k's largest entry), else starts a group. A step makes a handful of candidates, so
  // this is pairwise; past kMaxGroups groups the rest are not compared (they stay as they are).
  constexpr std::size_t kMaxGroups = 32;
  for (auto& g : groups) g.clear();
  std::size_t used = 0;
  for (std::uint32_t m = 0; m < fresh.size(); ++m) {
    const double* gm = &col[m * n];
    bool joined = false;
    for (std::size_t g = 0; g < used && !joined; ++g) {
      const std::uint32_t k = groups[g][0].first;
      const double* gk = &col[k * n];
      const double l = gm[row[k]] / gk[row[k]];
      joined = true;
      for (std::size_t v = 0; v < n && joined; ++v) joined = std::fabs(gm[v] - l * gk[v]) <= 0x1p-40 * size[m];
      if (joined) groups[g].emplace_back(m, l);
    }
    if (joined || used == kMaxGroups) continue;
    if (groups.size() <= used) groups.emplace_back();
    groups[used++].assign(1, {m, 1.0});
  }
  for (std::size_t g = 0; g < used; ++g) {
    if (groups[g].size() < 2) continue;
    group.clear();
    lambda.clear();
    double Lambda = 0.0;
    for (const auto& [m, l] : groups[g]) {
      group.push_back(fresh[m]);
      lambda.push_back(l);
      Lambda = rounding::add_up(Lambda, std::fabs(l));
    }
    if (!std::isfinite(2.0 * Lambda * size[groups[g][0].first])) continue;  // a merged coefficient would overflow
    for (TaylorModel& t : b.values) t.merge_symbols(group.data(), lambda.data(), group.size(), Lambda);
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
