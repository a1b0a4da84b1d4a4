// Taylor-model operations against exact evaluation at sampled points: the value of the operation
// applied to the enclosed functions at a point (computed in interval arithmetic, so rigorously)
// must meet the model's enclosure at that point.
#include <doctest/doctest.h>

#include <iterator>
#include <random>

#include "sdcp/taylor_model.hpp"

using namespace sdcp;

namespace {
// A random model over n symbols with terms up to `deg` and a small remainder.
TaylorModel random_model(std::mt19937_64& rng, std::uint32_t n, int deg) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  TaylorModel t{Interval(u(rng))};
  for (std::uint32_t j = 0; j < n; ++j) t += TaylorModel::symbol(j, 0.0, 0.3 * u(rng));
  if (deg >= 2) {
    TaylorModel sq = multiply(TaylorModel::symbol(0, 0.0, 0.2 * u(rng)), TaylorModel::symbol(n - 1, 0.1, 0.2), deg);
    t += sq;
  }
  t.add_to_remainder(Interval(-1e-3, 2e-3));
  return t;
}
// The same coefficients, term by term (the remainders are the caller's to compare).
void check_same_polynomial(const TaylorModel& x, const TaylorModel& y) {
  CHECK(x.constant() == y.constant());
  CHECK(x.linear() == y.linear());
  REQUIRE(x.high().size() == y.high().size());
  for (auto a = x.high().begin(), b = y.high().begin(); a != x.high().end(); ++a, ++b) {
    CHECK(!(a->first < b->first));
    CHECK(!(b->first < a->first));
    CHECK(a->second == b->second);
  }
}
std::vector<double> random_point(std::mt19937_64& rng, std::uint32_t n) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> s(n);
  for (double& x : s) x = u(rng);
  return s;
}
// The model's enclosure at s must contain every value of f(values in the argument enclosures at s);
// checked at the argument enclosure's ends and middle (the remainder is an unknown in [lo, hi]).
void check_unary(Elementary f, int order, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  for (int trial = 0; trial < 50; ++trial) {
    const std::uint32_t n = 3;
    TaylorModel a = random_model(rng, n, order);
    if (f == Elementary::reciprocal) a.add_constant(Interval(3.0));  // keep away from 0
    const TaylorModel r = compose(f, a, order);
    for (int k = 0; k < 20; ++k) {
      const auto s = random_point(rng, n);
      const Interval x = a.eval(s);
      const Interval enc = r.eval(s);
      for (double w : {x.lo() + 1e-12, x.mid(), x.hi() - 1e-12}) {
        const Interval exact = apply(f, Interval(w));
        CHECK_MESSAGE(overlaps(exact, enc), name_of(f) << " order " << order << ": " << to_string(exact) << " outside " << to_string(enc));
      }
    }
  }
}
}  // namespace

TEST_CASE("taylor model arithmetic encloses the exact results at sampled points") {
  std::mt19937_64 rng(1);
  for (int order : {1, 2, 3}) {
    for (int trial = 0; trial < 100; ++trial) {
      const std::uint32_t n = 4;
      const TaylorModel a = random_model(rng, n, order), b = random_model(rng, n, order);
      const TaylorModel sum = a + b, diff = a - b, prod = multiply(a, b, order);
      TaylorModel scaled = a;
      scaled.scale(Interval(0.3, 0.31));
      const auto s = random_point(rng, n);
      const Interval xa = a.eval(s), xb = b.eval(s);
      // Near the corners of the enclosures (1e-12 inside: the enclosures' own outward rounding
      // puts their ends a few ulps outside the true values): the operation of such exact values
      // lies in the result.
      constexpr double kIn = 1e-12;
      for (double va : {xa.lo() + kIn, xa.hi() - kIn}) {
        for (double vb : {xb.lo() + kIn, xb.hi() - kIn}) {
          CHECK(overlaps(Interval(va) + Interval(vb), sum.eval(s)));
          CHECK(overlaps(Interval(va) - Interval(vb), diff.eval(s)));
          CHECK(overlaps(Interval(va) * Interval(vb), prod.eval(s)));
        }
        CHECK(scaled.eval(s).contains(Interval(va) * Interval(0.3)));
        CHECK(scaled.eval(s).contains(Interval(va) * Interval(0.31)));
      }
      CHECK(a.range().contains(xa));
      CHECK(prod.degree() <= order);
    }
  }
}

TEST_CASE("truncation, symbol dropping and symbolising keep the enclosure") {
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 100; ++trial) {
    const TaylorModel a = random_model(rng, 3, 3);
    TaylorModel t = a, d = a, z = a;
    t.truncate(1);
    d.drop_symbol(1);
    z.symbolize_remainder(3);  // the remainder becomes symbol 3
    const auto s = random_point(rng, 3);
    const Interval x = a.eval(s);
    CHECK(t.eval(s).contains(x));
    CHECK(d.range().contains(a.range().mid()));
    // z(s, s3) over s3 in [-1, 1] covers a's enclosure at s
    auto s_lo = s, s_hi = s;
    s_lo.push_back(-1.0);
    s_hi.push_back(1.0);
    CHECK(z.eval(s_lo).lo() <= x.lo());
    CHECK(z.eval(s_hi).hi() >= x.hi());
  }
}

TEST_CASE("substitution is the model on the sub-box") {
  std::mt19937_64 rng(3);
  for (int trial = 0; trial < 100; ++trial) {
    const TaylorModel a = random_model(rng, 3, 3);
    TaylorModel b = a;
    b.substitute(0, 0.25, 0.5);  // s0 = 0.25 + 0.5 t, t in [-1, 1]
    auto t = random_point(rng, 3);
    auto s = t;
    s[0] = 0.25 + 0.5 * t[0];
    CHECK(overlaps(a.eval(s), b.eval(t)));
  }
}

TEST_CASE("dense products (a flow's few symbols at high order) sum into the direct table: sorted, distinct, enclosing") {
  // Over 4 symbols at order 8 the keys take 16 bits: past the small table, into the dense one
  // when the product fills a quarter of the layout's 494 monomials.
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const TaylorModel a = random_model(rng, 4, 2);
    const TaylorModel a2 = multiply(a, a, 8), a4 = multiply(a2, a2, 8);
    const TaylorModel p = multiply(a4, a2, 8);
    CHECK(p.high().size() > 120);
    for (auto it = p.high().begin(); it != p.high().end(); ++it)
      if (std::next(it) != p.high().end()) CHECK(it->first < std::next(it)->first);
    for (int k = 0; k < 20; ++k) {
      const auto s = random_point(rng, 4);
      const Interval x = a.eval(s);
      CHECK(overlaps(p.eval(s), x * x * x * x * x * x));
    }
  }
}

TEST_CASE("fix_symbol (substitute with r = 0): the model at s_j = m, for every m and power") {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 300; ++trial) {
    const TaylorModel a = random_model(rng, 3, 3 + trial % 4);
    const int j = trial % 3;
    for (double m : {1.0, -1.0, 0.0, 0.3, u(rng)}) {
      TaylorModel b = a;
      b.substitute(static_cast<std::uint32_t>(j), m, 0.0);
      CHECK_FALSE(b.depends_on(static_cast<std::uint32_t>(j)));
      for (int k = 0; k < 4; ++k) {
        auto s = random_point(rng, 3);
        s[static_cast<std::size_t>(j)] = m;
        const Interval x = a.eval(s), y = b.eval(s);
        // x encloses poly(s) + rem with outward rounding of about 1e-16 relative
        const double pad = 1e-13 * (1.0 + x.mag());
        CHECK(y.lo() <= x.lo() + pad);
        CHECK(y.hi() >= x.hi() - pad);
      }
    }
  }
}

TEST_CASE("merge_symbols: parallel columns become one symbol, the residuals go into the remainder") {
  // Rows over symbols 0..5; symbols 1, 3, 4 have columns lambda_i times symbol 1's (lambda 1, -0.5,
  // 0.25), exactly or perturbed by delta; s'_1 = t / Lambda with t = sum_i lambda_i s_i.
  const std::uint32_t group[] = {1, 3, 4};
  const double lambda[] = {1.0, -0.5, 0.25};
  const double Lambda = 1.75;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (double delta : {0.0, 1e-9}) {
    for (int trial = 0; trial < 200; ++trial) {
      std::vector<TaylorModel> rows, merged;
      std::vector<std::vector<double>> lin;
      for (int r = 0; r < 3; ++r) {
        std::vector<double> l(6);
        for (double& x : l) x = u(rng);
        l[3] = -0.5 * l[1] + delta * u(rng);
        l[4] = 0.25 * l[1] + delta * u(rng);
        lin.push_back(l);
        rows.push_back(TaylorModel::affine(u(rng), Coefficients(l.begin(), l.end()), Interval(0.0)));
      }
      merged = rows;
      for (TaylorModel& t : merged) t.merge_symbols(group, lambda, 3, Lambda);
      for (std::size_t r = 0; r < 3; ++r) {
        CHECK(merged[r].linear(3) == 0.0);
        CHECK(merged[r].linear(4) == 0.0);
        if (delta == 0.0) {  // the same set: the same range, up to rounding
          CHECK(merged[r].linear(1) == doctest::Approx(1.75 * lin[r][1]).epsilon(1e-15));
          CHECK(merged[r].range().lo() == doctest::Approx(rows[r].range().lo()).epsilon(1e-14));
          CHECK(merged[r].range().hi() == doctest::Approx(rows[r].range().hi()).epsilon(1e-14));
        }
      }
      // Random points and the corners that push the residuals one way (a missing residual shows).
      std::vector<double> s = random_point(rng, 6);
      if (trial % 2) for (std::uint32_t j : {3u, 4u}) s[j] = ((lin[trial % 3][j] - lambda[j == 3 ? 1 : 2] * lin[trial % 3][1]) > 0) == (trial % 4 == 1) ? 1.0 : -1.0;
      auto t = s;
      t[1] = (s[1] - 0.5 * s[3] + 0.25 * s[4]) / Lambda;
      REQUIRE(std::fabs(t[1]) <= 1.0);
      for (std::size_t r = 0; r < 3; ++r) {
        const Interval widened = merged[r].eval(t) + Interval::symmetric(1e-14);
        CHECK(overlaps(rows[r].eval(s), widened));
      }
    }
  }
}

TEST_CASE("composition with elementary functions encloses them (Taylor and min-range)") {
  for (Elementary f : {Elementary::sigmoid, Elementary::tanh, Elementary::cos, Elementary::sin, Elementary::exp,
                       Elementary::reciprocal, Elementary::relu}) {
    for (int order : {1, 2, 4}) check_unary(f, order, 7u + static_cast<std::uint64_t>(order));
  }
}

TEST_CASE("range of a linear model is exact up to rounding") {
  TaylorModel t = TaylorModel::symbol(0, 1.0, 0.5) + TaylorModel::symbol(1, 0.0, -0.25);
  const Interval r = t.range();
  CHECK(r.lo() == doctest::Approx(0.25));
  CHECK(r.hi() == doctest::Approx(1.75));
  CHECK(r.lo() <= 0.25);
  CHECK(r.hi() >= 1.75);
}

TEST_CASE("derivative enclosures of sigmoid and tanh match finite differences") {
  for (double x : {-3.0, -0.5, 0.0, 0.7, 2.5}) {
    const double h = 1e-5;
    for (Elementary f : {Elementary::sigmoid, Elementary::tanh}) {
      const double fd = (apply(f, Interval(x + h)).mid() - apply(f, Interval(x - h)).mid()) / (2 * h);
      CHECK(derivative(f, 1, Interval(x)).mid() == doctest::Approx(fd).epsilon(1e-6));
      const double fd2 = (derivative(f, 1, Interval(x + h)).mid() - derivative(f, 1, Interval(x - h)).mid()) / (2 * h);
      CHECK(derivative(f, 2, Interval(x)).mid() == doctest::Approx(fd2).epsilon(1e-5));
    }
  }
}

TEST_CASE("mark_symbols marks exactly the symbols depends_on reports; negate is operator-") {
  std::mt19937_64 rng(13);
  for (int trial = 0; trial < 50; ++trial) {
    const std::uint32_t n = 2 + static_cast<std::uint32_t>(trial % 7);
    TaylorModel t = random_model(rng, n, trial % 2 == 0 ? 1 : 3);
    if (trial % 3 == 0) t.drop_symbol(static_cast<std::uint32_t>(trial) % n);  // a zero coefficient inside
    for (std::uint32_t size : {n + 2, n - 1}) {  // a mark vector longer and shorter than the span
      std::vector<char> used(size, 0);
      t.mark_symbols(used);
      for (std::uint32_t j = 0; j < size; ++j) CHECK(static_cast<bool>(used[j]) == t.depends_on(j));
    }
    std::vector<char> used(n, 0);
    used[0] = 1;  // marks are only ever set
    TaylorModel(Interval(1.0)).mark_symbols(used);
    CHECK(used[0] == 1);
    TaylorModel neg = t;
    neg.negate();
    const TaylorModel ref = -t;
    check_same_polynomial(neg, ref);
    CHECK(neg.remainder() == ref.remainder());
  }
}

TEST_CASE("products and affine maps over few symbols (dense sums) equal those over many (sparse)") {
  // Over the n = 4 symbols, ProductSum indexes its table directly (order <= 3: keys of 8 bits;
  // order 5: the hash). The same models with symbol j renamed to 28 + j (keys of 64 bits: the hash)
  // and to 40 + 7 j (order kept, span > 32: keys over 64 bits, the sparse path) must give the same
  // coefficients, renamed, and remainders that differ only by the rounding bounds, which count the
  // longer linear part's zeros.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::uint32_t n = 4;
  std::vector<std::uint32_t> spread(n), back(40 + 7 * n, 0), top(n);
  for (std::uint32_t j = 0; j < n; ++j) { spread[j] = 40 + 7 * j; back[spread[j]] = j; }
  for (std::uint32_t j = 0; j < n; ++j) { top[j] = 28 + j; back[top[j]] = j; }  // span 32: order 3's keys fill 64 bits
  auto rich = [&]() {  // every degree up to 3 over the n symbols
    TaylorModel t = random_model(rng, n, 1);
    for (int k = 0; k < 6; ++k) {
      const auto i = static_cast<std::uint32_t>(rng() % n), j = static_cast<std::uint32_t>(rng() % n);
      TaylorModel p = multiply(TaylorModel::symbol(i, 0.1 * u(rng), 0.3), TaylorModel::symbol(j, 0.0, 0.2 * u(rng)), 3);
      if (k % 2 == 0) p = multiply(p, TaylorModel::symbol(static_cast<std::uint32_t>(rng() % n), 0.0, 0.5), 3);
      t += p;
    }
    return t;
  };
  auto same = [&](TaylorModel few, const TaylorModel& many) {
    TaylorModel m = many;
    m.renumber(back);
    check_same_polynomial(few, m);
    CHECK(few.remainder().lo() == doctest::Approx(m.remainder().lo()).epsilon(1e-9));
    CHECK(few.remainder().hi() == doctest::Approx(m.remainder().hi()).epsilon(1e-9));
  };
  for (int trial = 0; trial < 40; ++trial) {
    const TaylorModel a = rich(), b = rich();
    REQUIRE(a.degree() == 3);
    TaylorModel wa = a, wb = b;
    wa.renumber(spread);
    wb.renumber(spread);
    for (int order : {2, 3, 5}) same(multiply(a, b, order), multiply(wa, wb, order));
    TaylorModel ta = a, tb = b;
    ta.renumber(top);
    tb.renumber(top);
    for (int order : {2, 3, 5}) same(multiply(a, b, order), multiply(ta, tb, order));
    Eigen::MatrixXd w(3, 2);
    w << u(rng), u(rng), u(rng), 0.0, u(rng), u(rng);
    std::vector<TaylorModel> few, many;
    affine_map(w, {0.5, -0.25, 1.0}, {a, b}, few);
    affine_map(w, {0.5, -0.25, 1.0}, {wa, wb}, many);
    for (std::size_t i = 0; i < 3; ++i) same(few[i], many[i]);
  }
}

TEST_CASE("monomial products merge the symbols; even() is every symbol's power even") {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 20000; ++trial) {
    std::vector<std::uint32_t> a(rng() % 5), b(rng() % 4);
    for (auto& s : a) s = static_cast<std::uint32_t>(rng() % 4);
    for (auto& s : b) s = static_cast<std::uint32_t>(rng() % 4);
    const Monomial p = monomial_product(monomial_of(a), monomial_of(b));
    std::vector<std::uint32_t> all = a;
    all.insert(all.end(), b.begin(), b.end());
    std::sort(all.begin(), all.end());
    REQUIRE(p.degree == static_cast<int>(all.size()));
    for (std::size_t i = 0; i < all.size(); ++i) CHECK(p.sym[i] == all[i]);
    bool even = true;
    for (std::uint32_t s = 0; s < 4; ++s) even = even && p.power_of(s) % 2 == 0;
    CHECK(p.even() == even);
  }
}

TEST_CASE("multiply_into with the second factor's ranges kept is the product without them, bit for bit") {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto same = [](const TaylorModel& x, const TaylorModel& y) {
    check_same_polynomial(x, y);
    CHECK(x.remainder() == y.remainder());
  };
  for (int trial = 0; trial < 40; ++trial) {
    TaylorModel b = random_model(rng, 3, 3);
    b += multiply(multiply(TaylorModel::symbol(1, 0.1, 0.3), TaylorModel::symbol(2, 0.0, 0.2 * u(rng)), 3),
                  TaylorModel::symbol(0, 0.0, 0.4), 3);  // a cubic part: products past the order are ranged
    const TaylorModel a0 = random_model(rng, 3, 2);
    for (int order : {1, 2, 3, 4}) {
      FactorRanges kept;
      if (order % 2 == 0) kept.poly = b.poly_range();  // given before the first product, as compose does
      TaylorModel a = a0, with, without;
      for (int k = 0; k < 3; ++k) {  // Horner-like: the same b, a new a each time
        multiply_into(a, b, order, with, &kept);
        multiply_into(a, b, order, without);
        same(with, without);
        a = with;
        a.add_constant(Interval(0.25 * u(rng)));
      }
      REQUIRE(kept.poly);
      CHECK(*kept.poly == b.poly_range());
    }
    // scale with the range given is scale with it computed
    const Interval w(0.3, 0.30001);
    TaylorModel s1 = b, s2 = b;
    s1.scale(w);
    s2.scale(w, b.range());
    same(s1, s2);
  }
}

TEST_CASE("LinearSymbols: products keep the chosen symbols linear and stay enclosures") {
  // a, b over symbols 0, 1 (full order) and 2, 3 (kept linear): the product's degree >= 2 terms
  // with 2 or 3 go into the remainder; every point value is still inside.
  TaylorModel a = TaylorModel::symbol(0, 0.5, 0.3) + TaylorModel::symbol(2, 0.0, 0.1) + TaylorModel::symbol(1, 0.1, 0.2);
  TaylorModel b = multiply(TaylorModel::symbol(0, 1.0, 0.5), TaylorModel::symbol(1, -0.2, 0.4), 4) + TaylorModel::symbol(3, 0.0, 0.05);
  b.add_to_remainder(Interval(-1e-3, 2e-3));
  const TaylorModel full = multiply(a, b, 4);
  TaylorModel mixed;
  {
    const LinearSymbols scope(2);
    mixed = multiply(a, b, 4);
    CHECK(!mixed.high().empty());
    for (const auto& [m, c] : mixed.high())
      for (int i = 0; i < m.degree; ++i) CHECK(m.sym[static_cast<std::size_t>(i)] < 2);
  }
  CHECK(multiply(a, b, 4).high().size() == full.high().size());  // the scope ended
  std::mt19937 gen(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 2000; ++k) {
    const std::vector<double> s{u(gen), u(gen), u(gen), u(gen)};
    const Interval truth = a.eval(s) * (b.polynomial_part().eval(s) + Interval(k % 2 ? -1e-3 : 2e-3));  // b's remainder at an end
    CHECK(mixed.eval(s).contains(truth));
  }
  CHECK(mixed.range().width() < 4 * full.range().width());
}

TEST_CASE("composed: the model at symbols replaced by models encloses it at every point they take") {
  // phi over s0, s1 (kept), r2, r3 (replaced) and s5 (kept linear), with mixed terms (s0 r2,
  // s0^2 r3, s1 s5); z over s0, s1, s4 and s5, with remainders, values inside [-1, 1].
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const LinearSymbols scope(5);
  int cheaper = 0;  // trials where the budget bounded a term
  for (int trial = 0; trial < 40; ++trial) {
    const auto sym = [&](std::uint32_t j, double r) { return TaylorModel::symbol(j, 0.0, r); };
    TaylorModel phi = TaylorModel(Interval(u(rng))) + sym(2, 0.7 * u(rng)) + sym(3, 0.5 * u(rng)) + sym(1, 0.3 * u(rng)) + sym(5, 0.2);
    phi += multiply(sym(0, u(rng)), sym(2, 1.0), 5);
    phi += multiply(multiply(sym(0, u(rng)), sym(0, 1.0), 5), sym(3, 1.0), 5);
    phi += multiply(multiply(sym(2, u(rng)), sym(2, 1.0), 5), sym(3, 1.0), 5);
    phi += multiply(multiply(sym(3, 0.4 * u(rng)), sym(3, 1.0), 5), multiply(sym(3, 1.0), sym(2, 1.0), 5), 5);
    phi.add_to_remainder(Interval(-1e-4, 3e-4));
    std::vector<TaylorModel> z(2);
    z[0] = sym(0, 0.3) + sym(4, 0.2) + multiply(sym(1, 0.2), sym(4, 1.0), 4) + sym(5, 0.05);
    z[0].add_to_remainder(Interval(-0.01, 0.02));
    z[1] = TaylorModel(Interval(0.1)) + multiply(sym(0, 0.4), sym(0, 1.0), 4) + sym(1, 0.3);
    z[1].add_to_remainder(Interval::symmetric(0.01));
    for (const TaylorModel& m : z) REQUIRE(Interval(-1.0, 1.0).contains(m.range()));
    const TaylorModel c = TaylorModel::composed({phi}, 2, z, 4)[0];
    const std::vector<double> budget = {0.3};  // the smallest terms bounded instead
    const TaylorModel cheap = TaylorModel::composed({phi}, 2, z, 4, &budget)[0];
    CHECK(cheap.remainder().width() >= c.remainder().width());
    cheaper += cheap.remainder().width() > c.remainder().width();
    for (const auto& [m, k] : c.high())
      for (int i = 0; i < m.degree; ++i) CHECK((m.sym[static_cast<std::size_t>(i)] < 2 || m.sym[static_cast<std::size_t>(i)] == 4));
    for (int k = 0; k < 50; ++k) {
      std::vector<double> s = {u(rng), u(rng), 0.0, 0.0, u(rng), u(rng)};
      if (k < 4) s[0] = s[1] = s[4] = s[5] = k % 2 ? 1.0 : -1.0;  // corners
      std::vector<double> at = s;
      for (std::size_t j = 0; j < 2; ++j) {
        const Interval zv = z[j].eval(s);
        at[2 + j] = zv.lo() + (zv.hi() - zv.lo()) * (k % 3 == 0 ? 0.0 : k % 3 == 1 ? 1.0 : 0.5 * (1 + u(rng)));
      }
      CHECK(c.eval(s).contains(phi.eval(at)));
      CHECK(cheap.eval(s).contains(phi.eval(at)));
    }
  }
  CHECK(cheaper > 20);
}

TEST_CASE("range_split: the range over halves of the most nonlinear symbols holds every value, within range()") {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int narrower = 0;
  for (int trial = 0; trial < 60; ++trial) {
    TaylorModel a = random_model(rng, 4, 4);
    a += multiply(multiply(TaylorModel::symbol(1, 0.2, 0.5), TaylorModel::symbol(2, -0.1, 0.4), 4), TaylorModel::symbol(1, 0.0, 0.3 * u(rng)), 4);
    const Interval whole = a.range();
    for (int split : {0, 1, 3, 8}) {
      const Interval r = a.range_split(split);
      CHECK(whole.contains(r));
      if (split == 0) CHECK(r == whole);
      if (split == 3) narrower += r.width() < whole.width();
      for (int k = 0; k < 40; ++k) {
        std::vector<double> s = random_point(rng, 4);
        if (k < 16) for (std::size_t j = 0; j < 4; ++j) s[j] = (k >> j) & 1 ? 1.0 : -1.0;  // corners
        const Interval v = a.eval(s);
        CHECK(r.contains(Interval(v.lo() + (v.hi() - v.lo()) * (k % 2))));  // the value with the remainder at an end
      }
    }
  }
  CHECK(narrower > 30);
}
