// Order-1 networks over many symbols (the tight model: ~100 symbols, 2 inputs): the network runs on
// models over its inputs' directions instead of the branch's symbols, one dense row per neuron.
//
// Input k is x_k = c_k + l_k . s + R_k (no higher terms); with N_k >= ||l_k||_1 a power of two,
// q_k = l_k . s / N_k lies in [-1, 1] and x_k = c_k + N_k q_k + R_k exactly. Every layer is affine in
// the q_k and the neuron symbols, so the layers are plain Taylor models over n_in + (neurons so far)
// symbols, sound on the whole box and so at the true points (q = L s / N). Only the range an
// activation is linearised over needs the dependence of the q_k on s: it is that of
// sum_k a_k q_k = (sum_k a_k / N_k l_k) . s (InputBasis::range), the same as the range of the model
// over s. The outputs go back to s (to_symbols); the neuron symbols get fresh branch symbols in
// creation order, as the layer-by-layer evaluation makes them.
//
// Layout: a layer's models are the rows [c, m, l] of one matrix (constant, remainder midpoint,
// coefficients over the q_k and the neuron symbols) with their remainders beside; a layer is one
// affine_rows product, an activation the same steps as TaylorModel's scale / add_constant /
// symbolize_remainder (affine_rows.hpp) on the row. Buffers are per thread and keep their capacity.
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
    l_.assign(n_ * span_, 0.0);
    inv_.resize(n_);
    scale_.resize(n_);
    for (std::size_t k = 0; k < n_; ++k) {
      const std::vector<double>& lin = in[k].linear();
      double norm = 0.0;
      for (std::size_t j = 0; j < lin.size(); ++j) {
        l_[k * span_ + j] = lin[j];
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

  // Range at the true points of the model c + a . q + (neuron coefficients nu) . t + rem (a: n_
  // entries): c + [-rad, rad] + rem with rad >= ||v||_1 + ||nu||_1, v = sum_k (a_k / N_k) l_k.
  // v_j is computed with error <= g_n sum_k |a_k / N_k| |l_kj| (g_n <= (n + 1) 2^-53 for a dot
  // product of n terms in any order), so sum_j |err_j| <= g_n sum_k |a_k| (||l_k||_1 <= N_k);
  // a_k / N_k is exact but for underflow (< 2^-1074 each, times N_k <= 2^60), covered with the
  // products' own underflows by 2^-1000. `count` is the length of the row's linear part.
  Interval range(double c, const double* a, const double* nu, std::size_t neurons, std::size_t count, const Interval& rem) {
    const double bound = directions(a);
    const double rest = inflate_sum(Eigen::Map<const Eigen::ArrayXd>(nu, static_cast<Eigen::Index>(neurons)).abs().sum(), count);
    double rad = inflate_sum(view().abs().sum(), span_);
    rad = add_up(rad, add_up(error_bound(bound), rest));
    return Interval(sub_down(c, rad), add_up(c, rad)) + rem;
  }

  // The model over the branch's symbols: v . s + nu_m s_{symbols[m]} (m < dense) + d s_{symbols[own]}
  // (own < 0: none) + rem, v's rounding (as in range()) in the remainder.
  TaylorModel to_symbols(double c, const double* a, const double* nu, std::size_t dense, std::ptrdiff_t own, double d,
                         const std::vector<std::uint32_t>& symbols, const Interval& rem) {
    const double bound = directions(a);
    std::size_t size = span_;
    for (std::uint32_t j : symbols) size = std::max<std::size_t>(size, j + 1);
    std::vector<double> out(v_.begin(), v_.end());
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
      v += (a[k] * inv_[k]) * Eigen::Map<const Eigen::ArrayXd>(l_.data() + k * span_, static_cast<Eigen::Index>(span_));
    }
    return inflate_sum(sum, n_);
  }
  double error_bound(double a) const {
    return add_up(rounding::mul_up(a, static_cast<double>(n_ + 1) * 0x1p-52), 0x1p-1000);
  }

  std::size_t n_ = 0, span_ = 0;
  std::vector<double> l_, inv_, scale_, v_;  // l_: the inputs' linear parts, n_ rows of span_
};

// A layer's models: rows [c, m, l] of x over its first `dense` columns, remainders rem (m is rem's
// midpoint and rho its radius once the rows go into a product), and each row's own neuron symbol:
// coefficient d at column own (-1: none), kept apart so a product does not run over the zeros of
// the other rows' own columns.
struct Rows {
  RowMatrix x;
  Eigen::Index dense = 0;
  std::vector<Interval> rem;
  std::vector<double> rho, d;
  std::vector<Eigen::Index> own;
  void reset(Eigen::Index rows, Eigen::Index cols) {
    const auto n = static_cast<std::size_t>(rows);
    if (x.rows() != rows || x.cols() != cols) x.resize(rows, cols);
    rem.resize(n);
    rho.resize(n);
    d.assign(n, 0.0);
    own.assign(n, -1);
  }
};

// Packs the remainders as midpoint and radius for affine_rows.
void pack_remainders(Rows& r) {
  for (std::size_t i = 0; i < r.rem.size(); ++i) {
    const Interval& e = r.rem[i];
    const double mid = e.mid();
    r.x(static_cast<Eigen::Index>(i), 1) = mid;
    r.rho[i] = rounding::max(sub_up(e.hi(), mid), sub_up(mid, e.lo()));
  }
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
  a.x.leftCols(a.dense).setZero();
  for (std::size_t k = 0; k < n; ++k) {  // x_k = c_k + N_k q_k + R_k
    a.x(static_cast<Eigen::Index>(k), 0) = in[k].constant();
    a.x(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(2 + k)) = basis.scale(k);
    a.rem[k] = in[k].remainder();
  }
  std::size_t made = 0;  // neuron symbols so far: column 2 + n + m is the m-th
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const Layer& L = layers[l];
    const Eigen::Index rows = static_cast<Eigen::Index>(L.biases.size());
    pack_remainders(a);
    z.reset(rows, cols);
    z.dense = static_cast<Eigen::Index>(2 + n + made);  // a's columns and a's own ones
    affine_rows(weights[l], L.biases.data(), a.x.leftCols(a.dense), a.rho.data(), a.own.data(), a.d.data(),
                z.x.leftCols(z.dense), z.rho.data());
    const std::size_t count = static_cast<std::size_t>(z.dense - 2);  // the linear part's length
    for (Eigen::Index i = 0; i < rows; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const double r = z.rho[k], m = z.x(i, 1);
      Interval& rem = z.rem[k];
      rem = std::isfinite(r) && std::isfinite(m) ? Interval(sub_down(m, r), add_up(m, r)) : Interval::entire();
      if (L.activation == Activation::linear) continue;
      double* row = z.x.row(i).data();
      const Elementary f = elementary_of(L.activation);
      const Interval range = basis.range(row[0], row + 2, row + 2 + n, count - n, count, rem);
      if (!range.is_finite()) throw std::domain_error(std::string(name_of(f)) + " of an unbounded range");
      const LinearEnclosure e = linearise(f, range.lo(), range.hi(), ctx.slope);  // as compose() does
      if (e.slope == 0.0) {  // the constant model of the rest, as TaylorModel(rest)
        z.x.row(i).head(z.dense).setZero();
        row[0] = e.rest.mid();
        rem = e.rest - Interval(row[0]);
      } else if (!(e.slope == 1.0 && e.rest == Interval(0.0))) {
        RoundoffLedger ledger;
        scale_row(row[0], row + 2, count, e.slope, ledger);
        rem = rem * Interval(e.slope) + Interval::symmetric(ledger.bound());
        shift_row(row[0], rem, e.rest);
      }
      if (symbolize && rem.width() > 0) {
        z.own[k] = static_cast<Eigen::Index>(2 + n + made++);
        z.d[k] = symbolize_row(row[0], rem);
      }
    }
    std::swap(a, z);
  }
  std::vector<std::uint32_t> symbols;
  for (std::size_t m = 0; m < made; ++m) symbols.push_back(ctx.new_symbol());
  std::vector<TaylorModel> out;
  for (Eigen::Index i = 0; i < a.x.rows(); ++i) {
    const auto k = static_cast<std::size_t>(i);
    const double* row = a.x.row(i).data();
    const auto dense = static_cast<std::size_t>(a.dense - 2) - n;
    const std::ptrdiff_t own = a.own[k] < 0 ? -1 : a.own[k] - static_cast<std::ptrdiff_t>(2 + n);
    out.push_back(basis.to_symbols(row[0], row + 2, row + 2 + n, dense, own, a.d[k], symbols, a.rem[k]));
  }
  return out;
}

}  // namespace sdcp
