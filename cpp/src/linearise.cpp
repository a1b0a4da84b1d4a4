// Order-1 enclosures of sigmoid and tanh: f(x) in lam x + g([l, u]) with g = f - lam x.
//
// Any lam >= 0 is sound once the range of g over [l, u] is enclosed. f' is even and decreasing in
// |x| (its maximum f'(0) is 1 for tanh, 1/4 for sigmoid), so g' = f' - lam >= 0 exactly where
// |x| <= x*, f'(x*) = lam: g rises on [-x*, x*] and falls outside it, and its extremes over [l, u]
// are at l, u and at -x* or x* where they lie inside. The min-range slope (the smaller endpoint
// slope: g is monotone, the output range is exact) is the default; NeuronSlope::secant also tries
// the secant slope (g(l) = g(u): near the smallest rest, which a Taylor model carries forward as a
// fresh error; on [-0.5, 0.5] tanh's rest is 0.028 wide instead of 0.14) and keeps the smaller rest.
// Neither wins everywhere: a rest is an independent error downstream, while the min-range slope
// keeps each neuron's exact range, which wins where later layers do not cancel (benchmarks,
// "neuron slope").
#include "linearise.hpp"

#include <array>
#include <cmath>
#include <optional>

namespace sdcp {

using rounding::above;
using rounding::below;

namespace {

// f' at a point from f's value enclosure y there (sigmoid' = y (1 - y), tanh' = 1 - y^2). Every
// operand is finite and at most 1 in magnitude, and every step one operation on doubles, so
// rounding::above / below bound it (interval.hpp).
Interval slope_from_value(Elementary f, const Interval& y) {
  if (f == Elementary::sigmoid)  // y in [y1, y2] within [0, 1]: y1 (1 - y2) <= y (1 - y) <= y2 (1 - y1)
    return Interval(rounding::max(0.0, below(y.lo() * below(1.0 - y.hi()))), rounding::min(0.25, above(y.hi() * above(1.0 - y.lo()))));
  return Interval(rounding::max(0.0, below(1.0 - above(y.mag() * y.mag()))), rounding::min(1.0, above(1.0 - below(y.mig() * y.mig()))));
}

// f at a point (sigmoid or tanh), without apply()'s dispatch over every elementary function.
Interval value_at(Elementary f, double x) { return f == Elementary::sigmoid ? sigmoid(Interval(x)) : tanh(Interval(x)); }
// f at the two ends of a range (sigmoid's two enclosures computed together).
std::array<Interval, 2> values_at(Elementary f, double l, double u) {
  if (f == Elementary::sigmoid) return sigmoid_at(l, u);
  return {tanh(Interval(l)), tanh(Interval(u))};
}

double peak_slope(Elementary f) { return f == Elementary::sigmoid ? 0.25 : 1.0; }

// g = f - lam x over [a, b] (lam >= 0) from value enclosures fa, fb: f rises, lam x rises. The
// operands are finite (lam <= 1, a and b finite), one operation on doubles a step (above / below).
Interval rest_over(double lam, double a, double b, const Interval& fa, const Interval& fb) {
  return Interval(below(fa.lo() - above(lam * b)), above(fb.hi() - below(lam * a)));
}

// Is x* (the positive point with f'(x*) = lam) possibly in [a, b], b > 0? From f' enclosures at
// max(a, 0) and at b: f' > lam at b puts x* beyond b, f' < lam at max(a, 0) puts it before a.
bool may_hold_peak(double lam, double a, const Interval& slope_a, const Interval& slope_b) {
  if (slope_b.lo() > lam) return false;
  return !(a > 0 && slope_a.hi() < lam);
}

// An interval [a, b] > 0 proven to hold x*: f'(a) >= lam >= f'(b) (f' decreasing on x > 0).
std::optional<std::pair<double, double>> peak(Elementary f, double lam, Interval& fa, Interval& fb) {
  double x;
  if (f == Elementary::tanh) {
    x = std::atanh(std::sqrt(1.0 - lam));
  } else {
    const double d = 1.0 - 4.0 * lam;
    if (!(d > 0)) return std::nullopt;
    const double s = 0.5 * (1.0 + std::sqrt(d));
    x = std::log(s) - std::log1p(-s);
  }
  if (!std::isfinite(x) || !(x > 0)) return std::nullopt;
  for (const double e : {1e-12, 1e-9, 1e-6}) {
    const double a = x * (1.0 - e), b = x * (1.0 + e);
    fa = value_at(f, a);
    fb = value_at(f, b);
    if (slope_from_value(f, fa).lo() >= lam && slope_from_value(f, fb).hi() <= lam) return std::make_pair(a, b);
  }
  return std::nullopt;
}

// The rest of the secant slope, or nothing where it is not worth it or not proven.
std::optional<LinearEnclosure> secant(Elementary f, double l, double u, const Interval& fl, const Interval& fu) {
  const double lam = (fu.mid() - fl.mid()) / (u - l);
  if (!(lam > 0 && lam < peak_slope(f))) return std::nullopt;
  const Interval sl = slope_from_value(f, fl), su = slope_from_value(f, fu);
  const Interval s0(peak_slope(f));
  Interval rest = hull(rest_over(lam, l, l, fl, fl), rest_over(lam, u, u, fu, fu));
  // +x* in [l, u] (checked on [max(l, 0), u]) and -x* in [l, u] (x* in [max(-u, 0), -l]; f' is even).
  const bool right = u > 0 && may_hold_peak(lam, l, l > 0 ? sl : s0, su);
  const bool left = l < 0 && may_hold_peak(lam, -u, u < 0 ? su : s0, sl);
  if (right || left) {
    Interval fa, fb;
    const auto p = peak(f, lam, fa, fb);
    if (!p) return std::nullopt;
    const auto [a, b] = *p;
    if (right) rest = hull(rest, rest_over(lam, a, b, fa, fb));
    if (left) {  // f(-x) = -f(x) (tanh), 1 - f(x) (sigmoid)
      const Interval fma = f == Elementary::tanh ? -fa : Interval(1.0) - fa;
      const Interval fmb = f == Elementary::tanh ? -fb : Interval(1.0) - fb;
      rest = hull(rest, rest_over(lam, -b, -a, fmb, fma));
    }
  }
  return LinearEnclosure{lam, rest};
}

}  // namespace

LinearEnclosure linearise(Elementary f, double l, double u, NeuronSlope slope) {
  if (f == Elementary::relu) {
    if (l >= 0) return {1.0, Interval(0.0)};
    if (u <= 0) return {0.0, Interval(0.0)};
    // relu(x) - lam x over [l, u] lies in [0, max(-lam l, (1 - lam) u)] for any lam in [0, 1].
    const double lam = u / (u - l);
    const Interval top = hull(Interval(-lam) * Interval(l), (Interval(1.0) - Interval(lam)) * Interval(u));
    return {lam, Interval(0.0, top.hi())};
  }
  const auto [fl, fu] = values_at(f, l, u);
  // Min-range: lam = min f' on [l, u], at an endpoint (f' unimodal): g is nondecreasing.
  const double lam = rounding::min(slope_from_value(f, fl).lo(), slope_from_value(f, fu).lo());
  LinearEnclosure best{lam, Interval(below(fl.lo() - above(lam * l)),  // as rest_over
                                     rounding::max(above(fl.hi() - below(lam * l)), above(fu.hi() - below(lam * u))))};
  if (slope == NeuronSlope::secant && u > l) {
    if (const auto s = secant(f, l, u, fl, fu); s && s->rest.width() < best.rest.width()) best = *s;
  }
  return best;
}

}  // namespace sdcp
