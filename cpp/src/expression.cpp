// Expression parser and evaluators.
#include "sdcp/expression.hpp"

#include <algorithm>

#include <cctype>
#include <cstdlib>
#include <utility>

namespace sdcp {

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
  Parser(const std::string& text, const NameTable& names, bool all_outputs)
      : s_(text), names_(names), all_outputs_(all_outputs) {}

  Expr parse() {
    Expr e = sum();
    skip();
    if (pos_ != s_.size()) fail("unexpected '" + std::string(1, s_[pos_]) + "'");
    // A call of a network with several outputs and no index is all of them: only as the whole
    // right-hand side of an assignment of every output.
    const bool whole = e.kind == Expr::Kind::call && e.output < 0 && e.outputs != 1;
    if (!all_outputs_calls_.empty() && !(all_outputs_ && whole && all_outputs_calls_.size() == 1)) {
      const std::string& n = all_outputs_calls_.front();
      fail("network '" + n + "' has several outputs: take one with " + n + "[k](...) (k from 0), or assign all at once "
           "({\"assign\": [names], \"expr\": \"" + n + "(...)\"})");
    }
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
  // Nodes are built by moving (an initializer_list would copy the subtree: quadratic in a chain).
  static Expr node(Expr::Kind k, Expr a) {
    Expr e;
    e.kind = k;
    e.args.push_back(std::move(a));
    return e;
  }
  static Expr node(Expr::Kind k, Expr a, Expr b) {
    Expr e = node(k, std::move(a));
    e.args.push_back(std::move(b));
    return e;
  }
  // Nesting (parentheses, function arguments, unary signs, products) is limited, so the recursive
  // parser and evaluators cannot overflow the stack; a long flat sum is one n-ary node (no depth).
  void deeper() {
    if (++depth_ > kMaxExpressionDepth) fail("expression nested deeper than " + std::to_string(kMaxExpressionDepth) + " levels");
  }
  struct Deeper {
    explicit Deeper(Parser& p) : p_(p) { p_.deeper(); }
    ~Deeper() { --p_.depth_; }
    Parser& p_;
  };

  Expr sum() {
    Deeper d(*this);
    Expr e = product();
    if (!peek('+') && !peek('-')) return e;
    Expr s;
    s.kind = Expr::Kind::add;
    s.args.push_back(std::move(e));
    for (;;) {
      if (eat('+')) s.args.push_back(product());
      else if (eat('-')) s.args.push_back(node(Expr::Kind::neg, product()));  // negation is exact
      else return s;
    }
  }
  Expr product() {  // a chain of n factors is a tree n deep: each one counts
    Expr e = unary();
    const int base = depth_;
    for (;;) {
      if (peek('*') || peek('/')) deeper();
      if (eat('*')) e = node(Expr::Kind::mul, std::move(e), unary());
      else if (eat('/')) e = node(Expr::Kind::div, std::move(e), unary());
      else break;
    }
    depth_ = base;
    return e;
  }
  Expr unary() {
    if (eat('-')) {
      Deeper d(*this);
      return node(Expr::Kind::neg, unary());
    }
    if (eat('+')) {
      Deeper d(*this);
      return unary();
    }
    return power();
  }
  bool peek(char c) {
    skip();
    return pos_ < s_.size() && s_[pos_] == c;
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
    Expr e = node(Expr::Kind::pow, std::move(base));
    e.exponent = std::atoi(s_.substr(start, pos_ - start).c_str()) * (negative ? -1 : 1);
    return e;
  }
  // A decimal number, enclosed (exact when the text is a double, else its two neighbours).
  Interval number() {
    skip();
    const std::size_t start = pos_;
    auto digits = [&] { while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_; };
    digits();
    if (pos_ < s_.size() && s_[pos_] == '.') { ++pos_; digits(); }
    if (pos_ < s_.size() && (s_[pos_] == 'e' || s_[pos_] == 'E')) {
      const std::size_t mark = pos_++;
      if (pos_ < s_.size() && (s_[pos_] == '+' || s_[pos_] == '-')) ++pos_;
      if (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) digits();
      else pos_ = mark;  // "2e" is 2 followed by a name: let the caller complain
    }
    if (pos_ < s_.size() && (std::isalpha(static_cast<unsigned char>(s_[pos_])) || s_[pos_] == '_' || s_[pos_] == '.')) {
      pos_ = start;
      fail("malformed number (only decimal numbers like 1, 0.5, 2e-3)");
    }
    try {
      return decimal_enclosure(s_.substr(start, pos_ - start));
    } catch (const std::invalid_argument&) {
      pos_ = start;
      fail("expected a finite decimal number");
    }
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
      const bool n1 = eat('-');
      Interval a = number();
      if (!eat(',')) fail("expected ',' in an interval constant [a, b]");
      const bool n2 = eat('-');
      Interval b = number();
      if (!eat(']')) fail("expected ']'");
      if (n1) a = -a;
      if (n2) b = -b;
      if (a.lo() > b.hi()) fail("interval constant with a > b");
      Expr e;
      e.kind = Expr::Kind::interval;
      e.value = Interval(a.lo(), b.hi());
      return e;
    }
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '.') {
      Expr e;
      e.kind = Expr::Kind::literal;
      e.value = number();
      return e;
    }
    if (std::isalpha(static_cast<unsigned char>(c)) || c == '_') {
      const std::size_t start = pos_;
      while (pos_ < s_.size() && (std::isalnum(static_cast<unsigned char>(s_[pos_])) || s_[pos_] == '_')) ++pos_;
      const std::string name = s_.substr(start, pos_ - start);
      skip();
      // net[k](...): the k-th output (0-based) of a network with several outputs
      int output = -1;
      if (pos_ < s_.size() && s_[pos_] == '[' && names_.network && names_.network(name) >= 0) {
        ++pos_;
        skip();
        const std::size_t k0 = pos_;
        while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_;
        if (k0 == pos_ || pos_ - k0 > 6) fail("expected an output index in " + name + "[k]");
        output = std::atoi(s_.substr(k0, pos_ - k0).c_str());
        if (!eat(']')) fail("expected ']' after the output index of " + name);
        skip();
        if (pos_ >= s_.size() || s_[pos_] != '(') fail("expected '(' after " + name + "[" + std::to_string(output) + "]");
      }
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
            Expr e = node(Expr::Kind::func, std::move(args.front()));
            e.func = f;
            return e;
          }
        }
        const int net = names_.network ? names_.network(name) : -1;
        if (net < 0) fail("unknown function or network '" + name + "'");
        const std::size_t want = names_.network_inputs(net);
        if (args.size() != want)
          fail("network '" + name + "' takes " + std::to_string(want) + " arguments, got " + std::to_string(args.size()));
        const std::size_t outs = names_.network_outputs ? names_.network_outputs(net) : 1;
        if (output >= 0 && static_cast<std::size_t>(output) >= outs)
          fail("network '" + name + "' has " + std::to_string(outs) + " output(s): index " + std::to_string(output) + " is out of range");
        Expr e;
        e.kind = Expr::Kind::call;
        e.args = std::move(args);
        e.index = net;
        e.output = output;
        e.outputs = outs;
        if (output < 0 && outs != 1) all_outputs_calls_.push_back(name);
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
  bool all_outputs_ = false;
  std::vector<std::string> all_outputs_calls_;  // names of calls that take every output
  std::size_t pos_ = 0;
  int depth_ = 0;
};

bool is_constant(const TaylorModel& t) { return t.degree() == 0; }
const Interval& nonzero(const Interval& divisor) {
  if (divisor.contains_zero()) throw std::domain_error("division by a range containing 0: " + to_string(divisor));
  return divisor;
}

}  // namespace

Expr parse_expression(const std::string& text, const NameTable& names, bool all_outputs) {
  return Parser(text, names, all_outputs).parse();
}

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
    case K::neg: {
      TaylorModel r = arg(0);
      r.negate();  // in place: no copy
      return r;
    }
    case K::add: {  // a variable term is added from where it is (no copy)
      TaylorModel r = arg(0);
      for (std::size_t i = 1; i < e.args.size(); ++i) {
        const Expr& a = e.args[i];
        if (a.kind == K::variable) r += env.vars->at(static_cast<std::size_t>(a.index));
        else r += arg(i);
      }
      return r;
    }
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
      if (is_constant(b)) return a.scale(Interval(1.0) / nonzero(b.range()));
      nonzero(b.range());  // the expansion inside compose() would name its centre, not the divisor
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
        nonzero(base.range());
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
      if (e.output < 0 && e.outputs != 1) throw std::logic_error("a network with several outputs called for one value");
      const std::uint32_t first = env.symbol_count ? env.symbol_count() : 0;
      TaylorModel out = std::move(evaluate_outputs(e, env).at(static_cast<std::size_t>(std::max(e.output, 0))));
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

std::vector<TaylorModel> evaluate_outputs(const Expr& e, const TMEnv& env) {
  if (e.kind != Expr::Kind::call) throw std::logic_error("evaluate_outputs: not a network call");
  std::vector<TaylorModel> in;
  in.reserve(e.args.size());
  for (const Expr& a : e.args) in.push_back(evaluate(a, env));
  return env.networks->at(static_cast<std::size_t>(e.index)).propagate(in, env.ctx);
}

std::vector<Interval> evaluate_outputs(const Expr& e, const std::vector<Interval>& vars, const std::vector<Network>& networks) {
  if (e.kind != Expr::Kind::call) throw std::logic_error("evaluate_outputs: not a network call");
  std::vector<Interval> in;
  for (const Expr& a : e.args) in.push_back(evaluate(a, vars, networks));
  return networks.at(static_cast<std::size_t>(e.index)).propagate(in);
}

Interval evaluate(const Expr& e, const std::vector<Interval>& vars, const std::vector<Network>& networks) {
  using K = Expr::Kind;
  auto arg = [&](std::size_t i) { return evaluate(e.args[i], vars, networks); };
  switch (e.kind) {
    case K::literal:
    case K::interval: return e.value;
    case K::variable: return vars.at(static_cast<std::size_t>(e.index));
    case K::neg: return -arg(0);
    case K::add: {
      Interval r = arg(0);
      for (std::size_t i = 1; i < e.args.size(); ++i) r += arg(i);
      return r;
    }
    case K::mul: return arg(0) * arg(1);
    case K::div: {
      const Interval b = arg(1);
      if (b.contains_zero()) throw std::domain_error("division by a range containing 0: " + to_string(b));
      return arg(0) / b;
    }
    case K::pow: return pow(arg(0), e.exponent);
    case K::func: return apply(e.func, arg(0));
    case K::call: {
      if (e.output < 0 && e.outputs != 1) throw std::logic_error("a network with several outputs called for one value");
      return evaluate_outputs(e, vars, networks).at(static_cast<std::size_t>(std::max(e.output, 0)));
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
    case K::add: {
      auto a = linear_form(e.args[0], nvars);
      if (!a) return std::nullopt;
      for (std::size_t k = 1; k < e.args.size(); ++k) {
        auto b = linear_form(e.args[k], nvars);
        if (!b) return std::nullopt;
        for (std::size_t i = 0; i < nvars; ++i) a->first[i] += b->first[i];
        a->second += b->second;
      }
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
