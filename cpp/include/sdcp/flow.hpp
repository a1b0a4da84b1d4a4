// Validated Taylor-model flowpipes of x' = f(x) between control steps (Berz-Makino; Flow*).
//
// What:   integrate_flow(ode, values, settings, first_free_symbol) integrates the state variables
//         `ode.variables` over [0, duration] from their Taylor models in `values`, every other
//         value held constant (the control over the period, parameters, noise). Per integration
//         step of length h: the order-k polynomial in the set's symbols and time by Picard
//         iteration, a remainder guessed and enlarged until the Picard operator maps the Taylor
//         model into itself, then the set at t = h and the box of the segment over [0, h].
// Sound:  the remainder is accepted only when P(p + J) is inside p + J, checked in interval
//         arithmetic over every symbol and t in [0, h] (Schauder: the solution exists on the step
//         and lies in p + J); the Taylor-model arithmetic rounds outward. A step that does not
//         validate is halved; after max_halvings the integration stops with status
//         flow_not_validated (finite-time blow-up, stiffness beyond the step), never a bounded
//         answer.
// Source: K. Makino, M. Berz, Verified integration of ODEs (2003-09); X. Chen, E. Abraham,
//         S. Sankaranarayanan, Taylor model flowpipe construction for non-linear hybrid systems
//         (RTSS 2012).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sdcp/expression.hpp"
#include "sdcp/interval.hpp"
#include "sdcp/taylor_model.hpp"

namespace sdcp {

struct FlowOde {
  std::vector<int> variables;  // value indices integrated (state variables)
  std::vector<Expr> rhs;       // their derivatives, over all values (no network calls)
};

struct FlowSettings {
  Interval duration{0.0};   // the real duration, enclosed (a written 0.05 is no double)
  double step = 0.0;        // fixed step (the last one ends at duration); the first try when adaptive
  // Adaptive: a step whose remainder grows over `tolerance` is halved while halving pays (half a
  // step grows it by less than 0.9 of half the whole one's); when it does not, the growth is the
  // set's own truncation, which shorter steps only spread: the whole step is taken, and the next
  // tries twice as long. A step whose growth is under a tenth of the tolerance doubles the next.
  bool adaptive = false;
  double tolerance = 1e-6;  // adaptive: the remainder growth per integration step aimed at
  double min_step = 0.0;    // adaptive: no halving below it (a validated step there is taken)
  double max_step = rounding::kInf;  // adaptive: no growth above it
  int order = 4;            // Taylor order (total degree in the set's symbols and time)
  int max_halvings = 12;
  // Each step's remainder becomes a new symbol of its variable (kept linear: LinearSymbols), so the
  // next steps carry it through the flow's linear part instead of widening it as an interval (the
  // wrapping effect); beyond max_remainder_symbols, the half that weighs least goes back into
  // the remainders.
  bool remainder_symbols = true;
  int max_remainder_symbols = 64;
  // Terms over those symbols (and the engine's other linear ones: noise, neurons) keep degree
  // <= linear_order in the Picard iteration (s_tau^2 s_r at 3; higher goes into the remainder):
  // 24-31 % fewer instructions than the full order, widths within 0.2 % (BENCHMARKS.md).
  int linear_order = 3;
  // A polynomial ODE goes through a tape (cpp/src/flow_tape.hpp): the remainder guesses replayed in
  // interval arithmetic, the linear symbols' terms as dense rows; 2.5-3x fewer instructions on
  // small systems (BENCHMARKS.md). False: every Picard pass in full (the reference the tape's tests
  // compare with).
  bool tape = true;
  // Preconditioned steps (Flow*'s scheme): each step integrates from the set's box, c + a r over
  // fresh symbols r in [-1, 1], and composes its end with r = (x - c) / a. The step's Picard
  // remainder is then the flow's own truncation only (the set's polynomial enters once a step, in
  // the composition), so long steps stay tight: what adaptive steps need (the problem format's
  // default with adaptive steps).
  bool precondition = false;
};

struct FlowResult {
  bool ok = false;
  std::string error;                     // when not ok: what failed, and when
  std::vector<TaylorModel> end;          // the integrated variables' models at t = duration
  std::vector<Interval> end_box;         // per integrated variable: its box at t = duration (range_split)
  std::vector<Interval> hull;            // per integrated variable: the box of the whole flowpipe
  std::vector<std::vector<Interval>> segments;  // per integration step, per variable: its box
  std::vector<double> times;             // per integration step: its end time
  std::uint32_t new_symbols = 0;         // the end models' symbols first_free_symbol .. + new_symbols - 1
};

// `first_free_symbol`: the first symbol index no value references (each step's time symbol
// while it runs; the remainder symbols the result keeps are numbered from it).
FlowResult integrate_flow(const FlowOde& ode, const std::vector<TaylorModel>& values, const FlowSettings& settings,
                          std::uint32_t first_free_symbol);

}  // namespace sdcp
