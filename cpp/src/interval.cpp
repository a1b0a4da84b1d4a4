// Interval utilities and powers. The elementary functions live in elementary.cpp.
#include "sdcp/interval.hpp"

#include <cstdio>

namespace sdcp {

void Interval::throw_invalid(double lo, double hi) {
  if (std::isnan(lo) || std::isnan(hi)) throw std::domain_error("interval with a NaN endpoint");
  if (lo <= hi) throw std::domain_error("interval [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                        "] contains no real number");
  throw std::domain_error("interval with lo > hi: [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
}

Interval intersect(const Interval& a, const Interval& b) {
  if (!overlaps(a, b)) throw std::domain_error("empty intersection of " + to_string(a) + " and " + to_string(b));
  return Interval(rounding::max(a.lo(), b.lo()), rounding::min(a.hi(), b.hi()));
}

Interval sqr(const Interval& x) {
  using namespace rounding;
  if (x.lo() >= 0) return Interval(mul_down(x.lo(), x.lo()), mul_up(x.hi(), x.hi()));
  if (x.hi() <= 0) return Interval(mul_down(x.hi(), x.hi()), mul_up(x.lo(), x.lo()));
  const double m = x.mag();
  return Interval(0.0, mul_up(m, m));
}

namespace {
// a^n for a >= 0, n >= 1, rounded down / up by square-and-multiply: every factor is >= 0 and each
// directed product is monotone in its factors, so keeping one direction throughout gives a bound.
double pow_nonneg(double a, unsigned n, bool up) {
  const auto mul = [up](double x, double y) { return up ? rounding::mul_up(x, y) : rounding::mul_down(x, y); };
  double result = 1.0, base = a;
  for (;;) {
    if (n & 1u) result = mul(result, base);
    n >>= 1u;
    if (n == 0) return result;
    base = mul(base, base);
  }
}
}  // namespace

Interval pow(const Interval& x, int n) {
  if (n == 0) return Interval(1.0);
  // |n| as unsigned (n = INT_MIN has no int negation).
  const unsigned m = n < 0 ? 0u - static_cast<unsigned>(n) : static_cast<unsigned>(n);
  Interval y = x;
  if (m == 1) {
    y = x;
  } else if (m % 2 == 0) {
    const Interval a = sqr(x);  // |x|^2 as a nonnegative interval
    y = Interval(pow_nonneg(a.lo(), m / 2, false), pow_nonneg(a.hi(), m / 2, true));
  } else {
    // Odd: monotone increasing; a negative endpoint is -( |a|^m ) with the opposite direction.
    auto odd = [m](double a, bool up) { return a >= 0 ? pow_nonneg(a, m, up) : -pow_nonneg(-a, m, !up); };
    y = Interval(odd(x.lo(), false), odd(x.hi(), true));
  }
  return n < 0 ? Interval(1.0) / y : y;
}

Interval sqrt(const Interval& x) {
  if (x.hi() < 0) throw std::domain_error("sqrt of a negative interval " + to_string(x));
  const double lo = x.lo() < 0 ? 0.0 : x.lo();
  return Interval(rounding::sqrt_down(lo), rounding::sqrt_up(x.hi()));
}

std::string to_string(const Interval& x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "[%.17g, %.17g]", x.lo(), x.hi());
  return buf;
}

}  // namespace sdcp
