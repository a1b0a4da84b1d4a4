// Rigorous interval arithmetic on doubles.
//
// What:   closed intervals [lo, hi] with outward-rounded + - * / sqrt and integer powers, and proven
//         enclosures of exp, log, sin, cos, tanh, sigmoid (see elementary.cpp, elementary_fast.cpp).
// How:    the FPU stays in round-to-nearest. Each operation computes the nearest result and its
//         exact rounding error with an error-free transformation (TwoSum, or an FMA residual); the
//         sign of the error says which way to step one ulp, so every bound is the correctly
//         directed rounding of the true value (the tightest double bound).
// Sound:  assumes IEEE-754 binary64 with round-to-nearest, no x87 excess precision, no FMA
//         contraction (-ffp-contract=off) and no -ffast-math. Where an FMA residual could itself
//         round (products and quotients below 2^-960, tiny numerators) the result is widened by one
//         ulp without crossing 0; tiny square roots are computed exactly scaled by 2^1000.
// Values: an interval must contain a real number: NaN endpoints, lo > hi, [inf, inf] and
//         [-inf, -inf] throw std::domain_error; an infinite endpoint means "unbounded on that side"
//         and 0 * inf is 0 in products of endpoints. Overflow gives [max, inf] (or [-inf, -max]).
// Domain: sqrt of an interval reaching below 0 uses its part >= 0; log of one with lo <= 0 < hi
//         has lo = -inf; sqrt of an interval wholly below 0 and log of one with hi <= 0 throw
//         std::domain_error. Division by an interval containing 0 gives [-inf, inf].
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>

namespace sdcp {

namespace rounding {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMax = std::numeric_limits<double>::max();
constexpr double kMinSub = std::numeric_limits<double>::denorm_min();
// Below this magnitude an FMA residual may itself be inexact: widen unconditionally.
constexpr double kTiny = 0x1p-960;

// Neighbouring doubles by bit stepping (inline; std::nextafter is an out-of-line libm call).
// next_up(+inf) = +inf, next_up(-inf) = -max; NaN passes through.
inline double next_up(double x) {
  if (!(x < kInf)) return x;
  if (x == 0) return kMinSub;
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  b = x > 0 ? b + 1 : b - 1;
  std::memcpy(&x, &b, sizeof b);
  return x;
}
inline double next_down(double x) { return -next_up(-x); }

// Rounding of an exact real value r = s + err, s the nearest double and err its exact residual
// (callers make sure it is exact: TwoSum always; FMA residuals away from the subnormal range).
// A NaN residual (an intermediate overflow in TwoSum) fails both tests below and steps.
inline double down_from(double s, double err) {
  if (s == kInf) return kMax;  // s = +inf came from a finite overflow
  if (s == -kInf) return s;
  return err >= 0 ? s : next_down(s);  // NaN err: step
}
inline double up_from(double s, double err) {
  if (s == -kInf) return -kMax;
  if (s == kInf) return s;
  return err <= 0 ? s : next_up(s);
}

// Beyond a round-to-nearest result: c = fl(x op y) for one + - * / of doubles, c finite; the exact
// value z lies in [below(c), above(c)]. z rounds to c, so pred(c) <= z <= succ(c), and |succ(c) - c|,
// |c - pred(c)| <= 2^-52 |c| for normal c, 2^-1074 otherwise. e = fl(fl(2^-51 |c|) + 2^-1074) is
// at least that: for normal c, fl(2^-51 |c|) >= 2^-51 |c| - 2^-1075 >= 2^-52 |c| (|c| >= 2^-1022)
// and adding 2^-1074 does not lower it; else e >= 2^-1074. Then c + e >= succ(c), so fl(c + e) >=
// succ(c) (rounding is monotone), and the same below. Four plain flops, no branch (a looser
// variant of Rump, Zimmermann, Boldo and Melquiond, BIT 49 (2009)): for the hot paths.
inline double beyond(double c) { return 0x1p-51 * std::fabs(c) + kMinSub; }
inline double above(double c) { return c + beyond(c); }
inline double below(double c) { return c - beyond(c); }

// min / max of non-NaN doubles, inline (std::fmin / fmax are libm calls because of NaN rules).
inline double min(double a, double b) { return b < a ? b : a; }
inline double max(double a, double b) { return a < b ? b : a; }

inline double two_sum_err(double a, double b, double s) {
  const double bb = s - a;
  return (a - (s - bb)) + (b - bb);
}

// Each op: x, y finite or infinite; an infinite operand gives the IEEE result (exact). A finite sum
// has finite operands (inf + x is inf or NaN), so it is tested first: the common case.
// The four are always inlined: GCC otherwise calls them out of line in the big loops (the verisig
// model's products, ~10^7 calls a subset; inlined, 4 % fewer instructions there, BENCHMARKS.md).
[[gnu::always_inline]] inline double add_down(double x, double y) {
  const double s = x + y;
  if (std::fabs(s) <= kMax) return two_sum_err(x, y, s) >= 0 ? s : next_down(s);
  if (!std::isfinite(x) || !std::isfinite(y)) return s;
  return down_from(s, two_sum_err(x, y, s));
}
[[gnu::always_inline]] inline double add_up(double x, double y) {
  const double s = x + y;
  if (std::fabs(s) <= kMax) return two_sum_err(x, y, s) <= 0 ? s : next_up(s);
  if (!std::isfinite(x) || !std::isfinite(y)) return s;
  return up_from(s, two_sum_err(x, y, s));
}
inline double sub_down(double x, double y) { return add_down(x, -y); }
inline double sub_up(double x, double y) { return add_up(x, -y); }

// Products with the convention 0 * inf = 0 (the interval endpoint inf stands for "unbounded",
// and a zero factor that is exact makes the product exactly 0).
// Tiny results (|p| < kTiny, where the residual may round): one ulp outward, but never across 0,
// whose side the signs of the operands decide.
inline double tiny_down(double p, bool positive) {
  const double d = next_down(p);
  return positive && d < 0 ? 0.0 : d;
}
inline double tiny_up(double p, bool positive) {
  const double u = next_up(p);
  return !positive && u > 0 ? 0.0 : u;
}
// The common case is tested first: a product that is finite and at least kTiny in magnitude has
// finite, nonzero operands, so none of the cases after it applies and the result is the same.
[[gnu::always_inline]] inline double mul_down(double x, double y) {
  const double p = x * y;
  if (std::fabs(p) >= kTiny && std::fabs(p) <= kMax) return std::fma(x, y, -p) >= 0 ? p : next_down(p);
  if (x == 0 || y == 0) return 0.0;
  if (!std::isfinite(x) || !std::isfinite(y)) return p;
  if (std::fabs(p) < kTiny) return tiny_down(p, (x > 0) == (y > 0));
  return down_from(p, std::fma(x, y, -p));
}
[[gnu::always_inline]] inline double mul_up(double x, double y) {
  const double p = x * y;
  if (std::fabs(p) >= kTiny && std::fabs(p) <= kMax) return std::fma(x, y, -p) <= 0 ? p : next_up(p);
  if (x == 0 || y == 0) return 0.0;
  if (!std::isfinite(x) || !std::isfinite(y)) return p;
  if (std::fabs(p) < kTiny) return tiny_up(p, (x > 0) == (y > 0));
  return up_from(p, std::fma(x, y, -p));
}
// x / y for y != 0: the residual x - q y has the sign of (x/y - q) times sign(y). It is exact when
// neither x nor q is tiny (it is then a multiple of 2^(e_x - 105) below ulp(x) in size).
// inf / inf (a corner of two unbounded intervals) gives the limit bound: 0 or +-inf by sign.
inline bool div_inexact_residual(double x, double q) { return std::fabs(x) < kTiny || std::fabs(q) < kTiny; }
inline double div_down(double x, double y) {
  const double q = x / y;
  if (!std::isfinite(x) || !std::isfinite(y) || x == 0) {
    if (std::isnan(q)) return (x > 0) == (y > 0) ? 0.0 : -kInf;
    return q == 0 ? 0.0 : q;
  }
  if (div_inexact_residual(x, q)) return tiny_down(q, (x > 0) == (y > 0));
  const double r = std::fma(-q, y, x);
  return down_from(q, y > 0 ? r : -r);
}
inline double div_up(double x, double y) {
  const double q = x / y;
  if (!std::isfinite(x) || !std::isfinite(y) || x == 0) {
    if (std::isnan(q)) return (x > 0) == (y > 0) ? kInf : 0.0;
    return q == 0 ? 0.0 : q;
  }
  if (div_inexact_residual(x, q)) return tiny_up(q, (x > 0) == (y > 0));
  const double r = std::fma(-q, y, x);
  return up_from(q, y > 0 ? r : -r);
}
// sqrt(x) for x >= 0. Tiny x is scaled by 2^1000 first (exact), so its residual is exact too, and
// the root scaled back by 2^-500 (exact: it lands in the normal range).
inline double sqrt_dir(double x, bool up) {
  if (!std::isfinite(x) || x == 0) return std::sqrt(x);
  if (x < kTiny) return std::ldexp(sqrt_dir(std::ldexp(x, 1000), up), -500);
  const double s = std::sqrt(x);
  const double r = std::fma(-s, s, x);
  return up ? up_from(s, r) : down_from(s, r);
}
inline double sqrt_down(double x) { return sqrt_dir(x, false); }
inline double sqrt_up(double x) { return sqrt_dir(x, true); }

}  // namespace rounding

class Interval {
 public:
  Interval() : lo_(0.0), hi_(0.0) {}
  // A point: a finite double (NaN and +-inf contain no real number).
  Interval(double x) : lo_(x), hi_(x) {  // NOLINT: a double is the point interval
    if (!std::isfinite(x)) throw_invalid(x, x);
  }
  // [lo, hi] with lo <= hi; an endpoint may be infinite ("unbounded on that side") but the interval
  // must contain a real number: NaN, lo > hi, [inf, inf] and [-inf, -inf] are rejected
  // (std::domain_error, built out of line).
  Interval(double lo, double hi) : lo_(lo), hi_(hi) {
    if (!(lo <= hi) || lo == rounding::kInf || hi == -rounding::kInf) throw_invalid(lo, hi);
  }
  static Interval entire() { return Interval(-rounding::kInf, rounding::kInf); }
  // [-r, r] for r >= 0.
  static Interval symmetric(double r) { return Interval(-r, r); }

  double lo() const { return lo_; }
  double hi() const { return hi_; }
  // Width rounded up, so it never understates the interval.
  double width() const { return rounding::sub_up(hi_, lo_); }
  // Midpoint (rounded; a choice of point inside, not a bound). Never overflows ([-max, max] has
  // midpoint 0) and always lies in [lo, hi]; a half-infinite interval gives its finite end.
  double mid() const {
    if (std::isinf(lo_) || std::isinf(hi_)) return std::isinf(lo_) && std::isinf(hi_) ? 0.0
                                                   : (std::isinf(lo_) ? hi_ : lo_);
    const double w = hi_ - lo_;
    const double m = w < rounding::kInf ? lo_ + 0.5 * w : 0.5 * lo_ + 0.5 * hi_;
    return rounding::min(rounding::max(m, lo_), hi_);
  }
  // Largest |x| over the interval.
  double mag() const { return rounding::max(std::fabs(lo_), std::fabs(hi_)); }
  // Smallest |x| over the interval.
  double mig() const { return contains_zero() ? 0.0 : rounding::min(std::fabs(lo_), std::fabs(hi_)); }
  bool contains(double x) const { return lo_ <= x && x <= hi_; }
  bool contains(const Interval& o) const { return lo_ <= o.lo_ && o.hi_ <= hi_; }
  bool contains_zero() const { return lo_ <= 0 && 0 <= hi_; }
  bool is_finite() const { return std::isfinite(lo_) && std::isfinite(hi_); }

  Interval operator-() const { return Interval(-hi_, -lo_); }
  Interval& operator+=(const Interval& o);
  Interval& operator-=(const Interval& o);
  Interval& operator*=(const Interval& o);
  Interval& operator/=(const Interval& o);

 private:
  [[noreturn]] static void throw_invalid(double lo, double hi);  // std::domain_error
  double lo_, hi_;
};

inline Interval operator+(const Interval& a, const Interval& b) {
  return Interval(rounding::add_down(a.lo(), b.lo()), rounding::add_up(a.hi(), b.hi()));
}
inline Interval operator-(const Interval& a, const Interval& b) {
  return Interval(rounding::sub_down(a.lo(), b.hi()), rounding::sub_up(a.hi(), b.lo()));
}
// Products and quotients by the classical sign-case table: two directed products in eight of the
// nine cases (four when both factors straddle 0), same result as the four-corner rule.
inline Interval operator*(const Interval& a, const Interval& b) {
  using namespace rounding;
  const double a1 = a.lo(), a2 = a.hi(), b1 = b.lo(), b2 = b.hi();
  if (a1 >= 0) {
    if (b1 >= 0) return Interval(mul_down(a1, b1), mul_up(a2, b2));
    if (b2 <= 0) return Interval(mul_down(a2, b1), mul_up(a1, b2));
    return Interval(mul_down(a2, b1), mul_up(a2, b2));
  }
  if (a2 <= 0) {
    if (b1 >= 0) return Interval(mul_down(a1, b2), mul_up(a2, b1));
    if (b2 <= 0) return Interval(mul_down(a2, b2), mul_up(a1, b1));
    return Interval(mul_down(a1, b2), mul_up(a1, b1));
  }
  if (b1 >= 0) return Interval(mul_down(a1, b2), mul_up(a2, b2));
  if (b2 <= 0) return Interval(mul_down(a2, b1), mul_up(a1, b1));
  // Both straddle 0. Both symmetric (the range of an odd part, a rounding bound): the corners are
  // +-a2 b2, and mul_down(-x, y) = -mul_up(x, y), so one product gives the same interval.
  if (a1 == -a2 && b1 == -b2) return Interval::symmetric(mul_up(a2, b2));
  return Interval(min(mul_down(a1, b2), mul_down(a2, b1)), max(mul_up(a1, b1), mul_up(a2, b2)));
}
inline Interval operator/(const Interval& a, const Interval& b) {
  using namespace rounding;
  if (b.contains_zero()) return Interval::entire();
  const double a1 = a.lo(), a2 = a.hi(), b1 = b.lo(), b2 = b.hi();
  if (b1 > 0) {
    if (a1 >= 0) return Interval(div_down(a1, b2), div_up(a2, b1));
    if (a2 <= 0) return Interval(div_down(a1, b1), div_up(a2, b2));
    return Interval(div_down(a1, b1), div_up(a2, b1));
  }
  if (a1 >= 0) return Interval(div_down(a2, b2), div_up(a1, b1));
  if (a2 <= 0) return Interval(div_down(a2, b1), div_up(a1, b2));
  return Interval(div_down(a2, b2), div_up(a1, b2));
}
inline Interval& Interval::operator+=(const Interval& o) { return *this = *this + o; }
inline Interval& Interval::operator-=(const Interval& o) { return *this = *this - o; }
inline Interval& Interval::operator*=(const Interval& o) { return *this = *this * o; }
inline Interval& Interval::operator/=(const Interval& o) { return *this = *this / o; }

inline bool operator==(const Interval& a, const Interval& b) { return a.lo() == b.lo() && a.hi() == b.hi(); }
inline bool operator!=(const Interval& a, const Interval& b) { return !(a == b); }

// Smallest interval containing both.
inline Interval hull(const Interval& a, const Interval& b) {
  return Interval(rounding::min(a.lo(), b.lo()), rounding::max(a.hi(), b.hi()));
}
// Intersection; throws std::domain_error when empty.
Interval intersect(const Interval& a, const Interval& b);
// Whether the intersection is nonempty.
inline bool overlaps(const Interval& a, const Interval& b) { return a.lo() <= b.hi() && b.lo() <= a.hi(); }

Interval sqr(const Interval& x);
Interval pow(const Interval& x, int n);  // integer power; n < 0 is 1 / x^|n|
Interval sqrt(const Interval& x);
Interval exp(const Interval& x);
Interval log(const Interval& x);
Interval sin(const Interval& x);
Interval cos(const Interval& x);
Interval tanh(const Interval& x);
Interval sigmoid(const Interval& x);
// sigmoid(Interval(a)) and sigmoid(Interval(b)), computed together (a neuron's two range ends).
std::array<Interval, 2> sigmoid_at(double a, double b);

// exp, sin, cos, tanh and sigmoid above are the fast enclosures (elementary_fast.cpp: a polynomial
// kernel in plain double with an a-priori error bound, a few ulps wide, tens of ns). These are the
// reference enclosures they are tested against (elementary.cpp: interval Taylor series, 1-2 ulps,
// ~1 us); the fast sin and cos call them for |x| > 2^19.
namespace reference {
Interval exp(const Interval& x);
Interval sin(const Interval& x);
Interval cos(const Interval& x);
Interval tanh(const Interval& x);
Interval sigmoid(const Interval& x);
}  // namespace reference

std::string to_string(const Interval& x);

// A decimal number exactly: (negative, significant digits without leading or trailing zeros,
// exponent of the last digit); zero has no digits. Written numbers compare as the reals they are
// (a partition's shared edge must be one real number, not two with the same nearest double).
struct Decimal {
  bool negative = false;
  std::string digits;
  long exponent = 0;
  // nullopt when the text is not [-+]digits[.digits][(e|E)[-+]digits]
  static std::optional<Decimal> read(const std::string& text);
  static int compare(const Decimal& a, const Decimal& b);  // -1, 0, 1 as the reals compare
  std::string text() const;  // "[-]digits e exponent", which read() and decimal_enclosure() take
  Decimal times(std::uint64_t k) const;  // k times this, exactly
  bool operator<(const Decimal& o) const { return compare(*this, o) < 0; }
  bool operator==(const Decimal& o) const { return compare(*this, o) == 0; }
};

// The real number a decimal text denotes ("-0.015", "1e-3", "42"), enclosed: the double itself
// when the text is exactly that double, else its two neighbours (strtod rounds to nearest). Any
// other form strtod reads (hex, "inf") throws std::invalid_argument; so does text it cannot read.
Interval decimal_enclosure(const std::string& text);

}  // namespace sdcp
