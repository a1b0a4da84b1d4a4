// The fast sin and cos (elementary_fast.cpp) against the reference interval series (elementary.cpp)
// and against identities that need no oracle: both enclosures hold the true value, so they meet;
// sin^2 + cos^2 must contain 1 and sin(2x) must meet 2 sin(x) cos(x) (2x is exact); the fast one is
// at most a few ulps wider. (The mpmath oracle, 100,000 cases, is in tests/test_interval.py.)
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "sdcp/interval.hpp"

using namespace sdcp;

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

double ulp_of(double m) { return std::nextafter(m, kInf) - m; }

// Points where the fast path is stressed: multiples of pi/2 (the reduction cancels), the tiny
// branch 2^-26, the fast limit 2^19, and ordinary arguments.
std::vector<double> stress_points() {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> k_small(-100, 100), k_big(-(1 << 19), 1 << 19);
  std::vector<double> xs = {0.0, -0.0, 0x1p-26, -0x1p-26, 0x1.0000000000001p-26, 1e-310, 0x1p19,
                            -0x1p19, std::nextafter(0x1p19, kInf), 0.7853981633974483, 3.0, -3.6};
  for (int i = 0; i < 20000; ++i) {
    xs.push_back(4.0 * u(rng));
    xs.push_back(1e5 * u(rng));
    const int k = i % 2 ? k_small(rng) : k_big(rng);
    double x = k * 1.5707963267948966;
    for (int s = static_cast<int>(4 * u(rng)); s != 0; s += s > 0 ? -1 : 1) x = std::nextafter(x, s > 0 ? kInf : -kInf);
    xs.push_back(x);
    xs.push_back(std::ldexp(u(rng), -static_cast<int>(40 * std::fabs(u(rng)))));
  }
  return xs;
}
}  // namespace

TEST_CASE("fast sin and cos meet the reference and keep sin^2 + cos^2 = 1 at points") {
  for (double x : stress_points()) {
    const Interval X(x), s = sdcp::sin(X), c = sdcp::cos(X);
    const Interval rs = reference::sin(X), rc = reference::cos(X);
    INFO("x = ", x, ": sin ", to_string(s), " ref ", to_string(rs), "; cos ", to_string(c), " ref ", to_string(rc));
    CHECK(overlaps(s, rs));
    CHECK(overlaps(c, rc));
    CHECK((sqr(s) + sqr(c)).contains(1.0));
    if (std::fabs(x) <= 0x1p18) CHECK(overlaps(sdcp::sin(Interval(2 * x)), Interval(2.0) * s * c));
    CHECK(s.width() <= rs.width() + 8 * ulp_of(s.mag()));
    CHECK(c.width() <= rc.width() + 8 * ulp_of(c.mag()));
  }
}

TEST_CASE("fast sin and cos over intervals hold the reference's range up to ulps") {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0), w(0.0, 7.0);
  for (int i = 0; i < 50000; ++i) {
    const double a = (i % 3 == 0 ? 1e4 : 5.0) * u(rng);
    const Interval x(a, a + (i % 2 ? w(rng) : std::ldexp(w(rng), -20)));
    for (int phase = 0; phase < 2; ++phase) {
      const Interval f = phase ? sdcp::cos(x) : sdcp::sin(x), r = phase ? reference::cos(x) : reference::sin(x);
      INFO((phase ? "cos(" : "sin("), to_string(x), ") = ", to_string(f), ", reference ", to_string(r));
      // same extrema test, endpoints within ulps: the two meet and differ by a few ulps a side
      CHECK(overlaps(f, r));
      CHECK(f.lo() >= r.lo() - 8 * ulp_of(r.mag()));
      CHECK(f.hi() <= r.hi() + 8 * ulp_of(r.mag()));
      CHECK(f.lo() >= -1.0);
      CHECK(f.hi() <= 1.0);
    }
  }
}

TEST_CASE("fast sin and cos at the edges") {
  CHECK(sdcp::sin(Interval(0.0)) == Interval(0.0));
  CHECK(sdcp::cos(Interval(0.0)) == Interval(1.0));
  CHECK(sdcp::sin(Interval(-0.0)).contains(0.0));
  CHECK(sdcp::sin(Interval(0.0, kInf)) == Interval(-1.0, 1.0));
  CHECK(sdcp::cos(Interval(-kInf, 0.0)) == Interval(-1.0, 1.0));
  CHECK(sdcp::sin(Interval(1e300)) == reference::sin(Interval(1e300)));  // beyond 2^19: the reference
  CHECK(sdcp::cos(Interval(6e5)) == reference::cos(Interval(6e5)));
  CHECK(sdcp::sin(Interval(0.0, 6.3)) == Interval(-1.0, 1.0));
  const Interval s = sdcp::sin(Interval(1.0, 2.0));  // holds the maximum at pi/2
  CHECK(s.hi() == 1.0);
  CHECK(s.lo() <= std::sin(1.0));
  const Interval c = sdcp::cos(Interval(3.0, 3.5));  // the minimum at pi
  CHECK(c.lo() == -1.0);
  const Interval tiny = sdcp::sin(Interval(std::numeric_limits<double>::denorm_min()));
  CHECK(tiny.lo() == 0.0);
  CHECK(tiny.hi() == std::numeric_limits<double>::denorm_min());
}
