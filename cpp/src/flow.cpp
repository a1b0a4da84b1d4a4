// Validated Taylor-model flowpipes (see flow.hpp).
#include "sdcp/flow.hpp"

#include "flow_tape.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <stdexcept>

namespace sdcp {

namespace {

// Adaptive steps: halving pays when half a step grows its remainder by at most this fraction of
// half the whole step's (the growth per unit time falls by a tenth). VdP order 4 at tolerance
// 1e-4: 692 steps instead of 1810; VdP, Brusselator, Lorenz at tighter tolerances 2-27x faster and
// as narrow or narrower (BENCHMARKS.md).
constexpr double kPay = 0.9;

// Preconditioned steps: the box symbols' smallest terms, summing to at most this fraction of the
// step's remainder, are bounded (|r| <= 1) instead of composed. Lorenz adaptive at order 8 (3
// variables: 164 products of the set's models a step) 3.5x less CPU (0.35 -> 0.10 s), widths up 3e-5.
constexpr double kNegligible = 0.01;

// One integration step over a length in 2w (an interval: the real length is in it), time
// t = w (1 + s_tau). Builds the Picard operator's image of the integrated variables' models `x`
// (over the set's symbols and s_tau), the other values held at `values`.
class Picard {
 public:
  Picard(const FlowOde& ode, const std::vector<TaylorModel>& values, int order, int linear_order, std::uint32_t tau, const Interval& w)
      : ode_(ode), vals_(values), order_(order), linear_order_(linear_order), tau_(tau), w_(w) {}
  int order() const { return order_; }

  // x0 + integral of f(x) over [0, t], each model truncated to the order (or `order`, when
  // given). `start`: the models at t = 0 (with their remainders for the enclosure, without for
  // the polynomial iteration).
  // `keep`: the degree start's terms are kept to (default: the order of the pass).
  std::vector<TaylorModel> operator()(const std::vector<TaylorModel>& x, const std::vector<TaylorModel>& start, int order = 0,
                                      int keep = 0) const {
    const int k = order > 0 ? order : order_;
    for (std::size_t i = 0; i < x.size(); ++i) vals_[static_cast<std::size_t>(ode_.variables[i])] = x[i];  // the held ones stay
    TMEnv env;
    env.vars = &vals_;
    env.ctx.order = k;
    std::vector<TaylorModel> out;
    out.reserve(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      TaylorModel d = evaluate(ode_.rhs[i], env);
      d.truncate(k);
      d.integrate(tau_, w_, k, linear_order_);
      d += start[i];
      d.truncate(keep > 0 ? keep : k);
      out.push_back(std::move(d));
    }
    return out;
  }

 private:
  const FlowOde& ode_;
  mutable std::vector<TaylorModel> vals_;  // the values, the integrated ones replaced per pass (copied once)
  int order_, linear_order_;
  std::uint32_t tau_;
  Interval w_;
};

bool finite(const std::vector<Interval>& v) {
  for (const Interval& x : v) if (!x.is_finite()) return false;
  return true;
}

// range(q_i - p_i): how far the Picard image of p + J is from p (remainders included).
std::vector<Interval> deviation(const std::vector<TaylorModel>& q, const std::vector<TaylorModel>& p) {
  std::vector<Interval> r;
  for (std::size_t i = 0; i < q.size(); ++i) r.push_back((q[i] - p[i]).range());
  return r;
}

struct Step {
  std::vector<Interval> box;       // per variable: its box over the step
  std::vector<TaylorModel> end;    // per variable: its model at the step's end
  std::vector<Interval> remainder; // per variable: J
  double remainder_width = 0.0;    // the widest growth of a remainder on this step
};

// The polynomial of the flow over the step by `order` Picard passes from `start` (polynomials).
// Every term of the integral has a factor t, so a pass over p right up to degree k - 1 is right
// up to degree k; pass k needs only degree k (cheaper products), and `order` passes fix every term
// up to the order (x0 is right up to degree 0). The terms of x0 over the linear symbols (the
// remainder symbols: most of a small system's terms) join only the last linear_order passes: no
// other term depends on them (a product keeps them only times the other factor's constant), and
// theirs, s_r s_tau^q with q < linear_order, need linear_order - 1 (each adds one power of s_tau;
// one more keeps the Brusselator's T = 20 box within 0.03 % of all passes). Any p is sound, as
// only the remainder is checked.
std::vector<TaylorModel> polynomial(const Picard& P, const std::vector<TaylorModel>& start_poly, int order, int linear_order) {
  const std::size_t n = start_poly.size();
  std::vector<TaylorModel> start_rest(n), start_linear(n);
  bool linear_terms = false;
  for (std::size_t i = 0; i < n; ++i) {
    start_poly[i].split_copy(LinearSymbols::scope(), start_rest[i], start_linear[i]);
    linear_terms = linear_terms || start_linear[i].degree() > 0;  // (its constant is 0)
  }
  std::vector<TaylorModel> p = linear_terms ? start_rest : start_poly;
  const std::vector<TaylorModel>& first_start = linear_terms ? start_rest : start_poly;
  const int extra = linear_terms ? std::min(order, linear_order) : 0;  // passes over all of p
  for (int k = 1; k <= order; ++k) {
    if (linear_terms && k == order - extra + 1)
      for (std::size_t i = 0; i < n; ++i) p[i] += start_linear[i];
    // The last pass keeps x0's terms to the flow's order: its own terms are right (a tape
    // recorded at p then moves only by the integral's terms of degree `order`).
    p = P(p, k > order - extra ? start_poly : first_start, k, k == order ? P.order() : k);
    for (TaylorModel& t : p) t = t.polynomial_part();
  }
  return p;
}

// The remainder: J with P(p + J) in p + J, from a guess (given, or from one pass with J = 0)
// enlarged; `image(J)` is range(P(p + J) - p). Nothing when none validates in 16 tries.
template <class Image>
std::optional<std::vector<Interval>> remainder(const Image& image, const std::vector<TaylorModel>& x0, const std::vector<double>* guess) {
  const std::size_t n = x0.size();
  std::vector<Interval> r(n), J(n, Interval(0.0));
  if (guess) {
    for (std::size_t i = 0; i < n; ++i) J[i] = Interval::symmetric(rounding::add_up(x0[i].remainder().mag(), (*guess)[i]));
  } else {
    r = image(J);
    if (!finite(r)) return std::nullopt;
    for (std::size_t i = 0; i < n; ++i) J[i] = Interval::symmetric(rounding::add_up(2.0 * r[i].mag(), 1e-300));
  }
  bool inside = false;
  for (int tries = 0; tries < 16 && !inside; ++tries) {
    r = image(J);
    if (!finite(r)) return std::nullopt;
    inside = true;
    for (std::size_t i = 0; i < n; ++i) inside = inside && J[i].contains(r[i]);
    if (!inside)
      for (std::size_t i = 0; i < n; ++i) J[i] = Interval::symmetric(rounding::mul_up(2.0, std::max(J[i].mag(), r[i].mag())));
  }
  if (!inside) return std::nullopt;
  // Proved: the solution is in p + J, hence in P(p + J) = p + r; each further pass is an
  // enclosure too, so the intersection of all is. Passes go on (at most 3) while one shrinks J
  // by a tenth: a first guess above the fixed point (the previous step's growth) may need two
  // or three (Brusselator T = 20: 10 % narrower than stopping unless J halves).
  for (std::size_t i = 0; i < n; ++i) J[i] = intersect(J[i], r[i]);
  for (int refine = 0; refine < 3; ++refine) {
    r = image(J);
    bool shrunk = false;
    for (std::size_t i = 0; i < n; ++i) {
      const Interval next = intersect(J[i], r[i]);
      shrunk = shrunk || next.width() < 0.9 * J[i].width();
      J[i] = next;
    }
    if (!shrunk) break;
  }
  return J;
}

// A validated step of length in 2w from the models x0 (the integrated variables), or nothing.
// `guess`: per variable, a first guess of the step's own remainder growth (the previous step's, of
// the same length), which saves the pass that makes one; any guess is safe, as only a remainder
// the Picard operator maps into itself is accepted.
// A polynomial ODE goes through the tape (flow_tape.hpp): the polynomial over the state and time
// symbols by Picard passes, the linear symbols' terms and every remainder in the tape; any other
// is evaluated in full, remainders included, for each guess.
// `held`: the values without their linear symbols' terms when the tape takes the ODE, else null.
std::optional<Step> validated_step(const FlowOde& ode, const std::vector<TaylorModel>& values, const std::vector<TaylorModel>* held,
                                   const std::vector<TaylorModel>& x0, const FlowSettings& st, std::uint32_t tau, const Interval& w,
                                   const std::vector<double>* guess) {
  const int order = st.order;
  const std::size_t n = x0.size();
  Step s;
  const auto finish = [&](const std::vector<Interval>& J) {
    s.remainder = J;
    for (std::size_t i = 0; i < n; ++i)
      s.remainder_width = std::max(s.remainder_width, J[i].width() - x0[i].remainder().width());  // this step's own
    return std::optional<Step>(std::move(s));
  };
  try {
    if (held) {
      const flow_detail::LinearRange lr = flow_detail::LinearRange::of(values, x0);
      std::vector<TaylorModel> x0h(n), start(n);
      std::vector<double> x0n(n * lr.count);
      bool split = true;
      for (std::size_t i = 0; split && i < n; ++i) {
        split = lr.split(x0[i], x0h[i], x0n.data() + i * lr.count);
        start[i] = x0h[i].polynomial_part();
      }
      if (split) {
        const Picard P(ode, *held, order, st.linear_order, tau, w);
        const std::vector<TaylorModel> p = polynomial(P, start, order - 1, st.linear_order);  // the tape makes the last
        if (const auto tape = flow_detail::RemainderTape::record(ode, values, p, x0h, x0n, lr, order, st.linear_order, tau, w)) {
          const auto J = remainder([&](const std::vector<Interval>& j) { return tape->deviation(j); }, x0, guess);
          if (!J) return std::nullopt;
          for (std::size_t i = 0; i < n; ++i) {
            s.box.push_back(tape->box(i, (*J)[i]));
            s.end.push_back(tape->end(i, (*J)[i]));
          }
          return finish(*J);
        }
      }
    }
    const Picard P(ode, values, order, st.linear_order, tau, w);
    std::vector<TaylorModel> start;
    for (const TaylorModel& t : x0) start.push_back(t.polynomial_part());
    const std::vector<TaylorModel> p = polynomial(P, start, order, st.linear_order);
    const auto J = remainder(
        [&](const std::vector<Interval>& j) {
          std::vector<TaylorModel> y = p;
          for (std::size_t i = 0; i < n; ++i) y[i].add_to_remainder(j[i]);
          return deviation(P(y, x0), p);
        },
        x0, guess);
    if (!J) return std::nullopt;
    for (std::size_t i = 0; i < n; ++i) {
      TaylorModel pipe = p[i];
      pipe.add_to_remainder((*J)[i]);
      s.box.push_back(pipe.range());
      pipe.substitute(tau, 1.0, 0.0);  // at the step's end
      pipe.drop_symbol(tau);           // zero terms left by the evaluation
      s.end.push_back(std::move(pipe));
    }
    return finish(*J);
  } catch (const std::domain_error&) {  // a division by a range with 0 in it: not on this step
    return std::nullopt;
  }
}

// Preconditioning (FlowSettings::precondition): per variable, c + a r_i (r_i = symbol first + i) with
// c, a the middle and radius of x_i's range, and r_i = (x_i - c) / a, a model whose values lie in
// [-1, 1] (checked): the step from the box, composed with it, encloses the step from x. False when
// a range is unbounded.
bool precondition(const std::vector<TaylorModel>& x, std::uint32_t first, std::vector<TaylorModel>& box,
                  std::vector<TaylorModel>& unbox) {
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Interval r = x[i].range();
    if (!r.is_finite()) return false;
    const double c = r.mid();
    TaylorModel d = x[i];
    d.add_constant(Interval(-c));
    const double a = rounding::add_up(rounding::mul_up(d.range().mag(), 1.0 + 0x1p-40), 1e-300);
    d.scale(Interval(1.0) / Interval(a));
    if (!Interval(-1.0, 1.0).contains(d.range())) return false;  // (not met: a is over the range)
    box[i] = TaylorModel::symbol(first + static_cast<std::uint32_t>(i), c, a);
    unbox[i] = std::move(d);
  }
  return true;
}

}  // namespace

FlowResult integrate_flow(const FlowOde& ode, const std::vector<TaylorModel>& values, const FlowSettings& st,
                          std::uint32_t first_free_symbol) {
  if (!(st.duration.lo() > 0.0) || !st.duration.is_finite()) throw std::invalid_argument("flow duration must be positive");
  if (!(st.step > 0.0)) throw std::invalid_argument("flow step must be positive");
  if (st.order < 2 || st.order > kMaxOrder) throw std::invalid_argument("flow order must be in [2, 8] (order 1 cannot hold state x time)");
  FlowResult res;
  std::vector<TaylorModel> x;
  for (int v : ode.variables) x.push_back(values.at(static_cast<std::size_t>(v)));
  res.hull.assign(x.size(), Interval(0.0));
  for (std::size_t i = 0; i < x.size(); ++i) res.hull[i] = x[i].range();
  const std::uint32_t tau = first_free_symbol;
  // Preconditioned: the box symbols r_i = tau + 1 + i, at full order like time.
  const auto boxes = static_cast<std::uint32_t>(st.precondition ? x.size() : 0);
  const std::uint32_t first_remainder = tau + 1 + boxes;
  std::uint32_t next = first_remainder;  // the next remainder symbol
  std::optional<LinearSymbols> linear;  // the remainder symbols linear (the engine's scope already does)
  if (!LinearSymbols::active()) linear.emplace(first_remainder);
  else if (boxes) linear.emplace(LinearSymbols::first(), tau, boxes + 1);
  std::vector<TaylorModel> from(boxes), unbox(boxes);  // preconditioned: a step's start (the box), and r = unbox(x)
  const double stop = st.duration.hi();  // the last step ends here, its length taken as the real one
  double t = 0.0, h = std::min(st.step, stop);
  // The last step's own remainder growth, a quarter over: the next step's first guess (any guess
  // is sound). Doubled, it validated as often but left the refinement more to do: 7-13 % more
  // instructions (VdP, Brusselator, Lorenz) and no narrower boxes.
  std::vector<double> growth(x.size(), 0.0);
  double growth_for = -1.0;                   // ... on a step of this length (-1: none)
  // Adaptive: a step whose remainder grows over the tolerance is halved while halving pays. When
  // half a step grows its remainder by more than PAY of half the whole step's, the growth is
  // mostly the set's own truncation (products of its polynomial bounded beyond the order), which
  // shorter steps only spread over more of them: the whole step is taken, steps up to that length
  // are taken over the tolerance from then on (`spread`, until one grows within it), and the
  // next step tries twice the length.
  double spread = 0.0;
  // The held values without their linear symbols' terms, for the tape's Picard passes: once, as
  // they stay over the flow (the integrated ones are replaced at every pass).
  std::optional<std::vector<TaylorModel>> held;
  if (st.tape && flow_detail::RemainderTape::supports(ode, values.size())) {
    const flow_detail::LinearRange lr = flow_detail::LinearRange::of(values, {});
    std::vector<double> row(lr.count);
    held.emplace(values.size());
    for (std::size_t v = 0; held && v < values.size(); ++v)
      if (!lr.split(values[v], (*held)[v], row.data())) held.reset();
  }
  while (t < stop) {
    if (boxes && !precondition(x, tau + 1, from, unbox)) {
      res.error = "the set is unbounded at t = " + std::to_string(t);
      return res;
    }
    const std::vector<TaylorModel>& start = boxes ? from : x;
    std::optional<Step> s, whole;  // whole: the step tried before the halving under way
    double tried = h;
    int halvings = 0;
    bool climb = false;
    for (;; ++halvings) {
      double end = std::min(t + tried, stop);
      if (stop - end < 1e-9 * st.step) end = stop;  // no sliver of a step left by rounding
      // The real length of [t, end], enclosed (the difference of doubles may round; the last
      // step ends at the real duration).
      const Interval w = ((end == stop ? st.duration : Interval(end)) - Interval(t)) * Interval(0.5);
      s = validated_step(ode, values, held ? &*held : nullptr, start, st, tau, w, tried == growth_for ? &growth : nullptr);
      if (whole && (!s || 2.0 * s->remainder_width > kPay * whole->remainder_width)) {  // halving did not pay
        s = std::move(whole);
        tried *= 2.0;
        --halvings;
        spread = std::max(spread, tried);
        climb = true;
        break;
      }
      whole.reset();
      const bool can_halve = halvings < st.max_halvings && 0.5 * tried >= st.min_step;
      if (s && st.adaptive && s->remainder_width > st.tolerance && can_halve && tried > spread) {
        whole = std::move(s);
        s.reset();
      }
      if (s || !can_halve) break;
      tried *= 0.5;
    }
    if (!s) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "no remainder validated at t = %.9g with steps down to %.3g (finite-time blow-up or too stiff for the step)",
                    t, tried);
      res.error = msg;
      return res;
    }
    double end = std::min(t + tried, stop);
    if (stop - end < 1e-9 * st.step) end = stop;
    for (std::size_t i = 0; i < x.size(); ++i)
      growth[i] = rounding::add_up(1.25 * std::max(0.0, s->remainder[i].mag() - start[i].remainder().mag()), 1e-300);
    growth_for = tried;
    std::vector<Interval> seg = s->box;
    for (std::size_t i = 0; i < x.size(); ++i) {
      res.hull[i] = hull(res.hull[i], seg[i]);
      x[i] = std::move(s->end[i]);
    }
    if (boxes) {  // the end from the box, composed with r = unbox(x)
      std::vector<double> negligible(x.size());
      for (std::size_t i = 0; i < x.size(); ++i) negligible[i] = kNegligible * x[i].remainder().mag();
      x = TaylorModel::composed(x, tau + 1, unbox, st.order, &negligible);
    }
    if (st.remainder_symbols) {
      if (next - first_remainder + x.size() > static_cast<std::size_t>(st.max_remainder_symbols)) {
        // Over the budget: the half of the remainder symbols that weigh least (sum of |coefficient|
        // over the variables) go back into the remainders; the rest are renumbered densely.
        std::vector<std::pair<double, std::uint32_t>> weight;
        for (std::uint32_t j = first_remainder; j < next; ++j) {
          double sum = 0.0;
          for (const TaylorModel& m : x) sum += std::fabs(m.linear(j));
          weight.emplace_back(sum, j);
        }
        std::sort(weight.begin(), weight.end());
        std::vector<std::uint32_t> map(next);
        for (std::uint32_t j = 0; j <= tau; ++j) map[j] = j;
        const std::size_t drop = weight.size() / 2;
        for (std::size_t k = 0; k < drop; ++k)
          for (TaylorModel& m : x) m.drop_symbol(weight[k].second);
        std::vector<std::uint32_t> kept;
        for (std::size_t k = drop; k < weight.size(); ++k) kept.push_back(weight[k].second);
        std::sort(kept.begin(), kept.end());
        next = first_remainder;
        for (std::uint32_t j : kept) map[j] = next++;
        for (std::size_t k = 0; k < drop; ++k) map[weight[k].second] = 0;  // no longer referenced
        for (TaylorModel& m : x) m.renumber(map);
      }
      for (TaylorModel& m : x) m.symbolize_remainder(next++);
    }
    if (!finite(seg)) {
      res.error = "the flowpipe is unbounded at t = " + std::to_string(t);
      return res;
    }
    res.segments.push_back(std::move(seg));
    res.times.push_back(end);
    t = end;
    // Fixed steps go back to the nominal step; adaptive ones grow when the remainder is small or
    // halving did not pay.
    if (s->remainder_width <= st.tolerance) spread = 0.0;
    const bool grow = (halvings == 0 && s->remainder_width < 0.1 * st.tolerance) || climb;
    h = st.adaptive && grow ? std::min({2.0 * tried, 64.0 * st.step, st.max_step}) : st.adaptive ? tried : st.step;
  }
  // The remainder symbols move down over the time and box symbols (no model references those):
  // first_free_symbol, ...
  std::vector<std::uint32_t> map(next);
  for (std::uint32_t j = 0; j < next; ++j) map[j] = j < first_remainder ? std::min(j, tau) : j - (first_remainder - tau);
  for (TaylorModel& m : x) m.renumber(map);
  res.new_symbols = next - first_remainder;
  // The box at the end: each range over the halves of its three most nonlinear symbols (Lorenz
  // T = 1 at order 8: 0.2-0.6 % narrower than one range; once a flow, a few substitutions).
  for (const TaylorModel& m : x) res.end_box.push_back(m.range_split(3));
  res.end = std::move(x);
  res.ok = true;
  return res;
}

}  // namespace sdcp
