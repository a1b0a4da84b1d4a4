// Networks, expressions, problem checking and the engine (jumps, regions, soundness by sampling).
#include <doctest/doctest.h>

#include <array>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>

#include "sdcp/expression.hpp"
#include "sdcp/network.hpp"
#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"
#include "random_network.hpp"

using namespace sdcp;
using nlohmann::json;
using sdcp::testing::random_network;

namespace {
// A small Mountain-Car-like problem with an inline network (no reference files needed).
json small_problem(const Network& net, const json& bound) {
  json layers = json::array();
  for (const Layer& L : net.layers()) layers.push_back({{"weights", L.weights}, {"biases", L.biases}, {"activation", name_of(L.activation)}});
  json update = json::array({
      {{"measure", "y"}, {"expr", "p"}, {"bound", bound}},
      {{"assign", "u"}, {"expr", "h(y, v)"}},
      {{"assign", "v"}, {"expr", "v + 0.0015*u - 0.0025*cos(3*p)"}},
      {{"jump", {{"guard", "v > 0.07"}, {"reset", {{"v", "0.07"}}}}}},
      {{"jump", {{"guard", "v < -0.07"}, {"reset", {{"v", "-0.07"}}}}}},
      {{"assign", "p"}, {"expr", "p + v"}},
      {{"jump", {{"guard", "p <= -1.2"}, {"reset", {{"p", "-1.2"}, {"v", "0"}}}}}},
      {{"jump", {{"guard", "p >= 0.45"}, {"target", "goal"}}}},
  });
  return {{"format", "sdcp-problem/1"}, {"variables", {"p", "v"}}, {"locals", {"y", "u"}},
          {"initial", {{"mode", "run"}, {"box", {{"p", {-0.5, -0.499}}, {"v", {0.0, 0.0}}}}}},
          {"steps", 40}, {"networks", {{"h", {{"layers", layers}}}}},
          {"modes", {{"run", {{"update", update}}}, {"goal", {{"update", json::array()}}}}}};
}

double eta_at(const json& bound, double p, double v, int k) {
  if (bound["kind"] == "time") return bound["eta"][static_cast<std::size_t>(k)].get<double>();
  if (bound["kind"] == "constant") return bound["eta"].get<double>();
  if (bound["kind"] == "partition") {  // over (p, v): lo < x <= hi, closed at the domain's floor
    const json& boxes = bound["boxes"];
    const double x[2] = {p, v};
    for (std::size_t b = 0; b < boxes.size(); ++b) {
      bool in = true;
      for (std::size_t a = 0; a < 2; ++a) {
        double floor = 1e300;
        for (const json& o : boxes) floor = std::fmin(floor, o[a][0].get<double>());
        const double lo = boxes[b][a][0].get<double>(), hi = boxes[b][a][1].get<double>();
        in = in && (x[a] > lo || (lo == floor && x[a] == lo)) && x[a] <= hi;
      }
      if (in) return bound["eta"][b].get<double>();
    }
    return 1e300;  // outside: the engine must have stopped
  }
  const auto edges = bound["edges"].get<std::vector<double>>();
  const auto eta = bound["eta"].get<std::vector<double>>();
  for (std::size_t i = 0; i + 1 < edges.size(); ++i) if (p <= edges[i + 1]) return eta[i];
  return eta.back();
}

// Samples trajectories with extreme and uniform noise; counts states outside the per-step hulls.
int escapes(const Network& net, const json& prob, const json& result, std::uint64_t seed, int n) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const json& bound = prob["modes"]["run"]["update"][0]["bound"];
  const auto box = prob["initial"]["box"]["p"].get<std::vector<double>>();
  int bad = 0;
  for (int t = 0; t < n; ++t) {
    double p = box[0] + (box[1] - box[0]) * u(rng), v = 0.0;
    bool goal = false;
    const int pattern = t % 3;
    const double sign = u(rng) < 0.5 ? -1.0 : 1.0;
    for (int k = 0; k < prob["steps"].get<int>(); ++k) {
      if (!goal) {
        const double e = eta_at(bound, p, v, k);
        const double w = pattern == 0 ? sign * e : pattern == 1 ? (u(rng) < 0.5 ? -e : e) : e * (2 * u(rng) - 1);
        const double uu = net.evaluate({p + w, v})[0];
        v = std::fmin(0.07, std::fmax(-0.07, v + 0.0015 * uu - 0.0025 * std::cos(3 * p)));
        p = p + v;
        if (p <= -1.2) { p = -1.2; v = 0.0; }
        goal = p >= 0.45;
      }
      const json& h = result["steps"][static_cast<std::size_t>(k + 1)]["hull"];
      const double tol = 1e-12;  // the sampler itself rounds
      if (p < h[0][0].get<double>() - tol || p > h[0][1].get<double>() + tol || v < h[1][0].get<double>() - tol ||
          v > h[1][1].get<double>() + tol) {
        ++bad;
        break;
      }
    }
  }
  return bad;
}
}  // namespace

TEST_CASE("network propagation on Taylor models encloses point evaluation") {
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    const Network net = random_network(rng);
    for (int order : {1, 3}) {
      std::vector<TaylorModel> in{TaylorModel::symbol(0, 0.2, 0.1), TaylorModel::symbol(1, -0.1, 0.05)};
      std::uint32_t next = 2;
      TMContext ctx;
      ctx.order = order;
      if (order == 1) ctx.new_symbol = [&next] { return next++; };
      const TaylorModel out = net.propagate(in, ctx).front();
      const Interval range = out.range();
      std::uniform_real_distribution<double> u(-1.0, 1.0);
      for (int k = 0; k < 50; ++k) {
        const double x0 = 0.2 + 0.1 * u(rng), x1 = -0.1 + 0.05 * u(rng);
        const Interval exact = net.propagate(std::vector<Interval>{Interval(x0), Interval(x1)}).front();
        CHECK(overlaps(exact, range));
        CHECK(std::fabs(net.evaluate({x0, x1})[0] - exact.mid()) < 1e-12);
      }
    }
  }
}

TEST_CASE("network over its inputs' directions: sound by sampling, the same enclosure as layer by layer") {
  // Inputs over many symbols (as in the tight model), with remainders: the projected propagation
  // (TMContext::project_inputs, network_order1.cpp) must enclose every point and match the plain
  // one up to rounding, with and without neuron symbols (tight / verisig), both slopes, and linear
  // hidden layers.
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::array<Activation, 3> nets[] = {{Activation::sigmoid, Activation::relu, Activation::tanh},
                                            {Activation::tanh, Activation::linear, Activation::sigmoid},
                                            {Activation::relu, Activation::sigmoid, Activation::linear}};
  for (int trial = 0; trial < 60; ++trial) {
    const std::size_t outputs = trial % 5 == 4 ? 2 : 1;  // two: the neuron symbols are shared, none is summed
    const Network net = random_network(rng, nets[trial % 3], outputs);
    const bool symbolize = trial % 2 == 0;
    const NeuronSlope slope = (trial / 2) % 2 == 0 ? NeuronSlope::min_range : NeuronSlope::secant;
    const std::uint32_t S = 40;
    std::vector<TaylorModel> in;
    for (int k = 0; k < 2; ++k) {
      TaylorModel t(Interval(0.1 * u(rng)));
      for (std::uint32_t j = 0; j < S; ++j) if (u(rng) > -0.5) t += TaylorModel::symbol(j, 0.0, 0.02 * u(rng));
      t.add_to_remainder(Interval::symmetric(1e-3 * (1 + u(rng))));
      in.push_back(t);
    }
    TaylorModel out[2];
    std::uint32_t made[2];
    for (int projected = 0; projected < 2; ++projected) {
      std::uint32_t next = S;
      TMContext ctx;
      ctx.slope = slope;
      if (symbolize) ctx.new_symbol = [&next] { return next++; };
      ctx.project_inputs = projected == 1;
      out[projected] = net.propagate(in, ctx).front();
      made[projected] = next;
    }
    // The same neuron symbols (a relu that is 0 throughout makes none), which the projected path
    // sums into one for its one output.
    CHECK(made[1] == (outputs == 1 ? S + std::min<std::uint32_t>(made[0] - S, 1) : made[0]));
    const double w0 = out[0].range().width(), w1 = out[1].range().width();
    CHECK(w1 == doctest::Approx(w0).epsilon(1e-9));
    for (int k = 0; k < 200; ++k) {  // a point of the symbol box and of the input remainders
      std::vector<double> s(S);
      for (double& x : s) x = u(rng);
      std::vector<Interval> x;
      for (const TaylorModel& t : in) {
        Interval v(t.constant());
        for (std::uint32_t j = 0; j < S; ++j) v += Interval(t.linear(j)) * Interval(s[j]);
        const double r = t.remainder().lo() + (t.remainder().hi() - t.remainder().lo()) * (0.5 + 0.5 * u(rng));
        x.push_back(v + Interval(r));
      }
      const Interval exact = net.propagate(x).front();
      for (const TaylorModel& o : out) {  // the neuron symbols s_S.. are free in [-1, 1]
        Interval v = Interval(o.constant()) + o.remainder();
        for (std::uint32_t j = 0; j < o.linear().size(); ++j)
          v += Interval(o.linear(j)) * (j < S ? Interval(s[j]) : Interval(-1.0, 1.0));
        CHECK(overlaps(exact, v));
      }
    }
  }
}

TEST_CASE("network over its inputs' directions: a pre-activation range past the largest double is a domain error") {
  // Weights near the largest double: the rows' ranges overflow (or their widening does), and the
  // engine must report that as the unbounded range it is, never pass infinities on.
  for (const double big : {1e308, 1.7e308, 8e307}) {
    const Network net({Layer{{{big, big}, {-big, 0.5 * big}}, {0.0, 0.0}, Activation::sigmoid},
                       Layer{{{1.0, 1.0}}, {0.0}, Activation::tanh}});
    std::vector<TaylorModel> in;
    for (int k = 0; k < 2; ++k) {
      TaylorModel t(Interval(0.5));
      for (std::uint32_t j = 0; j < 10; ++j) t += TaylorModel::symbol(j, 0.0, 0.05 * (k + 1));
      in.push_back(t);
    }
    std::uint32_t next = 10;
    TMContext ctx;
    ctx.new_symbol = [&next] { return next++; };
    ctx.project_inputs = true;
    CHECK_THROWS_AS(net.propagate(in, ctx), std::domain_error);
  }
}

TEST_CASE("Verisig YAML parser") {
  const std::string yml =
      "activations:\n  1: Sigmoid\n  2: Tanh\noffsets:\n  1:\n  - 0.5\n  - -0.25\n  2:\n  - -1.0\n"
      "weights:\n  1:\n  - - 1.0\n    - -2.0\n  - - -0.5\n    - 0.25\n  2:\n  - - 1.0\n    - 3.0\n";
  const Network n = Network::from_verisig_yaml(yml);
  REQUIRE(n.layers().size() == 2);
  CHECK(n.layers()[0].weights[0][1] == -2.0);
  CHECK(n.layers()[0].weights[1][0] == -0.5);
  CHECK(n.layers()[1].activation == Activation::tanh);
  CHECK_THROWS_AS(Network::from_verisig_yaml("weights:\n  1:\n  - - x\n"), std::invalid_argument);
  CHECK_THROWS_AS(Network::from_verisig_yaml("activations:\n  1: Sigmoid\noffsets:\n  1:\n  - 0.5\nweights:\n  1:\n  - - 1.0\n  - - 2.0\n"),
                  std::invalid_argument);  // 2 rows, 1 bias
  // A repeated key is refused, as Python's reader refuses it: one reading of a file.
  CHECK_THROWS_WITH_AS(Network::from_verisig_yaml(yml + "activations:\n  1: Tanh\n  2: Tanh\n"), doctest::Contains("duplicate key 'activations'"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(Network::from_verisig_yaml("activations:\n  1: Sigmoid\n  1: Tanh\n" + yml.substr(yml.find("offsets:"))),
                       doctest::Contains("duplicate key 1"), std::invalid_argument);
  CHECK_THROWS_AS(Network::from_verisig_yaml("activations:\n  1.5: Sigmoid\n" + yml.substr(yml.find("offsets:"))), std::invalid_argument);
#ifdef SDCP_SOURCE_DIR
  std::ifstream f(std::string(SDCP_SOURCE_DIR) + "/../shared/reference/verisig/sig16x16.yml");
  if (f) {
    std::stringstream ss;
    ss << f.rdbuf();
    const Network v = Network::from_verisig_yaml(ss.str());
    CHECK(v.inputs() == 2);
    CHECK(v.layers().size() == 3);
    CHECK(v.layers()[1].weights.size() == 16);
  } else {
    MESSAGE("skipped: ../shared/reference/verisig/sig16x16.yml not found");
  }
#endif
}

TEST_CASE("expression parser") {
  NameTable names;
  names.variable = [](const std::string& n) { return n == "x" ? 0 : n == "y" ? 1 : -1; };
  names.network = [](const std::string&) { return -1; };
  const Expr e = parse_expression("2*x^2 - cos(3*y) / [1, 2] + -x", names);
  const Interval v = evaluate(e, {Interval(0.5), Interval(0.1)}, {});
  const double lo = 2 * 0.25 - std::cos(0.3) / 1.0 - 0.5, hi = 2 * 0.25 - std::cos(0.3) / 2.0 - 0.5;
  CHECK(v.lo() <= lo);
  CHECK(v.hi() >= hi);
  CHECK(v.width() < hi - lo + 1e-9);
  CHECK(parse_expression("0.1", names).value.width() > 0.0);  // 0.1 is no double: enclosed
  CHECK(parse_expression("3", names).value.width() == 0.0);
  CHECK(parse_expression("0.5", names).value.width() == 0.0);
  CHECK_THROWS_AS(parse_expression("x + z", names), ExpressionError);
  CHECK_THROWS_AS(parse_expression("x +", names), ExpressionError);
  CHECK_THROWS_AS(parse_expression("cos(x, y)", names), ExpressionError);
  CHECK_THROWS_AS(parse_expression("(x", names), ExpressionError);
  auto lin = linear_form(parse_expression("2*x - y/4 + 1", names), 2);
  REQUIRE(lin);
  CHECK(lin->first[0] == Interval(2.0));
  CHECK(lin->first[1] == Interval(-0.25));
  CHECK(!linear_form(parse_expression("x*y", names), 2));
}

TEST_CASE("problem format errors name the field") {
  std::mt19937_64 rng(5);
  const Network net = random_network(rng);
  const json good = small_problem(net, {{"kind", "constant"}, {"eta", 0.01}});
  CHECK_NOTHROW(parse_problem(good.dump(), "."));
  auto error_of = [&](const std::function<void(json&)>& edit) {
    json p = good;
    edit(p);
    try {
      parse_problem(p.dump(), ".");
    } catch (const ProblemError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK(error_of([](json& p) { p["modes"]["run"]["update"][2]["expr"] = "vel + 1"; }).find("problem.modes.run.update[2].expr") == 0);
  CHECK(error_of([](json& p) { p["initial"]["box"]["q"] = {0, 1}; }).find("problem.initial.box.q") == 0);
  CHECK(error_of([](json& p) { p["initial"]["box"].erase("v"); }).find("problem.initial.box") == 0);
  CHECK(error_of([](json& p) { p["networks"]["h"]["layers"][1]["biases"] = {0.0}; }).find("problem.networks.h") == 0);
  CHECK(error_of([](json& p) {
          p["modes"]["run"]["update"][0]["bound"] = {{"kind", "region"}, {"variable", "p"}, {"edges", {-1.2, 0.0, -0.1}}, {"eta", {0.1, 0.1}}};
        }).find("problem.modes.run.update[0].bound.edges[2]") == 0);
  CHECK(error_of([](json& p) {
          p["modes"]["run"]["update"][0]["bound"] = {{"kind", "region"}, {"variable", "p"}, {"edges", {-1.2, 0.6}}, {"eta", {0.1, 0.1}}};
        }).find("problem.modes.run.update[0].bound.eta") == 0);
  CHECK(error_of([](json& p) { p["modes"]["run"]["update"][1]["expr"] = "h(y)"; }).find("problem.modes.run.update[1].expr") == 0);
  CHECK(error_of([](json& p) { p["modes"]["run"]["update"][3]["jump"]["guard"] = "v*v > 1"; }).find("problem.modes.run.update[3].jump.guard") == 0);
  CHECK(error_of([](json& p) { p["options"]["merge"] = "all"; }).find("problem.options.merge") == 0);
  CHECK(error_of([](json& p) { p["options"]["colour"] = 1; }).find("problem.options.colour") == 0);
  CHECK(error_of([](json& p) { p["modes"]["run"]["update"][0]["expr"] = "u"; }).find("problem.modes.run.update[0].expr") == 0);
  CHECK(error_of([](json& p) { p["steps"] = -1; }).find("problem.steps") == 0);
  CHECK_THROWS_AS(parse_problem("{\"format\": \"sdcp-problem/1\", \"steps\": NaN}", "."), ProblemError);
  CHECK_THROWS_AS(parse_problem("{", "."), ProblemError);
}

TEST_CASE("jumps: clip, wall and an absorbing goal mode") {
  const std::string prob = R"({"format": "sdcp-problem/1", "variables": ["x", "v"],
    "initial": {"mode": "run", "box": {"x": [0.0, 1.0], "v": [0.5, 0.5]}},
    "steps": 3,
    "modes": {"run": {"update": [
        {"assign": "x", "expr": "x + v"},
        {"jump": {"guard": "x > 1.2", "reset": {"x": "1.2"}}},
        {"jump": {"guard": "x >= 1.1", "target": "done"}}]},
      "done": {"update": []}},
    "property": {"kind": "stay", "box": {"x": [0, 1.2000001]}},
    "options": {"merge": "none"}})";
  const Problem p = parse_problem(prob, ".");
  const ReachResult r = reach(p, 1);
  const SubsetResult& s = r.subsets[0];
  REQUIRE(s.status == "ok");
  // step 1: x in [0.5, 1.5] -> clipped part [1.2, 1.2] -> done; [0.5, 1.2] splits at 1.1.
  double hi = -1;
  bool done = false;
  for (const BranchBox& b : s.steps[1]) {
    hi = std::fmax(hi, b.box[0].hi());
    done = done || p.modes[static_cast<std::size_t>(b.mode)].name == "done";
  }
  CHECK(hi <= 1.2 + 1e-9);
  CHECK(done);
  CHECK(s.verdict == "proved");
  // frozen mode keeps its box
  for (const BranchBox& b : s.steps[3]) if (p.modes[static_cast<std::size_t>(b.mode)].name == "done") CHECK(b.box[0].lo() >= 1.1 - 1e-9);
}

TEST_CASE("engine soundness by sampling: region, time and constant bounds, both models") {
  std::mt19937_64 rng(17);
  const Network net = random_network(rng);
  const json bounds[] = {
      {{"kind", "region"}, {"variable", "p"}, {"edges", {-1.2, -0.52, -0.5, -0.45, 0.6}}, {"eta", {0.01, 0.03, 0.005, 0.02}}},
      {{"kind", "time"}, {"eta", std::vector<double>(40, 0.015)}},
      {{"kind", "constant"}, {"eta", 0.02}},
      {{"kind", "partition"}, {"variables", {"p", "v"}},  // a guillotine partition of (p, v)
       {"boxes", {{{-1.2, -0.5}, {-0.07, 0.07}}, {{-0.5, 0.6}, {-0.07, 0.0}}, {{-0.5, 0.6}, {0.0, 0.07}}}},
       {"eta", {0.01, 0.03, 0.005}}}};
  for (const json& bound : bounds) {
    for (const char* model : {"tight", "verisig"}) {
      for (const char* merge : {"none", "opp", "join", "max", "greedy"}) {
        json prob = small_problem(net, bound);
        prob["options"] = {{"model", model}, {"merge", merge}};
        const std::string out = verify_json(prob.dump(), ".", 1);
        const json res = json::parse(out);
        INFO(bound["kind"].get<std::string>() << " " << model << " " << merge);
        REQUIRE(res["status"] == "ok");
        CHECK(escapes(net, prob, res, 3, 300) == 0);
        // deterministic for any thread count
        CHECK(json::parse(verify_json(prob.dump(), ".", 2))["steps"] == res["steps"]);
      }
    }
  }
  // The tight model with the smallest symbol cap: the parallel merge and the cap's boxing every step.
  for (const json& bound : bounds) {
    for (const char* merge : {"none", "opp", "join", "max", "greedy"}) {
      json prob = small_problem(net, bound);
      prob["options"] = {{"model", "tight"}, {"merge", merge}, {"max_symbols", 4}};
      const json res = json::parse(verify_json(prob.dump(), ".", 1));
      INFO(bound["kind"].get<std::string>() << " tight max_symbols 4 " << merge);
      REQUIRE(res["status"] == "ok");
      CHECK(escapes(net, prob, res, 5, 300) == 0);
    }
  }
}

TEST_CASE("verisig model, opp: a branch wrapped at a split drops those inside it there; the rest are none's") {
  // Step 1 makes three branches from x in [-1, 1]: A = [0.3, 0.4] (jumped at item 0), B = [-1, 1]
  // (jumped at item 1) and C = [0, 0]. At step 2, item 0 splits B, and the verisig model wraps both
  // halves: B_in = [0, 1] holds A, which takes the jump too, and B_out = [-1, 0] holds C, which does
  // not. Under opp they are dropped there (a branch wrapped only at the end of the step would keep
  // them all); a kept branch is computed as under none, so every box opp reports is one of none's.
  json prob = json::parse(R"({"format": "sdcp-problem/1", "variables": ["x"],
    "initial": {"mode": "m", "box": {"x": [-1, 1]}}, "steps": 3,
    "modes": {"m": {"update": [
       {"jump": {"guard": "x > 0", "reset": {"x": "0.3 + 0.1 * x"}}},
       {"jump": {"guard": "x < 0", "reset": {"x": "2 * x + 1"}}}]}},
    "options": {"model": "verisig", "merge": "none", "record_branches": true}})");
  const json none = json::parse(verify_json(prob.dump(), ".", 1));
  prob["options"]["merge"] = "opp";
  const json opp = json::parse(verify_json(prob.dump(), ".", 1));
  REQUIRE(none["status"] == "ok");
  REQUIRE(opp["status"] == "ok");
  const json& sn = none["subsets"][0]["steps"];
  const json& so = opp["subsets"][0]["steps"];
  CHECK(sn[1]["branches"].size() == 3);
  CHECK(so[1]["branches"].size() == 3);
  // in depth-first order (a guard's side that holds first), however the items ran
  const double step1[3][2] = {{0.3, 0.4}, {-1.0, 1.0}, {0.0, 0.0}};
  for (std::size_t j = 0; j < 3; ++j) {
    const json& box = so[1]["branches"][j]["box"][0];
    CHECK(box[0].get<double>() == doctest::Approx(step1[j][0]).epsilon(1e-12));
    CHECK(box[1].get<double>() == doctest::Approx(step1[j][1]).epsilon(1e-12));
  }
  CHECK(sn[2]["branches"].size() == 5);  // A, B_in, the two halves of B_out at item 1, C
  CHECK(so[2]["branches"].size() == 3);  // A and C dropped at item 0
  for (std::size_t k = 0; k < sn.size(); ++k) {
    std::multiset<std::string> boxes;
    for (const json& br : sn[k]["branches"]) boxes.insert(br.dump());
    for (const json& br : so[k]["branches"]) {
      CAPTURE(k);
      const auto at = boxes.find(br.dump());
      REQUIRE(at != boxes.end());
      boxes.erase(at);
    }
  }
  // Every true run, the guards' edges included, is in a box opp kept at every step.
  for (int t = 0; t <= 2000; ++t) {
    double x = -1.0 + t / 1000.0;
    for (std::size_t k = 1; k < so.size(); ++k) {
      if (x > 0) x = 0.3 + 0.1 * x;
      if (x < 0) x = 2 * x + 1;
      bool in = false;
      for (const json& br : so[k]["branches"])
        in = in || (br["box"][0][0].get<double>() <= x && x <= br["box"][0][1].get<double>());
      CAPTURE(t);
      CAPTURE(k);
      REQUIRE(in);
    }
  }
}

TEST_CASE("tight model: a step's parallel noise symbols merge into one, and the linear loop's set stays exact") {
  // x2' = 0.5 x2 - 0.3 y1 - 0.2 y2 with y1, y2 two measurements of x1 (noise 0.01, 0.02), then
  // x1' = x1 + 0.1 x2': x' = A x + B1 w1 + B2 w2, and the reachable set is the zonotope of the
  // initial generator mapped by A and the B's added every step. Both noises of a step enter through
  // x2' alone, so they are parallel: merged, 20 steps keep 1 + 20 symbols, under max_symbols 24, and
  // nothing is boxed (unmerged, 1 + 40 symbols would reach the cap, and A's mixed signs widen boxes).
  const json prob = json::parse(R"({"format": "sdcp-problem/1", "variables": ["x1", "x2"], "locals": ["y1", "y2"],
    "initial": {"mode": "m", "box": {"x1": [0.0, 0.1], "x2": [0.0, 0.0]}}, "steps": 20,
    "modes": {"m": {"update": [
      {"measure": "y1", "expr": "x1", "bound": {"kind": "constant", "eta": 0.01}},
      {"measure": "y2", "expr": "x1", "bound": {"kind": "constant", "eta": 0.02}},
      {"assign": "x2", "expr": "0.5*x2 - 0.3*y1 - 0.2*y2"},
      {"assign": "x1", "expr": "x1 + 0.1*x2"}]}},
    "options": {"model": "tight", "max_symbols": 24, "merge": "none"}})");
  const json res = json::parse(verify_json(prob.dump(), ".", 1));
  REQUIRE(res["status"] == "ok");
  std::vector<std::array<double, 2>> gens = {{0.05, 0.0}};
  std::array<double, 2> c = {0.05, 0.0};
  for (int k = 1; k <= 20; ++k) {
    const auto step = [](const std::array<double, 2>& x) {  // A x
      const double x2 = 0.5 * x[1] - 0.5 * x[0];
      return std::array<double, 2>{x[0] + 0.1 * x2, x2};
    };
    c = step(c);
    for (auto& g : gens) g = step(g);
    gens.push_back({-0.1 * 0.3 * 0.01, -0.3 * 0.01});
    gens.push_back({-0.1 * 0.2 * 0.02, -0.2 * 0.02});
    for (std::size_t v = 0; v < 2; ++v) {
      double r = 0.0;
      for (const auto& g : gens) r += std::fabs(g[v]);
      const json& h = res["steps"][static_cast<std::size_t>(k)]["hull"][v];
      INFO("step " << k << " variable " << v);
      CHECK(h[0].get<double>() <= c[v] - r + 1e-12 * r);  // sound: the zonotope's extremes are in it
      CHECK(h[1].get<double>() >= c[v] + r - 1e-12 * r);
      CHECK(h[1].get<double>() - h[0].get<double>() <= 2.0 * r * (1.0 + 1e-9));  // and exact
    }
  }
}

TEST_CASE("a clip jump bounds the reported box in both models (guard knowledge)") {
  for (const char* model : {"tight", "verisig"}) {
    json prob = json::parse(R"({"format": "sdcp-problem/1", "variables": ["x", "y"],
      "initial": {"mode": "m", "box": {"x": [0.0, 0.5], "y": [0.0, 0.0]}}, "steps": 6,
      "modes": {"m": {"update": [
        {"assign": "x", "expr": "x + [0, 0.3] + 0.1*y"},
        {"assign": "y", "expr": "x - 0.5"},
        {"jump": {"guard": "x > 1", "reset": {"x": "1"}}}]}},
      "options": {"merge": "join"}})");
    prob["options"]["model"] = model;
    const json res = json::parse(verify_json(prob.dump(), ".", 1));
    INFO(model);
    REQUIRE(res["status"] == "ok");
    for (const json& st : res["steps"]) CHECK(st["hull"][0][1].get<double>() <= 1.0 + 1e-12);
    CHECK(res["steps"][6]["hull"][0][0].get<double>() > -0.35);  // x falls at most 0.05 a step
  }
}

TEST_CASE("Mountain Car example with the Verisig controller: sound, and within 1.5x of the samples") {
#ifdef SDCP_SOURCE_DIR
  const std::string root = SDCP_SOURCE_DIR;
  std::ifstream yml(root + "/../shared/reference/verisig/sig16x16.yml"), ex(root + "/examples/mountain_car.json");
  if (!yml || !ex) {
    MESSAGE("skipped: ../shared/reference/verisig/sig16x16.yml or examples/mountain_car.json not found");
    return;
  }
  std::stringstream ys, es;
  ys << yml.rdbuf();
  es << ex.rdbuf();
  const Network net = Network::from_verisig_yaml(ys.str());
  json prob = json::parse(es.str());
  prob["initial"]["box"]["position"] = {-0.5, -0.4999};
  prob["initial"].erase("split");
  prob["options"]["record_branches"] = false;
  const json res = json::parse(verify_json(prob.dump(), root + "/examples", 1));
  REQUIRE(res["status"] == "ok");
  // Sample with the problem's own semantics (simulator order, clips, wall, goal).
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const json& bound = prob["modes"]["run"]["update"][0]["bound"];
  const int T = prob["steps"].get<int>();
  std::vector<double> lo(static_cast<std::size_t>(T + 1), 1e9), hi(static_cast<std::size_t>(T + 1), -1e9);
  int escapes = 0;
  for (int t = 0; t < 600; ++t) {
    double p = -0.5 + 1e-4 * u(rng), v = 0.0;
    const double sign = u(rng) < 0.5 ? -1.0 : 1.0;
    const int flip = static_cast<int>(u(rng) * T), pattern = t % 3;
    bool goal = false, out = false;
    for (int k = 0; k < T && !goal; ++k) {
      const double e = eta_at(bound, p, v, k);
      const double w = pattern == 0 ? sign * e : pattern == 1 ? (k < flip ? sign * e : -sign * e) : e * (2 * u(rng) - 1);
      const double force = std::fmax(-1.0, std::fmin(1.0, net.evaluate({p + w, v})[0]));
      v = std::fmin(0.07, std::fmax(-0.07, v + 0.0015 * force - 0.0025 * std::cos(3 * p)));
      p = std::fmin(0.6, p + v);
      if (p <= -1.2) { p = -1.2; v = 0.0; }
      goal = p >= 0.45;
      const auto K = static_cast<std::size_t>(k + 1);
      lo[K] = std::fmin(lo[K], p);
      hi[K] = std::fmax(hi[K], p);
      const json& h = res["steps"][K]["hull"];
      out = out || p < h[0][0].get<double>() - 1e-12 || p > h[0][1].get<double>() + 1e-12;
    }
    escapes += out ? 1 : 0;
  }
  CHECK(escapes == 0);
  const json& h = res["steps"][static_cast<std::size_t>(T)]["hull"][0];
  const double width = h[1].get<double>() - h[0].get<double>();
  const double spread = hi[static_cast<std::size_t>(T)] - lo[static_cast<std::size_t>(T)];
  CHECK(width >= spread);
  CHECK(width <= 1.5 * spread);
  // The verisig model under opp on the same subset holds the same samples at every step, and drops
  // branches where a split's wrapped halves hold others (opp at the end of the step alone kept 454).
  prob["options"]["model"] = "verisig";
  prob["options"]["order"] = 3;
  prob["options"]["merge"] = "opp";
  const json vo = json::parse(verify_json(prob.dump(), root + "/examples", 1));
  REQUIRE(vo["status"] == "ok");
  CHECK(vo["max_branches"].get<int>() <= 150);
  for (std::size_t K = 1; K <= static_cast<std::size_t>(T); ++K) {
    if (lo[K] > hi[K]) continue;  // every sample had reached the goal
    const json& vh = vo["steps"][K]["hull"][0];
    CAPTURE(K);
    CHECK(vh[0].get<double>() <= lo[K] + 1e-12);
    CHECK(hi[K] <= vh[1].get<double>() + 1e-12);
  }
#endif
}

TEST_CASE("a block of subsets is those subsets of the whole run, indexed as in it") {
  std::mt19937_64 rng(5);
  json prob = small_problem(random_network(rng), {{"kind", "constant"}, {"eta", 0.01}});
  prob["initial"]["split"] = {{"p", 5}};
  const Problem p = parse_problem(prob.dump(), ".");
  const ReachResult whole = reach(p, 2);
  const ReachResult block = reach(p, 1, nullptr, 3, 10);  // the count stops at the last subset
  REQUIRE(block.subsets.size() == 2);
  for (std::size_t i = 0; i < 2; ++i) {
    const SubsetResult &a = block.subsets[i], &b = whole.subsets[3 + i];
    CHECK(a.index == b.index);
    REQUIRE(a.steps.size() == b.steps.size());
    for (std::size_t k = 0; k < a.steps.size(); ++k)
      for (std::size_t j = 0; j < a.steps[k].size(); ++j)
        for (std::size_t v = 0; v < 2; ++v) {
          CHECK(a.steps[k][j].box[v].lo() == b.steps[k][j].box[v].lo());
          CHECK(a.steps[k][j].box[v].hi() == b.steps[k][j].box[v].hi());
        }
  }
  CHECK_THROWS_AS(reach(p, 1, nullptr, 5, 1), ProblemError);
}

TEST_CASE("POLAR network text: counts, activations, weights then bias per neuron, offset and scale") {
  // 2 inputs, 1 output, one hidden layer of 2: h = relu(W1 x + b1), y = tanh(W2 h + b2)
  const std::string text = "2\n1\n1\n2\nReLU\ntanh\n1.0\n-2.0\n0.5\n0.25\n3.0\n-1.0\n1.5\n-0.5\n0.0\n0.0\n1.0\n";
  const Network n = Network::from_polar_text(text);
  REQUIRE(n.layers().size() == 2);
  CHECK(n.layers()[0].weights[0] == std::vector<double>{1.0, -2.0});
  CHECK(n.layers()[0].biases == std::vector<double>{0.5, -1.0});
  CHECK(n.layers()[0].weights[1] == std::vector<double>{0.25, 3.0});
  CHECK(n.layers()[1].weights[0] == std::vector<double>{1.5, -0.5});
  CHECK(n.layers()[1].biases == std::vector<double>{0.0});
  CHECK(n.layers()[0].activation == Activation::relu);
  CHECK(n.layers()[1].activation == Activation::tanh);
  // offset 2, scale 3: a last linear layer 3 y - 6
  const Network post = Network::from_polar_text(text.substr(0, text.size() - 8) + "2.0\n3.0\n");
  REQUIRE(post.layers().size() == 3);
  CHECK(post.layers()[2].weights[0][0] == 3.0);
  CHECK(post.layers()[2].biases[0] == -6.0);
  // wrong counts and bad tokens: one clear error each
  CHECK_THROWS_WITH_AS(Network::from_polar_text(text + "7\n"), doctest::Contains("the counts need 11 more numbers"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(Network::from_polar_text(text.substr(0, text.size() - 4)), doctest::Contains("the counts need 11 more numbers"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(Network::from_polar_text("2\n1\n1\n"), doctest::Contains("ends early"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(Network::from_polar_text("2\n1\n1\n2.5\n"), doctest::Contains("hidden layer size must be an integer"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(Network::from_polar_text("2\n1\n1\n2\nswish\ntanh\n"), doctest::Contains("unknown activation"), std::invalid_argument);
  std::string bad = text;
  bad.replace(bad.find("0.25"), 4, "0x1p");
  CHECK_THROWS_WITH_AS(Network::from_polar_text(bad), doctest::Contains("is not a finite decimal number"), std::invalid_argument);
}
