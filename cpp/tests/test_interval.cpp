// Interval arithmetic: directed rounding and elementary enclosures on cases with known answers.
// (The 100,000-case property test against mpmath lives in tests/test_interval.py.)
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "sdcp/interval.hpp"

using sdcp::Interval;
namespace rounding = sdcp::rounding;

TEST_CASE("addition of 0.1 and 0.2 brackets the real sum") {
  const Interval s = Interval(0.1) + Interval(0.2);
  // 0.1 + 0.2 rounds to 0.30000000000000004; the exact sum of the two doubles is below it.
  CHECK(s.lo() < s.hi());
  CHECK(s.hi() == 0.1 + 0.2);
  CHECK(s.lo() == std::nextafter(0.1 + 0.2, 0.0));
}

TEST_CASE("exact operations stay thin") {
  CHECK((Interval(1.5) + Interval(2.25)).width() == 0.0);
  CHECK((Interval(3.0) * Interval(0.5)).width() == 0.0);
  CHECK((Interval(1.0) / Interval(4.0)).width() == 0.0);
  CHECK(sdcp::sqrt(Interval(9.0)) == Interval(3.0));
}

TEST_CASE("one third is enclosed by one ulp") {
  const Interval t = Interval(1.0) / Interval(3.0);
  CHECK(t.hi() == std::nextafter(t.lo(), 1.0));
  CHECK(t.lo() * 3.0 <= 1.0);
}

TEST_CASE("multiplication handles signs and zero times infinity") {
  const Interval a(-2.0, 3.0), b(-1.0, 4.0);
  CHECK(a * b == Interval(-8.0, 12.0));
  CHECK(Interval(0.0) * Interval::entire() == Interval(0.0));
  CHECK(sdcp::sqr(Interval(-2.0, 1.0)) == Interval(0.0, 4.0));
  CHECK(sdcp::pow(Interval(-2.0, 1.0), 3) == Interval(-8.0, 1.0));
  CHECK(sdcp::pow(Interval(2.0), -2) == Interval(0.25));
}

TEST_CASE("division by an interval containing zero is the whole line") {
  const Interval q = Interval(1.0) / Interval(-1.0, 1.0);
  CHECK(q.lo() == -INFINITY);
  CHECK(q.hi() == INFINITY);
}

TEST_CASE("overflow keeps the lower bound finite and sound") {
  const double big = std::numeric_limits<double>::max();
  const Interval s = Interval(big) + Interval(big);
  CHECK(s.lo() == big);
  CHECK(s.hi() == INFINITY);
}

TEST_CASE("domain errors are reported, partial domains are clipped") {
  CHECK_THROWS_AS(sdcp::sqrt(Interval(-2.0, -1.0)), std::domain_error);
  CHECK_THROWS_AS(sdcp::log(Interval(-2.0, 0.0)), std::domain_error);
  CHECK(sdcp::sqrt(Interval(-1.0, 4.0)) == Interval(0.0, 2.0));
  CHECK(sdcp::log(Interval(0.0, 1.0)).lo() == -INFINITY);
  CHECK_THROWS_AS(Interval(2.0, 1.0), std::domain_error);
  CHECK_THROWS_AS(Interval(NAN), std::domain_error);
}

TEST_CASE("elementary functions at known points") {
  CHECK(sdcp::exp(Interval(0.0)).contains(1.0));
  CHECK(sdcp::log(Interval(1.0)).contains(0.0));
  CHECK(sdcp::sin(Interval(0.0)).contains(0.0));
  CHECK(sdcp::cos(Interval(0.0)).contains(1.0));
  CHECK(sdcp::tanh(Interval(0.0)) == Interval(0.0));
  CHECK(sdcp::sigmoid(Interval(0.0)).contains(0.5));
  // e = 2.718281828459045 09...: the double 2.718281828459045 is below e.
  // The reference (interval series) is within 4 ulps, the fast exp within 16 (a fixed 8 u widening).
  for (const auto& [e, ulps] : {std::pair{sdcp::reference::exp(Interval(1.0)), 4.0}, std::pair{sdcp::exp(Interval(1.0)), 16.0}}) {
    CHECK(e.lo() <= 2.718281828459045);
    CHECK(e.hi() >= 2.7182818284590455);
    CHECK(e.width() <= ulps * 4.5e-16);
  }
}

TEST_CASE("sin and cos include interior extrema") {
  const Interval s = sdcp::sin(Interval(1.0, 2.0));  // contains pi/2
  CHECK(s.hi() == 1.0);
  const Interval c = sdcp::cos(Interval(3.0, 3.5));  // contains pi
  CHECK(c.lo() == -1.0);
  CHECK(sdcp::sin(Interval(0.0, 7.0)) == Interval(-1.0, 1.0));
  CHECK(sdcp::sin(Interval(1e300)) == Interval(-1.0, 1.0));
}

TEST_CASE("enclosures are consistent with libm to a few ulps on random points") {
  // libm is not trusted for soundness (mpmath is the oracle in Python); here it only checks that
  // the enclosures are tight and centred, which catches a wrong series or reduction.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-20.0, 20.0);
  for (int i = 0; i < 2000; ++i) {
    const double x = u(rng);
    // ulps: 8 for the series enclosures, 32 for the fast exp, tanh, sigmoid (a few ulps wider).
    const struct {
      Interval y;
      double ref;
      double ulps;
    } cases[] = {{sdcp::reference::exp(Interval(x)), std::exp(x), 8},
                 {sdcp::exp(Interval(x)), std::exp(x), 32},
                 {sdcp::sin(Interval(x)), std::sin(x), 8},
                 {sdcp::cos(Interval(x)), std::cos(x), 8},
                 {sdcp::reference::tanh(Interval(x)), std::tanh(x), 8},
                 {sdcp::tanh(Interval(x)), std::tanh(x), 32},
                 {sdcp::reference::sigmoid(Interval(x)), 1.0 / (1.0 + std::exp(-x)), 8},
                 {sdcp::sigmoid(Interval(x)), 1.0 / (1.0 + std::exp(-x)), 32},
                 {sdcp::log(Interval(std::fabs(x) + 1e-3)), std::log(std::fabs(x) + 1e-3), 8}};
    for (const auto& c : cases) {
      const double tol = c.ulps * std::numeric_limits<double>::epsilon() * std::fmax(std::fabs(c.ref), 1e-300);
      CHECK(c.y.lo() <= c.ref + tol);
      CHECK(c.y.hi() >= c.ref - tol);
      CHECK(c.y.width() <= tol + 1e-300);
    }
  }
}

TEST_CASE("tiny operands: division and sqrt residuals that underflow still round outward") {
  // Regression: the FMA residual of 2^-1074 / (3 * 2^-1074) underflows to 0, which once made the
  // quotient look exact ([q, q] with q != 1/3).
  const double dmin = std::numeric_limits<double>::denorm_min();
  const Interval q = Interval(dmin) / Interval(3 * dmin);
  CHECK(q.lo() < q.hi());
  CHECK(std::fma(q.lo(), 3.0, -1.0) < 0);  // exact sign of 3 lo - 1
  CHECK(std::fma(q.hi(), 3.0, -1.0) > 0);
  const Interval s = sdcp::sqrt(Interval(3 * dmin));  // sqrt(3) 2^-537, irrational
  CHECK(s.lo() < s.hi());
  CHECK(sdcp::sqrt(Interval(dmin)) == Interval(0x1p-537));  // exact roots of tiny numbers stay exact
  CHECK(sdcp::sqrt(Interval(0x1p-1000)) == Interval(0x1p-500));
  const Interval p = Interval(0x1p-600) * Interval(0x1.8p-500);  // 1.5 * 2^-1100 underflows
  CHECK(p.lo() == 0.0);  // the sign is known: the lower bound does not cross 0
  CHECK(p.hi() == dmin);
}

TEST_CASE("exact answers are returned exactly") {
  CHECK(sdcp::exp(Interval(0.0)) == Interval(1.0));
  CHECK(sdcp::log(Interval(1.0)) == Interval(0.0));
  CHECK(sdcp::sin(Interval(0.0)) == Interval(0.0));
  CHECK(sdcp::cos(Interval(0.0)) == Interval(1.0));
  CHECK(sdcp::sigmoid(Interval(0.0)) == Interval(0.5));
  CHECK(sdcp::pow(Interval(3.0), 5) == Interval(243.0));
  CHECK(sdcp::pow(Interval(-2.0), 11) == Interval(-2048.0));
}

TEST_CASE("infinite endpoints") {
  const double inf = INFINITY, dmin = std::numeric_limits<double>::denorm_min();
  CHECK(sdcp::exp(Interval(-inf, 0.0)) == Interval(0.0, 1.0));
  CHECK(sdcp::exp(Interval(0.0, inf)) == Interval(1.0, inf));
  CHECK(sdcp::exp(Interval(1e300)) == Interval(std::numeric_limits<double>::max(), inf));
  CHECK(sdcp::exp(Interval(-1e300)) == Interval(0.0, dmin));
  CHECK(sdcp::log(Interval(1.0, inf)) == Interval(0.0, inf));
  CHECK(sdcp::tanh(Interval::entire()) == Interval(-1.0, 1.0));
  CHECK(sdcp::sigmoid(Interval::entire()) == Interval(0.0, 1.0));
  CHECK(sdcp::sin(Interval(0.0, inf)) == Interval(-1.0, 1.0));
  CHECK(sdcp::sqrt(Interval(4.0, inf)) == Interval(2.0, inf));
  CHECK(Interval(1.0, 2.0) * Interval(0.0, inf) == Interval(0.0, inf));
  CHECK(Interval(-1.0, 2.0) * Interval(1.0, inf) == Interval(-inf, inf));
  CHECK(Interval(1.0, inf) / Interval(1.0, inf) == Interval(0.0, inf));
  CHECK(Interval(-inf, -1.0) / Interval(2.0, inf) == Interval(-inf, 0.0));
  CHECK(Interval::entire() - Interval::entire() == Interval::entire());
  CHECK_THROWS_AS(Interval{inf}, std::domain_error);
  CHECK_THROWS_AS(Interval(inf, inf), std::domain_error);
  CHECK_THROWS_AS(Interval(-inf, -inf), std::domain_error);
}

TEST_CASE("integer powers: large and extreme exponents") {
  CHECK(sdcp::pow(Interval(1.0), 1000000000) == Interval(1.0));  // square-and-multiply: fast
  CHECK(sdcp::pow(Interval(2.0), 1023) == Interval(0x1p1023));
  CHECK(sdcp::pow(Interval(2.0), 1024).hi() == INFINITY);
  CHECK(sdcp::pow(Interval(2.0), 1024).lo() == std::numeric_limits<double>::max());
  CHECK(sdcp::pow(Interval(2.0), -1074).contains(std::numeric_limits<double>::denorm_min()));
  const Interval m = sdcp::pow(Interval(2.0), std::numeric_limits<int>::min());  // 2^-2^31: (0, tiny]
  CHECK(m.lo() == 0.0);
  CHECK(m.hi() > 0.0);
  CHECK(sdcp::pow(Interval(-1.0, 2.0), -2) == Interval::entire());
}

TEST_CASE("sigmoid keeps relative accuracy far in the negative tail") {
  // sigmoid(-700) = e^-700 / (1 + e^-700) ~ 9.86e-305: a few ulps, not [0, 1/max].
  for (const auto& [s, ulps] : {std::pair{sdcp::reference::sigmoid(Interval(-700.0)), 8.0}, std::pair{sdcp::sigmoid(Interval(-700.0)), 32.0}}) {
    CHECK(s.lo() > 0.0);
    CHECK(s.width() <= ulps * (std::nextafter(s.lo(), 1.0) - s.lo()));
  }
}

TEST_CASE("midpoint stays inside and finite") {
  const double big = std::numeric_limits<double>::max(), dmin = std::numeric_limits<double>::denorm_min();
  CHECK(Interval(-big, big).mid() == 0.0);
  CHECK(Interval(big / 2, big).mid() <= big);
  CHECK(Interval(dmin, dmin).mid() == dmin);
  CHECK(Interval(1.0, INFINITY).mid() == 1.0);
  CHECK(Interval::entire().mid() == 0.0);
}

TEST_CASE("above / below step past the neighbouring doubles in every binade") {
  // The lemma rounding::above / below rest on: fl(c + e) >= succ(c) and fl(c - e) <= pred(c) for
  // every finite c, so they bound any exact value that rounds to c. Every binade from the
  // subnormals to the largest double, random significands, both signs, and the edge values.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> frac(1.0, 2.0);
  std::vector<double> cs{0.0, rounding::kMinSub, 2 * rounding::kMinSub, 0x1p-1022, rounding::next_down(0x1p-1022),
                         1.0, rounding::next_down(1.0), rounding::kMax, rounding::next_down(rounding::kMax)};
  for (int e = -1074; e <= 1023; ++e)
    for (int k = 0; k < 20; ++k) cs.push_back(std::ldexp(frac(rng), e));
  long checked = 0;
  for (double c0 : cs) {
    for (double c : {c0, -c0}) {
      REQUIRE(std::isfinite(c));
      if (!(rounding::above(c) >= rounding::next_up(c)) || !(rounding::below(c) <= rounding::next_down(c))) {
        FAIL_CHECK("above / below do not pass the neighbours of " << c);
      }
      ++checked;
    }
  }
  CHECK(checked > 80000);
}

TEST_CASE("directed products are the neighbouring doubles of the exact product, at every magnitude") {
  // mul_down / mul_up test the common case (a finite product of at least kTiny) before the others;
  // whichever path a pair takes, the result must be the largest double <= x y (mul_down) and the
  // smallest >= x y (mul_up). Exact arbiter where the residual is exact (|x y| >= 2^-960, finite):
  // the sign of fma(x, y, -d). Elsewhere (zeros, infinities, overflow, tiny products) the result
  // must bracket the product by at most one step past it, on the side the rounding asks for.
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> frac(1.0, 2.0);
  std::uniform_int_distribution<int> expo(-560, 560);
  std::vector<std::pair<double, double>> pairs;
  const double edge[] = {0.0, 1.0, rounding::kMinSub, 0x1p-1022, rounding::kTiny, rounding::next_down(rounding::kTiny),
                         rounding::kMax, rounding::kInf, 3.0, 0x1p-480, 0x1p-481, 0x1p512};
  for (double a : edge)
    for (double b : edge) pairs.emplace_back(a, b);
  for (int k = 0; k < 200000; ++k) pairs.emplace_back(std::ldexp(frac(rng), expo(rng)), std::ldexp(frac(rng), expo(rng)));
  long exact = 0;
  for (const auto& [a0, b0] : pairs) {
    for (double a : {a0, -a0}) {
      for (double b : {b0, -b0}) {
        const double lo = rounding::mul_down(a, b), hi = rounding::mul_up(a, b), p = a * b;
        if (std::isnan(p)) {  // 0 * inf: the convention 0
          CHECK(lo == 0.0);
          CHECK(hi == 0.0);
          continue;
        }
        REQUIRE(lo <= hi);
        if (std::isfinite(p) && std::fabs(p) >= rounding::kTiny) {
          ++exact;
          if (!(std::fma(a, b, -lo) >= 0 && std::fma(a, b, -rounding::next_up(lo)) < 0 && std::fma(a, b, -hi) <= 0 &&
                std::fma(a, b, -rounding::next_down(hi)) > 0))
            FAIL_CHECK("not the neighbours of " << a << " * " << b << ": [" << lo << ", " << hi << "]");
        } else if (std::isfinite(p)) {  // tiny: within one step past the nearest product
          CHECK(lo <= p);
          CHECK(hi >= p);
          CHECK(lo >= rounding::next_down(p));
          CHECK(hi <= rounding::next_up(p));
        } else {  // overflow or an infinite operand
          CHECK(((lo == p && hi == p) || (p > 0 && lo == rounding::kMax && hi == rounding::kInf) ||
                 (p < 0 && lo == -rounding::kInf && hi == -rounding::kMax)));
        }
      }
    }
  }
  CHECK(exact > 700000);
}

TEST_CASE("directed sums are the neighbouring doubles of the exact sum") {
  // add_down / add_up test the common case (a finite sum) before the others. Arbiter: the exact
  // sum in long double (64 significand bits on x86, more elsewhere) for operands at most 10 binades
  // apart, which it holds exactly; infinite operands and overflow give the IEEE sum or the largest
  // double on the inner side.
  static_assert(std::numeric_limits<long double>::digits >= 64, "needs a long double of >= 64 bits");
  std::mt19937_64 rng(19);
  std::uniform_real_distribution<double> frac(1.0, 2.0);
  std::uniform_int_distribution<int> expo(-1000, 1000), gap(-10, 10);
  long checked = 0;
  for (int k = 0; k < 200000; ++k) {
    const int e = expo(rng);
    const double a0 = std::ldexp(frac(rng), e), b0 = std::ldexp(frac(rng), std::min(1023, e + gap(rng)));
    for (double a : {a0, -a0}) {
      for (double b : {b0, -b0}) {
        const double lo = rounding::add_down(a, b), hi = rounding::add_up(a, b);
        const long double exact = static_cast<long double>(a) + static_cast<long double>(b);
        if (!std::isfinite(a + b)) {
          CHECK((a + b > 0 ? lo == rounding::kMax && hi == rounding::kInf : lo == -rounding::kInf && hi == -rounding::kMax));
          continue;
        }
        ++checked;
        if (!(static_cast<long double>(lo) <= exact && exact < static_cast<long double>(rounding::next_up(lo)) &&
              static_cast<long double>(hi) >= exact && exact > static_cast<long double>(rounding::next_down(hi))))
          FAIL_CHECK("not the neighbours of " << a << " + " << b << ": [" << lo << ", " << hi << "]");
      }
    }
  }
  CHECK(checked > 790000);
  CHECK(rounding::add_up(rounding::kInf, 1.0) == rounding::kInf);
  CHECK(rounding::add_down(-rounding::kInf, 1.0) == -rounding::kInf);
  CHECK(rounding::add_up(rounding::kMax, rounding::kMax) == rounding::kInf);
  CHECK(rounding::add_down(rounding::kMax, rounding::kMax) == rounding::kMax);
}
