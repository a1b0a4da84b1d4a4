// Proven enclosures of exp, log, sin, cos, tanh, sigmoid.
//
// No libm transcendental is trusted (glibc does not promise correct rounding). Each function is
// evaluated at an endpoint in interval arithmetic: exact-by-construction argument reduction
// (Cody-Waite constants whose products with the reduction index are exact, the leftover constant
// kept as an interval), then a truncated Taylor series with interval coefficients plus a Lagrange
// remainder interval. The range over an interval argument follows from monotonicity (exp, log,
// tanh, sigmoid) or from the endpoints plus the extrema inside (sin, cos). The constants are
// checked against mpmath at 300 bits in tests/test_interval.py.
#include <array>
#include <cstdint>

#include "sdcp/interval.hpp"

namespace sdcp {
namespace {

using rounding::next_down;
using rounding::next_up;

// ln 2 = LN2_HI + LN2_LO; LN2_HI has 32 significant bits, so k * LN2_HI is exact for |k| < 2^21.
constexpr double kLn2Hi = 0x1.62e42feep-1;
const Interval kLn2Lo(next_down(0x1.a39ef35793c76p-33), next_up(0x1.a39ef35793c76p-33));
const Interval kLn2(0x1.62e42fefa39efp-1, 0x1.62e42fefa39f0p-1);
// pi / 2 = PIO2_1 + PIO2_2 + PIO2_3; the first two have 33 bits (k * PIO2_i exact for |k| < 2^20).
constexpr double kPio2_1 = 0x1.921fb544p+0;
constexpr double kPio2_2 = 0x1.0b4611a6p-34;
const Interval kPio2_3(next_down(0x1.3198a2e037073p-69), next_up(0x1.3198a2e037073p-69));
const Interval kPio2(0x1.921fb54442d18p+0, 0x1.921fb54442d19p+0);
constexpr double kMaxReduction = 0x1p19;  // |x| / (pi/2) beyond this: sin, cos return [-1, 1]

// 1 / n! as intervals (n! is exact in double up to 22!).
struct InverseFactorials {
  std::array<Interval, 23> c;
  InverseFactorials() {
    double f = 1.0;
    for (int n = 0; n < 23; ++n) {
      if (n > 0) f *= n;
      c[static_cast<std::size_t>(n)] = Interval(1.0) / Interval(f);
    }
  }
};
const InverseFactorials kInvFact;
inline const Interval& inv_fact(int n) { return kInvFact.c[static_cast<std::size_t>(n)]; }

// sum_{n=first}^{last} c_n r^n for c_n = 1/n!, by Horner, plus the Lagrange remainder of the
// exponential series: |R| <= e^|r| |r|^(last+1) / (last+1)!, with e^|r| <= 3 for |r| <= 1.09
// (callers pass |r| <= 1).
Interval exp_series(const Interval& r, int first, int last) {
  Interval acc = inv_fact(last);
  for (int n = last - 1; n >= first; --n) acc = acc * r + inv_fact(n);
  for (int n = 0; n < first; ++n) acc = acc * r;
  const double m = r.mag();
  double bound = rounding::mul_up(3.0, inv_fact(last + 1).hi());
  for (int n = 0; n <= last; ++n) bound = rounding::mul_up(bound, m);
  return acc + Interval::symmetric(bound);
}

// Exact scaling by 2^k, widened when the result leaves the normal range (ldexp rounds there).
Interval scale2(const Interval& x, int k) {
  const double lo = std::ldexp(x.lo(), k), hi = std::ldexp(x.hi(), k);
  const bool tiny = std::fabs(lo) < 0x1p-1021 || std::fabs(hi) < 0x1p-1021;
  if (!tiny) return Interval(std::isinf(lo) ? rounding::kMax : lo, hi);
  return Interval(std::fmax(0.0, next_down(lo)), next_up(hi));
}

// exp at a point.
Interval exp_point(double x) {
  if (x > 709.79) return Interval(rounding::kMax, rounding::kInf);
  if (x < -745.2) return Interval(0.0, std::numeric_limits<double>::denorm_min());
  const int k = static_cast<int>(std::nearbyint(x / 0.6931471805599453));
  // r = x - k ln2, |r| <= 0.35 (+ a hair). k * kLn2Hi is exact; the subtraction is outward.
  const Interval r = (Interval(x) - Interval(k * kLn2Hi)) - Interval(k) * kLn2Lo;
  return scale2(exp_series(r, 0, 16), k);
}

// exp(x) - 1 at a point with |x| <= 1 (series without the leading 1: no cancellation).
Interval expm1_point(double x) { return exp_series(Interval(x), 1, 20); }

// log at a point x > 0: x = m 2^e, m in [sqrt(1/2), sqrt(2)); log m = 2 atanh(s), s = (m-1)/(m+1),
// 2 atanh(s) = 2 sum s^(2n+1)/(2n+1); remainder of the tail <= 2 |s|^(2N+3) / ((2N+3)(1 - s^2)).
Interval log_point(double x) {
  if (std::isinf(x)) return Interval(rounding::kMax, rounding::kInf);
  int e = 0;
  double m = std::frexp(x, &e);  // m in [0.5, 1), exact
  if (m < 0.7071067811865476) {
    m *= 2;
    --e;
  }
  const Interval mi(m);
  const Interval s = (mi - Interval(1.0)) / (mi + Interval(1.0));  // m - 1 is exact (Sterbenz)
  const Interval t = sqr(s);
  constexpr int N = 14;  // |s| <= 0.172: tail < 1e-23 relative
  Interval acc = Interval(1.0) / Interval(2 * N + 1);
  for (int n = N - 1; n >= 0; --n) acc = acc * t + Interval(1.0) / Interval(2 * n + 1);
  double tail = s.mag();
  for (int n = 0; n < 2 * N + 2; ++n) tail = rounding::mul_up(tail, s.mag());
  tail = rounding::div_up(rounding::mul_up(2.0, tail),
                          rounding::mul_down(2 * N + 3, rounding::sub_down(1.0, t.hi())));
  const Interval log_m = Interval(2.0) * s * acc + Interval::symmetric(tail);
  return Interval(e * kLn2Hi) + Interval(e) * kLn2Lo + log_m;  // e * kLn2Hi is exact
}

// sin and cos of a point with |x| / (pi/2) < kMaxReduction; quadrant q = k mod 4.
struct Reduced {
  Interval r;
  int q;
};
Reduced reduce_pio2(double x) {
  const double kd = std::nearbyint(x / 1.5707963267948966);
  const Interval r = ((Interval(x) - Interval(kd * kPio2_1)) - Interval(kd * kPio2_2)) - Interval(kd) * kPio2_3;
  const auto k = static_cast<std::int64_t>(kd);
  return {r, static_cast<int>(((k % 4) + 4) % 4)};
}
// sin r = r (1 - r^2/3! + ...), cos r = 1 - r^2/2! + ...; |r| <= pi/4 + tiny, terms to r^21.
Interval sin_series(const Interval& r) {
  const Interval t = sqr(r);
  Interval acc = inv_fact(21);
  for (int n = 19; n >= 1; n -= 2) acc = acc * t * Interval(-1.0) + inv_fact(n);
  double rem = inv_fact(22).hi();  // |remainder| <= |r|^22 / 22!
  for (int n = 0; n < 22; ++n) rem = rounding::mul_up(rem, r.mag());
  return r * acc + Interval::symmetric(rem);
}
Interval cos_series(const Interval& r) {
  const Interval t = sqr(r);
  Interval acc = inv_fact(20);
  for (int n = 18; n >= 0; n -= 2) acc = acc * t * Interval(-1.0) + inv_fact(n);
  double rem = inv_fact(21).hi();
  for (int n = 0; n < 21; ++n) rem = rounding::mul_up(rem, r.mag());
  return acc + Interval::symmetric(rem);
}
// phase 0: sin, phase 1: cos (cos x = sin(x + pi/2): one quadrant further).
Interval sincos_point(double x, int phase) {
  const Reduced red = reduce_pio2(x);
  switch ((red.q + phase) % 4) {
    case 0: return sin_series(red.r);
    case 1: return cos_series(red.r);
    case 2: return -sin_series(red.r);
    default: return -cos_series(red.r);
  }
}
Interval clamp_unit(const Interval& y) { return Interval(std::fmax(y.lo(), -1.0), std::fmin(y.hi(), 1.0)); }

// Range of sin (phase 0) or cos (phase 1) over [a, b]: the endpoint values plus every extremum
// that may lie inside. Extrema of sin(x + phase pi/2) sit at x = j pi/2 with j + phase odd; the
// test "j pi/2 may lie in [a, b]" uses an outward enclosure of a/(pi/2) and b/(pi/2), so it can
// only include an extremum too many, never miss one.
Interval sincos(const Interval& x, int phase) {
  if (!x.is_finite() || x.mag() / 1.5707963267948966 >= kMaxReduction || x.width() >= 6.3) {
    return Interval(-1.0, 1.0);
  }
  Interval y = hull(sincos_point(x.lo(), phase), sincos_point(x.hi(), phase));
  const double qa = (Interval(x.lo()) / kPio2).lo(), qb = (Interval(x.hi()) / kPio2).hi();
  for (double j = std::ceil(qa); j <= qb; j += 1.0) {
    const auto ji = static_cast<std::int64_t>(j) + phase;
    if (ji % 2 == 0) continue;
    const bool max = ((ji % 4) + 4) % 4 == 1;  // sin(j pi/2) = 1 for j = 1 mod 4
    y = hull(y, Interval(max ? 1.0 : -1.0));
  }
  return clamp_unit(y);
}

// tanh at a point: x/|x| small: expm1(2x) / (expm1(2x) + 2); else 1 - 2 / (e^{2x} + 1).
Interval tanh_point(double x) {
  if (x < 0) return -tanh_point(-x);
  if (x == 0) return Interval(0.0);
  if (x > 20) {
    // 1 - 2 e^{-2x} < tanh x < 1, and 2 e^{-2x} < 1e-17.
    const Interval e = exp_point(-2 * x);
    return Interval((Interval(1.0) - Interval(2.0) * e).lo(), 1.0);
  }
  if (x <= 0.5) {
    const Interval e = expm1_point(2 * x);
    return e / (e + Interval(2.0));
  }
  return Interval(1.0) - Interval(2.0) / (exp_point(2 * x) + Interval(1.0));
}

Interval sigmoid_point(double x) { return Interval(1.0) / (Interval(1.0) + exp_point(-x)); }

template <class F>
Interval monotone(const Interval& x, F f) {
  return Interval(f(x.lo()).lo(), f(x.hi()).hi());
}

}  // namespace

Interval exp(const Interval& x) {
  return Interval(std::isinf(x.lo()) ? 0.0 : exp_point(x.lo()).lo(),
                  std::isinf(x.hi()) ? rounding::kInf : exp_point(x.hi()).hi());
}

Interval log(const Interval& x) {
  if (x.hi() <= 0) throw std::domain_error("log of a non-positive interval " + to_string(x));
  return Interval(x.lo() <= 0 ? -rounding::kInf : log_point(x.lo()).lo(), log_point(x.hi()).hi());
}

Interval sin(const Interval& x) { return sincos(x, 0); }
Interval cos(const Interval& x) { return sincos(x, 1); }

Interval tanh(const Interval& x) {
  const auto f = [](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : -1.0) : tanh_point(v); };
  const Interval y = monotone(x, f);
  return Interval(std::fmax(y.lo(), -1.0), std::fmin(y.hi(), 1.0));
}

Interval sigmoid(const Interval& x) {
  const auto f = [](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : 0.0) : sigmoid_point(v); };
  const Interval y = monotone(x, f);
  return Interval(std::fmax(y.lo(), 0.0), std::fmin(y.hi(), 1.0));
}

}  // namespace sdcp
