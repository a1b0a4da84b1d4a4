// The Picard operator's remainder for many guesses (see flow_tape.hpp).
#include "flow_tape.hpp"

#include <stdexcept>

namespace sdcp::flow_detail {

class TapeRecorder {
 public:
  // A recorded value: its op, and its polynomial (a value that does not depend on the integrated
  // variables: its whole model, `moves` false).
  struct Value {
    int op = -1;
    TaylorModel model;
    bool moves = false;
  };

  TapeRecorder(RemainderTape& tape, const FlowOde& ode, const std::vector<TaylorModel>& values, const std::vector<TaylorModel>& p, int order)
      : tape_(tape), p_(p), position_(values.size(), -1) {
    for (std::size_t i = 0; i < ode.variables.size(); ++i) position_.at(static_cast<std::size_t>(ode.variables[i])) = static_cast<int>(i);
    env_.vars = &values;  // read only by values that do not depend on the integrated ones
    env_.ctx.order = order;
    order_ = order;
  }

  // Nothing when the expression has an operation the tape cannot replay.
  std::optional<Value> record(const Expr& e) {
    using K = Expr::Kind;
    if (!moves(e)) {
      Value v;
      v.model = evaluate(e, env_);
      v.op = push({RemainderTape::Op::Kind::fixed, -1, -1, v.model.remainder()});
      return v;
    }
    switch (e.kind) {
      case K::variable: {
        Value v;
        const int i = position_[static_cast<std::size_t>(e.index)];
        v.model = p_[static_cast<std::size_t>(i)].polynomial_part();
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
          r->model = polynomial(r->model) + polynomial(b->model);
          r->op = push({RemainderTape::Op::Kind::add, r->op, b->op, r->model.remainder()});
          r->model = r->model.polynomial_part();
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
        if (moves(e.args[1])) return std::nullopt;  // a reciprocal's expansion would move
        std::optional<Value> a = record(e.args[0]);
        if (!a) return a;
        const TaylorModel b = evaluate(e.args[1], env_);
        // As evaluate(): a number divides by scaling, a model through its reciprocal.
        if (b.range().contains_zero()) throw std::domain_error("division by a range containing 0");
        Value inv;
        inv.model = b.degree() == 0 ? TaylorModel(Interval(1.0) / b.range()) : compose(Elementary::reciprocal, b, order_);
        inv.op = push({RemainderTape::Op::Kind::fixed, -1, -1, inv.model.remainder()});
        return product(*a, inv);
      }
      case K::pow: {
        if (e.exponent < 0) return std::nullopt;
        std::optional<Value> base = record(e.args[0]);
        if (!base) return base;
        if (e.exponent == 0) {
          Value one;
          one.model = TaylorModel(Interval(1.0));
          one.op = push({RemainderTape::Op::Kind::fixed});
          return one;
        }
        Value r = *base;
        for (int i = 1; i < e.exponent; ++i) r = product(r, *base);
        return r;
      }
      case K::literal:  // (does not move)
      case K::interval:
      case K::func:
      case K::call:
        return std::nullopt;
    }
    return std::nullopt;
  }

 private:
  bool moves(const Expr& e) const {
    if (e.kind == Expr::Kind::variable) return position_.at(static_cast<std::size_t>(e.index)) >= 0;
    for (const Expr& a : e.args)
      if (moves(a)) return true;
    return false;
  }
  static TaylorModel polynomial(const TaylorModel& t) { return t.polynomial_part(); }
  int push(const RemainderTape::Op& op) {
    tape_.ops_.push_back(op);
    return static_cast<int>(tape_.ops_.size()) - 1;
  }
  // a b with at least one of them moving. A fixed number scales (as evaluate() does: its whole
  // range); otherwise the polynomials' product, the remainders' terms on the tape.
  Value product(const Value& a, const Value& b) {
    Value r;
    r.moves = true;
    const Value* num = !a.moves && a.model.degree() == 0 ? &a : !b.moves && b.model.degree() == 0 ? &b : nullptr;
    if (num) {
      const Value& other = num == &a ? b : a;
      const Interval factor = num->model.range();
      r.model = polynomial(other.model);
      r.model.scale(factor);
      r.op = push({RemainderTape::Op::Kind::scale, other.op, -1, r.model.remainder(), factor});
    } else {
      const TaylorModel pa = polynomial(a.model), pb = polynomial(b.model);
      if (pa.degree() == 0) r.model = TaylorModel(pb).scale(pa.constant());
      else if (pb.degree() == 0) r.model = TaylorModel(pa).scale(pb.constant());
      else r.model = multiply(pa, pb, order_);
      r.op = push({RemainderTape::Op::Kind::mul, a.op, b.op, r.model.remainder(), pa.poly_range(), pb.poly_range()});
    }
    r.model = r.model.polynomial_part();
    return r;
  }

  RemainderTape& tape_;
  const std::vector<TaylorModel>& p_;
  std::vector<int> position_;  // value index -> integrated variable's position (-1: held)
  TMEnv env_;
  int order_ = 0;
};

std::optional<RemainderTape> RemainderTape::record(const FlowOde& ode, const std::vector<TaylorModel>& values,
                                                   const std::vector<TaylorModel>& p, const std::vector<TaylorModel>& x0, int order,
                                                   int linear_order, std::uint32_t tau, const Interval& w) {
  RemainderTape tape;
  tape.time_ = Interval(0.0, 2.0) * w;  // as integrate() widens a remainder
  TapeRecorder rec(tape, ode, values, p, order);
  for (std::size_t i = 0; i < ode.rhs.size(); ++i) {
    std::optional<TapeRecorder::Value> d = rec.record(ode.rhs[i]);
    if (!d) return std::nullopt;
    Root root;
    root.op = d->op;
    TaylorModel q = d->model.polynomial_part();
    q.truncate(order);
    root.truncated = q.remainder();
    q = q.polynomial_part();
    q.integrate(tau, w, order, linear_order);
    const Interval integral = q.remainder();
    q = q.polynomial_part();
    q += x0[i].polynomial_part();
    q.truncate(order);
    root.fixed = integral + q.remainder() + x0[i].remainder();
    root.polynomial = (q.polynomial_part() - p[i]).range();
    tape.roots_.push_back(root);
  }
  return tape;
}

std::vector<Interval> RemainderTape::deviation(const std::vector<Interval>& J) const {
  thread_local std::vector<Interval> rem;
  rem.assign(ops_.size(), Interval(0.0));
  using K = Op::Kind;
  for (std::size_t k = 0; k < ops_.size(); ++k) {
    const Op& op = ops_[k];
    const auto a = static_cast<std::size_t>(op.a), b = static_cast<std::size_t>(op.b);
    switch (op.kind) {
      case K::variable: rem[k] = J[a]; break;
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

}  // namespace sdcp::flow_detail
