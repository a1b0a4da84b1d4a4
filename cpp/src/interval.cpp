// Interval utilities and powers. The elementary functions live in elementary.cpp and
// elementary_fast.cpp.
#include "sdcp/interval.hpp"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <optional>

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

namespace sdcp {

std::optional<Decimal> Decimal::read(const std::string& s) {
  Decimal d;
  std::size_t i = 0;
  if (i < s.size() && (s[i] == '-' || s[i] == '+')) d.negative = s[i++] == '-';
  std::string mantissa;
  long point = -1;
  bool any = false;
  for (; i < s.size() && (std::isdigit(static_cast<unsigned char>(s[i])) || (s[i] == '.' && point < 0)); ++i) {
    if (s[i] == '.') point = static_cast<long>(mantissa.size());
    else { mantissa += s[i]; any = true; }
  }
  if (!any) return std::nullopt;
  long exp10 = 0;
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    bool neg = false;
    if (i < s.size() && (s[i] == '-' || s[i] == '+')) neg = s[i++] == '-';
    if (i == s.size()) return std::nullopt;
    for (; i < s.size() && std::isdigit(static_cast<unsigned char>(s[i])); ++i)
      exp10 = std::min(exp10 * 10 + (s[i] - '0'), 100000000L);  // beyond any double: saturate
    if (neg) exp10 = -exp10;
  }
  if (i != s.size()) return std::nullopt;
  const long frac = point < 0 ? 0 : static_cast<long>(mantissa.size()) - point;
  const std::size_t first = mantissa.find_first_not_of('0');
  if (first == std::string::npos) return d;  // zero: no digits
  const std::size_t last = mantissa.find_last_not_of('0');
  d.digits = mantissa.substr(first, last - first + 1);
  d.exponent = exp10 - frac + static_cast<long>(mantissa.size() - 1 - last);
  return d;
}

std::string Decimal::text() const {
  if (digits.empty()) return "0";
  return (negative ? "-" : "") + digits + "e" + std::to_string(exponent);
}

Decimal Decimal::times(std::uint64_t k) const {
  Decimal d;
  if (k == 0 || digits.empty()) return d;
  if (k >= (std::uint64_t{1} << 59)) throw std::invalid_argument("Decimal::times: factor too large");
  d.negative = negative;
  d.exponent = exponent;
  std::string out;  // reversed, schoolbook: each digit times k plus the carry
  std::uint64_t carry = 0;
  for (auto it = digits.rbegin(); it != digits.rend(); ++it) {
    const std::uint64_t v = static_cast<std::uint64_t>(*it - '0') * k + carry;  // carry <= k: fits for k < 2^59
    out += static_cast<char>('0' + static_cast<int>(v % 10));
    carry = static_cast<std::uint64_t>(v / 10);
  }
  for (; carry > 0; carry /= 10) out += static_cast<char>('0' + static_cast<int>(carry % 10));
  std::size_t zeros = 0;  // trailing zeros of the product move into the exponent
  while (zeros + 1 < out.size() && out[zeros] == '0') ++zeros;
  d.exponent += static_cast<long>(zeros);
  d.digits.assign(out.rbegin(), out.rend() - static_cast<std::ptrdiff_t>(zeros));
  return d;
}

int Decimal::compare(const Decimal& a, const Decimal& b) {
  const int sa = a.digits.empty() ? 0 : a.negative ? -1 : 1, sb = b.digits.empty() ? 0 : b.negative ? -1 : 1;
  if (sa != sb) return sa < sb ? -1 : 1;
  if (sa == 0) return 0;
  // Same sign: compare magnitudes by the leading digit's power of ten, then digit by digit (no
  // trailing zeros, so a longer string with an equal prefix is the larger).
  const long la = a.exponent + static_cast<long>(a.digits.size()), lb = b.exponent + static_cast<long>(b.digits.size());
  const int c = la != lb ? (la < lb ? -1 : 1) : a.digits.compare(b.digits);
  return sa * (c < 0 ? -1 : c > 0 ? 1 : 0);
}

Interval decimal_enclosure(const std::string& text) {
  const auto dec = Decimal::read(text);
  if (!dec) throw std::invalid_argument("'" + text + "' is not a decimal number");
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (!std::isfinite(v)) throw std::invalid_argument("'" + text + "' is out of the range of doubles");
  // The exact decimal expansion of v (a double has at most 767 significant digits; glibc prints
  // them exactly) compared with the text's: equal means the text is exactly v.
  char buf[1100];
  std::snprintf(buf, sizeof buf, "%.800e", v);
  const auto exact = Decimal::read(buf);
  const bool same = exact && exact->digits == dec->digits && (dec->digits.empty() || (exact->negative == dec->negative && exact->exponent == dec->exponent));
  if (same) return Interval(v);
  return Interval(rounding::next_down(v), rounding::next_up(v));
}

}  // namespace sdcp
