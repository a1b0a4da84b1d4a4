// The Picard operator of a polynomial ODE over one step (see flow_tape.hpp).
#include "flow_tape.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/LU>

namespace sdcp::flow_detail {

LinearRange LinearRange::of(const std::vector<TaylorModel>& a, const std::vector<TaylorModel>& b) {
  LinearRange r;
  if (!LinearSymbols::active()) return r;
  r.scope = LinearSymbols::scope();
  r.first = r.scope.first;
  std::uint32_t span = 0;
  for (const TaylorModel& t : a) span = std::max(span, t.symbol_span());
  for (const TaylorModel& t : b) span = std::max(span, t.symbol_span());
  r.count = span > r.first ? span - r.first : 0;
  return r;
}

bool LinearRange::split(const TaylorModel& t, TaylorModel& h, double* row) const {
  thread_local TaylorModel n;
  t.split_copy(scope, h, n);
  if (!n.high().empty()) return false;
  const auto& lin = n.linear();
  for (std::size_t j = first; j < lin.size(); ++j) {
    if (j - first >= count) {
      if (lin[j] != 0.0) return false;
      continue;
    }
    row[j - first] = lin[j];
  }
  for (std::size_t j = lin.size() > first ? lin.size() - first : 0; j < count; ++j) row[j] = 0.0;
  return true;
}

namespace {

// Which values are integrated: value index -> the variable's position (-1: held).
std::vector<int> positions(const FlowOde& ode, std::size_t value_count) {
  std::vector<int> pos(value_count, -1);
  for (std::size_t i = 0; i < ode.variables.size(); ++i) pos.at(static_cast<std::size_t>(ode.variables[i])) = static_cast<int>(i);
  return pos;
}

bool moves(const Expr& e, const std::vector<int>& pos) {
  if (e.kind == Expr::Kind::variable) return pos.at(static_cast<std::size_t>(e.index)) >= 0;
  for (const Expr& a : e.args)
    if (moves(a, pos)) return true;
  return false;
}

bool taken(const Expr& e, const std::vector<int>& pos) {
  using K = Expr::Kind;
  if (!moves(e, pos)) return true;
  switch (e.kind) {
    case K::variable: return true;
    case K::neg:
    case K::add:
    case K::mul:
      for (const Expr& a : e.args)
        if (!taken(a, pos)) return false;
      return true;
    case K::div: return !moves(e.args[1], pos) && taken(e.args[0], pos);  // a reciprocal's expansion would move
    case K::pow: return e.exponent >= 0 && taken(e.args[0], pos);
    default: return false;  // compositions (their expansion centre moves), network calls
  }
}

}  // namespace

bool RemainderTape::supports(const FlowOde& ode, std::size_t value_count) {
  const std::vector<int> pos = positions(ode, value_count);
  for (const Expr& e : ode.rhs)
    if (!taken(e, pos)) return false;
  return true;
}

class TapeRecorder {
 public:
  // A recorded value: its op and its polynomial without the linear symbols, remainder 0 (it is on
  // the op). A value that does not depend on the integrated variables: `moves` false, `range` its
  // whole range, `linear` whether it has terms over the linear symbols.
  struct Value {
    int op = -1;
    TaylorModel model;
    Interval range{0.0};
    bool moves = false, linear = false;
  };

  TapeRecorder(RemainderTape& tape, const FlowOde& ode, const std::vector<TaylorModel>& values, int order)
      : tape_(tape), pos_(positions(ode, values.size())), order_(order) {
    env_.vars = &values;  // read only by values that do not depend on the integrated ones
    env_.ctx.order = order;
  }

  // Nothing when a value leaves the tape's scope (supports() has checked the operations).
  std::optional<Value> record(const Expr& e) {
    using K = Expr::Kind;
    if (!moves(e, pos_)) return fixed(evaluate(e, env_));
    switch (e.kind) {
      case K::variable: {
        Value v;
        const int i = pos_[static_cast<std::size_t>(e.index)];
        v.model = tape_.p_[static_cast<std::size_t>(i)];
        v.moves = true;
        v.op = push({RemainderTape::Op::Kind::variable, i});
        return v;
      }
      case K::neg: {
        std::optional<Value> a = record(e.args[0]);
        if (!a) return a;
        a->model.negate();
        a->op = push({RemainderTape::Op::Kind::neg, a->op});
        return a;
      }
      case K::add: {
        std::optional<Value> r = record(e.args[0]);
        for (std::size_t i = 1; r && i < e.args.size(); ++i) {
          std::optional<Value> b = record(e.args[i]);
          if (!b) return b;
          r->model += b->model;
          r->op = push({RemainderTape::Op::Kind::add, r->op, b->op, r->model.take_remainder()});
          r->moves = true;
        }
        return r;
      }
      case K::mul: {
        std::optional<Value> a = record(e.args[0]), b;
        if (a) b = record(e.args[1]);
        if (!a || !b) return std::nullopt;
        return product(*a, *b);
      }
      case K::div: {
        std::optional<Value> a = record(e.args[0]);
        if (!a) return a;
        const TaylorModel b = evaluate(e.args[1], env_);
        // As evaluate(): a number divides by scaling, a model through its reciprocal.
        if (b.range().contains_zero()) throw std::domain_error("division by a range containing 0");
        std::optional<Value> inv = fixed(b.degree() == 0 ? TaylorModel(Interval(1.0) / b.range()) : compose(Elementary::reciprocal, b, order_));
        if (!inv) return inv;
        return product(*a, *inv);
      }
      case K::pow: {
        std::optional<Value> base = record(e.args[0]);
        if (!base) return base;
        if (e.exponent == 0) return fixed(TaylorModel(Interval(1.0)));
        Value r = *base;
        for (int i = 1; i < e.exponent; ++i) r = product(r, *base);
        return r;
      }
      default:
        throw std::logic_error("flow tape: an operation supports() refuses");
    }
  }

 private:
  int push(const RemainderTape::Op& op) {
    tape_.ops_.push_back(op);
    return static_cast<int>(tape_.ops_.size()) - 1;
  }
  // A value that does not move: its model without the linear symbols, their row on the side.
  std::optional<Value> fixed(const TaylorModel& t) {
    const std::size_t L = tape_.lr_.count;
    std::vector<double>& rows = tape_.rows_;
    const std::size_t at = rows.size();
    rows.resize(at + L);
    Value v;
    if (!tape_.lr_.split(t, v.model, rows.data() + at)) return std::nullopt;
    v.linear = std::any_of(rows.begin() + static_cast<std::ptrdiff_t>(at), rows.end(), [](double c) { return c != 0.0; });
    v.range = v.model.range();
    RemainderTape::Op op{RemainderTape::Op::Kind::fixed, -1, -1, v.model.take_remainder()};
    if (v.linear) op.row = static_cast<int>(at / std::max<std::size_t>(L, 1));
    else rows.resize(at);
    v.op = push(op);
    return v;
  }
  // a b with at least one of them moving. A fixed number scales (as evaluate() does: its whole
  // range); otherwise the polynomials' product, the remainders' terms on the tape.
  Value product(const Value& a, const Value& b) {
    Value r;
    r.moves = true;
    const auto number = [](const Value& v) { return !v.moves && !v.linear && v.model.degree() == 0; };
    const Value* num = number(a) ? &a : number(b) ? &b : nullptr;
    if (num) {
      const Value& other = num == &a ? b : a;
      r.model = other.model;
      r.model.scale(num->range);
      r.op = push({RemainderTape::Op::Kind::scale, other.op, -1, r.model.take_remainder(), num->range});
      return r;
    }
    const TaylorModel& pa = a.model;
    const TaylorModel& pb = b.model;
    if (pa.degree() == 0) r.model = TaylorModel(pb).scale(pa.constant());
    else if (pb.degree() == 0) r.model = TaylorModel(pa).scale(pb.constant());
    else r.model = multiply(pa, pb, order_);
    RemainderTape::Op op{RemainderTape::Op::Kind::mul, a.op, b.op, r.model.take_remainder(), pa.poly_range(), pb.poly_range()};
    op.ca = pa.constant();
    op.cb = pb.constant();
    r.op = push(op);
    return r;
  }

  RemainderTape& tape_;
  std::vector<int> pos_;
  TMEnv env_;
  int order_ = 0;
};

std::optional<RemainderTape> RemainderTape::record(const FlowOde& ode, const std::vector<TaylorModel>& values,
                                                   const std::vector<TaylorModel>& p, const std::vector<TaylorModel>& x0h,
                                                   const std::vector<double>& x0n, const LinearRange& lr, int order, int linear_order, std::uint32_t tau,
                                                   const Interval& w) {
  RemainderTape tape;
  tape.lr_ = lr;
  tape.p_ = p;
  tape.top_ = std::min(order, linear_order);
  tape.rows_per_ = static_cast<std::size_t>(std::max(1, tape.top_));
  tape.tau_ = tau;
  tape.w_ = w;
  tape.time_ = Interval(0.0, 2.0) * w;  // as integrate() widens a remainder
  const std::size_t n = x0h.size();
  tape.x0n_ = x0n;
  TapeRecorder rec(tape, ode, values, order);
  std::vector<TaylorModel> image(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::optional<TapeRecorder::Value> d = rec.record(ode.rhs[i]);
    if (!d) return std::nullopt;
    Root root;
    root.op = d->op;
    TaylorModel& q = d->model;
    q.truncate(order);
    root.truncated = q.take_remainder();
    q.integrate(tau, w, order, linear_order);
    const Interval integral = q.take_remainder();
    q += x0h[i].polynomial_part();
    q.truncate(order);
    root.fixed_h = integral + q.take_remainder() + x0h[i].remainder();
    image[i] = std::move(q);
    tape.roots_.push_back(root);
  }
  tape.shift(image, order, linear_order);
  tape.settle();
  tape.bound_linear();
  return tape;
}

void RemainderTape::shift(std::vector<TaylorModel>& image, int order, int linear_order) {
  // Recorded at p (right up to degree order - 1), the image is the step's polynomial right up to
  // the order: the flowpipe's. Each op moves by what delta = image - p makes of it: delta's terms
  // have degree `order`, so a product keeps them only times the other factor's constant and
  // bounds the rest by ranges (as the linear symbols' terms), and the image moves only beyond the
  // order (into the remainder).
  std::vector<TaylorModel> delta(ops_.size());
  using K = Op::Kind;
  for (std::size_t k = 0; k < ops_.size(); ++k) {
    Op& op = ops_[k];
    const auto a = static_cast<std::size_t>(op.a), b = static_cast<std::size_t>(op.b);
    TaylorModel& d = delta[k];
    switch (op.kind) {
      case K::variable:
        d = image[a] - p_[a];
        op.fixed_h = d.take_remainder();  // the image is p + d + (this), exactly
        break;
      case K::fixed: break;
      case K::neg:
        d = delta[a];
        d.negate();
        break;
      case K::add:
        d = delta[a] + delta[b];
        op.fixed_h += d.take_remainder();
        break;
      case K::mul: {
        d = delta[b];
        d.scale(op.ca);
        d.axpy(op.cb, delta[a]);
        const Interval da = delta[a].poly_range(), db = delta[b].poly_range();
        op.fixed_h += d.take_remainder() + (op.ha - Interval(op.ca)) * db + da * (op.hb - Interval(op.cb)) + da * db;
        op.ha += da;
        op.hb += db;
        break;
      }
      case K::scale: {
        const double m = op.ha.mid();
        d = delta[a];
        d.scale(m);
        op.fixed_h += d.take_remainder() + delta[a].poly_range() * (op.ha - Interval(m));
        break;
      }
    }
  }
  for (std::size_t i = 0; i < roots_.size(); ++i) {
    TaylorModel d = delta[static_cast<std::size_t>(roots_[i].op)];
    d.truncate(order);
    roots_[i].truncated += d.take_remainder();
    d.integrate(tau_, w_, order, linear_order);
    roots_[i].fixed_h += d.take_remainder();
    roots_[i].polynomial_h = d.poly_range();  // the image's polynomial is the flowpipe's plus this
  }
  p_ = std::move(image);
}

void RemainderTape::settle() {
  // N is the fixed point of a linear map: every op takes its arguments' N times constants, the
  // same for every symbol and power of s_tau, so the roots' integrands are d_i = sum_j A_ij N_j +
  // g_i (A: the Jacobian at the centre the ops make, g: the held values' rows) and the integral
  // acts on the powers of s_tau alone (W). For each symbol, (I - A (x) W) N = x0's row + W g: one
  // small solve (n powers x variables) for all symbols. Any N is sound (the remainder is checked);
  // an unsolvable system (a step far too long) leaves x0's.
  const std::size_t n = roots_.size(), L = lr_.count, R = rows_per_, S = R * L;
  n_.assign(n * S, 0.0);
  for (std::size_t i = 0; i < n; ++i) std::copy_n(x0n_.data() + i * L, L, n_.data() + i * S);
  if (L == 0) return;
  std::vector<double> alpha(ops_.size() * n, 0.0), gamma(ops_.size() * L, 0.0);
  using K = Op::Kind;
  for (std::size_t k = 0; k < ops_.size(); ++k) {
    const Op& op = ops_[k];
    double* al = alpha.data() + k * n;
    double* ga = gamma.data() + k * L;
    const double* aa = op.a >= 0 ? alpha.data() + static_cast<std::size_t>(op.a) * n : nullptr;
    const double* ab = op.b >= 0 ? alpha.data() + static_cast<std::size_t>(op.b) * n : nullptr;
    const double* gA = op.a >= 0 ? gamma.data() + static_cast<std::size_t>(op.a) * L : nullptr;
    const double* gB = op.b >= 0 ? gamma.data() + static_cast<std::size_t>(op.b) * L : nullptr;
    switch (op.kind) {
      case K::variable: al[op.a] = 1.0; break;
      case K::fixed:
        if (op.row >= 0) std::copy_n(rows_.data() + static_cast<std::size_t>(op.row) * L, L, ga);
        break;
      case K::neg:
        for (std::size_t j = 0; j < n; ++j) al[j] = -aa[j];
        for (std::size_t j = 0; j < L; ++j) ga[j] = -gA[j];
        break;
      case K::add:
        for (std::size_t j = 0; j < n; ++j) al[j] = aa[j] + ab[j];
        for (std::size_t j = 0; j < L; ++j) ga[j] = gA[j] + gB[j];
        break;
      case K::mul:
        for (std::size_t j = 0; j < n; ++j) al[j] = op.ca * ab[j] + op.cb * aa[j];
        for (std::size_t j = 0; j < L; ++j) ga[j] = op.ca * gB[j] + op.cb * gA[j];
        break;
      case K::scale: {
        const double m = op.ha.mid();
        for (std::size_t j = 0; j < n; ++j) al[j] = m * aa[j];
        for (std::size_t j = 0; j < L; ++j) ga[j] = m * gA[j];
        break;
      }
    }
  }
  // W: row q of an integrand goes to q + 1 (kept while q + 2 <= top_) times w / (q + 1), and to
  // row 0 times (-1)^q w / (q + 1) (TaylorModel::integrate).
  Eigen::MatrixXd W = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(R), static_cast<Eigen::Index>(R));
  for (std::size_t q = 0; q < R; ++q) {
    const double k = (w_ / Interval(static_cast<double>(q + 1))).mid();
    if (static_cast<int>(q) + 2 <= top_) W(static_cast<Eigen::Index>(q + 1), static_cast<Eigen::Index>(q)) += k;
    W(0, static_cast<Eigen::Index>(q)) += q % 2 == 0 ? k : -k;
  }
  const auto N = static_cast<Eigen::Index>(n * R);
  Eigen::MatrixXd M = Eigen::MatrixXd::Identity(N, N), B = Eigen::MatrixXd::Zero(N, static_cast<Eigen::Index>(L));
  for (std::size_t i = 0; i < n; ++i) {
    const double* al = alpha.data() + static_cast<std::size_t>(roots_[i].op) * n;
    const double* ga = gamma.data() + static_cast<std::size_t>(roots_[i].op) * L;
    for (std::size_t q = 0; q < R; ++q) {
      const auto row = static_cast<Eigen::Index>(i * R + q);
      for (std::size_t j = 0; j < n; ++j)
        for (std::size_t r = 0; r < R; ++r) M(row, static_cast<Eigen::Index>(j * R + r)) -= al[j] * W(static_cast<Eigen::Index>(q), static_cast<Eigen::Index>(r));
      for (std::size_t c = 0; c < L; ++c) B(row, static_cast<Eigen::Index>(c)) = (q == 0 ? x0n_[i * L + c] : 0.0) + W(static_cast<Eigen::Index>(q), 0) * ga[c];
    }
  }
  const Eigen::MatrixXd X = M.partialPivLu().solve(B);
  if (!X.allFinite()) return;
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t q = 0; q < R; ++q)
      for (std::size_t c = 0; c < L; ++c) n_[i * S + q * L + c] = X(static_cast<Eigen::Index>(i * R + q), static_cast<Eigen::Index>(c));
}

void RemainderTape::bound_linear() {
  const std::vector<double>& n = n_;
  using rounding::add_up;
  const std::size_t L = lr_.count, R = rows_per_, S = R * L;
  thread_local std::vector<double> z;
  thread_local std::vector<Interval> range;  // per op: the range of its N
  thread_local std::vector<double> image;     // per root: its image's N
  z.resize(ops_.size() * S);  // every op writes all of its S
  range.assign(ops_.size(), Interval(0.0));
  using K = Op::Kind;
  for (std::size_t k = 0; k < ops_.size(); ++k) {
    Op& op = ops_[k];
    double* out = z.data() + k * S;
    const double* za = op.a >= 0 ? z.data() + static_cast<std::size_t>(op.a) * S : nullptr;
    const double* zb = op.b >= 0 ? z.data() + static_cast<std::size_t>(op.b) * S : nullptr;
    RoundoffLedger ledger;
    switch (op.kind) {
      case K::variable: std::copy_n(n.data() + static_cast<std::size_t>(op.a) * S, S, out); break;
      case K::fixed:
        std::fill_n(out, S, 0.0);
        if (op.row >= 0) std::copy_n(rows_.data() + static_cast<std::size_t>(op.row) * L, L, out);
        break;
      case K::neg:
        for (std::size_t j = 0; j < S; ++j) out[j] = -za[j];
        break;
      case K::add:
        for (std::size_t j = 0; j < S; ++j) {
          out[j] = za[j] + zb[j];
          ledger.add(out[j]);
        }
        break;
      case K::mul:  // c_a bN + c_b aN
        for (std::size_t j = 0; j < S; ++j) {
          const double u = op.ca * zb[j], v = op.cb * za[j];
          out[j] = u + v;
          ledger.add(u);
          ledger.add(v);
          ledger.add(out[j]);
        }
        break;
      case K::scale: {
        const double m = op.ha.mid();
        for (std::size_t j = 0; j < S; ++j) {
          out[j] = m * za[j];
          ledger.add(out[j]);
        }
        break;
      }
    }
    double sum = 0.0;
    for (std::size_t j = 0; j < S; ++j) sum += std::fabs(out[j]);
    range[k] = Interval::symmetric(inflate_sum(sum, S));  // each term is odd in its linear symbol
    const Interval err = Interval::symmetric(ledger.bound());
    switch (op.kind) {
      case K::fixed: op.fixed = op.fixed_h; break;
      case K::add: op.fixed = op.fixed_h + err; break;
      case K::mul: {
        const Interval& na = range[static_cast<std::size_t>(op.a)];
        const Interval& nb = range[static_cast<std::size_t>(op.b)];
        op.fixed = op.fixed_h + err + (op.ha - Interval(op.ca)) * nb + na * (op.hb - Interval(op.cb)) + na * nb;
        op.ra = op.ha + na;
        op.rb = op.hb + nb;
        break;
      }
      case K::scale:
        op.fixed = op.fixed_h + err + range[static_cast<std::size_t>(op.a)] * (op.ha - Interval(op.ha.mid()));
        op.ra = op.ha;
        break;
      case K::variable: op.fixed = op.fixed_h; break;  // p + delta's rounding (shift)
      case K::neg: break;
    }
  }
  // The integral from s_tau = -1 (c s_r s_tau^q -> k s_r s_tau^(q+1) + (-1)^q k s_r, k = c w / (q + 1),
  // as TaylorModel::integrate), plus x0's.
  image.assign(roots_.size() * S, 0.0);
  std::array<Interval, kMaxOrder + 2> qw;
  std::array<double, kMaxOrder + 2> qm{};
  for (std::size_t q = 0; q < R; ++q) {
    qw[q] = w_ / Interval(static_cast<double>(q + 1));
    qm[q] = qw[q].mid();
  }
  for (std::size_t i = 0; i < roots_.size(); ++i) {
    const double* d = z.data() + static_cast<std::size_t>(roots_[i].op) * S;
    double* o = image.data() + i * S;
    std::copy_n(x0n_.data() + i * L, L, o);
    RoundoffLedger ledger;
    std::array<double, kMaxOrder + 2> kept{}, dropped{};
    std::array<std::size_t, kMaxOrder + 2> n_kept{}, n_dropped{};
    for (std::size_t q = 0; q < R; ++q) {
      const bool up = static_cast<int>(q) + 2 <= top_;
      for (std::size_t j = 0; j < L; ++j) {
        const double c = d[q * L + j];
        if (c == 0.0) continue;
        const double k = c * qm[q];  // both new coefficients: its rounding and |c| rad counted for each
        ledger.add(k);
        kept[q] += std::fabs(c);
        ++n_kept[q];
        if (up) {
          o[(q + 1) * L + j] = k;  // row q + 1 comes from row q only
          ledger.add(k);
          kept[q] += std::fabs(c);
          ++n_kept[q];
        } else {
          dropped[q] += std::fabs(c);
          ++n_dropped[q];
        }
        o[j] += q % 2 == 0 ? k : -k;
        ledger.add(o[j]);
      }
    }
    double rem = ledger.bound();
    for (std::size_t q = 0; q < R; ++q) {
      const double rad = rounding::max(rounding::sub_up(qw[q].hi(), qm[q]), rounding::sub_up(qm[q], qw[q].lo()));
      if (n_kept[q]) rem = add_up(rem, rounding::mul_up(inflate_sum(kept[q], n_kept[q]), rad));
      if (n_dropped[q]) rem = add_up(rem, rounding::mul_up(inflate_sum(dropped[q], n_dropped[q]), qw[q].mag()));
    }
    RoundoffLedger diff_ledger;
    double diff = 0.0;
    for (std::size_t j = 0; j < S; ++j) {
      const double e = o[j] - n[i * S + j];
      diff_ledger.add(e);
      diff += std::fabs(e);
    }
    roots_[i].fixed = roots_[i].fixed_h + Interval::symmetric(rem);
    roots_[i].polynomial = roots_[i].polynomial_h + Interval::symmetric(add_up(inflate_sum(diff, S), diff_ledger.bound()));
  }
}

std::vector<Interval> RemainderTape::deviation(const std::vector<Interval>& J) const {
  thread_local std::vector<Interval> rem;
  rem.assign(ops_.size(), Interval(0.0));
  using K = Op::Kind;
  for (std::size_t k = 0; k < ops_.size(); ++k) {
    const Op& op = ops_[k];
    const auto a = static_cast<std::size_t>(op.a), b = static_cast<std::size_t>(op.b);
    switch (op.kind) {
      case K::variable: rem[k] = J[a] + op.fixed; break;
      case K::fixed: rem[k] = op.fixed; break;
      case K::neg: rem[k] = -rem[a]; break;
      case K::add: rem[k] = rem[a] + rem[b] + op.fixed; break;
      case K::mul: rem[k] = op.fixed + op.ra * rem[b] + op.rb * rem[a] + rem[a] * rem[b]; break;
      case K::scale: rem[k] = op.fixed + rem[a] * op.ra; break;
    }
  }
  std::vector<Interval> out;
  out.reserve(roots_.size());
  for (const Root& r : roots_)
    out.push_back(r.polynomial + (time_ * (rem[static_cast<std::size_t>(r.op)] + r.truncated) + r.fixed));
  return out;
}

Interval RemainderTape::box(std::size_t i, const Interval& J) const {
  const std::size_t S = rows_per_ * lr_.count;
  double sum = 0.0;
  for (std::size_t j = 0; j < S; ++j) sum += std::fabs(n_[i * S + j]);
  return p_[i].poly_range() + Interval::symmetric(inflate_sum(sum, S)) + J;
}

TaylorModel RemainderTape::end(std::size_t i, const Interval& J) const {
  TaylorModel e = p_[i];
  e.substitute(tau_, 1.0, 0.0);
  e.drop_symbol(tau_);  // zero terms left by the evaluation
  const std::size_t L = lr_.count, S = rows_per_ * L;
  if (L > 0) {  // s_tau = 1: the sum of each symbol's powers
    Coefficients lin(lr_.first + L, 0.0);
    RoundoffLedger ledger;
    for (std::size_t j = 0; j < L; ++j) {
      double s = 0.0;
      for (std::size_t q = 0; q < rows_per_; ++q) {
        s += n_[i * S + q * L + j];
        ledger.add(s);
      }
      lin[lr_.first + j] = s;
    }
    e += TaylorModel::affine(0.0, std::move(lin), Interval::symmetric(ledger.bound()));
  }
  e.add_to_remainder(J);
  return e;
}

}  // namespace sdcp::flow_detail
