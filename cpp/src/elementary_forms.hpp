// How sigmoid and tanh are built from enclosures of exp and expm1, and sin and cos over an interval
// from their point enclosures (private to cpp/src).
//
// Shared by the reference enclosures (elementary.cpp, interval series) and the fast ones
// (elementary_fast.cpp, a-priori bounded polynomial): one set of formulas, two kernels each (the
// fast sigmoid has its own plain-double form for the common arguments). `Exp` and `Expm1` map a
// double to an enclosure of e^x (any x) and of e^x - 1 (0 < x <= expm1_limit).
#pragma once

#include <cmath>
#include <cstdint>

#include "sdcp/interval.hpp"

namespace sdcp::forms {

// e / (e + d) for the interval e, d = 1 or 2: increasing in e (for e > -d), so each bound comes from
// one endpoint with the numerator and denominator rounded the right way (no dependency widening).
inline Interval ratio_increasing(const Interval& e, double d) {
  using namespace rounding;
  const double e1 = e.lo(), e2 = e.hi();
  const double lo = div_down(e1, e1 >= 0 ? add_up(e1, d) : add_down(e1, d));
  const double hi = div_up(e2, e2 >= 0 ? add_down(e2, d) : add_up(e2, d));
  return Interval(lo, hi);
}

// tanh at a point x >= 0 (odd symmetry for x < 0): x <= expm1_limit / 2: expm1(2x) / (expm1(2x) + 2);
// up to 20: 1 - 2 / (e^{2x} + 1); beyond: 1 - 2 e^{-2x} < tanh x < 1.
template <class Exp, class Expm1>
Interval tanh_point(double x, Exp exp, Expm1 expm1, double expm1_limit) {
  if (x < 0) return -tanh_point(-x, exp, expm1, expm1_limit);
  if (x == 0) return Interval(0.0);
  // x - x^3/3 < tanh x < x, and for x <= 2^-28, x^3/3 is below the gap under x (>= x 2^-53 for
  // normal x, one subnormal step otherwise): tanh x lies in [prev(x), x].
  if (x <= 0x1p-28) return Interval(rounding::next_down(x), x);
  if (x > 20) {
    const Interval e = exp(-2 * x);  // 2 e^{-2x} < 1e-17
    return Interval(rounding::sub_down(1.0, rounding::mul_up(2.0, e.hi())), 1.0);
  }
  if (2 * x <= expm1_limit) return ratio_increasing(expm1(2 * x), 2.0);
  return Interval(1.0) - Interval(2.0) / (exp(2 * x) + Interval(1.0));
}

// sigmoid at a point: x < 0: e^x / (e^x + 1) (keeps its relative accuracy for very negative x,
// where sigmoid x ~ e^x); x >= 0: 1 - e^{-x} / (e^{-x} + 1) (the rounding errors of the fraction
// <= 1/2 shrink with it, so the result is mostly within 1-2 ulps of the exp enclosure's width).
template <class Exp>
Interval sigmoid_point(double x, Exp exp) {
  if (x < 0) return ratio_increasing(exp(x), 1.0);
  return Interval(1.0) - ratio_increasing(exp(-x), 1.0);
}

// The range of an increasing function over x from its point enclosures at the endpoints.
template <class F>
Interval monotone(const Interval& x, F f) {
  if (x.lo() == x.hi()) return f(x.lo());
  return Interval(f(x.lo()).lo(), f(x.hi()).hi());
}

// tanh and sigmoid over an interval from a point enclosure (infinite endpoints are the limits),
// clamped to their ranges.
template <class Point>
Interval tanh_of(const Interval& x, Point point) {
  const auto f = [&](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : -1.0) : point(v); };
  const Interval y = monotone(x, f);
  return Interval(rounding::max(y.lo(), -1.0), rounding::min(y.hi(), 1.0));
}
template <class Point>
Interval sigmoid_of(const Interval& x, Point point) {
  const auto f = [&](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : 0.0) : point(v); };
  const Interval y = monotone(x, f);
  return Interval(rounding::max(y.lo(), 0.0), rounding::min(y.hi(), 1.0));
}

// pi/2 lies strictly between these neighbouring doubles (checked at 300 bits in tests/test_interval.py).
constexpr double kPio2Lo = 0x1.921fb54442d18p+0;
constexpr double kPio2Hi = 0x1.921fb54442d19p+0;

// Range of sin (phase 0) or cos (phase 1) over x from `point(v)`, an enclosure of sin(v + phase pi/2)
// at a double; for |x| within the point enclosure's range (callers send the rest to [-1, 1]). The
// endpoint values plus every extremum that may lie inside: extrema of sin(v + phase pi/2) sit at
// v = j pi/2 with j + phase odd, and "j pi/2 may lie in [a, b]" is decided from outward bounds of
// a / (pi/2) and b / (pi/2), so it can include an extremum too many, never miss one. Wider than
// 6.3 > 2 pi: every value, [-1, 1].
template <class Point>
Interval sincos_of(const Interval& x, int phase, Point point) {
  const auto clamp = [](const Interval& y) {
    return Interval(rounding::max(y.lo(), -1.0), rounding::min(y.hi(), 1.0));
  };
  const double a = x.lo(), b = x.hi();
  if (a == b) return clamp(point(a));
  if (x.width() >= 6.3) return Interval(-1.0, 1.0);
  Interval y = hull(point(a), point(b));
  const double qa = rounding::div_down(a, a >= 0 ? kPio2Hi : kPio2Lo);
  const double qb = rounding::div_up(b, b >= 0 ? kPio2Lo : kPio2Hi);
  for (double j = std::ceil(qa); j <= qb; j += 1.0) {
    const auto ji = static_cast<std::int64_t>(j) + phase;
    if (ji % 2 == 0) continue;
    const bool max = ((ji % 4) + 4) % 4 == 1;  // sin(j pi/2) = 1 for j = 1 mod 4
    y = hull(y, Interval(max ? 1.0 : -1.0));
  }
  return clamp(y);
}

}  // namespace sdcp::forms
