// Networks with several outputs: net[k](...) and an assignment of every output from one call.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>
#include <random>
#include <string>

#include "sdcp/network.hpp"
#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"
#include "random_network.hpp"

using namespace sdcp;
using nlohmann::json;

namespace {

// 2 inputs -> 3 tanh -> 3 tanh -> 3 outputs (linear), random weights.
Network three_outputs(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  return sdcp::testing::random_network(rng, {Activation::tanh, Activation::tanh, Activation::linear}, 3, 3);
}

// x, v under the three controls; `control` is the list of items that computes u0, u1, u2.
json problem(const Network& net, const json& control, const std::string& model, const std::string& merge) {
  json layers = json::array();
  for (const Layer& L : net.layers()) layers.push_back({{"weights", L.weights}, {"biases", L.biases}, {"activation", name_of(L.activation)}});
  json update = control;
  update.push_back({{"assign", "x"}, {"expr", "x + 0.05*v + 0.02*u2"}});
  update.push_back({{"assign", "v"}, {"expr", "v + 0.02*u0 - 0.02*u1*x"}});
  update.push_back({{"jump", {{"guard", "v > 1"}, {"reset", {{"v", "1"}}}}}});
  return {{"format", "sdcp-problem/1"}, {"variables", {"x", "v"}}, {"locals", {"y", "u0", "u1", "u2"}},
          {"initial", {{"mode", "run"}, {"box", {{"x", {-0.2, 0.2}}, {"v", {0.0, 0.1}}}}}},
          {"steps", 12}, {"networks", {{"h", {{"layers", layers}}}}},
          {"modes", {{"run", {{"update", update}}}}},
          {"options", {{"model", model}, {"merge", merge}}}};
}

json all_at_once() {
  return json::array({{{"measure", "y"}, {"expr", "x"}, {"bound", {{"kind", "constant"}, {"eta", 0.01}}}},
                      {{"assign", {"u0", "u1", "u2"}}, {"expr", "h(y, v)"}}});
}

json one_by_one() {
  return json::array({{{"measure", "y"}, {"expr", "x"}, {"bound", {{"kind", "constant"}, {"eta", 0.01}}}},
                      {{"assign", "u0"}, {"expr", "h[0](y, v)"}},
                      {{"assign", "u1"}, {"expr", "h[1](y, v)"}},
                      {{"assign", "u2"}, {"expr", "h[ 2 ](y, v)"}}});
}

// Runs from extreme and uniform noise that leave the per-step hulls.
int escapes(const Network& net, const ReachResult& r, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int bad = 0;
  for (int t = 0; t < 400; ++t) {
    double x = -0.2 + 0.4 * u(rng), v = 0.1 * u(rng);
    if (t < 4) { x = t % 2 ? 0.2 : -0.2; v = t / 2 ? 0.1 : 0.0; }
    for (int k = 0; k < 12; ++k) {
      const double w = t % 3 == 0 ? (u(rng) < 0.5 ? -0.01 : 0.01) : 0.01 * (2 * u(rng) - 1);
      const std::vector<double> c = net.evaluate({x + w, v});
      const double x1 = x + 0.05 * v + 0.02 * c[2];
      v = std::fmin(1.0, v + 0.02 * c[0] - 0.02 * c[1] * x);
      x = x1;
      bool in = false;
      for (const BranchBox& b : r.subsets[0].steps[static_cast<std::size_t>(k + 1)])
        in = in || (b.box[0].lo() - 1e-12 <= x && x <= b.box[0].hi() + 1e-12 && b.box[1].lo() - 1e-12 <= v && v <= b.box[1].hi() + 1e-12);
      if (!in) { ++bad; break; }
    }
  }
  return bad;
}

std::string error_of(const json& p) {
  try {
    parse_problem(p.dump(), ".");
  } catch (const ProblemError& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("several outputs: one call for all or one output each, sound by sampling in both models and every merge") {
  const Network net = three_outputs(2);
  for (const char* model : {"tight", "verisig"}) {
    for (const char* merge : {"none", "opp", "greedy", "join", "max"}) {
      const std::string setting = std::string(model) + "/" + merge;
      CAPTURE(setting);
      const ReachResult all = reach(parse_problem(problem(net, all_at_once(), model, merge).dump(), "."), 1);
      const ReachResult each = reach(parse_problem(problem(net, one_by_one(), model, merge).dump(), "."), 1);
      CAPTURE(all.subsets[0].error);
      CAPTURE(each.subsets[0].error);
      // the verisig model may give up on a random loop ("the set became unbounded": a refusal,
      // sound); the tight model must finish
      for (const ReachResult* r : {&all, &each}) {
        if (std::string(model) == "tight") REQUIRE(r->subsets[0].status == "ok");
        else if (r->subsets[0].status != "ok") CHECK(r->subsets[0].error.find("unbounded") != std::string::npos);
      }
      if (all.subsets[0].status == "ok") CHECK(escapes(net, all, 11) == 0);
      if (each.subsets[0].status == "ok") CHECK(escapes(net, each, 12) == 0);
    }
  }
}

TEST_CASE("several outputs: the interval evaluation of net[k] is that output") {
  const Network net = three_outputs(5);
  const Problem p = parse_problem(problem(net, one_by_one(), "tight", "none").dump(), ".");
  const std::vector<double> c = net.evaluate({0.1, 0.05});
  std::vector<Interval> vals = {Interval(0.1), Interval(0.05), Interval(0.1), Interval(0.0), Interval(0.0), Interval(0.0)};
  for (int k = 0; k < 3; ++k) {
    const Interval r = evaluate(p.modes[0].update[static_cast<std::size_t>(1 + k)].expr, vals, p.networks);
    CHECK(r.lo() <= c[static_cast<std::size_t>(k)]);
    CHECK(c[static_cast<std::size_t>(k)] <= r.hi());
    CHECK(r.width() < 1e-12);
  }
}

TEST_CASE("several outputs: what is refused, with the field named") {
  const Network net = three_outputs(7);
  auto with = [&](const json& control) { return error_of(problem(net, control, "tight", "none")); };
  auto item = [](const json& assign, const std::string& expr) {
    json c = all_at_once();
    c[1] = {{"assign", assign}, {"expr", expr}};
    return c;
  };
  CHECK(with(all_at_once()) == "no error");
  const std::string scalar = with(item("u0", "h(y, v)"));
  CHECK(scalar.find("problem.modes.run.update[1].expr") == 0);
  CHECK(scalar.find("has several outputs") != std::string::npos);
  CHECK(with(item("u0", "1 + h(y, v)")).find("has several outputs") != std::string::npos);
  CHECK(with(item({"u0", "u1", "u2"}, "2*h(y, v)")).find("has several outputs") != std::string::npos);
  CHECK(with(item({"u0", "u1", "u2"}, "h[0](y, v)")).find("one network call without an index") != std::string::npos);
  CHECK(with(item("u0", "h[3](y, v)")).find("out of range") != std::string::npos);
  CHECK(with(item("u0", "h[](y, v)")).find("output index") != std::string::npos);
  CHECK(with(item("u0", "h[1]")).find("expected '('") != std::string::npos);
  CHECK(with(item({"u0", "u1"}, "h(y, v)")).find("the network has 3 output(s)") != std::string::npos);
  CHECK(with(item({"u0", "u0", "u1"}, "h(y, v)")).find("twice") != std::string::npos);
  CHECK(with(item(json::array(), "h(y, v)")).find("at least one") != std::string::npos);
  CHECK(with(item({"u0", "u1", "zz"}, "h(y, v)")).find("unknown variable 'zz'") != std::string::npos);
  // an assignment reads its targets only after the call: u0 is not defined before
  CHECK(with(item({"u0", "u1", "u2"}, "h(u0, v)")).find("before it is assigned") != std::string::npos);
}
