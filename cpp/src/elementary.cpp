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

// Series coefficients as intervals, computed once: 1/n! (n! is exact in double up to 22!) and
// 1/(2n+1) for the log series.
struct Coefficients {
  std::array<Interval, 23> inv_fact;
  std::array<Interval, 16> inv_odd;
  Coefficients() {
    double f = 1.0;
    for (int n = 0; n < 23; ++n) {
      if (n > 0) f *= n;
      inv_fact[static_cast<std::size_t>(n)] = Interval(1.0) / Interval(f);
    }
    for (int n = 0; n < 16; ++n) inv_odd[static_cast<std::size_t>(n)] = Interval(1.0) / Interval(2.0 * n + 1);
  }
};
const Coefficients kCoef;
inline const Interval& inv_fact(int n) { return kCoef.inv_fact[static_cast<std::size_t>(n)]; }
inline const Interval& inv_odd(int n) { return kCoef.inv_odd[static_cast<std::size_t>(n)]; }

// m^n rounded up, m >= 0.
double pow_up(double m, int n) {
  double p = 1.0;
  for (int i = 0; i < n; ++i) p = rounding::mul_up(p, m);
  return p;
}

// sum_{n=first}^{last} c_n r^n for c_n = 1/n!, by Horner, plus the Lagrange remainder of the
// exponential series: |R| <= e^|r| |r|^(last+1) / (last+1)!, with e^|r| <= 3 for |r| <= 1.09
// (callers pass |r| <= 1).
Interval exp_series(const Interval& r, int first, int last) {
  Interval acc = inv_fact(last);
  for (int n = last - 1; n >= first; --n) acc = acc * r + inv_fact(n);
  for (int n = 0; n < first; ++n) acc = acc * r;
  const double bound = rounding::mul_up(rounding::mul_up(3.0, inv_fact(last + 1).hi()), pow_up(r.mag(), last + 1));
  return acc + Interval::symmetric(bound);
}

// Exact scaling by 2^k, widened when the result leaves the normal range (ldexp rounds there).
Interval scale2(const Interval& x, int k) {
  const double lo = std::ldexp(x.lo(), k), hi = std::ldexp(x.hi(), k);
  const bool tiny = std::fabs(lo) < 0x1p-1021 || std::fabs(hi) < 0x1p-1021;
  if (!tiny) return Interval(std::isinf(lo) ? rounding::kMax : lo, hi);
  return Interval(rounding::max(0.0, next_down(lo)), next_up(hi));
}

// exp at a point (x may be +-inf).
Interval exp_point(double x) {
  if (x > 709.79) return Interval(rounding::kMax, rounding::kInf);  // e^709.79 > max double
  if (x < -745.2) return Interval(0.0, rounding::kMinSub);           // e^-745.2 < min subnormal
  const int k = static_cast<int>(std::nearbyint(x / 0.6931471805599453));
  // r = x - k ln2, |r| <= 0.347. k * kLn2Hi is exact; the subtraction is outward.
  const Interval r = (Interval(x) - Interval(k * kLn2Hi)) - Interval(k) * kLn2Lo;
  // Terms to r^14: remainder 3 |r|^15 / 15! < 3e-19, a few thousandths of an ulp of e^r.
  return scale2(exp_series(r, 0, 14), k);
}

// exp(x) - 1 at a point with |x| <= 1 (series without the leading 1: no cancellation).
// Terms to x^18: remainder 3 |x|^19 / 19! < |x| 3e-17 for |x| <= 1, below an ulp of e^x - 1 >= 0.63 |x|.
Interval expm1_point(double x) { return exp_series(Interval(x), 1, 18); }

// log at a point x > 0: x = m 2^e, m in [sqrt(1/2), sqrt(2)); log m = 2 atanh(s), s = (m-1)/(m+1),
// 2 atanh(s) = 2 sum s^(2n+1)/(2n+1); remainder of the tail <= 2 |s|^(2N+3) / ((2N+3)(1 - s^2)).
Interval log_point(double x) {
  if (std::isinf(x)) return Interval(rounding::kMax, rounding::kInf);
  int e = 0;
  double m = std::frexp(x, &e);  // m in [0.5, 1), exact (subnormals too)
  if (m < 0.7071067811865476) {
    m *= 2;
    --e;
  }
  const Interval mi(m);
  const Interval s = (mi - Interval(1.0)) / (mi + Interval(1.0));  // m - 1 is exact (Sterbenz)
  const Interval t = sqr(s);
  constexpr int N = 11;  // |s| <= 0.1716: tail / |2 s| < 0.1716^24 / 27 < 2e-20
  Interval acc = inv_odd(N);
  for (int n = N - 1; n >= 0; --n) acc = acc * t + inv_odd(n);
  const double tail = rounding::div_up(rounding::mul_up(2.0, pow_up(s.mag(), 2 * N + 3)),
                                       rounding::mul_down(2 * N + 3, rounding::sub_down(1.0, t.hi())));
  const Interval log_m = Interval(2.0) * s * acc + Interval::symmetric(tail);
  if (e == 0) return log_m;
  return Interval(e * kLn2Hi) + (Interval(e) * kLn2Lo + log_m);  // e * kLn2Hi is exact
}

// sin and cos of a point with |x| / (pi/2) < kMaxReduction; quadrant q = k mod 4.
struct Reduced {
  Interval r;
  int q;
};
Reduced reduce_pio2(double x) {
  const double kd = std::nearbyint(x / 1.5707963267948966);
  if (kd == 0) return {Interval(x), 0};
  const Interval r = ((Interval(x) - Interval(kd * kPio2_1)) - Interval(kd * kPio2_2)) - Interval(kd) * kPio2_3;
  const auto k = static_cast<std::int64_t>(kd);
  return {r, static_cast<int>(((k % 4) + 4) % 4)};
}
// sin r = r (1 - r^2/3! + ...) to r^17, remainder |r|^19 / 19! (the r^18 term is 0);
// cos r = 1 - r^2/2! + ... to r^16, remainder |r|^18 / 18!. For |r| <= pi/4 (+ a hair) both are
// below 0.03 ulp of the result.
Interval sin_series(const Interval& r) {
  const Interval t = sqr(r);
  Interval acc = inv_fact(17);
  for (int n = 15; n >= 1; n -= 2) acc = inv_fact(n) - acc * t;
  const double rem = rounding::mul_up(inv_fact(19).hi(), pow_up(r.mag(), 19));
  return r * acc + Interval::symmetric(rem);
}
Interval cos_series(const Interval& r) {
  const Interval t = sqr(r);
  Interval acc = inv_fact(16);
  for (int n = 14; n >= 0; n -= 2) acc = inv_fact(n) - acc * t;
  const double rem = rounding::mul_up(inv_fact(18).hi(), pow_up(r.mag(), 18));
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
Interval clamp_unit(const Interval& y) { return Interval(rounding::max(y.lo(), -1.0), rounding::min(y.hi(), 1.0)); }

// Range of sin (phase 0) or cos (phase 1) over [a, b]: the endpoint values plus every extremum
// that may lie inside. Extrema of sin(x + phase pi/2) sit at x = j pi/2 with j + phase odd; the
// test "j pi/2 may lie in [a, b]" uses an outward enclosure of a/(pi/2) and b/(pi/2), so it can
// only include an extremum too many, never miss one.
Interval sincos(const Interval& x, int phase) {
  if (!x.is_finite() || x.mag() / 1.5707963267948966 >= kMaxReduction || x.width() >= 6.3) {
    return Interval(-1.0, 1.0);
  }
  if (x.lo() == x.hi()) return clamp_unit(sincos_point(x.lo(), phase));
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

// e / (e + d) for the interval e, d = 1 or 2: increasing in e (for e > -d), so each bound comes from
// one endpoint with the numerator and denominator rounded the right way (no dependency widening).
Interval ratio_increasing(const Interval& e, double d) {
  using namespace rounding;
  const double e1 = e.lo(), e2 = e.hi();
  const double lo = div_down(e1, e1 >= 0 ? add_up(e1, d) : add_down(e1, d));
  const double hi = div_up(e2, e2 >= 0 ? add_down(e2, d) : add_up(e2, d));
  return Interval(lo, hi);
}

// tanh at a point x >= 0 (odd symmetry for x < 0): x <= 0.5: expm1(2x) / (expm1(2x) + 2);
// 0.5 < x <= 20: 1 - 2 / (e^{2x} + 1); beyond: 1 - 2 e^{-2x} < tanh x < 1.
Interval tanh_point(double x) {
  if (x < 0) return -tanh_point(-x);
  if (x == 0) return Interval(0.0);
  if (x > 20) {
    const Interval e = exp_point(-2 * x);  // 2 e^{-2x} < 1e-17
    return Interval(rounding::sub_down(1.0, rounding::mul_up(2.0, e.hi())), 1.0);
  }
  if (x <= 0.5) return ratio_increasing(expm1_point(2 * x), 2.0);
  return Interval(1.0) - Interval(2.0) / (exp_point(2 * x) + Interval(1.0));
}

// sigmoid at a point: x >= 0: 1 / (1 + e^{-x}); x < 0: e^x / (e^x + 1) (no underflow of the
// relative accuracy for very negative x, where sigmoid x ~ e^x).
Interval sigmoid_point(double x) {
  if (x < 0) return ratio_increasing(exp_point(x), 1.0);
  return Interval(1.0) / (Interval(1.0) + exp_point(-x));
}

template <class F>
Interval monotone(const Interval& x, F f) {
  if (x.lo() == x.hi()) return f(x.lo());
  return Interval(f(x.lo()).lo(), f(x.hi()).hi());
}

}  // namespace

Interval exp(const Interval& x) { return monotone(x, exp_point); }

Interval log(const Interval& x) {
  if (x.hi() <= 0) throw std::domain_error("log of a non-positive interval " + to_string(x));
  if (x.lo() <= 0) return Interval(-rounding::kInf, log_point(x.hi()).hi());
  return monotone(x, log_point);
}

Interval sin(const Interval& x) { return sincos(x, 0); }
Interval cos(const Interval& x) { return sincos(x, 1); }

Interval tanh(const Interval& x) {
  const auto f = [](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : -1.0) : tanh_point(v); };
  const Interval y = monotone(x, f);
  return Interval(rounding::max(y.lo(), -1.0), rounding::min(y.hi(), 1.0));
}

Interval sigmoid(const Interval& x) {
  const auto f = [](double v) { return std::isinf(v) ? Interval(v > 0 ? 1.0 : 0.0) : sigmoid_point(v); };
  const Interval y = monotone(x, f);
  return Interval(rounding::max(y.lo(), 0.0), rounding::min(y.hi(), 1.0));
}

}  // namespace sdcp
