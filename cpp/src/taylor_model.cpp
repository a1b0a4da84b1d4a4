// Taylor models (see taylor_model.hpp for the soundness argument).
#include "sdcp/taylor_model.hpp"

#include "affine_rows.hpp"
#include "linearise.hpp"

#include <algorithm>
#include <functional>
#include <map>
#include <optional>
#include <stdexcept>

namespace sdcp {

namespace {
using Vector = Eigen::Map<Eigen::VectorXd>;
using ConstVector = Eigen::Map<const Eigen::VectorXd>;
template <class V>
ConstVector view(const V& v) { return ConstVector(v.data(), static_cast<Eigen::Index>(v.size())); }
}  // namespace

using rounding::add_up;
using rounding::mul_down;
using rounding::mul_up;
using rounding::sub_down;
using rounding::sub_up;

// ---------------------------------------------------------------- monomials

int Monomial::power_of(std::uint32_t s) const {
  int p = 0;
  for (int i = 0; i < degree; ++i) p += sym[static_cast<std::size_t>(i)] == s ? 1 : 0;
  return p;
}

Monomial monomial_product(const Monomial& a, const Monomial& b) {
  if (a.degree + b.degree > kMaxOrder) throw std::logic_error("monomial degree above kMaxOrder");
  Monomial m;
  int i = 0, j = 0, k = 0;
  while (i < a.degree && j < b.degree) {
    const std::uint32_t x = a.sym[static_cast<std::size_t>(i)], y = b.sym[static_cast<std::size_t>(j)];
    if (y < x) { m.sym[static_cast<std::size_t>(k++)] = y; ++j; }
    else { m.sym[static_cast<std::size_t>(k++)] = x; ++i; }
  }
  while (i < a.degree) m.sym[static_cast<std::size_t>(k++)] = a.sym[static_cast<std::size_t>(i++)];
  while (j < b.degree) m.sym[static_cast<std::size_t>(k++)] = b.sym[static_cast<std::size_t>(j++)];
  m.degree = k;
  return m;
}

Monomial monomial_of(const std::vector<std::uint32_t>& symbols) {
  if (symbols.size() > static_cast<std::size_t>(kMaxOrder)) throw std::logic_error("monomial degree above kMaxOrder");
  Monomial m;
  std::copy(symbols.begin(), symbols.end(), m.sym.begin());
  m.degree = static_cast<int>(symbols.size());
  std::sort(m.sym.begin(), m.sym.begin() + m.degree);
  return m;
}

double& HighTerms::operator[](const Monomial& m) {
  auto it = std::lower_bound(terms_.begin(), terms_.end(), m, [](const Term& t, const Monomial& x) { return t.first < x; });
  if (it == terms_.end() || m < it->first) it = terms_.emplace(it, m, 0.0);
  return it->second;
}

void HighTerms::sort() {
  std::sort(terms_.begin(), terms_.end(), [](const Term& a, const Term& b) { return a.first < b.first; });
}

namespace {
// Sums of a product's terms of degree >= 2 by monomial, each added to in the order the pairs
// arrive (so every sum, and every value a caller reads back to bound its rounding, is the one
// HighTerms::operator[] gives). A monomial's key holds its exponents in fields of `bits` bits, one
// per symbol (s0^2 s3 = 2 + 2^(3 bits)); no exponent of a kept product exceeds its degree, so the
// key of a product is the sum of its factors' keys, and a pair of terms finds its sum by one
// addition and a lookup instead of merging two symbol lists. Keys of at most kDirectBits bits (the
// verisig model's products are over 1-3 symbols) index a table directly, and the sums come out
// in the order of a list of every monomial there, sorted once per layout; longer keys go through a
// hash table and a sort; keys that would not fit in 64 bits (many symbols), the HighTerms search.
// Per thread, reused: warm calls allocate nothing.
class ProductSum {
 public:
  // For monomials of degree 2..`degree` over the symbols below `span`: the key layout.
  void begin(std::uint32_t span, int degree) {
    for (std::size_t k : touched_) keys_[k] = 0;  // left by a throw before finish
    touched_.clear();
    if (direct_count_ > 0) std::fill(used_.begin(), used_.end(), 0);
    direct_count_ = 0;
    sparse_.clear();
    bits_ = 1;
    while ((1 << bits_) <= degree) ++bits_;
    const std::uint64_t width = std::uint64_t{span} * static_cast<std::uint64_t>(bits_);
    keyed_ = width <= 64;
    direct_ = width <= kDirectBits;
    span_ = span;
    degree_ = degree;
    width_ = width;
    if (direct_) use_table(width, sorted_monomials(span, degree));
  }
  // Room for `count` distinct monomials. A dense product (the count near all the monomials the
  // key layout has: a flow's few symbols at high order) sums into the direct table up to
  // kDenseBits, whose walk in order replaces the hash's sort.
  void reserve(std::size_t count) {
    if (!keyed_ || direct_) return;
    if (width_ <= kDenseBits) {
      const Sorted& all = sorted_monomials(span_, degree_);
      if (4 * count >= all.size()) {
        direct_ = true;
        use_table(width_, all);
        return;
      }
    }
    std::size_t cap = 64;
    while (cap < 2 * count) cap *= 2;  // load <= 1/2
    if (keys_.size() < cap) { keys_.assign(cap, 0); values_.resize(cap); }
    shift_ = 64;
    for (std::size_t c = keys_.size(); c > 1; c /= 2) --shift_;  // keys_.size() = 2^(64 - shift_)
  }
  bool keyed() const { return keyed_; }
  std::uint64_t key_of_symbol(std::uint32_t j) const { return keyed_ ? std::uint64_t{1} << (bits_ * j) : 0; }
  std::uint64_t key_of(const Monomial& m) const {
    std::uint64_t k = 0;
    for (int i = 0; i < m.degree; ++i) k += key_of_symbol(m.sym[static_cast<std::size_t>(i)]);
    return k;
  }
  double& operator[](std::uint64_t key) {  // keyed: a monomial's key (never 0: degree >= 2)
    if (direct_) {
      if (!used_[key]) {
        used_[key] = 1;
        direct_values_[key] = 0.0;
        ++direct_count_;
      }
      return direct_values_[key];
    }
    const std::size_t mask = keys_.size() - 1;
    std::size_t h = static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_);
    while (keys_[h] != key) {
      if (keys_[h] == 0) {
        keys_[h] = key;
        values_[h] = 0.0;
        touched_.push_back(h);
        break;
      }
      h = (h + 1) & mask;
    }
    return values_[h];
  }
  double& operator[](const Monomial& m) { return sparse_[m]; }  // not keyed
  // Moves the sums into out (cleared first), sorted by monomial.
  void finish(HighTerms& out) {
    out.clear();
    if (!keyed_) { std::swap(out, sparse_); return; }
    if (direct_) {
      out.reserve(direct_count_);
      for (const auto& [key, m] : *order_) {
        if (!used_[key]) continue;
        out.append(m, direct_values_[key]);
        used_[key] = 0;
      }
      direct_count_ = 0;
      return;
    }
    const std::uint64_t field = (std::uint64_t{1} << bits_) - 1;
    out.reserve(touched_.size());
    for (std::size_t k : touched_) {
      Monomial m;
      std::uint64_t key = keys_[k];
      for (std::uint32_t s = 0; key != 0; ++s, key >>= bits_)
        for (std::uint64_t e = key & field; e > 0; --e) m.sym[static_cast<std::size_t>(m.degree++)] = s;
      out.append(m, values_[k]);
      keys_[k] = 0;
    }
    touched_.clear();
    out.sort();
  }

 private:
  static constexpr std::uint64_t kDirectBits = 8;  // a table of 256 sums
  static constexpr std::uint64_t kDenseBits = 16;  // ... of 65536, for dense products
  std::uint32_t span_ = 0;
  int degree_ = 0;
  std::uint64_t width_ = 0;
  using Sorted = std::vector<std::pair<std::uint64_t, Monomial>>;
  void use_table(std::uint64_t width, const Sorted& all) {
    order_ = &all;
    const std::size_t size = std::size_t{1} << std::max<std::uint64_t>(width, kDirectBits);
    if (used_.size() < size) { used_.assign(size, 0); direct_values_.resize(size); }
  }
  // Every monomial of degree 2..degree over the symbols below span with its key (this bits_), in
  // HighTerms order: by degree, then lexicographically (nondecreasing symbol lists in lex order).
  const Sorted& sorted_monomials(std::uint32_t span, int degree) {
    for (const Layout& l : layouts_)
      if (l.span == span && l.bits == bits_ && l.degree == degree) return l.sorted;
    Layout l{span, bits_, degree, {}};
    for (int d = 2; d <= degree && span > 0; ++d) {
      Monomial m;
      m.degree = d;  // sym starts all 0
      for (;;) {
        l.sorted.emplace_back(key_of(m), m);
        int i = d - 1;  // the last place that can grow; the places after it restart from it
        while (i >= 0 && m.sym[static_cast<std::size_t>(i)] + 1 == span) --i;
        if (i < 0) break;
        const std::uint32_t v = m.sym[static_cast<std::size_t>(i)] + 1;
        for (int k = i; k < d; ++k) m.sym[static_cast<std::size_t>(k)] = v;
      }
    }
    layouts_.push_back(std::move(l));
    return layouts_.back().sorted;
  }
  struct Layout {
    std::uint32_t span;
    int bits, degree;
    Sorted sorted;
  };

  bool keyed_ = false, direct_ = false;
  int bits_ = 1, shift_ = 58;
  std::vector<std::uint64_t> keys_;  // 0: an empty slot
  std::vector<double> values_;
  std::vector<std::size_t> touched_;
  std::vector<char> used_;  // direct: the sums present
  std::vector<double> direct_values_;
  std::size_t direct_count_ = 0;
  std::vector<Layout> layouts_;  // the layouts seen (a few: span <= 8 / bits, degree <= kMaxOrder)
  const Sorted* order_ = nullptr;
  HighTerms sparse_;
};

// A nonzero term of a factor of a product (a higher term even when 0, as it is stored): its
// coefficient, its ProductSum key, the monomial of a higher term or the symbol of a linear one.
struct FactorTerm {
  double c;
  std::uint64_t key;
  const Monomial* m;
  std::uint32_t sym;
};
using DegreeStarts = std::array<std::size_t, kMaxOrder + 2>;
// t's terms of degree 0..deg in the order of its parts (constant, linear by symbol, higher terms as
// stored: by degree, then monomial); those of degree d are out[start[d]] .. out[start[d + 1]).
// A term of degree above the product's kept degree may carry an exponent past its key field: its
// key is then meaningless, but such a term only enters truncated pairs, which read no key.
void factor_terms(double c0, const Coefficients& lin, const HighTerms& high, int deg, const ProductSum& sum,
                  std::vector<FactorTerm>& out, DegreeStarts& start) {
  out.clear();
  start.fill(0);
  if (c0 != 0.0) out.push_back({c0, 0, nullptr, 0});
  start[1] = out.size();
  if (deg >= 1)
    for (std::size_t j = 0; j < lin.size(); ++j)
      if (lin[j] != 0.0) out.push_back({lin[j], sum.key_of_symbol(static_cast<std::uint32_t>(j)), nullptr, static_cast<std::uint32_t>(j)});
  auto it = high.begin();
  for (int d = 2; d <= deg + 1; ++d) {
    start[static_cast<std::size_t>(d)] = out.size();
    for (; it != high.end() && it->first.degree == d; ++it) out.push_back({it->second, sum.key_of(it->first), &it->first, 0});
  }
}
// The monomial of a factor term of degree d (0: none).
Monomial monomial_of_term(const FactorTerm& t, int d) {
  if (t.m) return *t.m;
  Monomial x;
  if (d == 1) { x.sym[0] = t.sym; x.degree = 1; }
  return x;
}

// Range of c * monomial over [-1, 1]^n: [0, c] (or [c, 0]) for an even monomial, else [-|c|, |c|].
Interval term_range(double c, const Monomial& m) {
  if (m.even()) return c >= 0 ? Interval(0.0, c) : Interval(c, 0.0);
  return Interval::symmetric(std::fabs(c));
}
}  // namespace

// ---------------------------------------------------------------- construction and queries

TaylorModel::TaylorModel(const Interval& constant) {
  c0_ = constant.mid();
  rem_ = constant - Interval(c0_);
}

TaylorModel TaylorModel::symbol(std::uint32_t j, double center, double radius) {
  TaylorModel t;
  t.c0_ = center;
  if (radius != 0.0) t.set_lin(j, radius);
  return t;
}

TaylorModel TaylorModel::affine(double c, Coefficients lin, const Interval& rem) {
  TaylorModel t;
  t.c0_ = c;
  t.lin_ = std::move(lin);
  t.rem_ = rem;
  return t;
}

void TaylorModel::set_lin(std::uint32_t j, double v) {
  if (j >= lin_.size()) lin_.resize(j + 1, 0.0);
  lin_[j] = v;
}

int TaylorModel::degree() const {
  if (!high_.empty()) return high_.back().first.degree;
  for (double c : lin_) if (c != 0.0) return 1;
  return 0;
}


namespace {
// c0 plus a polynomial whose terms' magnitudes sum (round to nearest, n terms) to `odd` over the odd
// monomials (range [-|c|, |c|]) and to even_pos / even_neg over the even ones with c > 0 / c < 0
// (range [0, c] / [c, 0]).
Interval polynomial_range(double c0, double odd, double even_pos, double even_neg, std::size_t n) {
  // A part with odd monomials only, about +0 (multiply_into's part ranges of degrees 1 and 3): the
  // additions below are exact then, and give [-r, r] with [+0, +0] for r = 0.
  if (even_pos == 0.0 && even_neg == 0.0 && c0 == 0.0 && !std::signbit(c0)) {
    const double r = inflate_sum(odd, n);
    return Interval(r == 0.0 ? 0.0 : -r, r);
  }
  odd = inflate_sum(odd, n);
  even_pos = inflate_sum(even_pos, n);
  even_neg = inflate_sum(even_neg, n);
  return Interval(sub_down(c0, add_up(odd, even_neg)), add_up(c0, add_up(odd, even_pos)));
}
// A higher term's magnitude into the sums polynomial_range takes.
void add_term_magnitude(const Monomial& m, double c, double& odd, double& even_pos, double& even_neg) {
  if (!m.even()) odd += std::fabs(c);
  else if (c > 0) even_pos += c;
  else even_neg -= c;
}
}  // namespace

Interval TaylorModel::poly_range() const {
  double odd = view(lin_).cwiseAbs().sum(), even_pos = 0.0, even_neg = 0.0;
  for (const auto& [m, c] : high_) add_term_magnitude(m, c, odd, even_pos, even_neg);
  return polynomial_range(c0_, odd, even_pos, even_neg, lin_.size() + high_.size());
}

Interval TaylorModel::range() const { return poly_range() + rem_; }

namespace {
// range_split splits only when the split symbols' higher terms could take off more than this
// fraction of the width (ACC: the end models are nearly linear; 18 % of its instructions).
constexpr double kSplitPays = 1e-3;
}  // namespace

Interval TaylorModel::range_split(int split) const {
  std::map<std::uint32_t, double> weight;
  for (const auto& [m, c] : high_)
    for (int i = 0; i < m.degree; ++i)
      if (i == 0 || m.sym[static_cast<std::size_t>(i)] != m.sym[static_cast<std::size_t>(i - 1)]) weight[m.sym[static_cast<std::size_t>(i)]] += std::fabs(c);
  std::vector<std::pair<double, std::uint32_t>> by;
  for (const auto& [j, w] : weight) by.emplace_back(-w, j);
  std::sort(by.begin(), by.end());
  const std::size_t k = std::min<std::size_t>(by.size(), static_cast<std::size_t>(std::max(split, 0)));
  Interval out = range();
  double high = 0.0;  // what splitting can take off the width is at most twice the split terms' sum
  for (std::size_t i = 0; i < k; ++i) high -= by[i].first;
  if (k == 0 || !(2.0 * high > kSplitPays * out.width())) return out;
  std::optional<Interval> halves;
  for (std::size_t cell = 0; cell < (std::size_t{1} << k); ++cell) {
    TaylorModel t = *this;
    for (std::size_t i = 0; i < k; ++i) t.substitute(by[i].second, (cell >> i) & 1 ? 0.5 : -0.5, 0.5);  // s_j = +-0.5 + 0.5 t_j
    const Interval r = t.range();
    halves = halves ? hull(*halves, r) : r;
  }
  return intersect(out, *halves);  // both enclose the range
}

Interval TaylorModel::eval(const std::vector<double>& s) const {
  Interval acc(c0_);
  for (std::size_t j = 0; j < lin_.size(); ++j) {
    if (lin_[j] != 0.0) acc += Interval(lin_[j]) * Interval(s.at(j));
  }
  for (const auto& [m, c] : high_) {
    Interval term(c);
    for (int i = 0; i < m.degree; ++i) term *= Interval(s.at(m.sym[static_cast<std::size_t>(i)]));
    acc += term;
  }
  return acc + rem_;
}

std::uint32_t TaylorModel::symbol_span() const {
  std::uint32_t span = 0;
  for (std::size_t j = lin_.size(); j > 0; --j) {
    if (lin_[j - 1] != 0.0) { span = static_cast<std::uint32_t>(j); break; }
  }
  for (const auto& [m, c] : high_) span = std::max(span, m.sym[static_cast<std::size_t>(m.degree - 1)] + 1);
  return span;
}

bool TaylorModel::depends_on(std::uint32_t j) const {
  if (linear(j) != 0.0) return true;
  for (const auto& [m, c] : high_) if (m.power_of(j) > 0) return true;
  return false;
}

// ---------------------------------------------------------------- arithmetic

TaylorModel& TaylorModel::axpy(double w, const TaylorModel& o) {
  RoundoffLedger ledger;
  auto fma_into = [&](double& dst, double src) {
    const double p = w * src;
    ledger.add(p);
    dst += p;
    ledger.add(dst);
  };
  fma_into(c0_, o.c0_);
  if (o.lin_.size() > lin_.size()) lin_.resize(o.lin_.size(), 0.0);
  // The linear part: two recorded ops per coefficient, p = w src (the same rounded value each time
  // the expression is evaluated) and d = dst + p; the magnitudes are summed by Eigen's reduction.
  const std::size_t n = o.lin_.size();
  const ConstVector src = view(o.lin_);
  Vector dst(lin_.data(), static_cast<Eigen::Index>(n));
  const auto p = w * src.array();
  auto d = dst.array();
  d += p;
  const double mags = p.abs().sum() + d.abs().sum();
  ledger.add_sum(inflate_sum(mags, 2 * n), 2 * n);
  high_.merge(o.high_.begin(), o.high_.end(), fma_into);
  rem_ += Interval(w) * o.rem_ + Interval::symmetric(ledger.bound());
  return *this;
}

TaylorModel& TaylorModel::operator+=(const TaylorModel& o) { return axpy(1.0, o); }
TaylorModel& TaylorModel::operator-=(const TaylorModel& o) { return axpy(-1.0, o); }

TaylorModel TaylorModel::operator-() const {
  TaylorModel t = *this;  // negation is exact
  t.c0_ = -t.c0_;
  for (double& c : t.lin_) c = -c;
  for (auto& [m, c] : t.high_) c = -c;
  t.rem_ = -t.rem_;
  return t;
}

namespace {
// c, lin[0..n) *= w (an exact double), their roundings into `ledger` (the caller scales rem).
void scale_row(double& c, double* lin, std::size_t n, double w, RoundoffLedger& ledger) {
  c *= w;
  ledger.add(c);
  Eigen::Map<Eigen::ArrayXd> l(lin, static_cast<Eigen::Index>(n));
  l *= w;
  ledger.add_sum(inflate_sum(l.abs().sum(), n), n);
}

}  // namespace

TaylorModel& TaylorModel::scale(double w) {
  RoundoffLedger ledger;
  scale_row(c0_, lin_.data(), lin_.size(), w, ledger);
  for (auto& [m, c] : high_) { c *= w; ledger.add(c); }
  rem_ = rem_ * Interval(w) + Interval::symmetric(ledger.bound());
  return *this;
}

TaylorModel& TaylorModel::scale(const Interval& w) { return scale(w, range()); }

TaylorModel& TaylorModel::scale(const Interval& w, const Interval& range) {
  const double m = w.mid();
  scale(m);
  rem_ += range * (w - Interval(m));
  return *this;
}

namespace {
// c + rem += k, the rounding of c into rem.
void shift_row(double& c, Interval& rem, const Interval& k) {
  const double m = k.mid();
  RoundoffLedger ledger;
  c += m;
  ledger.add(c);
  rem += (k - Interval(m)) + Interval::symmetric(ledger.bound());
}

}  // namespace

TaylorModel& TaylorModel::add_constant(const Interval& c) {
  shift_row(c0_, rem_, c);
  return *this;
}

void TaylorModel::add_to_remainder(const Interval& e) { rem_ += e; }

TaylorModel multiply(const TaylorModel& a, const TaylorModel& b, int order) {
  TaylorModel r;
  multiply_into(a, b, order, r);
  return r;
}

namespace {
thread_local LinearScope linear_scope;  // LinearSymbols
}  // namespace

LinearSymbols::LinearSymbols(std::uint32_t first, std::uint32_t full, std::uint32_t full_count) : saved_(linear_scope) {
  linear_scope.first = first;
  linear_scope.full = full;
  linear_scope.full_end = full_count > UINT32_MAX - full ? UINT32_MAX : full + full_count;
}
LinearSymbols::~LinearSymbols() { linear_scope = saved_; }
bool LinearSymbols::active() { return linear_scope.first != UINT32_MAX; }
std::uint32_t LinearSymbols::first() { return linear_scope.first; }
LinearScope LinearSymbols::scope() { return linear_scope; }

bool TaylorModel::references(const LinearScope& scope) const {
  for (std::size_t j = scope.first; j < lin_.size(); ++j)
    if (lin_[j] != 0.0 && scope.linear(static_cast<std::uint32_t>(j))) return true;
  for (const auto& [m, c] : high_)
    for (int i = 0; i < m.degree; ++i)
      if (scope.linear(m.sym[static_cast<std::size_t>(i)])) return true;
  return false;
}

namespace {
// Whether m has a symbol kept linear: LinearSymbols' test, one for all.
bool over_linear(const Monomial& m, const LinearScope& scope) {
  for (int i = m.degree - 1; i >= 0; --i) {  // sorted: the large symbols last
    const std::uint32_t x = m.sym[static_cast<std::size_t>(i)];
    if (x < scope.first) return false;
    if (scope.linear(x)) return true;
  }
  return false;
}
}  // namespace

void TaylorModel::split_copy(const LinearScope& scope, TaylorModel& h, TaylorModel& n) const {
  h.c0_ = c0_;
  h.rem_ = rem_;
  n.c0_ = 0.0;
  n.rem_ = Interval(0.0);
  const std::size_t keep = std::min<std::size_t>(lin_.size(), scope.first);
  h.lin_.assign(lin_.begin(), lin_.begin() + static_cast<std::ptrdiff_t>(keep));
  n.lin_.assign(lin_.size(), 0.0);
  for (std::size_t j = keep; j < lin_.size(); ++j) {
    if (!scope.linear(static_cast<std::uint32_t>(j))) h.set_lin(static_cast<std::uint32_t>(j), lin_[j]);
    else n.lin_[j] = lin_[j];
  }
  h.high_.clear();
  n.high_.clear();
  for (const auto& t : high_) {
    (over_linear(t.first, scope) ? n : h).high_.append(t.first, t.second);  // in order: both stay sorted
  }
}

void multiply_into(const TaylorModel& a, const TaylorModel& b, int order, TaylorModel& r, FactorRanges* b_ranges) {
  if (&r == &a || &r == &b) throw std::logic_error("multiply_into: the output is a factor");
  if (order >= 2 && linear_scope.first < std::max(a.symbol_span(), b.symbol_span()) &&
      (a.references(linear_scope) || b.references(linear_scope))) {
    // a = aH + aN, b = bH + bN with aN, bN the terms over the linear symbols: ab = aH bH (full
    // order) + c_a bN + c_b aN (exact scalings) + the rest bounded by ranges (c: the constants).
    // (Per-thread parts, their storage reused: the product below has no linear symbol, so it
    // does not come back here.)
    thread_local TaylorModel aH, bH, aN, bN;
    a.split_copy(linear_scope, aH, aN);
    b.split_copy(linear_scope, bH, bN);
    {
      multiply_into(aH, bH, order, r, nullptr);  // no linear symbol left: the full product
      const Interval ra = aH.range() - Interval(aH.c0_), rb = bH.range() - Interval(bH.c0_);
      const Interval na = aN.range(), nb = bN.range();
      r.axpy(aH.c0_, bN);
      r.axpy(bH.c0_, aN);
      r.rem_ += ra * nb + na * rb + na * nb;
      return;
    }
  }
  // Homogeneous parts by degree; a pair whose degrees sum above `order` is bounded as the product
  // of the parts' ranges (O(n)), the others are multiplied out.
  const int da = a.degree(), db = b.degree();
  // Range of each homogeneous part, computed once per model (index = degree): the poly_range of
  // the part alone, its sums taken in the same order, in one pass over the higher terms. The same
  // pass gives the whole polynomial's range into *poly (when not null and not yet known), its sums
  // in poly_range()'s order: the same interval.
  using Parts = std::array<Interval, kMaxOrder + 1>;
  auto part_ranges = [](const TaylorModel& t, int deg, std::optional<Interval>* poly) {
    Parts out;
    out[0] = Interval(t.c0_);
    const double lin = view(t.lin_).cwiseAbs().sum();
    if (deg >= 1) out[1] = polynomial_range(0.0, lin, 0.0, 0.0, t.lin_.size());
    std::array<double, kMaxOrder + 1> odd{}, even_pos{}, even_neg{};
    std::array<std::size_t, kMaxOrder + 1> count{};
    double all_odd = lin, all_pos = 0.0, all_neg = 0.0;
    for (const auto& [m, c] : t.high_) {
      const auto d = static_cast<std::size_t>(m.degree);
      add_term_magnitude(m, c, odd[d], even_pos[d], even_neg[d]);
      add_term_magnitude(m, c, all_odd, all_pos, all_neg);
      ++count[d];
    }
    for (int d = 2; d <= deg; ++d) {
      const auto k = static_cast<std::size_t>(d);
      out[k] = polynomial_range(0.0, odd[k], even_pos[k], even_neg[k], count[k]);
    }
    if (poly && !*poly) *poly = polynomial_range(t.c0_, all_odd, all_pos, all_neg, t.lin_.size() + t.high_.size());
    return out;
  };
  FactorRanges own_b;
  FactorRanges& kb = b_ranges ? *b_ranges : own_b;
  Parts ra;
  std::optional<Interval> pa;  // a's poly_range
  bool ranged = false;
  r.c0_ = 0.0;
  const std::uint32_t span = std::max(a.symbol_span(), b.symbol_span());
  r.lin_.assign(span, 0.0);  // no growth on the way; cut to the symbols used at the end
  std::size_t lin_used = 0;
  RoundoffLedger ledger;
  thread_local ProductSum high;
  thread_local std::vector<FactorTerm> ta, tb;
  DegreeStarts sa, sb;
  high.begin(span, std::min(da + db, order));
  factor_terms(a.c0_, a.lin_, a.high_, da, high, ta, sa);
  factor_terms(b.c0_, b.lin_, b.high_, db, high, tb, sb);
  auto count = [](const DegreeStarts& st, int d) { return st[static_cast<std::size_t>(d) + 1] - st[static_cast<std::size_t>(d)]; };
  std::size_t pairs = 0;  // products of degree >= 2 kept: at most that many distinct monomials
  for (int d1 = 0; d1 <= da; ++d1)
    for (int d2 = 0; d2 <= db; ++d2)
      if (d1 + d2 >= 2 && d1 + d2 <= order) pairs += count(sa, d1) * count(sb, d2);
  high.reserve(pairs);
  Interval truncated(0.0);
  for (int d1 = 0; d1 <= da; ++d1) {
    for (int d2 = 0; d2 <= db; ++d2) {
      if (d1 + d2 > order) {
        if (!ranged) {
          ra = part_ranges(a, da, &pa);
          if (!kb.parts) kb.parts = part_ranges(b, db, &kb.poly);
          ranged = true;
        }
        truncated += ra[static_cast<std::size_t>(d1)] * (*kb.parts)[static_cast<std::size_t>(d2)];
        continue;
      }
      // Every term of degree d1 in a times every one of degree d2 in b, in order.
      const int deg = d1 + d2;
      for (std::size_t i = sa[static_cast<std::size_t>(d1)]; i < sa[static_cast<std::size_t>(d1) + 1]; ++i) {
        const FactorTerm& x = ta[i];
        for (std::size_t j = sb[static_cast<std::size_t>(d2)]; j < sb[static_cast<std::size_t>(d2) + 1]; ++j) {
          const FactorTerm& y = tb[j];
          const double c = x.c * y.c;
          ledger.add(c);
          double* dst;
          if (deg == 0) {
            dst = &r.c0_;
          } else if (deg == 1) {
            const std::uint32_t s = d1 == 1 ? x.sym : y.sym;
            lin_used = std::max<std::size_t>(lin_used, s + 1);
            dst = &r.lin_[s];
          } else if (high.keyed()) {
            dst = &high[x.key + y.key];
          } else {
            dst = &high[monomial_product(monomial_of_term(x, d1), monomial_of_term(y, d2))];
          }
          *dst += c;
          ledger.add(*dst);
        }
      }
    }
  }
  high.finish(r.high_);
  r.lin_.resize(lin_used);
  if (!kb.poly) kb.poly = b.poly_range();
  if (!pa) pa = a.poly_range();
  const Interval pb = *kb.poly;
  r.rem_ = truncated + *pa * b.rem_ + pb * a.rem_ + a.rem_ * b.rem_ + Interval::symmetric(ledger.bound());
}

// ---------------------------------------------------------------- affine maps (network layers)

namespace {
// Scratch matrices of affine_map, per thread, grown but never shrunk: warm calls allocate nothing.
struct AffineScratch {
  std::vector<double> x, y, norm, radius, r, g, p;
};
thread_local AffineScratch scratch;
double* grow(std::vector<double>& v, Eigen::Index size) {
  if (v.size() < static_cast<std::size_t>(size)) v.resize(static_cast<std::size_t>(size));
  return v.data();
}
}  // namespace

// z_i = b_i + sum_j w_ij x_j with x_j = c_j + l_j . s + h_j(s) + [m_j - rho_j, m_j + rho_j]
// (rho_j an upper bound of the radius: the remainder lies inside). Row j of X is [c_j, m_j, l_j];
// Y = fl(w X) by Eigen, in whatever order its kernel sums (FMA or not):
//  (1) each entry is a sum of n = w.cols() products, every term through <= n roundings, so
//      |Y_ik - (w X)_ik| <= g_n sum_j |w_ij| |X_jk| (g_n = n u / (1 - n u), u = 2^-53), plus
//      2n 2^-1075 for ops that underflow; summed over the columns k (|s_k| <= 1):
//      sum_k |err_ik| <= g_n sum_j |w_ij| R_j + (2 + s) n 2^-1074, R_j = sum_k |X_jk|.
//  (2) R_j <= inflate_sum(fl-sum): an upper bound in any summation order. G_i = fl(sum_j |w_ij| R_j)
//      has nonnegative terms through <= n + 1 roundings, so the true sum is <= G_i (1 + (n + 2) u), and
//      g_n (1 + (n + 2) u) <= (n + 1) u; fl(G_i (n + 2) u) >= that (its own rounding: (n+2)(1-u) >= n+1).
//  (3) the remainders: sum_j w_ij [m_j -+ rho_j] lies in (w m)_i +- P_i, P_i = sum_j |w_ij| rho_j <=
//      fl(P) (1 + (n + 2) u) as in (2); (w m)_i is column 1 of Y, its error already in (1).
//  (4) c_i = fl(b_i + Y_i0) errs by <= u |c_i|; the higher terms go through a RoundoffLedger.
//  The 2^-1000 absolute term covers every underflow above ((2 + s) n < 2^70).
//  So rem_i = Y_i1 +- (E_i + P_i (1 + (n + 2) 2^-52) + 2^-52 |c_i| + ledger + 2^-1000), rounded outward.
//  A row's own coefficient d_j at column own_j (a neuron's own symbol: no other row of x has that
//  column) is the column's whole sum: fl(w_ij d_j), one rounding, within (1) with |d_j| in R_j.
void affine_rows(const Eigen::MatrixXd& w, const double* b, const Eigen::Ref<const RowMatrix>& x, const double* rho,
                 const Eigen::Index* own, const double* d, Eigen::Ref<RowMatrix> y, double* r) {
  const Eigen::Index m = w.rows(), n = w.cols(), cols = x.cols();
  double* norm = grow(scratch.norm, n);
  for (Eigen::Index j = 0; j < n; ++j) {
    const bool has = own && own[j] >= 0;
    norm[j] = inflate_sum(x.row(j).cwiseAbs().sum() + (has ? std::fabs(d[j]) : 0.0), static_cast<std::size_t>(cols + 1));
  }
  // Row i of y is sum_j w(i, j) x(j, .), in column blocks of 4 (fixed size, vectorised, no setup:
  // the layers are small, 16 x 16 x 4 in the tight model) and the tail one by one. The bound holds
  // in any order of the sums.
  using Quad = Eigen::Array<double, 1, 4>;
  const Eigen::Index full = cols / 4 * 4;
  for (Eigen::Index i = 0; i < m; ++i) {
    for (Eigen::Index c = 0; c < full; c += 4) {
      Quad acc = Quad::Zero();
      for (Eigen::Index j = 0; j < n; ++j) acc += w(i, j) * x.row(j).segment<4>(c).array();
      y.row(i).segment<4>(c) = acc;
    }
    for (Eigen::Index c = full; c < cols; ++c) {
      double acc = 0.0;
      for (Eigen::Index j = 0; j < n; ++j) acc += w(i, j) * x(j, c);
      y(i, c) = acc;
    }
  }
  if (own)
    for (Eigen::Index j = 0; j < n; ++j) if (own[j] >= 0) y.col(own[j]) = w.col(j) * d[j];
  // g = |w| norm and p = |w| rho, column by column (vectorised over the rows, the sums over j in
  // order), |w_ij| read once for both.
  double* g = grow(scratch.g, m);
  double* p = grow(scratch.p, m);
  std::fill(g, g + m, 0.0);
  std::fill(p, p + m, 0.0);
  for (Eigen::Index j = 0; j < n; ++j) {
    const double* wj = w.data() + j * m;  // column j (w is column-major)
    const double nj = norm[j], rj = rho[j];
    for (Eigen::Index i = 0; i < m; ++i) {
      const double a = std::fabs(wj[i]);
      g[i] += a * nj;
      p[i] += a * rj;
    }
  }
  const double grow_n = static_cast<double>(n + 2) * 0x1p-53;
  for (Eigen::Index i = 0; i < m; ++i) {
    y(i, 0) = b[i] + y(i, 0);
    RoundoffLedger ledger;
    ledger.add(y(i, 0));
    const double e = g[i] * grow_n;
    r[i] = add_up(add_up(add_up(e, p[i] * (1.0 + 2.0 * grow_n)), ledger.bound()), 0x1p-1000);
  }
}

// The rows of X are the models [c, m, l, h]: h the coefficients of the higher terms, one column per
// monomial that some x[j] has (in order; a layer's inputs mostly share one list). A monomial of
// symbols in [-1, 1] lies in [-1, 1] as a symbol does, so affine_rows' bound covers those columns
// too. A remainder that is not finite (verisig model, a blown-up set) takes the axpy path instead.
void affine_map(const Eigen::MatrixXd& w, const std::vector<double>& b, const std::vector<TaylorModel>& x,
                std::vector<TaylorModel>& z) {
  const Eigen::Index m = w.rows(), n = w.cols();
  if (static_cast<std::size_t>(n) != x.size() || static_cast<std::size_t>(m) != b.size())
    throw std::invalid_argument("affine_map: shapes of w, b and x differ");
  std::size_t span = 0;
  bool finite = true;
  thread_local std::vector<Monomial> monos, merged;  // the union of the inputs' monomials, sorted
  monos.clear();
  for (const TaylorModel& t : x) {
    span = std::max(span, t.lin_.size());
    finite = finite && t.rem_.is_finite() && std::isfinite(t.c0_);
    const auto& h = t.high_;
    if (h.size() == monos.size() && std::equal(h.begin(), h.end(), monos.begin(), [](const auto& term, const Monomial& q) { return term.first == q; }))
      continue;
    merged.clear();
    auto a = monos.begin();
    for (const auto& [mono, c] : h) {
      while (a != monos.end() && *a < mono) merged.push_back(*a++);
      if (a != monos.end() && *a == mono) ++a;
      merged.push_back(mono);
    }
    merged.insert(merged.end(), a, monos.end());
    std::swap(monos, merged);
  }
  z.resize(static_cast<std::size_t>(m));
  if (!finite) {
    for (Eigen::Index i = 0; i < m; ++i) {
      TaylorModel& t = z[static_cast<std::size_t>(i)];
      t = TaylorModel(Interval(b[static_cast<std::size_t>(i)]));
      for (Eigen::Index j = 0; j < n; ++j) if (w(i, j) != 0.0) t.axpy(w(i, j), x[static_cast<std::size_t>(j)]);
    }
    return;
  }
  const Eigen::Index base = 2 + static_cast<Eigen::Index>(span);  // the first higher column
  const Eigen::Index cols = base + static_cast<Eigen::Index>(monos.size());
  Eigen::Map<RowMatrix> X(grow(scratch.x, n * cols), n, cols);
  Eigen::Map<RowMatrix> Y(grow(scratch.y, m * cols), m, cols);
  double* radius = grow(scratch.radius, n);
  for (Eigen::Index j = 0; j < n; ++j) {
    const TaylorModel& t = x[static_cast<std::size_t>(j)];
    const double mid = t.rem_.mid();
    const auto lin = static_cast<Eigen::Index>(t.lin_.size());
    X(j, 0) = t.c0_;
    X(j, 1) = mid;
    X.row(j).segment(2, lin) = view(t.lin_).transpose();
    X.row(j).tail(cols - 2 - lin).setZero();
    Eigen::Index k = base;
    for (const auto& [mono, c] : t.high_) {  // a sub-list of monos, in order
      while (!(monos[static_cast<std::size_t>(k - base)] == mono)) ++k;
      X(j, k++) = c;
    }
    radius[j] = rounding::max(sub_up(t.rem_.hi(), mid), sub_up(mid, t.rem_.lo()));
  }
  double* r = grow(scratch.r, m);
  affine_rows(w, b.data(), X, radius, nullptr, nullptr, Y, r);
  for (Eigen::Index i = 0; i < m; ++i) {
    TaylorModel& t = z[static_cast<std::size_t>(i)];
    t.c0_ = Y(i, 0);
    t.lin_.assign(Y.row(i).data() + 2, Y.row(i).data() + base);
    t.high_.clear();
    t.high_.reserve(static_cast<std::size_t>(cols - base));  // one allocation, not one per doubling
    for (Eigen::Index k = base; k < cols; ++k)
      if (Y(i, k) != 0.0) t.high_.append(monos[static_cast<std::size_t>(k - base)], Y(i, k));
    const double ri = r[i];
    const bool bounded = std::isfinite(ri) && std::isfinite(Y(i, 1));  // else an overflow on the way
    t.rem_ = bounded ? Interval(sub_down(Y(i, 1), ri), add_up(Y(i, 1), ri)) : Interval::entire();
  }
}

TaylorModel& TaylorModel::truncate(int order) {
  high_.erase_if([&](const HighTerms::Term& t) {
    if (t.first.degree <= order) return false;
    rem_ += term_range(t.second, t.first);
    return true;
  });
  if (order < 1) {
    for (double& c : lin_) { rem_ += Interval::symmetric(std::fabs(c)); c = 0.0; }
  }
  return *this;
}

TaylorModel& TaylorModel::drop_symbols_from(std::uint32_t first) {
  for (std::size_t j = first; j < lin_.size(); ++j) rem_ += Interval::symmetric(std::fabs(lin_[j]));
  if (lin_.size() > first) lin_.resize(first);
  high_.erase_if([&](const HighTerms::Term& t) {
    if (t.first.sym[static_cast<std::size_t>(t.first.degree - 1)] < first) return false;
    rem_ += term_range(t.second, t.first);
    return true;
  });
  return *this;
}

TaylorModel& TaylorModel::drop_symbol(std::uint32_t j) {
  if (j < lin_.size()) { rem_ += Interval::symmetric(std::fabs(lin_[j])); lin_[j] = 0.0; }
  high_.erase_if([&](const HighTerms::Term& t) {
    if (t.first.power_of(j) == 0) return false;
    rem_ += term_range(t.second, t.first);
    return true;
  });
  return *this;
}

TaylorModel& TaylorModel::merge_symbols(const std::uint32_t* group, const double* lambda, std::size_t count,
                                        double Lambda) {
  const double ak = linear(group[0]);
  double err = 0.0;  // an upper bound of sum_i |a_i - lambda_i a_k| plus the new coefficient's rounding
  for (std::size_t i = 1; i < count; ++i) {
    const std::uint32_t j = group[i];
    err = add_up(err, (Interval(linear(j)) - Interval(lambda[i]) * Interval(ak)).mag());
    if (j < lin_.size()) lin_[j] = 0.0;
  }
  if (ak != 0.0) {
    const Interval c = Interval(ak) * Interval(Lambda);
    const double mid = c.mid();
    err = add_up(err, rounding::max(rounding::sub_up(c.hi(), mid), rounding::sub_up(mid, c.lo())));
    lin_[group[0]] = mid;
  }
  if (err > 0.0) rem_ += Interval::symmetric(err);
  return *this;
}

TaylorModel& TaylorModel::integrate(std::uint32_t j, const Interval& w, int order, int linear_order) {
  // c s_j^p rest integrates to k s_j^(p+1) rest + (-1)^p k rest with k = c w / (p + 1): a term
  // one degree up and one without s_j. w / (p + 1) is an interval q_p; k takes its midpoint, and
  // |c| rad(q_p) per coefficient, the dropped terms and the rounding go into the remainder, summed
  // per power p. The terms one degree up come in the input's order, which is sorted while s_j is
  // the last symbol of each; the terms without s_j come in one sorted run per power p (the input
  // with s_j^p taken out keeps its order), each merged in linearly - no sort.
  Interval rem = Interval(0.0, 2.0) * w * rem_;
  constexpr std::size_t P = kMaxOrder + 2;
  std::array<Interval, P> q;
  std::array<double, P> qm{}, kept{}, dropped{};  // per power p: mid(q_p), sum |c| kept / dropped
  std::array<std::size_t, P> n_kept{}, n_dropped{};
  // Powers of s_j up to the model's degree occur (each factor w / (p + 1) an interval division).
  const std::size_t powers = static_cast<std::size_t>(std::max(high_.empty() ? 1 : high_.back().first.degree, 1)) + 1;
  for (std::size_t p = 0; p < powers; ++p) {
    q[p] = w / Interval(static_cast<double>(p + 1));
    qm[p] = q[p].mid();
  }
  const int top = std::min(order, kMaxOrder);
  RoundoffLedger ledger;
  thread_local HighTerms ups;
  thread_local std::array<std::vector<std::pair<Monomial, double>>, P> rests;
  ups.clear();
  ups.reserve(lin_.size() + high_.size());
  for (auto& r : rests) r.clear();
  std::array<bool, P> rest_sorted;
  rest_sorted.fill(true);
  bool ups_sorted = true;
  double c0 = 0.0;
  Coefficients lin(std::max<std::size_t>(lin_.size(), j + 1), 0.0);
  auto add = [&](const Monomial& m, double c) {
    if (c == 0.0) return;
    const auto p = static_cast<std::size_t>(m.power_of(j));
    const double k = c * qm[p];  // both new coefficients (the rest's, and the one up when kept):
    ledger.add(k);               // its rounding and |c| rad(q_p) are counted once for each
    kept[p] += std::fabs(c);
    ++n_kept[p];
    // A term over a linear symbol (LinearSymbols) goes up only to linear_order.
    if (m.degree + 1 > (over_linear(m, linear_scope) ? std::min(top, linear_order) : top)) {  // the term one degree up, bounded (|monomial| <= 1)
      dropped[p] += std::fabs(c);
      ++n_dropped[p];
    } else {
      ledger.add(k);
      kept[p] += std::fabs(c);
      ++n_kept[p];
      if (m.degree == 0) {
        lin[j] = k;
      } else {
        Monomial up = m;
        // s_j into its place (after the symbols <= j; only linear symbols come after it)
        auto i = static_cast<std::size_t>(up.degree++);
        for (; i > 0 && up.sym[i - 1] > j; --i) up.sym[i] = up.sym[i - 1];
        up.sym[i] = j;
        // Putting s_j into sorted monomials keeps them sorted, so this holds (a check, no sort).
        if (!ups.empty() && !(ups.back().first < up)) ups_sorted = false;
        ups.append(up, k);
      }
    }
    const double r = p % 2 == 0 ? k : -k;
    Monomial rest;
    if (p == 0) {
      rest = m;
    } else {
      for (int i = 0; i < m.degree; ++i)
        if (m.sym[static_cast<std::size_t>(i)] != j) rest.sym[static_cast<std::size_t>(rest.degree++)] = m.sym[static_cast<std::size_t>(i)];
    }
    if (rest.degree == 0) {
      c0 += r;
      ledger.add(c0);
    } else if (rest.degree == 1) {
      if (rest.sym[0] >= lin.size()) lin.resize(rest.sym[0] + 1, 0.0);  // a symbol only in higher terms
      double& l = lin[rest.sym[0]];
      l += r;
      ledger.add(l);
    } else {
      auto& run = rests[p];
      if (!run.empty() && !(run.back().first < rest)) rest_sorted[p] = false;
      run.emplace_back(rest, r);
    }
  };
  add(Monomial{}, c0_);
  for (std::size_t i = 0; i < lin_.size(); ++i) {
    Monomial m;
    m.sym[0] = static_cast<std::uint32_t>(i);
    m.degree = 1;
    add(m, lin_[i]);
  }
  for (const auto& [m, c] : high_) add(m, c);
  if (!ups_sorted) ups.sort();
  const auto by_monomial = [](const auto& a, const auto& b) { return a.first < b.first; };
  for (std::size_t p = 0; p < P; ++p) {
    auto& run = rests[p];
    if (run.empty()) continue;
    if (!rest_sorted[p]) std::sort(run.begin(), run.end(), by_monomial);
    ups.merge(run.begin(), run.end(), [&](double& a, double b) {
      a += b;
      ledger.add(a);
    });
  }
  for (std::size_t p = 0; p < powers; ++p) {
    const double rad = rounding::max(sub_up(q[p].hi(), qm[p]), sub_up(qm[p], q[p].lo()));
    if (n_kept[p]) rem += Interval::symmetric(rounding::mul_up(inflate_sum(kept[p], n_kept[p]), rad));
    if (n_dropped[p]) rem += Interval::symmetric(rounding::mul_up(inflate_sum(dropped[p], n_dropped[p]), q[p].mag()));
  }
  rem += Interval::symmetric(ledger.bound());
  c0_ = c0;
  lin_.swap(lin);
  high_.swap(ups);
  rem_ = rem;
  return *this;
}

// s_j := m (substitute with r = 0, a flow step's end): c s_j^p rest becomes c m^p rest, with
// m^p an interval q_p whose midpoint the coefficient takes (|c| rad(q_p) and the rounding into the
// remainder, summed per power). The rests of the terms with s_j^p come in the input's order, and
// taking s_j^p out of sorted monomials keeps them sorted: one linear merge per power, no sort.
TaylorModel& TaylorModel::fix_symbol(std::uint32_t j, double m) {
  RoundoffLedger ledger;
  if (j < lin_.size() && lin_[j] != 0.0) {
    const double am = lin_[j] * m;
    ledger.add(am);
    c0_ += am;
    ledger.add(c0_);
    lin_[j] = 0.0;
  }
  constexpr std::size_t P = kMaxOrder + 1;
  std::array<Interval, P> q;
  std::array<double, P> qm{}, sum{};
  std::array<std::size_t, P> count{};
  std::array<bool, P> sorted;
  sorted.fill(true);
  for (std::size_t p = 1; p < P; ++p) {
    q[p] = pow(Interval(m), static_cast<int>(p));
    qm[p] = q[p].mid();
  }
  thread_local HighTerms kept;
  thread_local std::array<std::vector<std::pair<Monomial, double>>, P> runs;
  kept.clear();
  kept.reserve(high_.size());
  for (auto& run : runs) run.clear();
  for (const auto& [mono, c] : high_) {
    const auto p = static_cast<std::size_t>(mono.power_of(j));
    if (p == 0) { kept.append(mono, c); continue; }  // in order: kept stays sorted
    const double k = c * qm[p];
    ledger.add(k);
    sum[p] += std::fabs(c);
    ++count[p];
    Monomial rest;
    for (int i = 0; i < mono.degree; ++i) {
      const std::uint32_t sym = mono.sym[static_cast<std::size_t>(i)];
      if (sym != j) rest.sym[static_cast<std::size_t>(rest.degree++)] = sym;
    }
    if (rest.degree == 0) {
      c0_ += k;
      ledger.add(c0_);
    } else if (rest.degree == 1) {
      if (rest.sym[0] >= lin_.size()) lin_.resize(rest.sym[0] + 1, 0.0);
      lin_[rest.sym[0]] += k;
      ledger.add(lin_[rest.sym[0]]);
    } else {
      auto& run = runs[p];
      if (!run.empty() && !(run.back().first < rest)) sorted[p] = false;
      run.emplace_back(rest, k);
    }
  }
  for (std::size_t p = 1; p < P; ++p) {
    auto& run = runs[p];
    if (run.empty()) continue;
    if (!sorted[p]) std::stable_sort(run.begin(), run.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    kept.merge(run.begin(), run.end(), [&](double& dst, double c) {
      dst += c;
      ledger.add(dst);
    });
    const double rad = rounding::max(sub_up(q[p].hi(), qm[p]), sub_up(qm[p], q[p].lo()));
    if (rad > 0.0) rem_ += Interval::symmetric(rounding::mul_up(inflate_sum(sum[p], count[p]), rad));
  }
  high_.swap(kept);
  rem_ += Interval::symmetric(ledger.bound());
  return *this;
}

std::vector<TaylorModel> TaylorModel::composed(const std::vector<TaylorModel>& t, std::uint32_t first,
                                               const std::vector<TaylorModel>& z, int order, const std::vector<double>* negligible) {
  const auto end = static_cast<std::uint32_t>(first + z.size());
  const auto replaced = [&](std::uint32_t j) { return j >= first && j < end; };
  // The products of z's, by the monomial of the replaced symbols (degree >= 2), each from the one
  // without its last symbol.
  std::map<Monomial, TaylorModel> products;
  const std::function<const TaylorModel&(const Monomial&)> product = [&](const Monomial& m) -> const TaylorModel& {
    if (m.degree == 1) return z[m.sym[0] - first];
    if (auto it = products.find(m); it != products.end()) return it->second;
    Monomial down = m;
    const std::uint32_t last = down.sym[static_cast<std::size_t>(--down.degree)];
    TaylorModel p = multiply(product(down), z[last - first], order);
    return products.emplace(m, std::move(p)).first->second;
  };
  std::vector<TaylorModel> outs;
  for (const TaylorModel& x : t) {
    TaylorModel out;  // the terms without a replaced symbol, as they are
    out.c0_ = x.c0_;
    out.rem_ = x.rem_;
    out.lin_ = x.lin_;
    for (std::uint32_t j = first; j < end && j < x.lin_.size(); ++j) out.lin_[j] = 0.0;
    std::vector<std::pair<Monomial, double>> over;  // the terms with one
    for (const auto& [m, c] : x.high_) {
      bool any = false;
      for (int i = 0; i < m.degree; ++i) any = any || replaced(m.sym[static_cast<std::size_t>(i)]);
      if (any) over.emplace_back(m, c);
      else out.high_.append(m, c);  // in order: stays sorted
    }
    if (negligible) {  // the smallest terms, |c| summing to at most the budget, bounded by |c| (|z| <= 1)
      const double budget = (*negligible)[outs.size()];
      std::vector<std::size_t> by(over.size());
      for (std::size_t k = 0; k < by.size(); ++k) by[k] = k;
      std::sort(by.begin(), by.end(), [&](std::size_t a, std::size_t b) { return std::fabs(over[a].second) < std::fabs(over[b].second); });
      double sum = 0.0;
      std::size_t dropped = 0;
      while (dropped < by.size() && sum + std::fabs(over[by[dropped]].second) <= budget) sum += std::fabs(over[by[dropped++]].second);
      if (dropped) {
        std::vector<char> gone(over.size(), 0);
        for (std::size_t k = 0; k < dropped; ++k) gone[by[k]] = 1;
        std::vector<std::pair<Monomial, double>> kept;
        for (std::size_t k = 0; k < over.size(); ++k) if (!gone[k]) kept.push_back(over[k]);
        over.swap(kept);
        out.rem_ += Interval::symmetric(inflate_sum(sum, dropped));
      }
    }
    for (std::uint32_t j = first; j < end && j < x.lin_.size(); ++j)
      if (x.lin_[j] != 0.0) out.axpy(x.lin_[j], z[j - first]);
    for (const auto& [m, c] : over) {
      Monomial mine, rest;  // the replaced symbols, the others
      for (int i = 0; i < m.degree; ++i) {
        const std::uint32_t s = m.sym[static_cast<std::size_t>(i)];
        Monomial& to = replaced(s) ? mine : rest;
        to.sym[static_cast<std::size_t>(to.degree++)] = s;
      }
      if (rest.degree == 0) {
        out.axpy(c, product(mine));
        continue;
      }
      TaylorModel r;
      if (rest.degree == 1) r = TaylorModel::symbol(rest.sym[0], 0.0, 1.0);
      else r.high_.append(rest, 1.0);
      out.axpy(c, multiply(product(mine), r, order));
    }
    outs.push_back(std::move(out));
  }
  return outs;
}

TaylorModel& TaylorModel::substitute(std::uint32_t j, double m, double r) {
  if (r == 0.0) return fix_symbol(j, m);
  RoundoffLedger ledger;
  if (j < lin_.size() && lin_[j] != 0.0) {
    const double a = lin_[j];
    const double am = a * m;
    ledger.add(am);
    c0_ += am;
    ledger.add(c0_);
    lin_[j] = a * r;
    ledger.add(lin_[j]);
  }
  HighTerms kept;
  thread_local std::vector<std::pair<Monomial, double>> expanded;
  expanded.clear();
  // pow(m, k) and pow(r, k) for the powers k the terms need, each computed once.
  std::array<std::optional<Interval>, kMaxOrder + 1> pm, pr;
  auto power = [](std::optional<Interval>& cache, double x, int k) -> const Interval& {
    if (!cache) cache = pow(Interval(x), k);
    return *cache;
  };
  for (const auto& [mono, c] : high_) {
    const int p = mono.power_of(j);
    if (p == 0) { kept.append(mono, c); continue; }  // in order: kept stays sorted
    // c s_j^p rest = sum_i c C(p, i) m^(p-i) r^i s_j^i rest, each coefficient as an interval.
    Monomial rest;
    for (int i = 0; i < mono.degree; ++i) {
      const std::uint32_t s = mono.sym[static_cast<std::size_t>(i)];
      if (s != j) rest.sym[static_cast<std::size_t>(rest.degree++)] = s;
    }
    double binom = 1.0;
    for (int i = 0; i <= p; ++i) {
      if (i > 0) binom = binom * (p - i + 1) / i;  // exact small integers
      const Interval coef = Interval(c) * Interval(binom) * power(pm[static_cast<std::size_t>(p - i)], m, p - i) *
                            power(pr[static_cast<std::size_t>(i)], r, i);
      Monomial term = rest;
      for (int q = 0; q < i; ++q) term.sym[static_cast<std::size_t>(term.degree++)] = j;
      std::sort(term.sym.begin(), term.sym.begin() + term.degree);
      const double mid = coef.mid();
      rem_ += term_range(1.0, term) * (coef - Interval(mid));
      expanded.emplace_back(term, mid);
    }
  }
  high_ = std::move(kept);
  // Stable: a monomial's parts are added in the order they were made.
  std::stable_sort(expanded.begin(), expanded.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  auto first_high = expanded.begin();
  for (; first_high != expanded.end() && first_high->first.degree < 2; ++first_high) {
    const Monomial& term = first_high->first;
    double* dst;
    if (term.degree == 0) dst = &c0_;
    else {
      if (term.sym[0] >= lin_.size()) lin_.resize(term.sym[0] + 1, 0.0);
      dst = &lin_[term.sym[0]];
    }
    *dst += first_high->second;
    ledger.add(*dst);
  }
  high_.merge(first_high, expanded.end(), [&](double& dst, double c) {
    dst += c;
    ledger.add(dst);
  });
  rem_ += Interval::symmetric(ledger.bound());
  return *this;
}

TaylorModel& TaylorModel::renumber(const std::vector<std::uint32_t>& map) {
  // The new linear part is built in a per-thread buffer and swapped in (the old one becomes the
  // buffer): no allocation once warm (the engine renumbers every model at every step).
  thread_local Coefficients lin;
  std::size_t size = 0;
  for (std::size_t j = 0; j < lin_.size(); ++j) if (lin_[j] != 0.0) size = std::max<std::size_t>(size, map.at(j) + 1);
  lin.assign(size, 0.0);
  for (std::size_t j = 0; j < lin_.size(); ++j) if (lin_[j] != 0.0) lin[map[j]] = lin_[j];
  lin_.swap(lin);
  for (auto& [m, c] : high_) {
    for (int i = 0; i < m.degree; ++i) m.sym[static_cast<std::size_t>(i)] = map.at(m.sym[static_cast<std::size_t>(i)]);
    std::sort(m.sym.begin(), m.sym.begin() + m.degree);
  }
  high_.sort();  // distinct symbols map to distinct symbols: the monomials stay distinct
  return *this;
}

double symbolize_row(double& c, Interval& rem) {
  if (!rem.is_finite()) throw std::domain_error("remainder is not finite");
  const double m = rem.mid();
  const double r = std::fmax(sub_up(rem.hi(), m), sub_up(m, rem.lo()));
  RoundoffLedger ledger;
  c += m;
  ledger.add(c);
  rem = Interval::symmetric(ledger.bound());
  return r;
}

TaylorModel& TaylorModel::symbolize_remainder(std::uint32_t j) {
  const double r = symbolize_row(c0_, rem_);
  if (r > 0.0) set_lin(j, r);
  return *this;
}

// ---------------------------------------------------------------- elementary functions

const char* name_of(Elementary f) {
  switch (f) {
    case Elementary::sigmoid: return "sigmoid";
    case Elementary::tanh: return "tanh";
    case Elementary::cos: return "cos";
    case Elementary::sin: return "sin";
    case Elementary::exp: return "exp";
    case Elementary::reciprocal: return "reciprocal";
    case Elementary::relu: return "relu";
  }
  return "?";
}

namespace {
// Derivatives of sigmoid and tanh as polynomials in the function value y:
// sigmoid: P_0 = y, P_{k+1} = P_k'(y) (y - y^2); tanh: P_0 = y, P_{k+1} = P_k'(y) (1 - y^2).
// The coefficients are integers (exact in double for k <= kMaxOrder + 1).
std::vector<std::vector<double>> derivative_polynomials(bool sigmoid) {
  std::vector<std::vector<double>> p{{0.0, 1.0}};
  for (int k = 0; k <= kMaxOrder; ++k) {
    const auto& q = p.back();
    std::vector<double> dq(q.size() > 1 ? q.size() - 1 : 1, 0.0);
    for (std::size_t i = 1; i < q.size(); ++i) dq[i - 1] = q[i] * static_cast<double>(i);
    // multiply by (y - y^2) or (1 - y^2)
    std::vector<double> next(dq.size() + 2, 0.0);
    for (std::size_t i = 0; i < dq.size(); ++i) {
      if (sigmoid) { next[i + 1] += dq[i]; next[i + 2] -= dq[i]; }
      else { next[i] += dq[i]; next[i + 2] -= dq[i]; }
    }
    p.push_back(next);
  }
  return p;
}
const std::vector<std::vector<double>>& sigmoid_polys() { static const auto p = derivative_polynomials(true); return p; }
const std::vector<std::vector<double>>& tanh_polys() { static const auto p = derivative_polynomials(false); return p; }

Interval horner(const std::vector<double>& c, const Interval& y) {
  Interval acc(c.back());
  for (std::size_t i = c.size() - 1; i > 0; --i) acc = acc * y + Interval(c[i - 1]);
  return acc;
}
}  // namespace

Interval derivative(Elementary f, int k, const Interval& x) {
  if (k < 0 || k > kMaxOrder + 1) throw std::logic_error("derivative order out of range");
  switch (f) {
    case Elementary::sigmoid: return k == 0 ? sigmoid(x) : horner(sigmoid_polys()[static_cast<std::size_t>(k)], sigmoid(x));
    case Elementary::tanh: return k == 0 ? tanh(x) : horner(tanh_polys()[static_cast<std::size_t>(k)], tanh(x));
    case Elementary::exp: return exp(x);
    case Elementary::sin: {
      switch (k % 4) { case 0: return sin(x); case 1: return cos(x); case 2: return -sin(x); default: return -cos(x); }
    }
    case Elementary::cos: {
      switch (k % 4) { case 0: return cos(x); case 1: return -sin(x); case 2: return -cos(x); default: return sin(x); }
    }
    case Elementary::reciprocal: {
      if (x.contains_zero()) throw std::domain_error("division by a range containing 0: " + to_string(x));
      double fact = 1.0;
      for (int i = 2; i <= k; ++i) fact *= i;
      return Interval(k % 2 == 0 ? fact : -fact) * pow(x, -(k + 1));
    }
    case Elementary::relu: {
      if (k == 0) return Interval(std::fmax(0.0, x.lo()), std::fmax(0.0, x.hi()));
      throw std::logic_error("relu has no derivative enclosure here");
    }
  }
  throw std::logic_error("unknown function");
}

Interval apply(Elementary f, const Interval& x) { return derivative(f, 0, x); }

namespace {
// derivative(f, k, x) for k = 0..order, with sigmoid(x) or tanh(x) computed once (the same values).
void derivatives(Elementary f, int order, const Interval& x, Interval* out) {
  if (f != Elementary::sigmoid && f != Elementary::tanh) {
    for (int k = 0; k <= order; ++k) out[k] = derivative(f, k, x);
    return;
  }
  const bool s = f == Elementary::sigmoid;
  const Interval y = s ? sigmoid(x) : tanh(x);
  const auto& polys = s ? sigmoid_polys() : tanh_polys();
  out[0] = y;
  for (int k = 1; k <= order; ++k) out[k] = horner(polys[static_cast<std::size_t>(k)], y);
}
}  // namespace

TaylorModel compose(Elementary f, TaylorModel t, int order, NeuronSlope slope) {
  const Interval range = t.range();
  return compose(f, std::move(t), order, range, slope);
}

TaylorModel compose(Elementary f, TaylorModel t, int order, const Interval& range, NeuronSlope slope) {
  if (!range.is_finite()) throw std::domain_error(std::string(name_of(f)) + " of an unbounded range");
  const double l = range.lo(), u = range.hi();
  if (f == Elementary::relu || (order == 1 && (f == Elementary::sigmoid || f == Elementary::tanh))) {  // linearise.cpp
    const LinearEnclosure e = linearise(f, l, u, slope);
    if (e.slope == 1.0 && e.rest == Interval(0.0)) return t;
    if (e.slope == 0.0) return TaylorModel(e.rest);
    t.scale(e.slope);
    t.add_constant(e.rest);
    return t;
  }
  // Taylor expansion about x0 with Lagrange remainder f^(n+1)(range)/(n+1)! (t - x0)^(n+1).
  const double x0 = range.mid();
  TaylorModel& d = t;  // t - x0
  d.add_constant(Interval(-x0));
  FactorRanges dk;  // d's ranges, computed once for the scaling and every product below
  dk.poly = d.poly_range();
  const Interval dr = *dk.poly + d.remainder();
  double fact = 1.0;
  std::array<Interval, kMaxOrder + 1> coef;
  derivatives(f, order, Interval(x0), coef.data());
  for (int k = 0; k <= order; ++k) {
    if (k > 0) fact *= k;
    coef[static_cast<std::size_t>(k)] = coef[static_cast<std::size_t>(k)] / Interval(fact);
  }
  fact *= order + 1;
  const Interval lagrange = derivative(f, order + 1, range) / Interval(fact) * pow(dr, order + 1);
  // Horner's rule; its first step, c_n (t - x0), is an interval scaling (the same enclosure as the
  // product with the constant model, up to rounding, without the product). At order 1 that is all,
  // in place.
  TaylorModel acc;
  if (order == 1) acc = std::move(d);
  else acc = d;
  acc.scale(coef[static_cast<std::size_t>(order)], dr);  // acc is d here
  acc.add_constant(coef[static_cast<std::size_t>(order - 1)]);
  thread_local TaylorModel product;  // its storage and acc's trade places each step
  for (int k = order - 2; k >= 0; --k) {
    multiply_into(acc, d, order, product, &dk);
    std::swap(acc, product);
    acc.add_constant(coef[static_cast<std::size_t>(k)]);
  }
  acc.add_to_remainder(lagrange);
  return acc;
}

// ---------------------------------------------------------------- symbol bookkeeping (engine)

void TaylorModel::mark_symbols(std::vector<char>& used) const {
  const std::size_t n = std::min(lin_.size(), used.size());
  for (std::size_t j = 0; j < n; ++j) used[j] = static_cast<char>(used[j] | (lin_[j] != 0.0));
  for (const auto& [m, c] : high_)
    for (int i = 0; i < m.degree; ++i) {
      const std::uint32_t s = m.sym[static_cast<std::size_t>(i)];
      if (s < used.size()) used[s] = 1;
    }
}

TaylorModel& TaylorModel::negate() {
  c0_ = -c0_;
  for (double& c : lin_) c = -c;
  for (auto& [m, c] : high_) c = -c;
  rem_ = -rem_;
  return *this;
}

}  // namespace sdcp
