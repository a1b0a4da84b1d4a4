// Expression parser and evaluators.
#include "sdcp/expression.hpp"

#include <cctype>
#include <cstdlib>
#include <utility>

namespace sdcp {

Interval literal_enclosure(double v, bool exact) {
  if (exact) return Interval(v);
  return Interval(rounding::next_down(v), rounding::next_up(v));
}

void Expr::variables(std::vector<int>& out) const {
  if (kind == Kind::variable) {
    for (int i : out) if (i == index) return;
    out.push_back(index);
  }
  for (const Expr& a : args) a.variables(out);
}

namespace {

class Parser {
 public:
  Parser(const std::string& text, const NameTable& names) : s_(text), names_(names) {}

  Expr parse() {
    Expr e = sum();
    skip();
    if (pos_ != s_.size()) fail("unexpected '" + std::string(1, s_[pos_]) + "'");
    return e;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw ExpressionError(what + " at character " + std::to_string(pos_ + 1) + " of \"" + s_ + "\"");
  }
  void skip() { while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_; }
  bool eat(char c) {
    skip();
    if (pos_ < s_.size() && s_[pos_] == c) { ++pos_; return true; }
    return false;
  }
  static Expr node(Expr::Kind k, std::vector<Expr> args) {
    Expr e;
    e.kind = k;
    e.args = std::move(args);
    return e;
  }

  Expr sum() {
    Expr e = product();
    for (;;) {
      if (eat('+')) e = node(Expr::Kind::add, {std::move(e), product()});
      else if (eat('-')) e = node(Expr::Kind::sub, {std::move(e), product()});
      else return e;
    }
  }
  Expr product() {
    Expr e = unary();
    for (;;) {
      if (eat('*')) e = node(Expr::Kind::mul, {std::move(e), unary()});
      else if (eat('/')) e = node(Expr::Kind::div, {std::move(e), unary()});
      else return e;
    }
  }
  Expr unary() {
    if (eat('-')) return node(Expr::Kind::neg, {unary()});
    if (eat('+')) return unary();
    return power();
  }
  Expr power() {
    Expr base = primary();
    if (!eat('^')) return base;
    skip();
    bool negative = eat('-');
    skip();
    const std::size_t start = pos_;
    while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_;
    if (start == pos_ || pos_ - start > 3) fail("expected an integer exponent (at most 3 digits)");
    Expr e = node(Expr::Kind::pow, {std::move(base)});
    e.exponent = std::atoi(s_.substr(start, pos_ - start).c_str()) * (negative ? -1 : 1);
    return e;
  }
  // A number; `exact` when it is an integer literal below 2^53.
  double number(bool& exact) {
    skip();
    const char* begin = s_.c_str() + pos_;
    char* end = nullptr;
    const double v = std::strtod(begin, &end);
    if (end == begin) fail("expected a number");
    const std::string lit(begin, static_cast<std::size_t>(end - begin));
    pos_ += lit.size();
    if (!std::isfinite(v)) fail("number out of range");
    exact = lit.find_first_of(".eExXpP") == std::string::npos && std::fabs(v) < 0x1p53;
    return v;
  }
  Expr primary() {
    skip();
    if (pos_ >= s_.size()) fail("unexpected end");
    const char c = s_[pos_];
    if (c == '(') {
      ++pos_;
      Expr e = sum();
      if (!eat(')')) fail("expected ')'");
      return e;
    }
    if (c == '[') {
      ++pos_;
      bool ex1 = false, ex2 = false;
      skip();
      const bool n1 = eat('-');
      double a = number(ex1);
      if (!eat(',')) fail("expected ',' in an interval constant [a, b]");
      skip();
      const bool n2 = eat('-');
      double b = number(ex2);
      if (!eat(']')) fail("expected ']'");
      a = n1 ? -a : a;
      b = n2 ? -b : b;
      if (a > b) fail("interval constant with a > b");
      Expr e;
      e.kind = Expr::Kind::interval;
      e.value = Interval(literal_enclosure(a, ex1).lo(), literal_enclosure(b, ex2).hi());
      return e;
    }
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '.') {
      bool exact = false;
      const double v = number(exact);
      Expr e;
      e.kind = Expr::Kind::literal;
      e.value = literal_enclosure(v, exact);
      return e;
    }
    if (std::isalpha(static_cast<unsigned char>(c)) || c == '_') {
      const std::size_t start = pos_;
      while (pos_ < s_.size() && (std::isalnum(static_cast<unsigned char>(s_[pos_])) || s_[pos_] == '_')) ++pos_;
      const std::string name = s_.substr(start, pos_ - start);
      skip();
      if (pos_ < s_.size() && s_[pos_] == '(') {
        ++pos_;
        std::vector<Expr> args;
        if (!eat(')')) {
          do { args.push_back(sum()); } while (eat(','));
          if (!eat(')')) fail("expected ')' after the arguments of " + name);
        }
        static const std::pair<const char*, Elementary> kFuncs[] = {
            {"cos", Elementary::cos}, {"sin", Elementary::sin}, {"exp", Elementary::exp},
            {"tanh", Elementary::tanh}, {"sigmoid", Elementary::sigmoid}, {"relu", Elementary::relu}};
        for (const auto& [fname, f] : kFuncs) {
          if (name == fname) {
            if (args.size() != 1) fail(name + " takes one argument");
            Expr e = node(Expr::Kind::func, std::move(args));
            e.func = f;
            return e;
          }
        }
        const int net = names_.network ? names_.network(name) : -1;
        if (net < 0) fail("unknown function or network '" + name + "'");
        const std::size_t want = names_.network_inputs(net);
        if (args.size() != want)
          fail("network '" + name + "' takes " + std::to_string(want) + " arguments, got " + std::to_string(args.size()));
        Expr e = node(Expr::Kind::call, std::move(args));
        e.index = net;
        return e;
      }
      const int var = names_.variable ? names_.variable(name) : -1;
      if (var < 0) {
        pos_ = start;
        fail("unknown variable '" + name + "'");
      }
      Expr e;
      e.kind = Expr::Kind::variable;
      e.index = var;
      return e;
    }
    fail("unexpected '" + std::string(1, c) + "'");
  }

  const std::string& s_;
  const NameTable& names_;
  std::size_t pos_ = 0;
};

bool is_constant(const TaylorModel& t) { return t.degree() == 0; }

}  // namespace

Expr parse_expression(const std::string& text, const NameTable& names) { return Parser(text, names).parse(); }

TaylorModel evaluate(const Expr& e, const TMEnv& env) {
  using K = Expr::Kind;
  const int order = env.ctx.order;
  auto arg = [&](std::size_t i) { return evaluate(e.args[i], env); };
  switch (e.kind) {
    case K::literal: return TaylorModel(e.value);
    case K::interval: {
      TaylorModel t(e.value);
      env.ctx.symbolize(t);  // tight model: a fresh unknown is a new symbol
      return t;
    }
    case K::variable: return env.vars->at(static_cast<std::size_t>(e.index));
    case K::neg: return -arg(0);
    case K::add: return arg(0) + arg(1);
    case K::sub: return arg(0) - arg(1);
    case K::mul: {
      TaylorModel a = arg(0), b = arg(1);
      if (is_constant(a) || is_constant(b)) {
        const bool ca = is_constant(a);
        const Interval c = (ca ? a : b).range();
        TaylorModel r = ca ? std::move(b) : std::move(a);  // scaled in place, no copy
        return r.scale(c);
      }
      TaylorModel r = multiply(a, b, order);
      env.ctx.symbolize(r);
      return r;
    }
    case K::div: {
      TaylorModel a = arg(0);
      const TaylorModel b = arg(1);
      if (is_constant(b)) return a.scale(Interval(1.0) / b.range());
      TaylorModel inv = compose(Elementary::reciprocal, b, order);
      env.ctx.symbolize(inv);
      TaylorModel r = is_constant(a) ? inv.scale(a.range()) : multiply(a, inv, order);
      env.ctx.symbolize(r);
      return r;
    }
    case K::pow: {
      TaylorModel base = arg(0);
      const int n = std::abs(e.exponent);
      if (e.exponent < 0) {
        base = compose(Elementary::reciprocal, base, order);
        env.ctx.symbolize(base);
      }
      TaylorModel r{Interval(1.0)};
      for (int i = 0; i < n; ++i) r = multiply(r, base, order);
      env.ctx.symbolize(r);
      return r;
    }
    case K::func: {
      TaylorModel r = compose(e.func, arg(0), order);
      env.ctx.symbolize(r);
      return r;
    }
    case K::call: {
      std::vector<TaylorModel> in;
      for (std::size_t i = 0; i < e.args.size(); ++i) in.push_back(arg(i));
      const std::uint32_t first = env.symbol_count ? env.symbol_count() : 0;
      TaylorModel out = env.networks->at(static_cast<std::size_t>(e.index)).propagate(in, env.ctx).front();
      if (env.symbol_count && env.symbol_count() > first) {
        out.drop_symbols_from(first);
        env.release_symbols_from(first);
        env.ctx.symbolize(out);
      }
      return out;
    }
  }
  throw std::logic_error("unknown expression kind");
}

Interval evaluate(const Expr& e, const std::vector<Interval>& vars, const std::vector<Network>& networks) {
  using K = Expr::Kind;
  auto arg = [&](std::size_t i) { return evaluate(e.args[i], vars, networks); };
  switch (e.kind) {
    case K::literal:
    case K::interval: return e.value;
    case K::variable: return vars.at(static_cast<std::size_t>(e.index));
    case K::neg: return -arg(0);
    case K::add: return arg(0) + arg(1);
    case K::sub: return arg(0) - arg(1);
    case K::mul: return arg(0) * arg(1);
    case K::div: {
      const Interval b = arg(1);
      if (b.contains_zero()) throw std::domain_error("division by a range containing 0: " + to_string(b));
      return arg(0) / b;
    }
    case K::pow: return pow(arg(0), e.exponent);
    case K::func: return apply(e.func, arg(0));
    case K::call: {
      std::vector<Interval> in;
      for (std::size_t i = 0; i < e.args.size(); ++i) in.push_back(arg(i));
      return networks.at(static_cast<std::size_t>(e.index)).propagate(in).front();
    }
  }
  throw std::logic_error("unknown expression kind");
}

std::optional<std::pair<std::vector<Interval>, Interval>> linear_form(const Expr& e, std::size_t nvars) {
  using K = Expr::Kind;
  using Form = std::pair<std::vector<Interval>, Interval>;
  auto constant = [&](const Interval& c) { return Form(std::vector<Interval>(nvars, Interval(0.0)), c); };
  auto is_const = [](const Form& f) {
    for (const Interval& c : f.first) if (c != Interval(0.0)) return false;
    return true;
  };
  auto scaled = [](Form f, const Interval& w) {
    for (Interval& c : f.first) c = c * w;
    f.second = f.second * w;
    return f;
  };
  switch (e.kind) {
    case K::literal:
    case K::interval: return constant(e.value);
    case K::variable: {
      Form f = constant(Interval(0.0));
      f.first.at(static_cast<std::size_t>(e.index)) = Interval(1.0);
      return f;
    }
    case K::neg: {
      auto a = linear_form(e.args[0], nvars);
      if (!a) return std::nullopt;
      return scaled(*a, Interval(-1.0));
    }
    case K::add:
    case K::sub: {
      auto a = linear_form(e.args[0], nvars), b = linear_form(e.args[1], nvars);
      if (!a || !b) return std::nullopt;
      const Interval sign(e.kind == K::add ? 1.0 : -1.0);
      for (std::size_t i = 0; i < nvars; ++i) a->first[i] += sign * b->first[i];
      a->second += sign * b->second;
      return a;
    }
    case K::mul: {
      auto a = linear_form(e.args[0], nvars), b = linear_form(e.args[1], nvars);
      if (!a || !b) return std::nullopt;
      if (is_const(*a)) return scaled(*b, a->second);
      if (is_const(*b)) return scaled(*a, b->second);
      return std::nullopt;
    }
    case K::div: {
      auto a = linear_form(e.args[0], nvars), b = linear_form(e.args[1], nvars);
      if (!a || !b || !is_const(*b) || b->second.contains_zero()) return std::nullopt;
      return scaled(*a, Interval(1.0) / b->second);
    }
    default: return std::nullopt;
  }
}

}  // namespace sdcp
