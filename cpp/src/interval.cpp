// Interval utilities and powers. The elementary functions live in elementary.cpp.
#include "sdcp/interval.hpp"

#include <cstdio>

namespace sdcp {

Interval intersect(const Interval& a, const Interval& b) {
  if (!overlaps(a, b)) throw std::domain_error("empty intersection of " + to_string(a) + " and " + to_string(b));
  return Interval(std::fmax(a.lo(), b.lo()), std::fmin(a.hi(), b.hi()));
}

Interval sqr(const Interval& x) {
  using namespace rounding;
  if (x.lo() >= 0) return Interval(mul_down(x.lo(), x.lo()), mul_up(x.hi(), x.hi()));
  if (x.hi() <= 0) return Interval(mul_down(x.hi(), x.hi()), mul_up(x.lo(), x.lo()));
  const double m = x.mag();
  return Interval(0.0, mul_up(m, m));
}

namespace {
// a^n for a >= 0, n >= 1, rounded down / up (each partial product keeps its direction, and the
// map is monotone on a >= 0, so the result is a directed bound).
double pow_nonneg(double a, int n, bool up) {
  double r = a;
  for (int i = 1; i < n; ++i) r = up ? rounding::mul_up(r, a) : rounding::mul_down(r, a);
  return r;
}
}  // namespace

Interval pow(const Interval& x, int n) {
  if (n == 0) return Interval(1.0);
  if (n < 0) return Interval(1.0) / pow(x, -n);
  if (n == 1) return x;
  if (n % 2 == 0) {
    const Interval a = sqr(x);  // |x|^2 as a nonnegative interval
    return Interval(pow_nonneg(a.lo(), n / 2, false), pow_nonneg(a.hi(), n / 2, true));
  }
  // Odd n: monotone increasing; a negative endpoint is -( |a|^n ) with the opposite direction.
  auto odd = [n](double a, bool up) { return a >= 0 ? pow_nonneg(a, n, up) : -pow_nonneg(-a, n, !up); };
  return Interval(odd(x.lo(), false), odd(x.hi(), true));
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
