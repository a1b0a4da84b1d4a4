// Taylor models: a polynomial over normalised symbols s_j in [-1, 1] plus an interval remainder.
//
// What:   TaylorModel T encloses a function f on the symbol box: for every s in [-1, 1]^n,
//         f(s) lies in poly(s) + remainder. Operations: + - *, scalar and interval factors,
//         truncation to an order (the dropped terms are bounded into the remainder), composition
//         with sigmoid, tanh, cos, sin, exp, reciprocal and relu, range bounding, symbol
//         substitution (domain contraction) and turning the remainder into a fresh symbol.
// Sound:  every coefficient is computed in round-to-nearest double and its rounding error (at most
//         2^-52 of the computed magnitude, plus 2^-1074 per product for underflow) is added to the
//         remainder through a RoundoffLedger, so the enclosure holds for the exact reals. Interval
//         quantities use sdcp::Interval (outward rounding). Compositions use Taylor expansions with
//         Lagrange remainders whose derivative enclosures come from the proven interval functions.
// Layout: the linear part is a dense vector (the tight model has many symbols, all linear), worked on
//         with Eigen; terms of degree >= 2 are a sorted flat array (HighTerms: few symbols in
//         practice). An affine map of many models (a network layer) is one dense matrix product
//         (affine_map).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "sdcp/interval.hpp"
#include "sdcp/pool.hpp"

namespace sdcp {

constexpr int kMaxOrder = 8;

// A monomial of degree 2..kMaxOrder: its symbols as a nondecreasing list (s0^2 s3 = {0, 0, 3}).
// (Inline: sorts, searches and ranges call these once per term.)
struct Monomial {
  std::array<std::uint32_t, kMaxOrder> sym{};
  int degree = 0;
  // By degree, then lexicographically by symbols.
  bool operator<(const Monomial& o) const {
    if (degree != o.degree) return degree < o.degree;
    for (std::size_t i = 0; i < static_cast<std::size_t>(degree); ++i)
      if (sym[i] != o.sym[i]) return sym[i] < o.sym[i];
    return false;
  }
  bool operator==(const Monomial& o) const {
    if (degree != o.degree) return false;
    for (std::size_t i = 0; i < static_cast<std::size_t>(degree); ++i)
      if (sym[i] != o.sym[i]) return false;
    return true;
  }
  // Whether every symbol appears an even number of times (then the monomial is in [0, 1]). The
  // symbols are sorted, so that holds exactly when they pair up from the start.
  bool even() const {
    if (degree % 2 != 0) return false;
    for (std::size_t i = 0; i < static_cast<std::size_t>(degree); i += 2)
      if (sym[i] != sym[i + 1]) return false;
    return true;
  }
  int power_of(std::uint32_t s) const;
};
Monomial monomial_product(const Monomial& a, const Monomial& b);  // degrees must sum <= kMaxOrder
Monomial monomial_of(const std::vector<std::uint32_t>& symbols);  // sorted copy

// The terms of degree >= 2 of a model, sorted by monomial, in one flat array: a model has a few
// dozen of them, and an array is searched, walked and copied without an allocation per term (a
// std::map's nodes were a quarter of the verisig model's time).
class HighTerms {
 public:
  using Term = std::pair<Monomial, double>;
  using Terms = std::vector<Term, PoolAllocator<Term>>;
  using iterator = Terms::iterator;
  using const_iterator = Terms::const_iterator;

  // The coefficient of m, inserted as 0 in its place when absent (a reference valid until the
  // next insertion).
  double& operator[](const Monomial& m);
  // Appends a term after every present one (m must be above them: a sorted build).
  void append(const Monomial& m, double c) { terms_.emplace_back(m, c); }
  // Removes the terms for which drop(term) holds, the others kept in order; drop is called once
  // per term, in order.
  template <class Drop>
  void erase_if(Drop&& drop) {
    auto out = terms_.begin();
    for (auto it = terms_.begin(); it != terms_.end(); ++it)
      if (!drop(*it)) *out++ = *it;
    terms_.erase(out, terms_.end());
  }
  // Sorts terms appended in any order with distinct monomials.
  void sort();
  // For each term (m, c) of the sorted range [first, last) in order: add(coefficient of m here,
  // inserted as 0 when absent, c). One linear merge instead of a search and an insertion per
  // term; a monomial repeated in the range is added to in the range's order.
  template <class It, class Add>
  void merge(It first, It last, Add&& add) {
    thread_local Terms out;
    out.clear();
    out.reserve(terms_.size() + static_cast<std::size_t>(last - first));
    auto a = terms_.begin();
    for (It b = first; b != last; ++b) {
      while (a != terms_.end() && a->first < b->first) out.push_back(*a++);
      if (!out.empty() && out.back().first == b->first) {
        add(out.back().second, b->second);
        continue;
      }
      if (a != terms_.end() && a->first == b->first) out.push_back(*a++);
      else out.emplace_back(b->first, 0.0);
      add(out.back().second, b->second);
    }
    while (a != terms_.end()) out.push_back(*a++);
    terms_.swap(out);
  }
  void clear() { terms_.clear(); }
  void swap(HighTerms& o) noexcept { terms_.swap(o.terms_); }
  void reserve(std::size_t n) { terms_.reserve(n); }
  bool empty() const { return terms_.empty(); }
  std::size_t size() const { return terms_.size(); }
  const Term& back() const { return terms_.back(); }
  iterator begin() { return terms_.begin(); }
  iterator end() { return terms_.end(); }
  const_iterator begin() const { return terms_.begin(); }
  const_iterator end() const { return terms_.end(); }

 private:
  Terms terms_;
};

// Accumulates bounds of coefficient rounding errors; bound() is a rigorous upper bound of their sum.
class RoundoffLedger {
 public:
  void add(double computed) { sum_ += std::fabs(computed); ++count_; }
  // `upper`: an upper bound of the magnitudes of `count` recorded ops.
  void add_sum(double upper, std::size_t count) { sum_ += upper; count_ += count; }
  double bound() const;

 private:
  double sum_ = 0.0;
  std::size_t count_ = 0;
};

// Each recorded op has |error| <= 2^-52 |computed| (round to nearest) + 2^-1074 (underflow of a
// product). The magnitudes were summed in round-to-nearest: the true sum is at most
// sum (1 + n 2^-53) <= sum (1 + 2^-22) for n < 2^31. b = sum 2^-52 is exact (or, subnormal, off by
// at most 2^-1074); fl(b (1 + 2^-20)) >= b (1 + 2^-21) covers the summation error and those
// underflow terms when b is normal, and the added 2^-1000 covers n 2^-1074 otherwise.
inline double RoundoffLedger::bound() const {  // inline: a few flops, called by every operation
  if (count_ == 0) return 0.0;
  if (count_ >= (1ull << 31) || !std::isfinite(sum_)) return rounding::kInf;
  const double b = sum_ * 0x1p-52;
  return b * (1.0 + 0x1p-20) + 0x1p-1000;
}

// Ranges of a product's factor (multiply_into): its polynomial's, and each homogeneous part's (index
// = degree), filled as a product needs them.
// The symbols a LinearSymbols scope keeps linear: from `first` on, except the full-order ones in
// [full, full_end) (a flow's time and its step's box symbols).
struct LinearScope {
  std::uint32_t first = UINT32_MAX, full = UINT32_MAX, full_end = UINT32_MAX;
  bool linear(std::uint32_t j) const { return j >= first && (j < full || j >= full_end); }
};

struct FactorRanges {
  std::optional<Interval> poly;
  std::optional<std::array<Interval, kMaxOrder + 1>> parts;
};

// A model's linear part (storage from the per-thread block cache: sdcp/pool.hpp).
using Coefficients = std::vector<double, PoolAllocator<double>>;

class TaylorModel {
 public:
  TaylorModel() = default;
  explicit TaylorModel(const Interval& constant);
  // c + r s_j (the identity model of an interval over symbol j).
  static TaylorModel symbol(std::uint32_t j, double center, double radius);
  // c + lin . s + rem, exactly these parts (no rounding happens).
  static TaylorModel affine(double c, Coefficients lin, const Interval& rem);

  double constant() const { return c0_; }
  const Coefficients& linear() const { return lin_; }
  double linear(std::uint32_t j) const { return j < lin_.size() ? lin_[j] : 0.0; }
  const HighTerms& high() const { return high_; }
  const Interval& remainder() const { return rem_; }
  int degree() const;

  // Enclosure of the range over the symbol box (polynomial bound + remainder).
  Interval range() const;
  Interval poly_range() const;
  // The range over the halves of its `split` symbols in the higher terms that weigh most (sum of
  // |coefficient| of the terms with them): the hull of 2^k sub-box ranges, the cross terms of
  // those symbols bounded on each half, so no wider than range() and often narrower.
  Interval range_split(int split) const;
  // Value enclosure at a point s of the symbol box (for tests).
  Interval eval(const std::vector<double>& s) const;
  // Number of symbols the model may reference (1 + highest index used).
  std::uint32_t symbol_span() const;
  bool depends_on(std::uint32_t j) const;
  // A copy with the linear coefficient of symbol j set to 0 (exact).
  TaylorModel without_linear(std::uint32_t j) const {
    TaylorModel t = *this;
    if (j < t.lin_.size()) t.lin_[j] = 0.0;
    return t;
  }

  TaylorModel& operator+=(const TaylorModel& o);
  TaylorModel& operator-=(const TaylorModel& o);
  TaylorModel operator-() const;
  // Multiplication by an exact double / by an interval (mid in the polynomial, rest in remainder).
  TaylorModel& scale(double w);
  TaylorModel& scale(const Interval& w);
  // The same, with range() already known (it must be this model's range()).
  TaylorModel& scale(const Interval& w, const Interval& range);
  TaylorModel& add_constant(const Interval& c);
  // this += w * o (one pass, no temporary; w an exact double).
  TaylorModel& axpy(double w, const TaylorModel& o);
  void add_to_remainder(const Interval& e);

  // Drop the terms of degree > order into the remainder.
  TaylorModel& truncate(int order);
  // Bound every term that references a symbol >= first into the remainder.
  TaylorModel& drop_symbols_from(std::uint32_t first);
  // Bound every term that references symbol j into the remainder.
  TaylorModel& drop_symbol(std::uint32_t j);
  // One symbol for a direction: with group[0] = k, lambda[0] = 1 and Lambda >= sum_i |lambda[i]|,
  // sum_i a_{group[i]} s_{group[i]} = a_k t + sum_i (a_{group[i]} - lambda[i] a_k) s_{group[i]}, where
  // t = sum_i lambda[i] s_{group[i]} lies in [-Lambda, Lambda], so t = Lambda s'_k. The coefficient
  // of k becomes a_k Lambda, the others 0; the residuals and the rounding go into the remainder.
  // Sound only when every model that references these symbols gets the same call (s'_k is then
  // one value for all of them) and none of the symbols is in a higher term.
  TaylorModel& merge_symbols(const std::uint32_t* group, const double* lambda, std::size_t count, double Lambda);
  // Replace symbol j by (m + r s_j) (r >= 0): the model over the sub-box s_j in [m - r, m + r].
  TaylorModel& substitute(std::uint32_t j, double m, double r);
  // The models t with symbols first .. first + z.size() - 1 replaced by the models z, to `order`
  // (composition; each product of z's made once for all of t). Each z[k] must take its values in
  // [-1, 1], the symbols' domain (the caller's duty: then each result encloses its function at
  // every point z can take). negligible[i]: t[i]'s smallest terms over those symbols, their
  // |coefficients| summing to at most it, go into the remainder instead (|z| <= 1).
  static std::vector<TaylorModel> composed(const std::vector<TaylorModel>& t, std::uint32_t first,
                                           const std::vector<TaylorModel>& z, int order,
                                           const std::vector<double>* negligible = nullptr);
  // s_j := m (the same as substitute(j, m, 0), which calls it): no term references j after.
  TaylorModel& fix_symbol(std::uint32_t j, double m);
  // Renumber symbols: new index = map[old] (every referenced symbol must map to a valid index, and
  // distinct ones to distinct indices).
  TaylorModel& renumber(const std::vector<std::uint32_t>& map);
  // The antiderivative in symbol j from s_j = -1, for a model over time t = w (1 + s_j) (t in
  // [0, 2w], w > 0): the result at s_j is the integral over [0, t] of this model (as a function of
  // t); terms beyond `order` and the rounding go into the remainder, and the remainder I becomes
  // [0, 2w] I (the integral of a function with values in I over a length in [0, 2w]). A term
  // over a symbol kept linear (LinearSymbols) goes up only to degree linear_order (s_j^2 s_r at
  // 3): the remainder symbols' own terms need little order in time. Validated flowpipes' Picard
  // operator (flow.cpp).
  TaylorModel& integrate(std::uint32_t j, const Interval& w, int order, int linear_order = kMaxOrder);
  // The polynomial alone, remainder 0: an approximation, not an enclosure (a Picard iterate).
  TaylorModel polynomial_part() const {
    TaylorModel t = *this;
    t.rem_ = Interval(0.0);
    return t;
  }
  // The same in place; returns the remainder it drops.
  Interval take_remainder() {
    const Interval r = rem_;
    rem_ = Interval(0.0);
    return r;
  }
  // Move the remainder onto a new symbol j (not referenced yet): rem = [c - r, c + r] becomes
  // c + r s_j; a rounding-size remainder stays.
  TaylorModel& symbolize_remainder(std::uint32_t j);

  friend void multiply_into(const TaylorModel& a, const TaylorModel& b, int order, TaylorModel& out,
                            FactorRanges* b_ranges);
  // Whether a term references a symbol the scope keeps linear.
  bool references(const LinearScope& scope) const;
  // Splits the model in one pass: n gets the terms over such a symbol, h the others and the
  // remainder (their storage reused; this model unchanged).
  void split_copy(const LinearScope& scope, TaylorModel& h, TaylorModel& n) const;

// z[i] = b[i] + sum_j w(i, j) x[j] for every row i of w (x.size() == w.cols(), b.size() == w.rows()),
// into z (resized to w.rows(); the buffers of its models are reused, so a warm caller allocates
// nothing). The constants, remainder midpoints and linear parts of all x[j] form one dense matrix,
// multiplied by w in one Eigen product whose rounding error is bounded a priori into each z[i]'s
// remainder (taylor_model.cpp); the same enclosure as the axpy sum, up to rounding.
void affine_map(const Eigen::MatrixXd& w, const std::vector<double>& b, const std::vector<TaylorModel>& x,
                std::vector<TaylorModel>& z);
  friend void affine_map(const Eigen::MatrixXd& w, const std::vector<double>& b, const std::vector<TaylorModel>& x,
                         std::vector<TaylorModel>& z);

  // Sets used[j] = 1 for every symbol j < used.size() the model references: one pass over the
  // linear part and the higher terms (the same set as depends_on(j) for every j, in O(n)).
  void mark_symbols(std::vector<char>& used) const;
  // -*this in place (exact, as operator-, without the copy).
  TaylorModel& negate();

 private:
  void set_lin(std::uint32_t j, double v);
  double c0_ = 0.0;
  Coefficients lin_;
  HighTerms high_;
  Interval rem_{0.0};
};

// High order where it pays: while a LinearSymbols scope is alive on a thread, products of order
// >= 2 on that thread keep the symbols from `first` on, but `full` (a flow's time), linear (a
// product term of degree >= 2 with one of them goes into the remainder, bounded). The tight model keeps its initial-set symbols
// (and a flow's time) at full order and its many per-step symbols (noise, neurons, linearisation
// errors) linear, as CORA keeps independent generators linear: the cost of a product grows with
// the square of the full-order symbols only. Sound for any range: only a truncation choice.
class LinearSymbols {
 public:
  // [full, full + full_count): symbols from `first` on that keep the full order.
  explicit LinearSymbols(std::uint32_t first, std::uint32_t full = UINT32_MAX, std::uint32_t full_count = 1);
  ~LinearSymbols();
  LinearSymbols(const LinearSymbols&) = delete;
  LinearSymbols& operator=(const LinearSymbols&) = delete;
  static bool active();  // whether a scope is alive on this thread
  static std::uint32_t first();  // this thread's scope's symbols (UINT32_MAX: none)
  static LinearScope scope();

 private:
  LinearScope saved_;
};

inline TaylorModel operator+(TaylorModel a, const TaylorModel& b) { return a += b; }
inline TaylorModel operator-(TaylorModel a, const TaylorModel& b) { return a -= b; }
TaylorModel multiply(const TaylorModel& a, const TaylorModel& b, int order);
// The same product written over `out` (not a or b), its storage reused: no allocation once warm.
// b_ranges: what the product computes of b, kept for the next product by the same unchanged b
// (compose's Horner steps); poly may be given (b.poly_range()) before the first.
void multiply_into(const TaylorModel& a, const TaylorModel& b, int order, TaylorModel& out, FactorRanges* b_ranges = nullptr);

enum class Elementary { sigmoid, tanh, cos, sin, exp, reciprocal, relu };
const char* name_of(Elementary f);
// Enclosure of f over an interval and of its k-th derivative (k >= 0) over an interval.
Interval apply(Elementary f, const Interval& x);
Interval derivative(Elementary f, int k, const Interval& x);

// An upper bound of the true sum of n >= 0 nonnegative doubles whose round-to-nearest sum, in any
// order, is s (inline: the order-1 network calls it a few times a neuron). Proof: each term passes
// <= n - 1 additions (Eigen's reductions reassociate); with s the computed sum, S the true one,
// S <= s / (1 - g) <= s (1 + 2g), g = n u / (1 - n u), u = 2^-53; for n < 2^26, 2g <= (n + 1) 2^-52,
// so fl(s (1 + (n + 2) 2^-52)) >= s (1 + 2g) (the product's own rounding costs at most 2^-53
// relative). Tiny s: the absolute 2^-1000 covers subnormal rounding.
inline double inflate_sum(double s, std::size_t n) {
  if (n >= (1u << 26)) return rounding::kInf;
  if (s == 0.0) return 0.0;  // a round-to-nearest sum of nonnegative values is 0 only when all are
  if (n <= 1) return s;      // 0 + x is exact
  const double f = 1.0 + static_cast<double>(n + 2) * 0x1p-52;
  return s < 0x1p-900 ? s * f + 0x1p-1000 : s * f;
}

// The slope of order-1 sigmoid/tanh enclosures (cpp/src/linearise.cpp): min_range (the smaller
// endpoint derivative: the exact output range) or secant (the smaller of the two rests: less error
// where neurons bend over wide ranges, a little more range where they are nearly linear).
enum class NeuronSlope { min_range, secant };

// f(T) as a Taylor model of the given order. Order 1 uses a linearisation for sigmoid/tanh/relu
// (slope lam, exact band of f(x) - lam x); otherwise a Taylor expansion about the midpoint of T's
// range with a Lagrange remainder.
// Throws std::domain_error when T's range leaves f's domain (reciprocal of a range containing 0).
TaylorModel compose(Elementary f, TaylorModel t, int order, NeuronSlope slope = NeuronSlope::min_range);
// The same with `range` an enclosure of T's values at the points that matter, used instead of
// T.range() (tighter when T's symbols are known to be dependent; network.cpp).
TaylorModel compose(Elementary f, TaylorModel t, int order, const Interval& range, NeuronSlope slope);

}  // namespace sdcp
