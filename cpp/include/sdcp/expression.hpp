// The expression language of problem files: + - * / ^integer, unary minus, parentheses, numbers,
// interval constants [a, b], variables, cos sin exp tanh sigmoid relu, and network calls
// (net(a, b) for a one-output network, net[k](a, b) for output k of several).
//
// What:   parse(text, names) -> Expr (names resolved to indices); evaluation on Taylor models (the
//         engine) and on intervals (rigorous point/box evaluation, used by tests and samplers);
//         linear_form() for guards.
// Sound:  a decimal literal is exact when its text is a double ("0.5", "3") and else enclosed by the
//         two neighbouring doubles, so "0.0015" denotes the real 0.0015. Division by a range
//         containing 0 is a std::domain_error naming that range.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "sdcp/network.hpp"
#include "sdcp/taylor_model.hpp"

namespace sdcp {

// A parse or name error; the message says what and where (character offset).
struct ExpressionError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

struct Expr {
  enum class Kind { literal, interval, variable, neg, add, mul, div, pow, func, call };  // add: n-ary (a - b is a + (-b))
  Kind kind = Kind::literal;
  Interval value{0.0};  // literal / interval
  int index = -1;       // variable or network index
  int output = -1;      // call: the output taken (net[k](...)); -1: the network's only output, or all
  std::size_t outputs = 1;  // call: the network's output count
  int exponent = 0;     // pow
  Elementary func = Elementary::exp;
  std::vector<Expr> args;
  // Variables read, in order of first use.
  void variables(std::vector<int>& out) const;
};

struct NameTable {
  std::function<int(const std::string&)> variable;  // -1 when unknown
  std::function<int(const std::string&)> network;   // -1 when unknown
  std::function<std::size_t(int)> network_inputs;
  std::function<std::size_t(int)> network_outputs;  // unset: every network has one output
};

// all_outputs: the text may be one call of a network with several outputs, no index (every output,
// for an assignment of all of them); elsewhere such a call is an error.
Expr parse_expression(const std::string& text, const NameTable& names, bool all_outputs = false);

// Values of the variables a Taylor-model evaluation reads; `defined[i]` false means "not assigned
// yet in this step" (reading it throws std::logic_error, which the problem checker rules out).
struct TMEnv {
  const std::vector<TaylorModel>* vars = nullptr;
  const std::vector<Network>* networks = nullptr;
  TMContext ctx;
  // Tight model: symbols created inside a network call are used by its output only, so they are
  // collapsed into one fresh symbol (exact for linear terms): size() then release(from).
  std::function<std::uint32_t()> symbol_count;
  std::function<void(std::uint32_t)> release_symbols_from;
};
TaylorModel evaluate(const Expr& e, const TMEnv& env);
// Every output of a network call from one propagation (an assignment of all outputs at once; the
// symbols made inside stay, shared by the outputs).
std::vector<TaylorModel> evaluate_outputs(const Expr& call, const TMEnv& env);
std::vector<Interval> evaluate_outputs(const Expr& call, const std::vector<Interval>& vars, const std::vector<Network>& networks);

Interval evaluate(const Expr& e, const std::vector<Interval>& vars, const std::vector<Network>& networks);

// e = sum coeff[i] x_i + constant, when e is affine in the variables (coefficients as intervals).
std::optional<std::pair<std::vector<Interval>, Interval>> linear_form(const Expr& e, std::size_t nvars);

// Nesting limit of the parser (parentheses, calls, unary signs, products); see Parser::Deeper.
constexpr int kMaxExpressionDepth = 200;

}  // namespace sdcp
