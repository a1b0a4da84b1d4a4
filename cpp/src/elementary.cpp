// Proven enclosures of log and the reference enclosures of exp, tanh, sigmoid, sin, cos (the fast
// ones in elementary_fast.cpp are tested against these and call them beyond their ranges).
//
// No libm transcendental is trusted (glibc does not promise correct rounding). Each function is
// evaluated at an endpoint in interval arithmetic: exact-by-construction argument reduction
// (Cody-Waite constants whose products with the reduction index are exact, the leftover constant
// kept as an interval), then a truncated Taylor series with interval coefficients plus a Lagrange
// remainder interval. The range over an interval argument follows from monotonicity (exp, log,
// tanh, sigmoid) or from the endpoints plus the extrema inside (sin, cos: forms::sincos_of). The constants are
// checked against mpmath at 300 bits in tests/test_interval.py.
#include <array>
#include <cstdint>

#include "elementary_forms.hpp"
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

// Remainder bounds as constants (computed once, rounded up), valid while |r| <= the stated radius;
// beyond it (never on the paths below, but kept rigorous) the bound is recomputed from |r|.
// exp: 3 |r|^15 / 15! <= kExpRem for |r| <= 0.35.
const double kExpRem = rounding::mul_up(rounding::mul_up(3.0, pow_up(0.35, 15)), inv_fact(15).hi());
// expm1: 3 |r|^21 / 21! <= |r|^2 kExpm1Rem for |r| <= 1.
const double kExpm1Rem = rounding::mul_up(3.0, inv_fact(21).hi());
// sin: |r|^19 / 19! <= |r| kSinRem, cos: |r|^18 / 18! <= kCosRem for |r| <= 0.786 (pi/4 + margin).
const double kSinRem = rounding::mul_up(pow_up(0.786, 18), inv_fact(19).hi());
const double kCosRem = rounding::mul_up(pow_up(0.786, 18), inv_fact(18).hi());

// A reduced argument r = s + d: s a double (the bulk), d a small interval (the exact rounding errors
// of the reduction and the constant tails). Series are written as s + (d + small correction), so
// the only rounding at the size of the result is the final sum: enclosures of about 1-2 ulps.
struct Reduced {
  double s;
  Interval d;
  int q;  // quadrant, for sin and cos
};

// s - t as s' + d exactly (TwoSum), d kept as a point interval.
inline Reduced exact_sub(double s, double t, int q) {
  const double h = s - t;
  return {h, Interval(rounding::two_sum_err(s, -t, h)), q};
}

// e^r (with_one) or e^r - 1 for r = s + d, |r| <= 1: e^r = 1 + s + (d + r^2 Q(r)) + R with
// Q(r) = sum_{n=2}^{last} r^(n-2) / n! by Horner and the Lagrange remainder
// |R| <= e^|r| |r|^(last+1) / (last+1)!, e^|r| <= 3. With the leading 1, 1 + s is split exactly
// (TwoSum) so the only rounding at the size of the result is the last addition.
Interval exp_series(double s, const Interval& d, bool with_one, int last) {
  const Interval r = Interval(s) + d;
  Interval q = inv_fact(last);
  for (int n = last - 1; n >= 2; --n) q = q * r + inv_fact(n);
  const double m = r.mag();
  double rem;
  if (m == 0) rem = 0.0;  // r = 0 exactly: e^0 = 1, no remainder
  else if (with_one && last == 14 && m <= 0.35) rem = kExpRem;
  else if (!with_one && last == 20 && m <= 1.0) rem = rounding::mul_up(rounding::mul_up(m, m), kExpm1Rem);
  else rem = rounding::mul_up(rounding::mul_up(3.0, inv_fact(last + 1).hi()), pow_up(m, last + 1));
  const Interval tail = d + sqr(r) * q + Interval::symmetric(rem);
  if (!with_one) return Interval(s) + tail;
  const double h = 1.0 + s;
  return Interval(h) + (Interval(rounding::two_sum_err(1.0, s, h)) + tail);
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
  if (k == 0) return exp_series(x, Interval(0.0), true, 14);
  // r = x - k ln2 = (x - k kLn2Hi) - k kLn2Lo, |r| <= 0.347; k * kLn2Hi is exact.
  Reduced red = exact_sub(x, k * kLn2Hi, 0);
  red.d -= Interval(k) * kLn2Lo;
  // Terms to r^14: remainder 3 |r|^15 / 15! < 3e-19, a few thousandths of an ulp of e^r.
  return scale2(exp_series(red.s, red.d, true, 14), k);
}

// exp(x) - 1 at a point with |x| <= 1 (series without the leading 1: no cancellation).
// Terms to x^20: remainder 3 |x|^21 / 21! < |x| 6e-20 for |x| <= 1, far below an ulp of
// e^x - 1 >= 0.63 |x|.
Interval expm1_point(double x) { return exp_series(x, Interval(0.0), false, 20); }

// Tail of the log series after the s^(2N+1) term: 2 |s|^(2N+3) / ((2N+3)(1 - s^2)), s2 >= s^2.
constexpr int kLogTerms = 11;  // |s| <= 0.1716: tail / |2 s| < 0.1716^24 / 25 < 2e-20
double log_tail(double m, double s2) {
  return rounding::div_up(rounding::mul_up(2.0, pow_up(m, 2 * kLogTerms + 3)),
                          rounding::mul_down(2 * kLogTerms + 3, rounding::sub_down(1.0, s2)));
}
// log_tail(m) <= m kLogRem for m <= 0.1716.
const double kLogRem = rounding::div_up(log_tail(0.1716, rounding::mul_up(0.1716, 0.1716)), 0.1716);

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
  // log m = 2s + 2s t (1/3 + t/5 + ...): the correction is < 0.03 of the result, so its rounding
  // errors hardly show; the width is that of s plus the final sums.
  Interval acc = inv_odd(kLogTerms);
  for (int n = kLogTerms - 1; n >= 1; --n) acc = acc * t + inv_odd(n);
  const double tail = s.mag() <= 0.1716 ? rounding::mul_up(s.mag(), kLogRem) : log_tail(s.mag(), t.hi());
  const Interval two_s = Interval(2.0) * s;  // exact
  const Interval log_m = two_s + (two_s * t * acc + Interval::symmetric(tail));
  if (e == 0) return log_m;
  return Interval(e * kLn2Hi) + (Interval(e) * kLn2Lo + log_m);  // e * kLn2Hi is exact
}

// x - k pi/2 for |x| / (pi/2) < kMaxReduction; quadrant q = k mod 4. k * kPio2_1 and k * kPio2_2
// are exact; both subtractions are split exactly (TwoSum), the tail k * kPio2_3 is an interval.
Reduced reduce_pio2(double x) {
  const double kd = std::nearbyint(x / 1.5707963267948966);
  if (kd == 0) return {x, Interval(0.0), 0};
  const Reduced r1 = exact_sub(x, kd * kPio2_1, 0);
  const Reduced r2 = exact_sub(r1.s, kd * kPio2_2, 0);
  const auto k = static_cast<std::int64_t>(kd);
  return {r2.s, (r1.d + r2.d) - Interval(kd) * kPio2_3, static_cast<int>(((k % 4) + 4) % 4)};
}
// sin r = s + (d + r t Q(t)), t = r^2, Q(t) = -1/3! + t/5! - ... to r^17, remainder |r|^19 / 19!;
// cos r = 1 + t P(t), P(t) = -1/2! + t/4! - ... to r^16, remainder |r|^18 / 18!. For |r| <= pi/4
// (+ a hair) both remainders are below 0.03 ulp of the result.
Interval sin_series(const Reduced& red) {
  const Interval r = Interval(red.s) + red.d;
  const Interval t = sqr(r);
  Interval q = inv_fact(17);
  for (int n = 15; n >= 3; n -= 2) q = inv_fact(n) - q * t;
  const double m = r.mag();
  const double rem = m <= 0.786 ? rounding::mul_up(m, kSinRem) : rounding::mul_up(inv_fact(19).hi(), pow_up(m, 19));
  return Interval(red.s) + (red.d - r * t * q + Interval::symmetric(rem));
}
Interval cos_series(const Reduced& red) {
  const Interval r = Interval(red.s) + red.d;
  const Interval t = sqr(r);
  Interval p = inv_fact(16);
  for (int n = 14; n >= 2; n -= 2) p = inv_fact(n) - p * t;
  const double m = r.mag();
  const double rem = m == 0 ? 0.0 : m <= 0.786 ? kCosRem : rounding::mul_up(inv_fact(18).hi(), pow_up(m, 18));
  return Interval(1.0) - (t * p + Interval::symmetric(rem));
}
// phase 0: sin, phase 1: cos (cos x = sin(x + pi/2): one quadrant further).
Interval sincos_point(double x, int phase) {
  const Reduced red = reduce_pio2(x);
  switch ((red.q + phase) % 4) {
    case 0: return sin_series(red);
    case 1: return cos_series(red);
    case 2: return -sin_series(red);
    default: return -cos_series(red);
  }
}
// sin (phase 0) or cos (phase 1) over x; beyond the reduction's range, every value.
Interval sincos(const Interval& x, int phase) {
  if (x.mag() / 1.5707963267948966 >= kMaxReduction) return Interval(-1.0, 1.0);  // +-inf too
  return forms::sincos_of(x, phase, [phase](double v) { return sincos_point(v, phase); });
}

}  // namespace

Interval log(const Interval& x) {
  if (x.hi() <= 0) throw std::domain_error("log of a non-positive interval " + to_string(x));
  if (x.lo() <= 0) return Interval(-rounding::kInf, log_point(x.hi()).hi());
  return forms::monotone(x, log_point);
}

namespace reference {
Interval sin(const Interval& x) { return sincos(x, 0); }
Interval cos(const Interval& x) { return sincos(x, 1); }
Interval exp(const Interval& x) { return forms::monotone(x, exp_point); }
Interval tanh(const Interval& x) {
  return forms::tanh_of(x, [](double v) { return forms::tanh_point(v, exp_point, expm1_point, 1.0); });
}
Interval sigmoid(const Interval& x) {
  return forms::sigmoid_of(x, [](double v) { return forms::sigmoid_point(v, exp_point); });
}
}  // namespace reference

}  // namespace sdcp
