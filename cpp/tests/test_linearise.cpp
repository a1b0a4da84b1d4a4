// Order-1 neuron enclosures (cpp/src/linearise.cpp) against long-double evaluation.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <utility>
#include <vector>

#include "../src/linearise.hpp"

using sdcp::Elementary;
using sdcp::Interval;
using sdcp::linearise;

namespace {
long double reference(Elementary f, long double x) {
  return f == Elementary::tanh ? std::tanh(x) : 1.0L / (1.0L + std::exp(-x));
}

// f(x) - slope x at x (long double: ~1e-19 relative, far below the bound's outward rounding).
bool encloses(Elementary f, const sdcp::LinearEnclosure& e, double x) {
  const long double g = reference(f, x) - static_cast<long double>(e.slope) * x;
  const long double tol = 1e-18L * (1.0L + std::fabs(static_cast<long double>(e.slope) * x));
  return g >= e.rest.lo() - tol && g <= e.rest.hi() + tol;
}
}  // namespace

TEST_CASE("linearise encloses sigmoid and tanh on random intervals, at the ends and the critical points") {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  long failures = 0, cases = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const double scale = std::pow(10.0, -6.0 + 8.0 * unit(rng));  // widths from 1e-6 to 100
    const double c = (unit(rng) - 0.5) * (trial % 3 == 0 ? 0.0 : 2.0 * scale + 10.0 * unit(rng));
    const double l = c - scale * unit(rng), u = c + scale * unit(rng);
    for (const auto& [f, slope] : {std::pair{Elementary::tanh, sdcp::NeuronSlope::secant}, std::pair{Elementary::sigmoid, sdcp::NeuronSlope::secant},
                                  std::pair{Elementary::tanh, sdcp::NeuronSlope::min_range}, std::pair{Elementary::sigmoid, sdcp::NeuronSlope::min_range}}) {
      const auto e = linearise(f, l, u, slope);
      REQUIRE(std::isfinite(e.slope));
      REQUIRE(e.slope >= 0.0);
      // The critical points of g = f - slope x: f'(x) = slope.
      std::vector<double> xs{l, u, 0.5 * (l + u)};
      if (f == Elementary::tanh && e.slope > 0 && e.slope < 1) {
        const double xc = std::atanh(std::sqrt(1.0 - e.slope));
        xs.insert(xs.end(), {xc, -xc, std::nextafter(xc, 0.0), std::nextafter(-xc, 0.0)});
      }
      if (f == Elementary::sigmoid && e.slope > 0 && e.slope < 0.25) {
        const double s = 0.5 * (1.0 + std::sqrt(1.0 - 4.0 * e.slope));
        const double xc = std::log(s / (1.0 - s));
        xs.insert(xs.end(), {xc, -xc});
      }
      for (int k = 0; k < 16; ++k) xs.push_back(l + (u - l) * unit(rng));
      for (double x : xs) {
        if (x < l || x > u) continue;
        ++cases;
        if (!encloses(f, e, x)) ++failures;
      }
    }
  }
  CHECK(cases > 100000);
  CHECK(failures == 0);
}

TEST_CASE("linearise: the secant slope shrinks the rest where the min-range slope is loose") {
  // tanh on [-0.5, 0.5]: min-range rest [-0.069, 0.069]; the secant's about [-0.0142, 0.0142].
  const auto t = linearise(Elementary::tanh, -0.5, 0.5, sdcp::NeuronSlope::secant);
  CHECK(t.rest.width() < 0.03);
  CHECK(t.slope == doctest::Approx(std::tanh(0.5) / 0.5).epsilon(1e-9));
  // One-sided (concave part): still enclosed and narrower than the min-range rest.
  const auto s = linearise(Elementary::sigmoid, 0.5, 4.0, sdcp::NeuronSlope::secant);
  const double lam = (1.0 / (1.0 + std::exp(-4.0)) - 1.0 / (1.0 + std::exp(-0.5))) / 3.5;
  CHECK(s.slope == doctest::Approx(lam).epsilon(1e-9));
  // A point interval: slope f'(x), rest of rounding size only.
  const auto p = linearise(Elementary::tanh, 0.3, 0.3, sdcp::NeuronSlope::secant);
  CHECK(p.rest.width() < 1e-12);
  // The default keeps the min-range slope: the smaller endpoint derivative.
  const auto m = linearise(Elementary::tanh, -0.5, 0.5, sdcp::NeuronSlope::min_range);
  CHECK(m.slope == doctest::Approx(1.0 - std::tanh(0.5) * std::tanh(0.5)).epsilon(1e-9));
  CHECK(m.rest.width() > 0.13);
}
