// The Picard operator of a polynomial ODE over one step, recorded once (private to cpp/src;
// flow.cpp).
//
// Why:   a validated step evaluates P(p + J) for several J (the guesses, their enlargements, the
//        refinements) with the polynomial p fixed, and each evaluation was a full product of
//        Taylor models. In Taylor-model arithmetic only remainders move with J: a product's
//        polynomial is its factors' polynomials' product whatever their remainders. The tape
//        evaluates the right-hand sides once on the polynomials and keeps, per operation, what its
//        remainder needs; each J then costs a few interval operations per operation.
//        And most of a small system's terms are over the linear symbols (LinearSymbols: each
//        step's remainder symbols, the engine's noise and neuron symbols): s_r s_tau^q, q below
//        the linear order. A product keeps them only times the other factor's constant (the
//        rest is bounded), so they follow the ODE's Jacobian at the centre, a linear map: the
//        tape keeps them as a dense matrix per operation (powers of s_tau x symbols), apart from
//        the sorted terms of the state and time symbols, and solves for their fixed point.
//        The record is the last Picard pass: made at p right to degree order - 1, its image is
//        the step's polynomial, and each op moves by what the image's new terms (degree `order`)
//        make of it, kept times constants and bounded by ranges like the linear symbols' terms.
// Sound: with a = pa + ea (ea in ra), b = pb + eb (eb in rb) and pa pb in q + F (the product of
//        the polynomials, F its truncation and rounding): ab in q + F + range(pa) rb + range(pb) ra
//        + ra rb; with pa = aH + aN (aN the linear symbols' terms, c_a aH's constant): aH bN =
//        c_a bN + (aH - c_a) bN, the second bounded by ranges, and aN bN by ranges, as the
//        Taylor-model product does; a fixed factor v in I: a v in pa v's model + ra I; the
//        integral from 0 to t in [0, 2w] of a function with values in E is in [0, 2w] E. Every
//        double of the dense part counts its rounding (RoundoffLedger).
// Scope: operations on the integrated variables: + - * ^n, and a product or quotient with a value
//        that does not depend on them (that value is evaluated in full once: parameters, the held
//        control, sin(u)); models whose terms over the linear symbols are linear. Otherwise
//        (sin(x): a composition's expansion centre moves with the remainder) the caller
//        evaluates in full.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "sdcp/flow.hpp"

namespace sdcp::flow_detail {

// The linear symbols of this thread's LinearSymbols scope that some model uses: dense index j is
// symbol first + j (the full-order symbols' indices stay 0).
struct LinearRange {
  LinearScope scope;
  std::uint32_t first = UINT32_MAX;
  std::size_t count = 0;
  static LinearRange of(const std::vector<TaylorModel>& a, const std::vector<TaylorModel>& b);
  // t = h + (the linear symbols' terms, into row[0 .. count)); false when one of them is in a term
  // of degree >= 2 or beyond count.
  bool split(const TaylorModel& t, TaylorModel& h, double* row) const;
};

class RemainderTape {
 public:
  // Whether record() can take this ODE (the operations of Scope).
  static bool supports(const FlowOde& ode, std::size_t value_count);
  // The Picard operator x0 + integral of f(x) over [0, t] at x = p + N, t = w (1 + s_tau), order
  // `order`. p: the integrated variables' polynomials without linear symbols (ode.variables'
  // order), right up to degree order - 1 (order - 1 Picard passes): recorded there, the image is
  // the step's polynomial, and the tape moves to it (the last pass and the record in one
  // evaluation). N: x0's linear symbols' terms carried through the step, solved for here. The
  // other values held at `values` (full models). x0 split by `lr`: x0h the rest with the
  // remainders, x0n the linear rows (lr.count each). Nothing when a value leaves the tape's
  // scope (a linear symbol in a higher term).
  static std::optional<RemainderTape> record(const FlowOde& ode, const std::vector<TaylorModel>& values,
                                             const std::vector<TaylorModel>& p, const std::vector<TaylorModel>& x0h,
                                             const std::vector<double>& x0n, const LinearRange& lr, int order, int linear_order,
                                             std::uint32_t tau, const Interval& w);
  // Per variable i: an enclosure of range(P(p + N + J)_i - (p + N)_i) (J[i]: variable i's remainder).
  std::vector<Interval> deviation(const std::vector<Interval>& J) const;
  // Over the step, p + N + J: variable i's box, and its model at the step's end (s_tau = 1).
  Interval box(std::size_t i, const Interval& J) const;
  TaylorModel end(std::size_t i, const Interval& J) const;

 private:
  struct Op {
    enum class Kind { variable, fixed, neg, add, mul, scale } kind;
    int a = -1, b = -1;         // argument ops (variable: the integrated variable's position)
    Interval fixed_h{0.0};      // fixed: the remainder; variable: the image minus p + delta; add, mul, scale: the result's
    Interval ha{0.0}, hb{0.0};  // mul: the factors' polynomial ranges (without N); scale: ha the factor
    double ca = 0.0, cb = 0.0;  // mul: the factors' constants
    int row = -1;               // fixed: its linear symbols' row in rows_ (-1: none)
    // For deviation(), with N: the remainder's fixed part, the factors' whole polynomial ranges.
    Interval fixed{0.0}, ra{0.0}, rb{0.0};
  };
  struct Root {
    int op = -1;
    Interval truncated{0.0};   // the derivative's truncation to the order, before the integral
    Interval fixed{0.0};       // the integral's own remainder, the sum with x0 (its remainder too), the truncation
    Interval polynomial{0.0};  // range of the image's polynomial minus p + N
    Interval fixed_h{0.0}, polynomial_h{0.0};  // the same without N (record, shift)
  };
  // The linear symbols' terms through the operations at N (n_): every remainder part (Op::fixed,
  // ra, rb; Root::fixed, polynomial) from the H parts' (fixed_h, ...), their roundings counted.
  void bound_linear();
  // N, the linear symbols' terms over the step: the fixed point of their linear Picard operator.
  void settle();
  // From the ops recorded at p to the ops at the image (the flowpipe's polynomial), which becomes p.
  void shift(std::vector<TaylorModel>& image, int order, int linear_order);

  std::vector<Op> ops_;
  std::vector<Root> roots_;
  std::vector<TaylorModel> p_;     // the variables' polynomials without N
  std::vector<double> n_, x0n_;    // N per variable (rows() x lr_.count), x0's (lr_.count)
  std::vector<double> rows_;       // fixed values' linear rows, lr_.count each
  LinearRange lr_;
  std::size_t rows_per_ = 1;       // powers of s_tau kept: min(order, linear_order), at least 1
  int top_ = 0;                    // min(order, linear_order): the linear symbols' highest degree
  std::uint32_t tau_ = 0;
  Interval w_{0.0}, time_{0.0};    // the half length, [0, 2w]
  friend class TapeRecorder;
};

}  // namespace sdcp::flow_detail
