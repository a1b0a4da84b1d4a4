// Interval arithmetic: directed rounding and elementary enclosures on cases with known answers.
// (The 100,000-case property test against mpmath lives in tests/test_interval.py.)
#include <doctest/doctest.h>

#include <random>

#include "sdcp/interval.hpp"

using sdcp::Interval;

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
  const Interval e = sdcp::exp(Interval(1.0));
  CHECK(e.lo() <= 2.718281828459045);
  CHECK(e.hi() >= 2.7182818284590455);
  CHECK(e.width() <= 4 * 4.5e-16);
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
    const struct {
      Interval y;
      double ref;
    } cases[] = {{sdcp::exp(Interval(x)), std::exp(x)},
                 {sdcp::sin(Interval(x)), std::sin(x)},
                 {sdcp::cos(Interval(x)), std::cos(x)},
                 {sdcp::tanh(Interval(x)), std::tanh(x)},
                 {sdcp::sigmoid(Interval(x)), 1.0 / (1.0 + std::exp(-x))},
                 {sdcp::log(Interval(std::fabs(x) + 1e-3)), std::log(std::fabs(x) + 1e-3)}};
    for (const auto& c : cases) {
      const double tol = 8 * std::numeric_limits<double>::epsilon() * std::fmax(std::fabs(c.ref), 1e-300);
      CHECK(c.y.lo() <= c.ref + tol);
      CHECK(c.y.hi() >= c.ref - tol);
      CHECK(c.y.width() <= tol + 1e-300);
    }
  }
}
