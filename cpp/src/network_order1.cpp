// Order-1 networks over many symbols (the tight model: ~100 symbols, 2 inputs): the network runs on
// models over its inputs' directions instead of the branch's symbols, one dense row per neuron.
//
// Input k is x_k = c_k + l_k . s + R_k (no higher terms); with N_k >= ||l_k||_1 a power of two,
// q_k = l_k . s / N_k lies in [-1, 1] and x_k = c_k + N_k q_k + R_k exactly. Every layer is affine in
// the q_k and the neuron symbols, so the layers are plain Taylor models over n_in + (neurons so far)
// symbols, sound on the whole box and so at the true points (q = L s / N). Only the range an
// activation is linearised over needs the dependence of the q_k on s: it is that of
// sum_k a_k q_k = (sum_k a_k / N_k l_k) . s (InputBasis::radius), the same as the range of the model
// over s. The outputs go back to s (to_symbols); the neuron symbols get fresh branch symbols in
// creation order, as the layer-by-layer evaluation makes them (one output: one symbol, their sum).
//
// Layout: a layer's models are the rows [c, m, l] of one matrix (constant, remainder midpoint,
// coefficients over the q_k and the neuron symbols) with their remainders beside; a layer is one
// affine_rows product, an activation one fused step on the row (activate_row: the enclosure of
// TaylorModel's scale / add_constant / symbolize_remainder with one a-priori rounding bound).
// Buffers are per thread and keep their capacity.
#include "network_order1.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "affine_rows.hpp"
#include "linearise.hpp"

namespace sdcp {
namespace {

using rounding::add_up;
using rounding::sub_down;
using rounding::sub_up;

class InputBasis {
  static constexpr std::size_t kBlock = 8;

 public:
  // False when the inputs do not qualify.
  bool build(const std::vector<TaylorModel>& in) {
    n_ = in.size();
    span_ = 0;
    for (const TaylorModel& t : in) {
      if (!t.high().empty() || !std::isfinite(t.constant()) || !t.remainder().is_finite()) return false;
      span_ = std::max(span_, t.linear().size());
    }
    if (span_ <= n_) return false;  // no gain
    padded_ = (span_ + kBlock - 1) / kBlock * kBlock;  // zero columns add nothing to ||v||_1
    l_.assign(n_ * padded_, 0.0);
    inv_.resize(n_);
    factors_.resize(n_);
    scale_.resize(n_);
    for (std::size_t k = 0; k < n_; ++k) {
      const Coefficients& lin = in[k].linear();
      double norm = 0.0;
      for (std::size_t j = 0; j < lin.size(); ++j) {
        l_[k * padded_ + j] = lin[j];
        norm += std::fabs(lin[j]);
      }
      norm = inflate_sum(norm, lin.size());
      if (!(norm <= 0x1p60)) return false;  // N_k and 1 / N_k stay exact powers of two within [2^-60, 2^60]
      int e = 0;
      std::frexp(std::fmax(norm, 0x1p-60), &e);  // norm < 2^e
      inv_[k] = std::ldexp(1.0, -e);
      scale_[k] = std::ldexp(1.0, e);
    }
    v_.resize(span_);
    return true;
  }
  std::size_t inputs() const { return n_; }
  double scale(std::size_t k) const { return scale_[k]; }  // N_k

  // Radius of the range of a . q + nu . t at the true points: rad >= ||v||_1 + ||nu||_1 with
  // v = sum_k (a_k / N_k) l_k. v_j is computed with error <= g_n sum_k |a_k / N_k| |l_kj| (g_n <=
  // (n + 1) 2^-53 for a dot product of n terms in any order), so sum_j |err_j| <= g_n sum_k |a_k|
  // (||l_k||_1 <= N_k); a_k / N_k is exact but for underflow (< 2^-1074 each, times N_k <= 2^60),
  // covered with the products' own underflows by 2^-1000. v is not stored: blocks of 8 of its
  // entries are summed as they are made. `sum_a` gets an upper bound of sum_k |a_k|, `sum_nu` one
  // of ||nu||_1 (both again needed by the neuron step).
  double radius(const double* a, const double* nu, std::size_t neurons, double& sum_a, double& sum_nu) {
    using Block = Eigen::Array<double, kBlock, 1>;
    double s = 0.0;
    for (std::size_t k = 0; k < n_; ++k) s += std::fabs(a[k]);
    sum_a = inflate_sum(s, n_);
    Block total;
    switch (n_) {  // the inputs' count unrolled where it is small (the same sums in the same order)
      case 1: total = norm_of_combination<1>(a); break;
      case 2: total = norm_of_combination<2>(a); break;
      case 3: total = norm_of_combination<3>(a); break;
      case 4: total = norm_of_combination<4>(a); break;
      default: total = norm_of_combination<0>(a);
    }
    sum_nu = inflate_sum(Eigen::Map<const Eigen::ArrayXd>(nu, static_cast<Eigen::Index>(neurons)).abs().sum(), neurons);
    // One sum of padded_ / kBlock * kBlock + neurons + 1 nonnegative terms (|v_j| in blocks, the
    // |nu_m| through sum_nu's own bound, and v's rounding), any order: one inflate_sum covers it.
    return inflate_sum(total.sum() + sum_nu + error_bound(sum_a), padded_ + 2);
  }

  // The model over the branch's symbols: v . s + nu_m s_{symbols[m]} (m < dense) + d s_{symbols[own]}
  // (own < 0: none) + rem, v's rounding (as in range()) in the remainder.
  TaylorModel to_symbols(double c, const double* a, const double* nu, std::size_t dense, std::ptrdiff_t own, double d,
                         const std::vector<std::uint32_t>& symbols, const Interval& rem) {
    const double bound = directions(a);
    std::size_t size = span_;
    for (std::uint32_t j : symbols) size = std::max<std::size_t>(size, j + 1);
    Coefficients out(v_.begin(), v_.end());
    out.resize(size, 0.0);
    for (std::size_t m = 0; m < dense; ++m) out[symbols[m]] = nu[m];
    if (own >= 0) out[symbols[static_cast<std::size_t>(own)]] = d;
    return TaylorModel::affine(c, std::move(out), rem + Interval::symmetric(error_bound(bound)));
  }

 private:
  Eigen::Map<Eigen::ArrayXd> view() { return Eigen::Map<Eigen::ArrayXd>(v_.data(), static_cast<Eigen::Index>(span_)); }
  // v = sum_k (a_k / N_k) l_k into v_; returns an upper bound of sum_k |a_k|.
  double directions(const double* a) {
    auto v = view();
    v.setZero();
    double sum = 0.0;
    for (std::size_t k = 0; k < n_; ++k) {
      if (a[k] == 0.0) continue;
      sum += std::fabs(a[k]);
      v += (a[k] * inv_[k]) * Eigen::Map<const Eigen::ArrayXd>(l_.data() + k * padded_, static_cast<Eigen::Index>(span_));
    }
    return inflate_sum(sum, n_);
  }
  // Blockwise |sum_k (a_k / N_k) l_k| summed over the blocks; N = 0: n_ terms, else N (== n_).
  template <std::size_t N>
  Eigen::Array<double, kBlock, 1> norm_of_combination(const double* a) {
    using Block = Eigen::Array<double, kBlock, 1>;
    const std::size_t n = N == 0 ? n_ : N;
    double fixed[N == 0 ? 1 : N];
    double* f = N == 0 ? factors_.data() : fixed;
    for (std::size_t k = 0; k < n; ++k) f[k] = a[k] * inv_[k];
    Block total = Block::Zero();
    for (std::size_t j = 0; j < padded_; j += kBlock) {
      Block acc = Block::Zero();
      for (std::size_t k = 0; k < n; ++k) acc += f[k] * Eigen::Map<const Block>(l_.data() + k * padded_ + j);
      total += acc.abs();
    }
    return total;
  }
  double error_bound(double a) const {
    return add_up(rounding::mul_up(a, static_cast<double>(n_ + 1) * 0x1p-52), 0x1p-1000);
  }

  std::size_t n_ = 0, span_ = 0, padded_ = 0;
  std::vector<double> l_, inv_, scale_, v_, factors_;  // l_: the inputs' linear parts, n_ rows of span_
};

// A layer's models: rows [c, m, l] of x over its first `dense` columns, remainders rem (m is rem's
// midpoint and rho its radius once the rows go into a product), and each row's own neuron symbol:
// coefficient d at column own (-1: none), kept apart so a product does not run over the zeros of
// the other rows' own columns. x is a view of a buffer that keeps its capacity (an Eigen matrix
// reallocates at every change of shape, and the layers' shapes alternate).
struct Rows {
  Eigen::Index dense = 0;
  std::vector<Interval> rem;
  std::vector<double> rho, d;
  std::vector<Eigen::Index> own;
  Eigen::Map<RowMatrix> x() { return Eigen::Map<RowMatrix>(buffer_.data(), rows_, cols_); }
  void reset(Eigen::Index rows, Eigen::Index cols) {
    const auto n = static_cast<std::size_t>(rows);
    rows_ = rows;
    cols_ = cols;
    const std::size_t size = n * static_cast<std::size_t>(cols);
    if (buffer_.size() < size) buffer_.resize(size);  // never shrunk: no fill on the next growth
    rem.resize(n);
    rho.resize(n);
    d.assign(n, 0.0);
    own.assign(n, -1);
  }

 private:
  std::vector<double> buffer_;
  Eigen::Index rows_ = 0, cols_ = 0;
};

// The remainder m +- r of a product row (affine_rows), the whole line where it overflowed.
Interval remainder_of(double m, double r) {
  return std::isfinite(r) && std::isfinite(m) ? Interval(sub_down(m, r), add_up(m, r)) : Interval::entire();
}

// Packs the remainders as midpoint and radius for affine_rows.
void pack_remainders(Rows& r) {
  for (std::size_t i = 0; i < r.rem.size(); ++i) {
    const Interval& e = r.rem[i];
    const double mid = e.mid();
    r.x()(static_cast<Eigen::Index>(i), 1) = mid;
    r.rho[i] = rounding::max(sub_up(e.hi(), mid), sub_up(mid, e.lo()));
  }
}

// The activation f on row [c, m, lin] (lin: count coefficients, the first n over the q_k) with
// remainder m +- r, in plain arithmetic with one a-priori bound per step (u = 2^-53; sums do not
// underflow, a product errs by <= u |result| + 2^-1074):
// - range: C = fl(c + m), R = fl(rad + r) (rad >= ||v||_1 + ||nu||_1), lo / hi = fl(C -+ R); the
//   true range lies in [lo - w, hi + w] for w = u (|C| + R + max(|lo|, |hi|)), and fl(2^-52 (...))
//   >= w.
// - f(x) in lam x + rest (linearise). Slope 0 and the identity keep their exact forms (below);
//   otherwise the row becomes lin' = fl(lam lin), c' = fl(fl(lam C) + mid(rest)) and a
//   remainder of radius d >= lam r + rho + E, rho the radius of rest about its midpoint and E the
//   rounding: sum_j |lin'_j - lam lin_j| <= u lam (A + Nu)(1 + u) + count 2^-1074 (A, Nu >= the
//   norms of a, nu); C = fl(c + m) errs by u |C|, times lam <= u (1 + u) (|p| + 2^-1074), p =
//   fl(lam C) by u |p| + 2^-1074 and c' by u |c'|: E <= u (1 + u) (lam (A + Nu) + 2 |p| + |c'|) +
//   (count + 3) 2^-1074. With T = fl(lam fl(A + Nu)) + 2 |p| + |c'| (>= (1 - 4u) the true, or for
//   underflow, 2^-1074 less), 2^-52 T covers the first part; fl(lam r), the two additions of d and
//   the widening err by <= 4u relative, covered by the factor 1 + 2^-50, and the absolute parts by
//   2^-1000.
// Returns d (0: none, rem is the remainder about row[0]); the row and rem change in place.
double activate_row(Elementary f, NeuronSlope slope, double* row, std::size_t count, double r, double rad,
                    double sum_a, double sum_nu, Interval& rem) {
  const double m = row[1];
  const double C = row[0] + m, R = rad + r;
  const double lo = C - R, hi = C + R;
  const double w = 0x1p-52 * (std::fabs(C) + R + rounding::max(std::fabs(lo), std::fabs(hi)));
  const double l = rounding::below(lo - w), u = rounding::above(hi + w);  // NaN and overflow fail below
  if (!(std::isfinite(l) && std::isfinite(u))) throw std::domain_error(std::string(name_of(f)) + " of an unbounded range");
  const LinearEnclosure e = linearise(f, l, u, slope);  // as compose() does
  if (e.slope == 0.0) {  // the constant model of the rest, as TaylorModel(rest)
    std::fill(row, row + 2 + count, 0.0);
    row[0] = e.rest.mid();
    rem = e.rest - Interval(row[0]);
    return 0.0;
  }
  if (e.slope == 1.0 && e.rest == Interval(0.0)) {  // the identity: the row as it is
    rem = remainder_of(m, r);
    return 0.0;
  }
  const double lam = e.slope, mid = e.rest.mid();
  const double rho = rounding::max(rounding::above(e.rest.hi() - mid), rounding::above(mid - e.rest.lo()));
  Eigen::Map<Eigen::ArrayXd>(row + 2, static_cast<Eigen::Index>(count)) *= lam;
  const double p = lam * C;
  row[0] = p + mid;
  row[1] = 0.0;
  const double T = lam * (sum_a + sum_nu) + 2.0 * std::fabs(p) + std::fabs(row[0]);
  const double d = (lam * r + rho + 0x1p-52 * T) * (1.0 + 0x1p-50) + 0x1p-1000;
  if (!(std::isfinite(d) && std::isfinite(row[0]))) throw std::domain_error("remainder is not finite");
  rem = Interval(0.0);
  return d;
}

}  // namespace

std::optional<std::vector<TaylorModel>> propagate_order1(const std::vector<Layer>& layers,
                                                         const std::vector<Eigen::MatrixXd>& weights,
                                                         const std::vector<TaylorModel>& in, const TMContext& ctx) {
  thread_local InputBasis basis;
  thread_local Rows a, z;
  if (!basis.build(in)) return std::nullopt;
  const std::size_t n = basis.inputs();
  const bool symbolize = static_cast<bool>(ctx.new_symbol);
  std::size_t neurons = 0;  // an upper bound of the neuron symbols made
  for (const Layer& L : layers) if (L.activation != Activation::linear) neurons += L.biases.size();
  const Eigen::Index cols = static_cast<Eigen::Index>(2 + n + (symbolize ? neurons : 0));

  a.reset(static_cast<Eigen::Index>(n), cols);
  a.dense = static_cast<Eigen::Index>(2 + n);
  a.x().leftCols(a.dense).setZero();
  for (std::size_t k = 0; k < n; ++k) {  // x_k = c_k + N_k q_k + R_k
    a.x()(static_cast<Eigen::Index>(k), 0) = in[k].constant();
    a.x()(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(2 + k)) = basis.scale(k);
    a.rem[k] = in[k].remainder();
  }
  std::size_t made = 0;  // neuron symbols so far: column 2 + n + m is the m-th
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const Layer& L = layers[l];
    const Eigen::Index rows = static_cast<Eigen::Index>(L.biases.size());
    pack_remainders(a);
    z.reset(rows, cols);
    z.dense = static_cast<Eigen::Index>(2 + n + made);  // a's columns and a's own ones
    affine_rows(weights[l], L.biases.data(), a.x().leftCols(a.dense), a.rho.data(), a.own.data(), a.d.data(),
                z.x().leftCols(z.dense), z.rho.data());
    const std::size_t count = static_cast<std::size_t>(z.dense - 2);  // the linear part's length
    for (Eigen::Index i = 0; i < rows; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const double r = z.rho[k], m = z.x()(i, 1);
      Interval& rem = z.rem[k];
      if (L.activation == Activation::linear) {
        rem = remainder_of(m, r);
        continue;
      }
      double* row = z.x().row(i).data();
      double sum_a = 0.0, sum_nu = 0.0;
      const double rad = basis.radius(row + 2, row + 2 + n, count - n, sum_a, sum_nu);
      const double d = activate_row(elementary_of(L.activation), ctx.slope, row, count, r, rad, sum_a, sum_nu, rem);
      if (d > 0.0 && symbolize) {  // the remainder +-d about row[0] becomes the own symbol
        z.own[k] = static_cast<Eigen::Index>(2 + n + made++);
        z.d[k] = d;
      } else if (d > 0.0) {
        rem = Interval::symmetric(d);
      } else if (symbolize && rem.width() > 0) {
        z.own[k] = static_cast<Eigen::Index>(2 + n + made++);
        z.d[k] = symbolize_row(row[0], rem);
      }
    }
    std::swap(a, z);
  }
  std::vector<std::uint32_t> symbols;
  if (a.x().rows() == 1 && made > 1) {
    // One output: every neuron symbol is in it alone (they are fresh), so their terms
    // sum_m nu_m s_m + d s_own range over exactly [-N, N], N = sum_m |nu_m| + |d|: one symbol
    // with coefficient N (rounded up) is the same set, and the steps after the network run over
    // one symbol instead of `made`.
    double* row = a.x().row(0).data();
    const std::size_t dense = static_cast<std::size_t>(a.dense - 2) - n;
    double N = std::fabs(a.d[0]);
    for (std::size_t m = 0; m < dense; ++m) N = add_up(N, std::fabs(row[2 + n + m]));
    if (!std::isfinite(N)) throw std::domain_error("remainder is not finite");
    std::fill(row + 2 + n, row + 2 + n + dense, 0.0);
    a.dense = static_cast<Eigen::Index>(2 + n);
    a.own[0] = static_cast<Eigen::Index>(2 + n);
    a.d[0] = N;
    made = 1;
  }
  symbols.reserve(made);
  for (std::size_t m = 0; m < made; ++m) symbols.push_back(ctx.new_symbol());
  std::vector<TaylorModel> out;
  out.reserve(static_cast<std::size_t>(a.x().rows()));
  for (Eigen::Index i = 0; i < a.x().rows(); ++i) {
    const auto k = static_cast<std::size_t>(i);
    const double* row = a.x().row(i).data();
    const auto dense = static_cast<std::size_t>(a.dense - 2) - n;
    const std::ptrdiff_t own = a.own[k] < 0 ? -1 : a.own[k] - static_cast<std::ptrdiff_t>(2 + n);
    out.push_back(basis.to_symbols(row[0], row + 2, row + 2 + n, dense, own, a.d[k], symbols, a.rem[k]));
  }
  return out;
}

}  // namespace sdcp
