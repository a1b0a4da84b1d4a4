// The engine's fast paths against the code they replace: the fast exp, tanh, sigmoid against the
// reference (interval-series) enclosures, and affine_map (one Eigen product) against a sum of axpys.
// (The mpmath oracle for the fast functions, 108,000 cases, is in tests/test_interval.py.)
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "sdcp/interval.hpp"
#include "sdcp/taylor_model.hpp"

using namespace sdcp;

namespace {
using Fn = Interval (*)(const Interval&);
struct Pair {
  const char* name;
  Fn fast, reference;
};
const Pair kPairs[] = {{"exp", sdcp::exp, sdcp::reference::exp},
                       {"tanh", sdcp::tanh, sdcp::reference::tanh},
                       {"sigmoid", sdcp::sigmoid, sdcp::reference::sigmoid}};
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMax = std::numeric_limits<double>::max();
constexpr double kSub = std::numeric_limits<double>::denorm_min();

// Both hold the true value, so they meet; the fast one is at most `ulps` ulps wider.
void check_point(const Pair& p, double x, double ulps) {
  const Interval f = p.fast(Interval(x)), r = p.reference(Interval(x));
  INFO(p.name, "(", x, "): fast ", to_string(f), " reference ", to_string(r));
  CHECK(overlaps(f, r));
  if (std::isfinite(f.hi()) && f.mag() > 0x1p-1022) {
    const double ulp = std::nextafter(f.mag(), kInf) - f.mag();
    CHECK(f.width() <= r.width() + ulps * ulp);
  }
}
}  // namespace

TEST_CASE("fast elementary functions meet the reference on stress points") {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> xs = {0.0, -0.0, kSub, -kSub, 1e-310, 0x1p-28, 0x1p-27, 0.175, 0.17500000000000002, 0.5,
                            20.0, 20.000000000000004, 30.0, 40.0, 700.0, 709.78, 709.7827, -700.0, -708.4,
                            -740.0, -745.1, 1000 * 0.6931471805599453, -1000 * 0.6931471805599453};
  for (int i = 0; i < 20000; ++i) {
    xs.push_back(20.0 * u(rng));
    xs.push_back(750.0 * u(rng));
    xs.push_back(std::ldexp(u(rng), static_cast<int>(-60 * std::fabs(u(rng)))));
    xs.push_back((std::round(1075 * u(rng)) + 0.5) * 0.6931471805599453);  // |r| at its largest
  }
  for (const Pair& p : kPairs) {
    for (double x : xs) {
      if (p.fast == sdcp::exp && std::fabs(x) > 709.79) continue;  // [max, inf] / [0, 2^-1074] both
      check_point(p, x, 48);
    }
  }
}

TEST_CASE("fast elementary functions at the ends of the doubles") {
  CHECK(sdcp::exp(Interval(0.0)) == Interval(1.0));
  CHECK(sdcp::exp(Interval(710.0)) == Interval(kMax, kInf));
  CHECK(sdcp::exp(Interval(-746.0)) == Interval(0.0, kSub));
  CHECK(sdcp::exp(Interval(-kInf, 0.0)) == Interval(0.0, 1.0));
  CHECK(sdcp::exp(Interval::entire()) == Interval(0.0, kInf));
  CHECK(sdcp::sigmoid(Interval::entire()) == Interval(0.0, 1.0));
  CHECK(sdcp::tanh(Interval::entire()) == Interval(-1.0, 1.0));
  CHECK(sdcp::sigmoid(Interval(0.0)) == Interval(0.5));
  CHECK(sdcp::tanh(Interval(0.0)) == Interval(0.0));
  const Interval t = sdcp::tanh(Interval(kSub));
  CHECK(t.contains(kSub));
  CHECK(t.lo() >= 0.0);
  const Interval s = sdcp::sigmoid(Interval(-kMax));  // e^x in [0, 2^-1074]
  CHECK(s.lo() == 0.0);
  CHECK(s.hi() <= 2 * kSub);
  CHECK(sdcp::sigmoid(Interval(kMax)).hi() == 1.0);
  const Interval e = sdcp::exp(Interval(-740.0));  // subnormal result: widened by a subnormal step
  CHECK(e.lo() > 0.0);
  CHECK(e.contains(sdcp::reference::exp(Interval(-740.0)).mid()));
}

TEST_CASE("fast elementary functions over wide intervals are monotone-correct") {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-30.0, 30.0);
  for (const Pair& p : kPairs) {
    for (int i = 0; i < 2000; ++i) {
      double a = u(rng), b = u(rng);
      if (a > b) std::swap(a, b);
      const Interval y = p.fast(Interval(a, b));
      // the range is [f(a), f(b)]: it holds the reference's enclosures at both ends and inside
      for (double x : {a, b, 0.5 * (a + b), a + 0.1 * (b - a)}) {
        INFO(p.name, " [", a, ", ", b, "] at ", x);
        CHECK(y.contains(p.reference(Interval(x))));
      }
    }
  }
}

namespace {
// A random model over n symbols with quadratic terms (when `high`) and a remainder.
TaylorModel random_model(std::mt19937_64& rng, std::uint32_t n, bool high) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  TaylorModel t{Interval(u(rng))};
  for (std::uint32_t j = 0; j < n; ++j) t += TaylorModel::symbol(j, 0.0, 0.3 * u(rng));
  if (high) t += multiply(TaylorModel::symbol(0, 0.0, 0.2), TaylorModel::symbol(n - 1, 0.1, 0.2 * u(rng)), 2);
  t.add_to_remainder(Interval(-1e-3 * std::fabs(u(rng)), 2e-3));
  return t;
}
}  // namespace

TEST_CASE("sigmoid_at is sigmoid at both points, bit for bit (the pair path and its fallbacks)") {
  std::mt19937_64 rng(41);
  std::uniform_real_distribution<double> wide(-700.0, 60.0), narrow(-10.0, 10.0);
  const double edges[] = {0.0, -0.0, 1e-300, -1e-300, kSub, -600.0, std::nextafter(-600.0, -kInf), 38.0,
                          std::nextafter(38.0, kInf), -745.3, 709.8, kMax, -kMax, 0.5, -0.5};
  std::vector<double> xs(std::begin(edges), std::end(edges));
  for (int i = 0; i < 20000; ++i) xs.push_back(i % 2 ? wide(rng) : narrow(rng));
  for (std::size_t i = 0; i + 1 < xs.size(); ++i) {
    for (const auto& [a, b] : {std::pair{xs[i], xs[i + 1]}, std::pair{xs[i + 1], xs[i]}, std::pair{xs[i], xs[i]}}) {
      const auto y = sigmoid_at(a, b);
      const Interval ya = sigmoid(Interval(a)), yb = sigmoid(Interval(b));
      INFO(a << " " << b);
      CHECK((y[0].lo() == ya.lo() && y[0].hi() == ya.hi()));
      CHECK((y[1].lo() == yb.lo() && y[1].hi() == yb.hi()));
    }
  }
  CHECK_THROWS(sigmoid_at(0.0, kInf));  // as Interval(inf) does
}

TEST_CASE("affine_map encloses the affine combination and matches the axpy sum") {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const bool high : {false, true}) {
    for (int trial = 0; trial < 40; ++trial) {
      const std::uint32_t n_sym = 1 + static_cast<std::uint32_t>(trial % 7) * 17;
      const Eigen::Index rows = 1 + trial % 16, cols = 1 + (trial * 7) % 16;
      Eigen::MatrixXd w(rows, cols);
      std::vector<double> b(static_cast<std::size_t>(rows));
      for (Eigen::Index i = 0; i < rows; ++i) {
        b[static_cast<std::size_t>(i)] = u(rng);
        for (Eigen::Index j = 0; j < cols; ++j) w(i, j) = trial % 3 == 0 && j % 3 == 0 ? 0.0 : 5 * u(rng);
      }
      std::vector<TaylorModel> x;
      for (Eigen::Index j = 0; j < cols; ++j) x.push_back(random_model(rng, n_sym - static_cast<std::uint32_t>(j % 3 == 1 ? 0 : n_sym / 2), high));
      std::vector<TaylorModel> z(3);  // reused buffers of another size
      affine_map(w, b, x, z);
      REQUIRE(z.size() == static_cast<std::size_t>(rows));
      for (Eigen::Index i = 0; i < rows; ++i) {
        TaylorModel sum{Interval(b[static_cast<std::size_t>(i)])};
        for (Eigen::Index j = 0; j < cols; ++j) sum.axpy(w(i, j), x[static_cast<std::size_t>(j)]);
        const TaylorModel& zi = z[static_cast<std::size_t>(i)];
        // the same set up to rounding
        CHECK(std::fabs(zi.range().width() - sum.range().width()) <= 1e-12 * (1 + sum.range().mag()));
        for (int k = 0; k < 10; ++k) {
          std::vector<double> s(n_sym);
          for (double& v : s) v = u(rng);
          // a true value: each x_j at its enclosure's end chosen by the sign of w (the extreme)
          for (const bool up : {false, true}) {
            Interval truth(b[static_cast<std::size_t>(i)]);
            for (Eigen::Index j = 0; j < cols; ++j) {
              const Interval xj = x[static_cast<std::size_t>(j)].eval(s);
              truth += Interval(w(i, j)) * Interval((w(i, j) > 0) == up ? xj.hi() : xj.lo());
            }
            CHECK(overlaps(zi.eval(s), truth));
          }
        }
      }
    }
  }
}

TEST_CASE("affine_map with an unbounded remainder takes the interval path") {
  std::vector<TaylorModel> x{TaylorModel::symbol(0, 1.0, 0.5), TaylorModel::symbol(1, -1.0, 0.25)};
  x[1].add_to_remainder(Interval(0.0, kInf));
  Eigen::MatrixXd w(2, 2);
  w << 1.0, -2.0, 0.5, 0.0;
  std::vector<TaylorModel> z;
  affine_map(w, {0.0, 1.0}, x, z);
  CHECK(z[0].remainder().lo() == -kInf);
  CHECK(z[1].remainder().is_finite());
  CHECK(z[1].range().contains(Interval(1.25, 1.75)));
}
