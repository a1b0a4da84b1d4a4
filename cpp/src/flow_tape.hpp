// The Picard operator's remainder for many remainder guesses J (private to cpp/src; flow.cpp).
//
// Why:   a validated step evaluates P(p + J) for several J (the guesses, their enlargements, the
//        refinements) with the polynomial p fixed, and each evaluation was a full product of
//        Taylor models. In Taylor-model arithmetic only remainders move with J: a product's
//        polynomial is its factors' polynomials' product whatever their remainders. The tape
//        evaluates the right-hand sides once on the polynomials (remainders 0) and keeps, per
//        operation, what its remainder needs; each J then costs a few interval operations per
//        operation.
// Sound: with a = pa + ea (ea in ra), b = pb + eb (eb in rb) and pa pb in q + F (the product of
//        the polynomials, F its truncation and rounding): ab in q + F + range(pa) rb + range(pb) ra
//        + ra rb; a sum in pa + pb's model + ra + rb; a fixed factor v in I: a v in pa v's model +
//        ra I; the integral from 0 to t in [0, 2w] of a function with values in E is in
//        [0, 2w] E. These are the bounds Taylor-model arithmetic uses itself.
// Scope: operations on the integrated variables: + - * ^n, and a product or quotient with a value
//        that does not depend on them (that value is evaluated in full once: parameters, the held
//        control, sin(u)). A composition over an integrated variable (sin(x)) moves its expansion
//        centre with the remainder: record() returns nothing and the caller evaluates in full.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "sdcp/flow.hpp"

namespace sdcp::flow_detail {

class RemainderTape {
 public:
  // The Picard operator x0 + integral of f(x) over [0, t] at x = p (the integrated variables'
  // polynomials, in ode.variables' order), t = w (1 + s_tau), order `order`, the other values
  // held at `values`; x0 with its remainders.
  static std::optional<RemainderTape> record(const FlowOde& ode, const std::vector<TaylorModel>& values,
                                             const std::vector<TaylorModel>& p, const std::vector<TaylorModel>& x0, int order,
                                             int linear_order, std::uint32_t tau, const Interval& w);
  // Per variable i: an enclosure of range(P(p + J)_i - p_i) (J[i]: variable i's remainder).
  std::vector<Interval> deviation(const std::vector<Interval>& J) const;

 private:
  struct Op {
    enum class Kind { variable, fixed, neg, add, mul, scale } kind;
    int a = -1, b = -1;  // argument ops (variable: the integrated variable's position)
    Interval fixed{0.0}; // fixed: the remainder; add, mul, scale: the remainder of the polynomials' result
    Interval ra{0.0}, rb{0.0};  // mul: the factors' polynomial ranges; scale: ra the factor
  };
  struct Root {
    int op = -1;
    Interval truncated{0.0};  // the derivative's truncation to the order, before the integral
    Interval fixed{0.0};      // the integral's own remainder, the sum with x0 (its remainder too), the truncation
    Interval polynomial{0.0}; // range of the image's polynomial minus p
  };
  std::vector<Op> ops_;
  std::vector<Root> roots_;
  Interval time_{0.0};  // [0, 2w]
  friend class TapeRecorder;
};

}  // namespace sdcp::flow_detail
