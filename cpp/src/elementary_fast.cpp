// Fast proven enclosures of exp, tanh, sigmoid (the engine's hot path, two per neuron a step) and
// of sin and cos (plants such as Mountain Car's cos(3 p), three a step).
//
// The reference enclosures (elementary.cpp) run every series operation in interval arithmetic,
// ~1 us a call. Here the series runs in plain round-to-nearest double, its rounding error is bounded
// once, below, and the result is widened by a fixed relative amount that covers the bound: ~20 ns,
// enclosures a few ulps wide. tanh is the reference's formula (elementary_forms.hpp) on top of
// this exp; sigmoid is one plain quotient with its own widening (sigmoid_point), and a neuron's
// two range ends run through it together, two lanes of the same operations (sigmoid_points).
//
// Proof (u = 2^-53; every op below is one IEEE binary64 op in round-to-nearest, -ffp-contract=off;
// a result within the normal range has relative error <= u).
//
// Kernel. For |r| <= 0.35, K(r) = r + fl(r^2) q(r), q by the scheme in `kernel` over the
// coefficients c_n = 1/n! rounded to nearest (|c_n - 1/n!| <= u/n!, checked at 300 bits in
// tests/test_interval.py), n = 2..13. With Q(r) = sum_{n=2}^{13} r^{n-2}/n!:
//  (a) truncation: e^r - 1 - r - r^2 Q(r) = e^xi r^14 / 14!, |.| <= r^2 e^0.35 0.35^12 / 14! < 0.5 u r^2;
//  (b) q: every term c_n r^{n-2} passes through at most 17 roundings (2 in its pair c + c' r, then
//      per level of the Horner scheme in r^2 one for fl(r^2), one product, one sum: 5 levels at
//      most), so |q - sum c_n r^{n-2}| <= g17 sum |c_n| |r|^{n-2}, g17 = 17u / (1 - 17u); with the
//      coefficient errors, |q - Q(r)| <= (g17 (1 + u) + u) Q(0.35) <= 18.01 u * 0.5639 <= 10.2 u,
//      and |q| <= 0.5641 (Q(|r|) <= Q(0.35) = 0.56382);
//  (c) t = fl(fl(r^2) q) = r^2 q (1 + e1)(1 + e2):
//      |t - r^2 Q| <= r^2 (10.2 u + 2.01 u 0.5641) <= 11.34 u r^2;
//  (d) s = fl(r + t): |s - (r + t)| <= u (|r| + 0.565 r^2).
//  Sum: |s - (e^r - 1)| <= u (|r| + 12.41 r^2) <= 5.35 u |r|               (|r| <= 0.35)    (K)
//
// expm1(z), 0 < z <= 0.35 (tanh's small arguments): e^z - 1 >= z, so by (K) s is within 5.35 u of
// e^z - 1 relative, and within 5.36 u s of it. The enclosure [s - w, s + w], w = 2^-49 s = 16 u s
// (exact: s >= 2^-28 here), holds after its own rounding: fl(s - w) <= s - 16 u s + u s (1 + 16 u)
// < s - 5.36 u s, and likewise above.
//
// exp(x), -745.2 <= x <= 709.79: k = the integer nearest fl(x / ln 2) (|x / ln 2 - k| <= 0.5 + 3e-13),
// r = fl(fl(x - k L1) - fl(k L2)) with L1 = kLn2Hi (32 bits: k L1 is exact for |k| < 2^21) and L2 the
// double nearest ln 2 - L1 (|L2 - (ln 2 - L1)| < 2^-86). The true reduced r* = x - k ln 2 has
// |r*| <= 0.3466, and |r - r*| <= u 0.35 (first difference, when not exact) + u 0.35 (second) +
// 1076 (u |L2| + 2^-86) (k L2 rounded, L2's own error) < 0.71 u, so |r| <= 0.35 and
// e^{r*} = e^r (1 + eta), |eta| <= 0.72 u. By (K),
// |s - (e^r - 1)| <= 5.35 u 0.35 <= 1.88 u; y = fl(1 + s) adds <= 1.42 u (1 + s <= 1.42), so
// |y - e^r| <= 3.3 u <= 4.7 u e^r (e^r >= e^-0.35 = 0.7047), and |y - e^{r*}| <= 5.43 u e^{r*} <= 5.44 u y.
// [y - w, y + w], w = 2^-50 y = 8 u y (exact), covers it after its own rounding (<= u y (1 + 8 u)):
// 8 u - 1.01 u > 5.44 u. Scaling by 2^k is exact while the results are normal (|k| <= 1000); beyond,
// see scale2. e^x = e^{r*} 2^k exactly. Outside the range: e^709.79 > max double, e^-745.2 < 2^-1074.
// Underflow: for tiny r (|r| < 2^-400) some products in the kernel are subnormal; each such op errs
// by at most 2^-1075 absolute (not u relative), a dozen of them far below the slack of the widening
// (8 - 1.01 - 5.44) u y > 2^-54. In expm1 (z > 2^-28) nothing underflows.
//
// sin and cos at a point x, 2^-26 < |x| <= 2^19 (beyond: the reference; below: the tiny forms in
// sincos_point). Reduction: k = the integer nearest fl(x fl(2/pi)), |x 2/pi - k| <= 0.5 + 2^-33, so
// r* = x - k pi/2 has |r*| <= pi/4 + 2^-32. pi/2 = P1 + P2 + P3 + P4 + tau with P1, P2, P3 multiples
// of 2^-32, 2^-65, 2^-98 below 2, 2^-33, 2^-66 (<= 33 bits: k Pi exact, |k| < 2^20), P4 the double
// nearest the rest, |tau| < 2^-159. r1 = x - k P1 is exact (k != 0: x and k P1 are multiples of 2^-53,
// |r1| < 1); (a, ea) = TwoSum(r1, -k P2), (b, eb) = TwoSum(a, -k P3) are exact; c = fl(fl(ea + eb) -
// fl(k P4)). Then r* = b + c + delta, |delta| <= 4 u^2 |r*| + 2^-130 (|ea| <= u |a|, |eb| <= u |b|,
// |a| <= |b| + 2^-48, |k P4| < 2^-84), |c| <= 2.01 u |b| + 2^-83, |b| <= 0.786. Premise (checked by
// continued fractions in tests/test_interval.py): |r*| >= 2^-61 for every double x, 1 <= |k| <= 2^19,
// so |delta| <= 2^-15 u |r*|. For k = 0: b = x, c = 0, delta = 0.
// Kernels (z = fl(b^2), |z - b^2| <= u b^2, z <= 0.618; coefficients (-1)^j/n! rounded to nearest,
// checked at 300 bits; Horner; each |Horner - exact| is bounded level by level: rounding of the
// coefficient (half an ulp), of the product, of the sum, plus z times the level below):
//  sin: y = fl(b + fl(fl(fl(b z) S) + fl(c - fl(fl(z/2) c)))), S = -1/3! + z/5! - ... + z^7/17!.
//   sin(b + c) = b + b^3 S(b^2) + R + c (1 - b^2/2) + e, |R| <= |b|^19/19! <= 0.001 u |b|,
//   |e| <= |c| b^4/24 + c^2 <= 0.032 u |b|. |fl S - S(b^2)| <= 0.32 u <= 1.98 u S(b^2) (S >= 0.1615),
//   so the product errs by <= (1.98 + 3) u |b^3 S| <= 4.99 u 0.103 |b| = 0.52 u |b|; the bracket
//   c (1 - z/2) by 1.7 u |c|; the inner sum by u (0.103 |b| + |c|) <= 0.104 u |b|. Total before the
//   last sum 0.66 u |b| (+ delta) <= 0.73 u |y| (sin b / b >= 0.900); the last sum u |y|: <= 1.74 u |y|.
//  cos: y = fl(1 - fl(fl(z/2) - fl(fl(fl(z z) C) - fl(b c)))), C = 1/4! - z/6! + ... + z^6/16!.
//   cos(b + c) = 1 - b^2/2 + b^4 C(b^2) + R - c b + e, |R| <= b^18/18! <= 0.019 u,
//   |e| <= |c| |b|^3/6 + c^2 <= 0.128 u. z/2 errs by <= 0.309 u; |fl C - C(b^2)| <= 0.077 u
//   <= 1.89 u C(b^2) (C >= 0.0408), the product by (1.89 + 4) u b^4 C <= 0.096 u; fl(b c) by
//   <= u^2; the difference by u 0.017, the next by u 0.309; total before the last difference
//   0.88 u <= 1.25 u |y| (|y| >= 0.707); the last difference u |y|: <= 2.25 u |y|.
// Widening: [y - 3 steps, y + 3 steps] on the double grid (bits -+ 3, |y| >= 2^-62 is normal, the
// sign kept). Away from 0 the three steps are >= 3 ulp(y) > 3 u |y|; towards 0 they are >= 3 u |y|
// even where they cross a power of 2 (y = 2^e: 3 half-size steps = 3 u y). 3 u |y| > 2.25 u |y|
// covers either kernel, and the steps themselves are exact. Nothing in the kernels underflows
// (|b| >= 2^-62: products >= 2^-250) except fl(fl(z/2) c) when c is below 2^-900, an absolute
// 2^-1075, far below the slack.
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>

#include <Eigen/Core>

#include "elementary_forms.hpp"
#include "sdcp/interval.hpp"

namespace sdcp {
namespace {

using rounding::kInf;
using rounding::kMax;
using rounding::kMinSub;

constexpr double kInvLn2 = 0x1.71547652b82fep+0;  // any double near 1 / ln 2 will do (only picks k)
constexpr double kLn2Hi = 0x1.62e42feep-1;        // 32 significant bits
constexpr double kLn2Lo = 0x1.a39ef35793c76p-33;  // nearest double to ln 2 - kLn2Hi
constexpr double kShift = 0x1.8p52;               // (v + kShift) - kShift rounds v to an integer, |v| < 2^51

// 1/n! rounded to nearest, n = 2..13.
constexpr double kInvFact[12] = {
    0x1.0000000000000p-1,  0x1.5555555555555p-3,  0x1.5555555555555p-5,  0x1.1111111111111p-7,
    0x1.6c16c16c16c17p-10, 0x1.a01a01a01a01ap-13, 0x1.a01a01a01a01ap-16, 0x1.71de3a556c734p-19,
    0x1.27e4fb7789f5cp-22, 0x1.ae64567f544e4p-26, 0x1.1eed8eff8d898p-29, 0x1.6124613a86d09p-33,
};

// Two doubles (Eigen: one SSE2 / NEON register): every operator is the scalar IEEE operation on
// each lane, so a pair is computed exactly as two scalars would be.
using Two = Eigen::Array2d;

// K(r) = r + r^2 q(r) for |r| <= 0.35: q in pairs (c_{2j+2} + c_{2j+3} r), combined by Horner in
// r^2 (the pairs are independent, so the dependent chain is half as long as plain Horner's).
// T = double, or Two for two arguments at once (the same operations).
template <class T>
inline T kernel(const T& r) {
  const T r2 = r * r;
  T q = kInvFact[10] + kInvFact[11] * r;
  for (int j = 4; j >= 0; --j) q = q * r2 + (kInvFact[2 * j] + kInvFact[2 * j + 1] * r);
  return r + r2 * q;
}

// 2^j for -1022 <= j <= 1023, from the bits.
inline double pow2(int j) {
  const std::uint64_t b = static_cast<std::uint64_t>(j + 1023) << 52;
  double d;
  std::memcpy(&d, &b, sizeof d);
  return d;
}

// [lo, hi] 2^k for 0.7 < lo <= hi < 1.5 and -1076 <= k <= 1025. |k| <= 1000: both products are
// normal, hence exact. k < -1000: the product by 2^(k+1000) may land in the subnormal range and
// round, so one subnormal step outward (staying >= 0) covers it. k > 1000: exact unless it
// overflows, and a lower bound that overflows means e^x > max double.
inline Interval scale2(double lo, double hi, int k) {
  if (k >= -1000 && k <= 1000) {
    const double p = pow2(k);
    return Interval(lo * p, hi * p);
  }
  const int k1 = k > 0 ? 1000 : -1000;
  const double p1 = pow2(k1), p2 = pow2(k - k1);
  const double l = (lo * p1) * p2, h = (hi * p1) * p2;
  if (k < 0) return Interval(rounding::max(0.0, rounding::next_down(l)), rounding::next_up(h));
  return Interval(l < kInf ? l : kMax, h);
}

Interval exp_point(double x) {
  if (x > 709.79) return Interval(kMax, kInf);
  if (x < -745.2) return Interval(0.0, kMinSub);
  if (x == 0) return Interval(1.0);
  const double kd = (x * kInvLn2 + kShift) - kShift;
  const double r = (x - kd * kLn2Hi) - kd * kLn2Lo;
  const double y = 1.0 + kernel(r);
  const double w = y * 0x1p-50;
  return scale2(y - w, y + w, static_cast<int>(kd));
}

// e^z - 1 for 2^-28 < z <= kExpm1Limit (tanh's only use).
constexpr double kExpm1Limit = 0.35;
Interval expm1_point(double z) {
  const double s = kernel(z);
  const double w = s * 0x1p-49;
  return Interval(s - w, s + w);
}

const auto kExp = [](double x) { return exp_point(x); };
const auto kExpm1 = [](double z) { return expm1_point(z); };

// sigmoid at a point, x >= -600: x > 0: 1 / (1 + E), E = e^-x, decreasing in E; x < 0: E / (1 + E),
// E = e^x, increasing in E; so each bound v is one quotient at one end of E's enclosure, computed
// as q = fl(. / fl(1 + .)). Everything is normal (q >= e^-600 / 2), so q = v (1 + d2) / (1 + d1),
// |q / v - 1| <= 2.01 u. The bound widened by w = 4 u q (exact) still holds after its own rounding:
// fl(q - w) <= q (1 - 4u)(1 + u) < q (1 - 2.99 u) <= v (1 + 2.01 u)(1 - 2.99 u) < v, and likewise
// fl(q + w) > v. The far tail (sigmoid ~ e^x, subnormal quotients) takes the directed form of
// elementary_forms.hpp.
Interval sigmoid_point(double x) {
  if (x == 0) return Interval(0.5);
  if (x < -600) return forms::sigmoid_point(x, kExp);
  if (x > 38) return Interval(rounding::next_down(1.0), 1.0);  // 1 > sigmoid x > 1 - e^-x > 1 - 2^-54
  const Interval e = exp_point(x < 0 ? x : -x);
  double lo, hi;
  if (x > 0) {
    lo = 1.0 / (1.0 + e.hi());
    hi = 1.0 / (1.0 + e.lo());
  } else {
    lo = e.lo() / (1.0 + e.lo());
    hi = e.hi() / (1.0 + e.hi());
  }
  return Interval(lo - lo * 0x1p-51, hi + hi * 0x1p-51);
}

// sigmoid_point at a and b, lane by lane the same operations (so the same enclosures, bit for bit),
// with exp_point's kernel on both at once; where either point is outside the common range
// (0 < |x|, -600 <= x <= 38: e^-|x| in exp_point's plain path, |k| <= 866) both go one by one.
std::array<Interval, 2> sigmoid_points(double a, double b) {
  const auto common = [](double x) { return x != 0 && x >= -600 && x <= 38; };
  if (!(common(a) && common(b))) return {sigmoid_point(a), sigmoid_point(b)};
  const Two x(-std::fabs(a), -std::fabs(b));  // the exponent sigmoid_point takes: x < 0 ? x : -x
  const Two kd = (x * kInvLn2 + kShift) - kShift;
  const Two r = (x - kd * kLn2Hi) - kd * kLn2Lo;
  const Two y = 1.0 + kernel(r);
  const Two w = y * 0x1p-50;
  const Two p(pow2(static_cast<int>(kd[0])), pow2(static_cast<int>(kd[1])));
  const Two elo = (y - w) * p, ehi = (y + w) * p;  // scale2's exact path
  // x > 0: [1 / (1 + ehi), 1 / (1 + elo)]; x < 0: [elo / (1 + elo), ehi / (1 + ehi)].
  const Eigen::Array<bool, 2, 1> positive = Two(a, b) > 0.0;
  const Two lo = positive.select(Two::Ones(), elo) / (1.0 + positive.select(ehi, elo));
  const Two hi = positive.select(Two::Ones(), ehi) / (1.0 + positive.select(elo, ehi));
  const Two l = lo - lo * 0x1p-51, h = hi + hi * 0x1p-51;
  return {Interval(l[0], h[0]), Interval(l[1], h[1])};
}

// pi/2 = kPio2_1 + kPio2_2 + kPio2_3 + kPio2_4 + tau (see the header): 33-bit pieces, the last the
// double nearest the rest.
constexpr double kTwoOverPi = 0x1.45f306dc9c883p-1;  // only picks k
constexpr double kPio2_1 = 0x1.921fb544p+0;
constexpr double kPio2_2 = 0x1.0b4611a6p-34;
constexpr double kPio2_3 = 0x1.3198a2ep-69;
constexpr double kPio2_4 = 0x1.b839a252049c1p-104;
constexpr double kSinCosLimit = 0x1p19;  // |x| beyond: the reference enclosures

// (-1)^j / (2j+1)!, j = 1..8, and (-1)^j / (2j+4)!, j = 0..6, rounded to nearest.
constexpr double kSinCoef[8] = {
    -0x1.5555555555555p-3, 0x1.1111111111111p-7,  -0x1.a01a01a01a01ap-13, 0x1.71de3a556c734p-19,
    -0x1.ae64567f544e4p-26, 0x1.6124613a86d09p-33, -0x1.ae7f3e733b81fp-41, 0x1.952c77030ad4ap-49,
};
constexpr double kCosCoef[7] = {
    0x1.5555555555555p-5,  -0x1.6c16c16c16c17p-10, 0x1.a01a01a01a01ap-16, -0x1.27e4fb7789f5cp-22,
    0x1.1eed8eff8d898p-29, -0x1.93974a8c07c9dp-37, 0x1.ae7f3e733b81fp-45,
};

// sin(b + c) and cos(b + c) for the reduced argument b + c, |b| <= 0.786, |c| tiny (header).
inline double sin_kernel(double b, double c) {
  const double z = b * b;
  double s = kSinCoef[7];
  for (int j = 6; j >= 0; --j) s = kSinCoef[j] + z * s;
  return b + ((b * z) * s + (c - (0.5 * z) * c));
}
inline double cos_kernel(double b, double c) {
  const double z = b * b;
  double s = kCosCoef[6];
  for (int j = 5; j >= 0; --j) s = kCosCoef[j] + z * s;
  return 1.0 - (0.5 * z - ((z * z) * s - b * c));
}

// y moved three steps of the double grid outward each side (|y| normal, >= 2^-62).
inline Interval three_steps(double y) {
  std::uint64_t bits;
  std::memcpy(&bits, &y, sizeof bits);
  const std::uint64_t towards0 = bits - 3, away = bits + 3;
  double t, a;
  std::memcpy(&t, &towards0, sizeof t);
  std::memcpy(&a, &away, sizeof a);
  return y > 0 ? Interval(t, a) : Interval(a, t);
}

// sin(x + phase pi/2) at a point (phase 0: sin, 1: cos), |x| <= kSinCosLimit.
Interval sincos_point(double x, int phase) {
  if (std::fabs(x) <= 0x1p-26) {
    // sin x in [prev x, x] (x - sin x <= |x|^3/6 < half the gap below x), cos x in [prev 1, 1]
    // (1 - cos x <= x^2/2 <= 2^-53).
    if (phase == 1) return x == 0 ? Interval(1.0) : Interval(rounding::next_down(1.0), 1.0);
    if (x == 0) return Interval(x);
    return x > 0 ? Interval(rounding::next_down(x), x) : Interval(x, rounding::next_up(x));
  }
  const double kd = (x * kTwoOverPi + kShift) - kShift;
  const double r1 = x - kd * kPio2_1;  // exact
  const double p2 = kd * kPio2_2, a = r1 - p2, ea = rounding::two_sum_err(r1, -p2, a);
  const double p3 = kd * kPio2_3, b = a - p3, eb = rounding::two_sum_err(a, -p3, b);
  const double c = (ea + eb) - kd * kPio2_4;
  const int q = (static_cast<int>(kd) + phase) & 3;  // sin(x) = sin(r + q pi/2)
  const double y = (q & 1) ? cos_kernel(b, c) : sin_kernel(b, c);
  return three_steps((q & 2) ? -y : y);
}

Interval sincos(const Interval& x, int phase) {
  if (!(x.mag() <= kSinCosLimit)) return phase == 0 ? reference::sin(x) : reference::cos(x);
  return forms::sincos_of(x, phase, [phase](double v) { return sincos_point(v, phase); });
}

}  // namespace

Interval exp(const Interval& x) { return forms::monotone(x, kExp); }
Interval tanh(const Interval& x) {
  return forms::tanh_of(x, [](double v) { return forms::tanh_point(v, kExp, kExpm1, kExpm1Limit); });
}
Interval sigmoid(const Interval& x) { return forms::sigmoid_of(x, sigmoid_point); }
std::array<Interval, 2> sigmoid_at(double a, double b) {
  if (!(std::isfinite(a) && std::isfinite(b))) return {sigmoid(Interval(a)), sigmoid(Interval(b))};  // (throws, as Interval(inf) does)
  std::array<Interval, 2> y = sigmoid_points(a, b);
  for (Interval& v : y) v = Interval(rounding::max(v.lo(), 0.0), rounding::min(v.hi(), 1.0));  // as sigmoid_of
  return y;
}
Interval sin(const Interval& x) { return sincos(x, 0); }
Interval cos(const Interval& x) { return sincos(x, 1); }

}  // namespace sdcp
