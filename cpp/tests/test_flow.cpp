// Validated flowpipes (flow.cpp): enclosures of exact solutions and of a long-double reference.
#include <doctest/doctest.h>

#include <cmath>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "sdcp/flow.hpp"

#include "../src/flow_tape.hpp"

using namespace sdcp;

namespace {
NameTable names_of(const std::vector<std::string>& vars) {
  NameTable n;
  n.variable = [vars](const std::string& s) {
    for (std::size_t i = 0; i < vars.size(); ++i) if (vars[i] == s) return static_cast<int>(i);
    return -1;
  };
  n.network = [](const std::string&) { return -1; };
  return n;
}

FlowOde ode_of(const std::vector<std::string>& vars, const std::vector<std::string>& rhs) {
  FlowOde o;
  for (std::size_t i = 0; i < rhs.size(); ++i) {
    o.variables.push_back(static_cast<int>(i));
    o.rhs.push_back(parse_expression(rhs[i], names_of(vars)));
  }
  return o;
}

// The initial box as identity models over symbols 0..n-1.
std::vector<TaylorModel> box_models(const std::vector<Interval>& box) {
  std::vector<TaylorModel> v;
  for (std::size_t i = 0; i < box.size(); ++i) v.push_back(TaylorModel::symbol(static_cast<std::uint32_t>(i), box[i].mid(), box[i].width() / 2));
  return v;
}

using Field = std::function<std::vector<long double>(const std::vector<long double>&)>;
// Classical RK4 in long double with a step far below the flowpipe's: a reference whose error is
// orders of magnitude under the enclosures' widths.
std::vector<long double> rk4(const Field& f, std::vector<long double> x, long double t, int n) {
  const long double h = t / n;
  for (int k = 0; k < n; ++k) {
    auto k1 = f(x), x2 = x;
    for (std::size_t i = 0; i < x.size(); ++i) x2[i] = x[i] + h / 2 * k1[i];
    auto k2 = f(x2), x3 = x;
    for (std::size_t i = 0; i < x.size(); ++i) x3[i] = x[i] + h / 2 * k2[i];
    auto k3 = f(x3), x4 = x;
    for (std::size_t i = 0; i < x.size(); ++i) x4[i] = x[i] + h * k3[i];
    auto k4 = f(x4);
    for (std::size_t i = 0; i < x.size(); ++i) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
  }
  return x;
}

// Samples of the initial box (corners and random points): every reference point at every
// integration step's end must be in that step's box, and at the end in the end models evaluated at
// the sample's symbols.
int escapes(const FlowOde& ode, const std::vector<Interval>& box, const FlowSettings& st, const Field& f, int samples) {
  const FlowResult r = integrate_flow(ode, box_models(box), st, static_cast<std::uint32_t>(box.size()));
  REQUIRE(r.ok);
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int bad = 0;
  const std::size_t n = box.size();
  for (int k = 0; k < samples; ++k) {
    std::vector<double> s(n + 1, 0.0);
    for (std::size_t i = 0; i < n; ++i) s[i] = k < (1 << n) ? ((k >> i) & 1 ? 1.0 : -1.0) : u(gen);
    std::vector<long double> x(n);
    for (std::size_t i = 0; i < n; ++i) x[i] = static_cast<long double>(box[i].mid()) + static_cast<long double>(box[i].width() / 2) * s[i];
    long double t = 0;
    for (std::size_t seg = 0; seg < r.times.size(); ++seg) {
      x = rk4(f, x, static_cast<long double>(r.times[seg]) - t, 200);
      t = r.times[seg];
      for (std::size_t i = 0; i < n; ++i) {
        const Interval b = r.segments[seg][i];
        if (!(b.lo() - 1e-13 <= x[i] && x[i] <= b.hi() + 1e-13)) ++bad;
      }
    }
    for (std::size_t i = 0; i < n; ++i) {
      TaylorModel at = r.end[i];
      at.drop_symbols_from(static_cast<std::uint32_t>(n));  // the remainder symbols over [-1, 1]
      const Interval e = at.eval(s);
      if (!(e.lo() - 1e-13 <= x[i] && x[i] <= e.hi() + 1e-13)) ++bad;
      if (!(r.end_box[i].lo() - 1e-13 <= x[i] && x[i] <= r.end_box[i].hi() + 1e-13)) ++bad;
    }
  }
  return bad;
}
}  // namespace

TEST_CASE("integrate: the antiderivative in the time symbol from t = 0") {
  // t = w (1 + s) with w = 0.5: the integral of 1 is t, of 2t is t^2.
  TaylorModel one(Interval(1.0));
  one.integrate(0, Interval(0.5), 4);
  for (double s : {-1.0, 0.0, 0.3, 1.0}) CHECK(one.eval({s}).contains(0.5 * (1 + s)));
  TaylorModel two_t = TaylorModel::symbol(0, 1.0, 1.0);  // 2t = 1 + s
  two_t.integrate(0, Interval(0.5), 4);
  for (double s : {-1.0, -0.5, 0.75, 1.0}) CHECK(two_t.eval({s}).contains(0.25 * (1 + s) * (1 + s)));
  // a remainder I integrates to [0, 2w] I
  TaylorModel r(Interval(-1.0, 1.0));
  r.integrate(0, Interval(0.5), 4);
  CHECK(r.range().contains(Interval(-1.0, 1.0)));
}

TEST_CASE("integrate: a symbol only in higher terms (no linear part of its own) gets one") {
  // f = s0 s3 with no linear coefficients at all: its integral has a term s3 alone.
  const TaylorModel f = multiply(TaylorModel::symbol(0, 0.0, 1.0), TaylorModel::symbol(3, 0.0, 1.0), 4);
  REQUIRE(f.linear().size() < 4);
  TaylorModel F = f;
  F.integrate(0, Interval(0.5), 4);
  for (double s0 : {-1.0, 0.0, 0.5, 1.0})
    for (double s3 : {-1.0, 0.25, 1.0}) {
      const double w = 0.5, t = w * (1.0 + s0);  // the integral of (u / w - 1) s3 over [0, t]
      const double exact = s3 * (t * t / (2.0 * w) - t);
      const Interval e = F.eval({s0, 0.0, 0.0, s3});
      CHECK(Interval(e.lo() - 1e-14, e.hi() + 1e-14).contains(exact));
    }
}

TEST_CASE("integrate: terms over a linear symbol go up to linear_order only, the rest into the remainder") {
  // Over s0 (time, full), s1 (a set symbol), s2 (kept linear): the integral of
  // f = 1 + s1 + s2 + s0 s2 + s0^2 s2 (+ s0^3 s2 at order 5) at sampled points.
  TaylorModel f(Interval(1.0));
  f += TaylorModel::symbol(1, 0.0, 1.0);
  TaylorModel s2 = TaylorModel::symbol(2, 0.0, 1.0), s0 = TaylorModel::symbol(0, 0.0, 1.0);
  f += s2;
  TaylorModel p = s2;
  for (int k = 1; k <= 3; ++k) {
    TaylorModel q;
    multiply_into(p, s0, 6, q);
    p = q;
    f += p;
  }
  for (int linear_order : {2, 3, 6}) {
    TaylorModel F = f;
    {
      const LinearSymbols scope(2, 0);  // after f is made: its products keep s0^k s2 at full order
      F.integrate(0, Interval(0.5), 6, linear_order);
    }
    CHECK(f.high().size() == 3);
    for (const auto& [m, c] : F.high())
      if (m.power_of(2) > 0) CHECK(m.degree <= linear_order);
    for (double s0v : {-1.0, -0.3, 0.5, 1.0})
      for (double s1v : {-1.0, 0.2, 1.0})
        for (double s2v : {-1.0, 0.7, 1.0}) {
          // t = 0.5 (1 + s0); the integral over [0, t] of 1 + s1 + s2 (1 + u + u^2 + u^3) with u = 2 tau - 1
          const int n = 200;
          const double t = 0.5 * (1.0 + s0v);
          double sum = 0.0;
          for (int i = 0; i <= n; ++i) {
            const double tau = t * i / n, u = 2.0 * tau - 1.0, wgt = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
            sum += wgt * (1.0 + s1v + s2v * (1.0 + u + u * u + u * u * u));
          }
          const double exact = sum * t / (3.0 * n);
          const Interval e = F.eval({s0v, s1v, s2v});
          CHECK(Interval(e.lo() - 1e-12, e.hi() + 1e-12).contains(exact));
        }
  }
}

TEST_CASE("flow: x' = -x encloses x0 e^-t, tightly") {
  const FlowOde ode = ode_of({"x"}, {"-x"});
  FlowSettings st;
  st.duration = Interval(1.0);
  st.step = 0.1;
  st.order = 6;
  const FlowResult r = integrate_flow(ode, box_models({Interval(0.9, 1.1)}), st, 1);
  REQUIRE(r.ok);
  TaylorModel end = r.end[0];
  end.drop_symbols_from(1);  // the remainder symbols over [-1, 1]
  for (double s : {-1.0, -0.5, 0.0, 0.5, 1.0}) CHECK(end.eval({s}).contains(std::exp(-1.0) * (1.0 + 0.1 * s)));
  CHECK(r.end[0].range().width() < 0.2 * std::exp(-1.0) * (1 + 1e-6));
  CHECK(r.times.size() == 10);
  CHECK(r.hull[0].contains(Interval(std::exp(-1.0) * 0.9, 1.1)));
}

TEST_CASE("flow: the real duration is the written one, not its double") {
  const FlowOde ode = ode_of({"x"}, {"1"});
  FlowSettings st;
  st.duration = decimal_enclosure("0.1");  // no double: the end encloses x0 + 0.1 exactly
  st.step = 0.03;
  const FlowResult r = integrate_flow(ode, box_models({Interval(0.0)}), st, 1);
  REQUIRE(r.ok);
  CHECK(r.end[0].range().contains(st.duration));
}

TEST_CASE("flow: sampled solutions of nonlinear ODEs stay in every segment and the end set") {
  struct Case {
    const char* name;
    std::vector<std::string> vars, rhs;
    std::vector<Interval> box;
    double duration, step;
    int order;
    Field f;
  };
  const std::vector<Case> cases = {
      {"harmonic", {"x", "y"}, {"y", "-x"}, {Interval(0.9, 1.1), Interval(-0.1, 0.1)}, 3.0, 0.1, 6,
       [](const std::vector<long double>& x) { return std::vector<long double>{x[1], -x[0]}; }},
      {"van der pol", {"x", "y"}, {"y", "(1 - x^2) * y - x"}, {Interval(1.25, 1.55), Interval(2.35, 2.45)}, 1.0, 0.02, 5,
       [](const std::vector<long double>& x) { return std::vector<long double>{x[1], (1 - x[0] * x[0]) * x[1] - x[0]}; }},
      {"brusselator", {"x", "y"}, {"1 + x^2 * y - 2.5 * x", "1.5 * x - x^2 * y"}, {Interval(0.8, 1.0), Interval(0.0, 0.2)}, 1.0, 0.02, 5,
       [](const std::vector<long double>& x) { return std::vector<long double>{1 + x[0] * x[0] * x[1] - 2.5L * x[0], 1.5L * x[0] - x[0] * x[0] * x[1]}; }},
      {"lotka-volterra", {"x", "y"}, {"1.5 * x - x * y", "-3 * y + x * y"}, {Interval(4.8, 5.2), Interval(1.8, 2.2)}, 1.0, 0.01, 5,
       [](const std::vector<long double>& x) { return std::vector<long double>{1.5L * x[0] - x[0] * x[1], -3 * x[1] + x[0] * x[1]}; }},
      {"pendulum", {"x", "y"}, {"y", "-sin(x)"}, {Interval(0.9, 1.1), Interval(-0.1, 0.1)}, 2.0, 0.05, 5,
       [](const std::vector<long double>& x) { return std::vector<long double>{x[1], -std::sin(x[0])}; }},
      {"stiff-ish", {"x", "t"}, {"-50 * (x - cos(t))", "1"}, {Interval(0.9, 1.1), Interval(0.0)}, 0.5, 0.01, 5,
       [](const std::vector<long double>& x) { return std::vector<long double>{-50 * (x[0] - std::cos(x[1])), 1}; }},
  };
  for (const Case& c : cases)
    for (bool precondition : {false, true}) {
      CAPTURE(c.name);
      CAPTURE(precondition);
      FlowSettings st;
      st.duration = Interval(c.duration);
      st.step = c.step;
      st.order = c.order;
      st.precondition = precondition;
      CHECK(escapes(ode_of(c.vars, c.rhs), c.box, st, c.f, 200) == 0);
    }
}

TEST_CASE("flow: remainder symbols keep long horizons tight (the wrapping effect)") {
  // Van der Pol from a small box over 7 s: as intervals the remainders grow with the flow's
  // rotation; as linear symbols they are carried through it.
  const FlowOde ode = ode_of({"x", "y"}, {"y", "(1 - x^2) * y - x"});
  FlowSettings st;
  st.duration = Interval(7.0);
  st.step = 0.02;
  st.order = 5;
  const std::vector<TaylorModel> x0 = box_models({Interval(1.4, 1.41), Interval(2.4, 2.41)});
  const FlowResult with = integrate_flow(ode, x0, st, 2);
  st.remainder_symbols = false;
  const FlowResult without = integrate_flow(ode, x0, st, 2);
  REQUIRE(with.ok);
  REQUIRE(without.ok);
  CHECK(with.new_symbols > 0);
  CHECK(without.new_symbols == 0);
  for (std::size_t i = 0; i < 2; ++i) CHECK(with.end[i].range().width() < 0.1 * without.end[i].range().width());
  // the remainder symbols are numbered from the first free symbol on, the time symbol gone
  CHECK(with.end[0].symbol_span() <= 2 + with.new_symbols);
}

TEST_CASE("flow: a finite-time blow-up is flow_not_validated, never a bounded answer") {
  const FlowOde ode = ode_of({"x"}, {"x^2"});  // x = 10 / (1 - 10 t): unbounded at t = 0.1
  FlowSettings st;
  st.duration = Interval(1.0);
  st.step = 0.05;
  st.order = 4;
  st.max_halvings = 6;
  const FlowResult r = integrate_flow(ode, box_models({Interval(10.0)}), st, 1);
  CHECK_FALSE(r.ok);
  CHECK(r.error.find("no remainder validated") != std::string::npos);
  if (!r.times.empty()) CHECK(r.times.back() < 0.1);
}

namespace {
FlowSettings adaptive(double duration, double tolerance, int order) {
  FlowSettings st;
  st.duration = Interval(duration);
  st.step = 0.1;
  st.adaptive = true;
  st.tolerance = tolerance;
  st.order = order;
  return st;
}
}  // namespace

TEST_CASE("flow: adaptive steps keep each remainder within the tolerance") {
  const FlowOde ode = ode_of({"x", "y"}, {"y", "(1 - x^2) * y - x"});
  FlowSettings st = adaptive(1.0, 1e-7, 5);
  const FlowResult r = integrate_flow(ode, box_models({Interval(1.4, 1.41), Interval(2.4, 2.41)}), st, 2);
  REQUIRE(r.ok);
  CHECK(r.times.back() == 1.0);
  for (std::size_t i = 0; i < 2; ++i) {
    TaylorModel e = r.end[i];
    e.drop_symbols_from(2);  // the remainders, carried as symbols
    CHECK(e.remainder().width() < 1e-7 * static_cast<double>(r.times.size()) * 4);
  }
  // steps in [min_step, max_step]: never longer than max_step, never halved below min_step (there
  // a validated step is taken although its remainder is over the tolerance)
  st.min_step = 0.05;
  st.max_step = 0.1;
  st.tolerance = 1e-12;
  const FlowResult b = integrate_flow(ode, box_models({Interval(1.4, 1.41), Interval(2.4, 2.41)}), st, 2);
  REQUIRE(b.ok);
  CHECK(b.times.back() == 1.0);
  double t = 0.0;
  for (double e : b.times) {
    CHECK(e - t <= 0.1 + 1e-15);
    CHECK(e - t >= 0.05 - 1e-15);
    t = e;
  }
}

TEST_CASE("flow: adaptive steps on Flow*'s Van der Pol halve only while halving pays; preconditioned ones are long and tight") {
  // A wide box at order 4. Without preconditioning, from t = 6 on the remainder is the set's own
  // truncation, over the tolerance at any step; halving on regardless sat at the floor (1810
  // steps); the whole step is taken instead. From the set's box (preconditioned) each step's
  // remainder is the flow's own truncation, so the steps grow to the longest the tolerance allows,
  // and the set's polynomial is truncated once a step (in the composition), not in every product.
  const FlowOde ode = ode_of({"x", "y"}, {"y", "(1 - x^2) * y - x"});
  FlowSettings st = adaptive(10.0, 1e-4, 4);
  st.min_step = 0.002;
  st.max_step = 0.1;
  const std::vector<Interval> box = {Interval(1.1, 1.4), Interval(2.35, 2.45)};
  const Field f = [](const std::vector<long double>& x) { return std::vector<long double>{x[1], (1 - x[0] * x[0]) * x[1] - x[0]}; };
  const FlowResult plain = integrate_flow(ode, box_models(box), st, 2);
  REQUIRE(plain.ok);
  CHECK(plain.times.size() < 900);
  CHECK(escapes(ode, box, st, f, 12) == 0);
  st.precondition = true;
  const FlowResult r = integrate_flow(ode, box_models(box), st, 2);
  REQUIRE(r.ok);
  CHECK(r.times.size() < 250);  // plain: 670
  for (std::size_t i = 0; i < 2; ++i) CHECK(r.end[i].range().width() < 0.8 * plain.end[i].range().width());
  CHECK(r.end[0].symbol_span() <= 2 + r.new_symbols);  // the box symbols composed away, the rest renumbered
  CHECK(escapes(ode, box, st, f, 40) == 0);
}

TEST_CASE("flow tape: which ODEs it takes") {
  const std::vector<std::string> vars = {"x", "y", "u"};
  const auto takes = [&](const std::vector<std::string>& rhs) {
    FlowOde o = ode_of(vars, rhs);  // x, y integrated; u held
    return flow_detail::RemainderTape::supports(o, vars.size());
  };
  CHECK(takes({"y", "(1 - x^2) * y - x"}));
  CHECK(takes({"x * sin(u) + y / 2", "x / (u + 3) - y^3"}));  // compositions of held values only
  CHECK(takes({"cos(u)", "-y"}));
  CHECK_FALSE(takes({"y", "-sin(x)"}));  // its expansion centre moves with the remainder
  CHECK_FALSE(takes({"u / x", "y"}));
  CHECK_FALSE(takes({"x^-2", "y"}));
}

namespace {
// x' = -x u + y, y' = x^2 u / 2 - y with u = 1 + 0.5 s_2 held: u's symbol linear (as the engine
// keeps a step's noise), so the tape carries it as a dense row; a wide box, so that every term
// of the products' bounds matters.
struct HeldNoise {
  FlowOde ode = ode_of({"x", "y", "u"}, {"-x * u + y", "x^2 * u / 2 - y"});
  std::vector<TaylorModel> values = {TaylorModel::symbol(0, 1.0, 0.2), TaylorModel::symbol(1, 0.5, 0.2), TaylorModel::symbol(2, 1.0, 0.5)};
  int order = 5;
  double step = 0.05;
  bool remainder_symbols = true;
  bool precondition = false;
  HeldNoise() = default;
  HeldNoise(int o, double h) : order(o), step(h) {}
  FlowResult run(bool tape) const {
    FlowOde o = ode;
    o.variables = {0, 1};
    FlowSettings st;
    st.duration = Interval(1.0);
    st.step = step;
    st.order = order;
    st.tape = tape;
    st.remainder_symbols = remainder_symbols;
    st.precondition = precondition;
    const LinearSymbols linear(2, 3);  // as the engine: u's symbol and the remainder symbols linear, time (3) full
    return integrate_flow(o, values, st, 3);
  }
};
}  // namespace

TEST_CASE("flow tape: at low order and long steps, within 1.5 % below and 10 % above every pass in full") {
  // No linear symbols (u a number, no remainder symbols): what differs is the tape's last pass,
  // whose ops move by the degree-order terms with bounds of their own; a bound left out makes the
  // tape narrower than the full evaluation (3-17 % here), a loose one wider.
  for (int order : {2, 3, 4})
    for (double step : {0.1, 0.25}) {
      CAPTURE(order);
      CAPTURE(step);
      HeldNoise h(order, step);
      h.values[2] = TaylorModel(Interval(1.0));
      h.remainder_symbols = false;
      const FlowResult t = h.run(true), f = h.run(false);
      REQUIRE(t.ok);
      REQUIRE(f.ok);
      for (std::size_t i = 0; i < 2; ++i) {
        CHECK(t.end[i].range().width() >= 0.985 * f.end[i].range().width());
        CHECK(t.end[i].range().width() <= 1.1 * f.end[i].range().width());
      }
    }
}

namespace {
// Sampled solutions (corners and random points of the box and of u's interval) outside the
// segments at their ends or outside the end models.
int held_noise_escapes(const HeldNoise& h) {
  const FlowResult r = h.run(true);
  REQUIRE(r.ok);
  std::mt19937 gen(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  int bad = 0;
  for (int k = 0; k < 300; ++k) {
    std::vector<double> s(3);
    for (std::size_t i = 0; i < 3; ++i) s[i] = k < 8 ? ((k >> i) & 1 ? 1.0 : -1.0) : U(gen);
    const long double u = 1.0L + 0.5L * s[2];
    const Field f = [u](const std::vector<long double>& x) { return std::vector<long double>{-x[0] * u + x[1], x[0] * x[0] * u / 2 - x[1]}; };
    std::vector<long double> x = {1.0L + 0.2L * s[0], 0.5L + 0.2L * s[1]};
    long double t = 0;
    for (std::size_t seg = 0; seg < r.times.size(); ++seg) {
      x = rk4(f, x, static_cast<long double>(r.times[seg]) - t, 100);
      t = r.times[seg];
      for (std::size_t i = 0; i < 2; ++i)
        if (!(r.segments[seg][i].lo() - 1e-13 <= x[i] && x[i] <= r.segments[seg][i].hi() + 1e-13)) ++bad;
    }
    for (std::size_t i = 0; i < 2; ++i) {
      TaylorModel at = r.end[i];
      at.drop_symbols_from(3);  // the remainder symbols over [-1, 1]
      const Interval e = at.eval(s);
      if (!(e.lo() - 1e-13 <= x[i] && x[i] <= e.hi() + 1e-13)) ++bad;
    }
  }
  return bad;
}
}  // namespace

TEST_CASE("flow tape: sampled solutions with held noise stay in every segment and the end set") {
  for (int order : {2, 3, 4, 5})
    for (double step : {0.05, 0.25})
      for (bool precondition : {false, true}) {
        CAPTURE(order);
        CAPTURE(step);
        CAPTURE(precondition);
        HeldNoise h(order, step);
        h.precondition = precondition;
        CHECK(held_noise_escapes(h) == 0);
      }
}

TEST_CASE("flow tape: the same sets as every Picard pass in full") {
  const HeldNoise h;
  const FlowResult tape = h.run(true), full = h.run(false);
  REQUIRE(tape.ok);
  REQUIRE(full.ok);
  REQUIRE(tape.times == full.times);
  for (std::size_t i = 0; i < 2; ++i) {
    CHECK(tape.end[i].range().width() <= full.end[i].range().width() * (1 + 1e-6));
    CHECK(tape.end[i].range().width() >= full.end[i].range().width() * (1 - 1e-3));
    CHECK(tape.hull[i].width() <= full.hull[i].width() * (1 + 1e-6));
  }
  // a held value with no noise and a wide interval remainder takes the scaling path
  HeldNoise c;
  c.values[2] = TaylorModel(Interval(0.5, 1.5));
  const FlowResult ct = c.run(true), cf = c.run(false);
  REQUIRE(ct.ok);
  REQUIRE(cf.ok);
  for (std::size_t i = 0; i < 2; ++i) CHECK(ct.end[i].range().width() <= cf.end[i].range().width() * (1 + 1e-6));
}

#include <nlohmann/json.hpp>

#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"

namespace {
std::string flow_problem(const std::string& update, const std::string& property, const std::string& options = "{}") {
  return R"({"format": "sdcp-problem/1", "variables": ["x", "u"], "initial": {"mode": "m", "box": {"x": [1, 1.1], "u": [0, 0]}},
    "steps": 5, "modes": {"m": {"update": )" + update + R"(}}, "property": )" + property + R"(, "options": )" + options + "}";
}
}  // namespace

TEST_CASE("flow item: a sampled-data loop with the control held over the period") {
  // u = -x, then x' = u over 0.1: x(k+1) = 0.9 x(k) exactly.
  const std::string update = R"([{"assign": "u", "expr": "-x"}, {"flow": {"odes": {"x": "u", "u": "0"}, "duration": 0.1, "step": 0.05, "order": 3}}])";
  for (const char* options : {R"({"model": "tight"})", R"({"model": "verisig"})"}) {
    CAPTURE(options);
    const nlohmann::json r = nlohmann::json::parse(verify_json(flow_problem(update, R"({"kind": "stay", "box": {"x": [0.5, 1.2]}})", options), ".", 1));
    REQUIRE(r["status"] == "ok");
    CHECK(r["verdict"] == "proved");
    const auto& last = r["steps"][5];
    CHECK(last["hull"][0][0].get<double>() <= std::pow(0.9, 5) * 1.0);
    CHECK(last["hull"][0][1].get<double>() >= std::pow(0.9, 5) * 1.1);
    CHECK(last["hull"][0][1].get<double>() - last["hull"][0][0].get<double>() < 0.1 * std::pow(0.9, 5) * 1.01);
    // the flowpipe of the step into sample 1 reaches from x(0) to x(1)
    CHECK(last["flowpipe"][0][1].get<double>() >= std::pow(0.9, 4) * 1.1);
    CHECK(r["steps"][0]["flowpipe"].is_null());
    // per subset and per branch too: the same box here (one subset, one branch)
    const auto& sub = r["subsets"][0]["steps"][5];
    CHECK(sub["flowpipe"] == last["flowpipe"]);
    CHECK(sub["branches"][0]["flowpipe"] == last["flowpipe"]);
    CHECK(r["subsets"][0]["steps"][0]["branches"][0]["flowpipe"].is_null());
  }
}

TEST_CASE("flow item: a stay property holds over the flowpipe, not only at the samples") {
  // x' = 1 over 1, then x = x - 1: every sample is in [1, 1.1], the flow reaches 2.1 in between.
  const std::string update = R"([{"flow": {"odes": {"x": "1"}, "duration": 1, "step": 0.25}}, {"assign": "x", "expr": "x - 1"}])";
  const std::string box = R"("box": {"x": [0.9, 1.2]})";
  auto verdict = [&](const std::string& property) { return nlohmann::json::parse(verify_json(flow_problem(update, property), ".", 1))["verdict"]; };
  CHECK(verdict("{\"kind\": \"stay\", " + box + "}") == "unknown");  // default: over the flowpipe
  CHECK(verdict("{\"kind\": \"stay\", " + box + ", \"over\": \"flowpipe\"}") == "unknown");
  CHECK(verdict("{\"kind\": \"stay\", " + box + ", \"over\": \"samples\"}") == "proved");
}

TEST_CASE("flow item: hostile settings are one clear error; a blow-up is flow_not_validated") {
  auto error = [](const std::string& flow) {
    try {
      parse_problem(flow_problem("[{\"flow\": " + flow + "}]", "{\"kind\": \"stay\", \"box\": {\"x\": [0, 9]}}"), ".");
    } catch (const ProblemError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0, "step": 0.1})").find("duration: must be > 0") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": -1, "step": 0.1})").find("must be > 0") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": 0.5})").find("longer than the duration") != std::string::npos);
  CHECK(error(R"({"odes": {"y": "1"}, "duration": 0.1, "step": 0.05})").find("not a state variable") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "[0, 1]"}, "duration": 0.1, "step": 0.05})").find("no interval constants") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": "adaptive"})").find("tolerance") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": "adaptive", "tolerance": 1e-6, "max_step": 0.2})").find("max_step") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": "adaptive", "tolerance": 1e-6, "max_step": 0.01, "min_step": 0.02})").find("min_step") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": "adaptive", "tolerance": 1e-6, "min_step": 0})").find("min_step") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": 0.05, "min_step": 0.01})").find("adaptive") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": 0.05, "order": 9})").find("order") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": 0.05, "order": 1})").find("must be in [2, 8]") != std::string::npos);
  CHECK(error(R"({"odes": {"x": "1"}, "duration": 0.1, "step": 0.05, "precondition": 1})").find("precondition: must be true or false") != std::string::npos);
  const std::string blowup = R"([{"flow": {"odes": {"x": "x^2"}, "duration": 1, "step": 0.05, "max_halvings": 5}}])";
  std::string text = flow_problem(blowup, R"({"kind": "stay", "box": {"x": [0, 1e9]}})");
  text.replace(text.find("[1, 1.1]"), 8, "[10, 10]");
  const nlohmann::json r = nlohmann::json::parse(verify_json(text, ".", 1));
  CHECK(r["status"] == "flow_not_validated");
  CHECK(r["verdict"] == "unknown");
}

TEST_CASE("properties: time windows, avoid, half-spaces, reach at a time") {
  // u = -x held, x' = u over 0.1: x(k) = 0.9^k x(0), x(0) in [1, 1.1]; times k 0.1.
  const std::string update = R"([{"assign": "u", "expr": "-x"}, {"flow": {"odes": {"x": "u", "u": "0"}, "duration": 0.1, "step": 0.05, "order": 3}}])";
  auto verdict = [&](const std::string& property) {
    return nlohmann::json::parse(verify_json(flow_problem(update, property), ".", 1))["verdict"].get<std::string>();
  };
  // x(0.3..0.5) in [0.59, 0.81]: in [0.55, 0.85] from 0.3 on, not from the start
  // from 0.3 = 3 periods exactly: the flowpipe into sample 3 meets the window only at sample 3
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.85]}, "from": 0.3, "to": 0.5})") == "proved");
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.85]}, "from": 0.29, "to": 0.5})") == "unknown");  // that flowpipe starts at 0.81 * 1.1
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.85]}, "from": 0.30000000000000001, "to": 0.5})") == "unknown");  // not 3 periods as reals
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.85]}, "from": 0.3, "to": 0.5, "over": "samples"})") == "proved");
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.9]}, "from": 0.3, "to": 0.5})") == "proved");
  CHECK(verdict(R"({"kind": "stay", "box": {"x": [0.55, 0.85]}})") == "unknown");
  // avoid: x never meets [1.2, 2]; it does meet [1.05, 2] (at t = 0)
  CHECK(verdict(R"({"kind": "avoid", "box": {"x": [1.2, 2]}})") == "proved");
  CHECK(verdict(R"({"kind": "avoid", "box": {"x": [1.05, 2]}})") == "unknown");
  CHECK(verdict(R"({"kind": "avoid", "box": {"x": [1.05, 2]}, "from": 0.2})") == "proved");
  // half-spaces (sum c x <= rhs): x <= 1.11 always (x(0) <= 1.1), x <= 1 not
  CHECK(verdict(R"({"kind": "stay", "halfspace": {"coeffs": {"x": 1}, "rhs": 1.11}})") == "proved");
  CHECK(verdict(R"({"kind": "stay", "halfspace": {"coeffs": {"x": 1}, "rhs": 1.0}})") == "unknown");
  CHECK(verdict(R"({"kind": "avoid", "halfspace": {"coeffs": {"x": -1}, "rhs": -1.2}})") == "proved");  // x >= 1.2 never
  // reach at a time: x(0.5) in [0.59, 0.65]; between samples the flowpipe is used
  CHECK(verdict(R"({"kind": "reach", "box": {"x": [0.59, 0.65]}, "at": 0.5})") == "proved");
  CHECK(verdict(R"({"kind": "reach", "box": {"x": [0.59, 0.62]}, "at": 0.5})") == "unknown");
  CHECK(verdict(R"({"kind": "reach", "box": {"x": [0.5, 0.75]}, "at": 0.45})") == "proved");
  CHECK_THROWS_WITH_AS(parse_problem(flow_problem(update, R"({"kind": "reach", "box": {"x": [0, 1]}, "at": 0.7})"), "."),
                       doctest::Contains("after the last step"), ProblemError);
  CHECK_THROWS_WITH_AS(parse_problem(flow_problem(update, R"({"kind": "stay", "box": {"x": [0, 1]}, "from": 0.5, "to": 0.2})"), "."),
                       doctest::Contains("from <= to"), ProblemError);
  CHECK_THROWS_AS(parse_problem(flow_problem(update, R"({"kind": "avoid"})"), "."), ProblemError);
}

TEST_CASE("properties: a window that starts or ends at a sample skips the flowpipe that only touches it, when the sample is the flow's end") {
  auto verdict = [&](const std::string& update, const std::string& property) {
    return nlohmann::json::parse(verify_json(flow_problem(update, property), ".", 1))["verdict"].get<std::string>();
  };
  // x' = 1: x(t) = x0 + t, x0 in [1, 1.1]; for t >= 1, x >= 2
  const std::string grow = R"([{"flow": {"odes": {"x": "1"}, "duration": 1, "step": 0.5}}])";
  CHECK(verdict(grow, R"({"kind": "stay", "box": {"x": [1.5, 10]}, "from": 1})") == "proved");
  CHECK(verdict(grow, R"({"kind": "stay", "box": {"x": [1.5, 10]}, "from": 0.99})") == "unknown");
  CHECK(verdict(grow, R"({"kind": "stay", "box": {"x": [0.5, 2.2]}, "to": 1})") == "proved");  // not the flowpipe of [1, 2]
  CHECK(verdict(grow, R"({"kind": "stay", "box": {"x": [0.5, 2.2]}, "to": 1.01})") == "unknown");
  // x' = 0, then x = x + 1 after the flow: at t = 1 the flow ends at x0 (then the jump), so the
  // sample (x0 + 1) is not the flow's end and the flowpipe into it stays checked
  const std::string jump_after = R"([{"flow": {"odes": {"x": "0"}, "duration": 1, "step": 0.5}}, {"assign": "x", "expr": "x + 1"}])";
  CHECK(verdict(jump_after, R"({"kind": "stay", "box": {"x": [1.5, 10]}, "from": 1})") == "unknown");
  CHECK(verdict(jump_after, R"({"kind": "stay", "box": {"x": [1.5, 10]}, "from": 1, "over": "samples"})") == "proved");
  // a jump before the flow: the flow's start is not the sample, the flowpipe after `to` stays
  const std::string jump_before = R"([{"assign": "x", "expr": "x + 1"}, {"flow": {"odes": {"x": "0"}, "duration": 1, "step": 0.5}}])";
  CHECK(verdict(jump_before, R"({"kind": "stay", "box": {"x": [0.5, 2.15]}, "to": 1})") == "unknown");
  CHECK(verdict(jump_before, R"({"kind": "stay", "box": {"x": [0.5, 2.15]}, "to": 1, "over": "samples"})") == "proved");
}

TEST_CASE("properties: a time is a sampling instant only when it is exactly k periods, as reals") {
  CHECK(Decimal::read("0.1")->times(5) == *Decimal::read("0.5"));
  CHECK(Decimal::read("0.2")->times(50) == *Decimal::read("10"));
  CHECK(!(Decimal::read("0.1")->times(3) == *Decimal::read("0.30000000000000004")));
  CHECK(Decimal::read("-1.25")->times(8) == *Decimal::read("-1e1"));
  const std::string update = R"([{"assign": "u", "expr": "-x"}, {"flow": {"odes": {"x": "u", "u": "0"}, "duration": 0.1, "step": 0.05, "order": 3}}])";
  auto prop = [&](const std::string& property) { return parse_problem(flow_problem(update, property), ".").property; };
  const Property exact = prop(R"({"kind": "reach", "box": {"x": [0.5, 0.75]}, "at": 0.5})");
  REQUIRE(exact.at_sample);
  CHECK(*exact.at_sample == 5);
  // 0.4999999999 is no sampling instant: the flowpipes on both sides of sample 5 (only 5 here: the
  // last); 0.5000000001 is after the horizon
  const Property near = prop(R"({"kind": "reach", "box": {"x": [0.5, 0.75]}, "at": 0.4999999999})");
  CHECK(!near.at_sample);
  CHECK(near.at_flowpipes == std::vector<std::size_t>{5});
  CHECK_THROWS_WITH_AS(prop(R"({"kind": "reach", "box": {"x": [0.5, 0.75]}, "at": 0.5000000001})"), doctest::Contains("after the last step"), ProblemError);
  const Property near3 = prop(R"({"kind": "reach", "box": {"x": [0.5, 0.95]}, "at": 0.30000000000000004})");
  CHECK(!near3.at_sample);
  CHECK(near3.at_flowpipes == std::vector<std::size_t>{3, 4});
  // two flow items whose durations are two reals with one nearest double have no common period
  const std::string two = R"([{"assign": "u", "expr": "-x"}, {"flow": {"odes": {"x": "u"}, "duration": 0.1, "step": 0.05}},
                              {"flow": {"odes": {"x": "u"}, "duration": 0.10000000000000000001, "step": 0.05}}])";
  CHECK_THROWS_WITH_AS(parse_problem(flow_problem(two, R"({"kind": "reach", "box": {"x": [0, 2]}, "at": 0.5})"), "."),
                       doctest::Contains("one control period"), ProblemError);
}
