// Hostile and edge-case input: the opp merge counterexample, parser limits, strict JSON, number
// enclosure, unbounded regions, cancellation, YAML number forms.
#include <doctest/doctest.h>

#include <atomic>
#include <chrono>
#include <nlohmann/json.hpp>
#include <string>

#include "sdcp/expression.hpp"
#include "sdcp/json_reader.hpp"
#include "sdcp/network.hpp"
#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"

using namespace sdcp;
using nlohmann::json;

namespace {
// The counterexample of issue 10: a branch shrink-wrapped mid-step (verisig model, restrict())
// used to drop a sibling whose true points its end-of-step set no longer holds.
json opp_counterexample(const std::string& merge) {
  json p = json::parse(R"({"format": "sdcp-problem/1", "variables": ["x", "y"],
    "initial": {"mode": "run", "box": {"x": [-1, 1], "y": [-2, -2]}}, "steps": 2,
    "modes": {"run": {"update": [
       {"jump": {"guard": "y >= x + 0.5", "target": "goal"}},
       {"assign": "x", "expr": "x + [-0.1, 0.1]"},
       {"jump": {"guard": "x >= 0.9", "reset": {"x": "0.5", "y": "-3.5"}}},
       {"assign": "y", "expr": "y + x + 3"}]},
      "goal": {"update": []}},
    "property": {"kind": "reach", "mode": "goal"},
    "options": {"model": "verisig", "merge": "opp", "threads": 1}})");
  p["options"]["merge"] = merge;
  return p;
}

// One state x with x' = x + y, y = x + w measured with the given region bound.
std::string region_problem(const std::string& box, const std::string& bound, int steps = 1) {
  return R"({"format": "sdcp-problem/1", "variables": ["x"], "locals": ["y"],
    "initial": {"mode": "m", "box": {"x": )" + box + R"(}, "split": {"x": 7}}, "steps": )" + std::to_string(steps) + R"(,
    "modes": {"m": {"update": [{"measure": "y", "expr": "x", "bound": )" + bound + R"(},
                               {"assign": "x", "expr": "x + 0 * y"}]}}})";
}

NameTable xy_names() {
  NameTable names;
  names.variable = [](const std::string& n) { return n == "x" ? 0 : n == "y" ? 1 : -1; };
  names.network = [](const std::string&) { return -1; };
  return names;
}
}  // namespace

TEST_CASE("opp: the mid-step shrink-wrap counterexample is not proved, with any policy") {
  // The true run x0 = 1, w = 0 is at (0.5, 0) in `run` after step 1 and still there after step 2.
  for (const char* merge : {"opp", "none", "greedy", "join", "max"}) {
    CAPTURE(merge);
    const json res = json::parse(verify_json(opp_counterexample(merge).dump(), ".", 1));
    CHECK(res["verdict"] == "unknown");
    bool run_at_end = false;
    for (const json& b : res["subsets"][0]["steps"][2]["branches"]) run_at_end = run_at_end || b["mode"] == "run";
    CHECK(run_at_end);
  }
}

TEST_CASE("expression parser: nesting is limited with a clear error, long sums are linear") {
  const NameTable names = xy_names();
  const std::string deep = std::string(10000, '(') + "x" + std::string(10000, ')');
  CHECK_THROWS_WITH_AS(parse_expression(deep, names), doctest::Contains("nested deeper than"), ExpressionError);
  CHECK_THROWS_AS(parse_expression(std::string(100000, '-') + "x", names), ExpressionError);
  std::string cosines;
  for (int i = 0; i < 100000; ++i) cosines += "cos(";
  cosines += "x" + std::string(100000, ')');
  CHECK_THROWS_AS(parse_expression(cosines, names), ExpressionError);
  std::string product = "x";
  for (int i = 0; i < 20000; ++i) product += "*x";
  CHECK_THROWS_AS(parse_expression(product, names), ExpressionError);
  // A 20,000-term flat sum parses (n-ary node) and evaluates exactly; in well under a second.
  std::string sum = "x";
  for (int i = 0; i < 20000; ++i) sum += i % 2 ? " + x" : " - y";
  const auto t0 = std::chrono::steady_clock::now();
  const Expr e = parse_expression(sum, names);
  CHECK(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < 2.0);  // quadratic took minutes
  const Interval v = evaluate(e, {Interval(1.0), Interval(0.5)}, {});
  CHECK(v == Interval(1.0 + 10000 * 1.0 - 10000 * 0.5));
  // Moderate nesting is fine.
  CHECK_NOTHROW(parse_expression(std::string(150, '(') + "x" + std::string(150, ')'), names));
  CHECK_THROWS_AS(parse_expression("0x10 + x", names), ExpressionError);  // decimal numbers only
}

TEST_CASE("division by a range containing 0 names that range") {
  const json p = json::parse(R"({"format": "sdcp-problem/1", "variables": ["x"],
    "initial": {"mode": "m", "box": {"x": [1, 2]}}, "steps": 1,
    "modes": {"m": {"update": [{"assign": "x", "expr": "x / [-1, 1]"}]}}})");
  const json res = json::parse(verify_json(p.dump(), ".", 1));
  CHECK(res["status"] == "domain_error");
  // the divisor's range (the symbol of [-1, 1], rounded outward), not the expansion point
  CHECK(res["subsets"][0]["error"].get<std::string>().find("containing 0: [-1.0") != std::string::npos);
}

TEST_CASE("strict JSON: duplicate keys and deep nesting are refused, with the place") {
  CHECK_THROWS_WITH_AS(JsonDocument(R"({"a": 1, "b": {"c": 2, "c": 3}})"), doctest::Contains("duplicate key \"c\""), std::invalid_argument);
  CHECK_THROWS_WITH_AS(JsonDocument(std::string(100000, '[') + std::string(100000, ']')), doctest::Contains("nested deeper"), std::invalid_argument);
  CHECK_THROWS_AS(JsonDocument("{\"a\": }"), std::invalid_argument);
  std::string dup = opp_counterexample("opp").dump();
  dup.insert(1, "\"steps\": 99, ");  // a second "steps"
  CHECK_THROWS_WITH_AS(parse_problem(dup, "."), doctest::Contains("duplicate key \"steps\""), ProblemError);
}

TEST_CASE("numbers are enclosed as written: eta up, the box outward, edges covering") {
  const JsonDocument d(R"([0.015, 0.5, 3, 0, 9007199254740993, 0.1000000000000000000001])");
  const json& a = d.root();
  CHECK(d.enclosure(a[0]).hi() > 0.015);  // the double nearest 0.015 is below it
  CHECK(d.enclosure(a[0]).lo() < 0.015);
  CHECK(d.enclosure(a[1]) == Interval(0.5));
  CHECK(d.enclosure(a[2]) == Interval(3.0));
  CHECK(d.enclosure(a[4]).width() > 0.0);  // 2^53 + 1 is no double
  CHECK(d.enclosure(a[5]).hi() > 0.1);     // same double as 0.1, a different real
  CHECK(d.enclosure(a[3]) == Interval(0.0));
  CHECK_THROWS_AS(JsonDocument("[1e400]"), std::invalid_argument);

  const Problem p = parse_problem(region_problem("[0.3, 0.7]", R"({"kind": "region", "variable": "x", "edges": [0.3, 0.5, 0.7], "eta": [0.015, 0.25]})"), ".");
  const Bound& b = p.modes[0].update[0].bound;
  CHECK(b.eta[0] > 0.015);
  CHECK(b.eta[1] == 0.25);
  CHECK(b.lower[0][0].lo() < 0.3);
  CHECK(b.upper[1][0].hi() > 0.7);
  CHECK(b.upper[0][0] == Interval(0.5));
  CHECK(b.lower[1][0] == Interval(0.5));
  CHECK(p.initial_box[0].lo() <= b.domain[0].lo());
  CHECK(p.initial_box[0].hi() >= b.domain[0].hi());
}

TEST_CASE("an initial box touching the regions' range does not leave it at step 0") {
  for (const char* box : {"[0.3, 0.7]", "[0.5, 0.7]", "[0.3, 0.31]"}) {
    CAPTURE(box);
    const Problem p = parse_problem(region_problem(box, R"({"kind": "region", "variable": "x", "edges": [0.3, 0.5, 0.7], "eta": [0.01, 0.02]})"), ".");
    const ReachResult r = reach(p, 1);
    for (const SubsetResult& s : r.subsets) CHECK(s.status == "ok");
  }
}

TEST_CASE("a region without a bound (null eta) stops the subsets that meet it, and only those") {
  const std::string bound = R"({"kind": "region", "variable": "x", "edges": [0, 0.5, 1], "eta": [0.01, null]})";
  for (const char* merge : {"max", "none", "opp"}) {
    CAPTURE(merge);
    std::string text = region_problem("[0, 1]", bound);
    text.insert(text.size() - 1, std::string(R"(, "options": {"merge": ")") + merge + "\"}");
    const ReachResult r = reach(parse_problem(text, "."), 1);
    int stopped = 0;
    for (const SubsetResult& s : r.subsets) {
      if (s.status == "no_bound") {
        ++stopped;
        CHECK(s.error.find("no bound") != std::string::npos);
        CHECK(s.initial[0].hi() > 0.5);
      } else {
        CHECK(s.status == "ok");
      }
    }
    CHECK(stopped == 4);  // subsets 3..6 of 7 reach above 0.5
  }
  CHECK_THROWS_WITH_AS(parse_problem(region_problem("[0, 1]", R"({"kind": "region", "variable": "x", "edges": [0, 1], "eta": [null]})"), "."),
                       doctest::Contains("no region has a bound"), ProblemError);
  CHECK_THROWS_AS(parse_problem(region_problem("[0, 1]", R"({"kind": "constant", "eta": null})"), "."), ProblemError);
}

TEST_CASE("a property box is taken inward: a proof holds for the real box written") {
  const std::string prob = R"({"format": "sdcp-problem/1", "variables": ["x"],
    "initial": {"mode": "m", "box": {"x": [0.1, 0.1]}}, "steps": 1,
    "modes": {"m": {"update": [{"assign": "x", "expr": "x"}]}},
    "property": {"kind": "stay", "box": {"x": [0, 0.1]}}})";
  // x stays at the real 0.1 (enclosed outward); the box [0, 0.1] taken inward cannot prove it.
  const ReachResult r = reach(parse_problem(prob, "."), 1);
  CHECK(r.subsets[0].verdict == "unknown");
}

TEST_CASE("cancellation stops the engine with no result") {
  std::atomic<bool> cancel{true};
  const Problem p = parse_problem(opp_counterexample("none").dump(), ".");
  CHECK_THROWS_AS(reach(p, 2, &cancel), Cancelled);
  cancel = false;
  CHECK_NOTHROW(reach(p, 2, &cancel));
}

TEST_CASE("Verisig YAML: one reading of numbers (no leading zeros, hex, .inf, sexagesimal)") {
  auto yaml = [](const std::string& w) {
    return "activations:\n  1: Linear\noffsets:\n  1:\n  - 0.5\nweights:\n  1:\n  - - " + w + "\n";
  };
  CHECK(Network::from_verisig_yaml(yaml("1.5e-3")).evaluate({1.0})[0] == doctest::Approx(0.5015));
  for (const char* bad : {"010", "0x10", ".inf", "1:30", "+1", ".5", "1.", "01.5", "-01"}) {
    CAPTURE(bad);
    CHECK_THROWS_AS(Network::from_verisig_yaml(yaml(bad)), std::invalid_argument);
  }
}

TEST_CASE("error messages stay on one line (control characters from the file are escaped)") {
  json p = opp_counterexample("opp");
  p["options"]["a\nb"] = 1;
  try {
    parse_problem(p.dump(), ".");
    FAIL("no error");
  } catch (const ProblemError& e) {
    CHECK(std::string(e.what()).find('\n') == std::string::npos);
    CHECK(std::string(e.what()).find("a\\x0ab") != std::string::npos);
  }
}

TEST_CASE("partition bounds: boxes must tile their hull exactly; membership per box") {
  auto bound = [](const std::string& boxes, const std::string& eta) {
    return R"({"kind": "partition", "variables": ["x", "v"], "boxes": )" + boxes + R"(, "eta": )" + eta + "}";
  };
  auto problem = [&](const std::string& b, const std::string& merge = "max") {
    return R"({"format": "sdcp-problem/1", "variables": ["x", "v"], "locals": ["y"],
      "initial": {"mode": "m", "box": {"x": [0, 1], "v": [0, 1]}, "split": {"x": 4, "v": 4}}, "steps": 1,
      "modes": {"m": {"update": [{"measure": "y", "expr": "x", "bound": )" + b + R"(}, {"assign": "x", "expr": "x"}]}},
      "options": {"merge": ")" + merge + R"("}})";
  };
  const std::string tiles = "[[[0, 0.5], [0, 1]], [[0.5, 1], [0, 0.5]], [[0.5, 1], [0.5, 1]]]";
  const Problem ok = parse_problem(problem(bound(tiles, "[0.1, 0.2, null]")), ".");
  CHECK(ok.modes[0].update[0].bound.lower.size() == 3);
  CHECK_THROWS_WITH_AS(parse_problem(problem(bound("[[[0, 0.5], [0, 1]], [[0.5, 1], [0, 0.5]]]", "[0.1, 0.2]")), "."),
                       doctest::Contains("leave a gap"), ProblemError);
  CHECK_THROWS_WITH_AS(parse_problem(problem(bound("[[[0, 0.6], [0, 1]], [[0.5, 1], [0, 1]]]", "[0.1, 0.2]")), "."),
                       doctest::Contains("overlap"), ProblemError);
  CHECK_THROWS_AS(parse_problem(problem(bound("[[[0, 0.5]]]", "[0.1]")), "."), ProblemError);  // one interval for two variables
  CHECK_THROWS_AS(parse_problem(problem(bound(tiles, "[0.1, 0.2]")), "."), ProblemError);      // eta count
  // A subset meeting the null box stops (no_bound); the others finish. max and none agree.
  for (const char* merge : {"max", "none", "opp"}) {
    CAPTURE(merge);
    const ReachResult r = reach(parse_problem(problem(bound(tiles, "[0.1, 0.2, null]"), merge), "."), 1);
    int stopped = 0;
    for (const SubsetResult& s : r.subsets) {
      const bool meets_null = s.initial[0].hi() > 0.5 && s.initial[1].hi() > 0.5;
      CHECK(s.status == (meets_null ? "no_bound" : "ok"));
      stopped += s.status == "no_bound";
    }
    CHECK(stopped == 4);
  }
  // Leaving the domain on any axis is left_regions.
  std::string wide = problem(bound(tiles, "[0.1, 0.2, 0.3]"));
  wide.replace(wide.find(R"("v": [0, 1])"), 11, R"("v": [0, 1.5])");
  const ReachResult r = reach(parse_problem(wide, "."), 1);
  CHECK(r.subsets.back().status == "left_regions");
}

// The two false proofs at partition edges (issue: trust on every path). y = x + w, x = y, stay in
// [0, 0.2]: a proof needs a bound for every true state; states outside the written partition have
// none (y can be anything there).
namespace {
std::string edge_problem(const std::string& initial, const std::string& bound, bool one_dim) {
  return std::string(R"({"format": "sdcp-problem/1", "variables": )") + (one_dim ? R"(["x"])" : R"(["x", "v"])") +
         R"(, "locals": ["y"], "initial": {"mode": "m", "box": {"x": )" + initial + (one_dim ? "" : R"(, "v": [0.1, 0.2])") +
         R"(}}, "steps": 2, "modes": {"m": {"update": [{"measure": "y", "expr": "x", "bound": )" + bound +
         R"(}, {"assign": "x", "expr": "y"}]}}, "property": {"kind": "stay", "box": {"x": [0, 0.2]}}})";
}
}  // namespace

TEST_CASE("a state just outside a written edge that is no double gets no bound") {
  // 0.09999999999999999167 is below the written floor 0.1 but encloses to the same doubles; at
  // step 1 the set [0.0999.., 0.11] + w (the assign moved it) starts below the floor.
  const std::string bound = R"({"kind": "region", "variable": "x", "edges": [0.1, 0.7], "eta": [0.01]})";
  const json below = json::parse(verify_json(edge_problem("[0.09999999999999999167, 0.11]", bound, true), ".", 1));
  CHECK(below["verdict"] != "proved");
  // The inward domain: its floor is above the double nearest 0.1 (0.1 is no double).
  const Problem p = parse_problem(edge_problem("[0.15, 0.16]", bound, true), ".");
  const Bound& b = p.modes[0].update[0].bound;
  CHECK(b.domain[0].lo() > 0.1);
  CHECK(b.domain[0].hi() < 0.7);
  CHECK(b.domain[0].hi() >= b.upper[0][0].lo());
}

TEST_CASE("step 0 knows the initial box as written: inside the domain is inside") {
  // The written initial box equals the domain's edges: not leaving it, although its enclosure does.
  const std::string bound = R"({"kind": "region", "variable": "x", "edges": [0.1, 0.7], "eta": [0.01]})";
  const Problem in = parse_problem(edge_problem("[0.1, 0.15]", bound, true), ".");
  CHECK(in.modes[0].update[0].initial_in_domain == std::vector<bool>{true});
  const Problem out = parse_problem(edge_problem("[0.09999999999999999167, 0.15]", bound, true), ".");
  CHECK(out.modes[0].update[0].initial_in_domain == std::vector<bool>{false});
  const ReachResult r = reach(out, 1);
  CHECK(r.subsets[0].status == "left_regions");
}

TEST_CASE("tiling is checked on the reals written, not their nearest doubles") {
  const std::string gap = R"({"kind": "partition", "variables": ["x", "v"], "boxes": [[[0, 0.5], [0, 1]], [[0.50000000000000001, 1], [0, 1]]], "eta": [0.01, 0.01]})";
  CHECK_THROWS_WITH_AS(parse_problem(edge_problem("[0.1, 0.11]", gap, false), "."), doctest::Contains("leave a gap"), ProblemError);
  const std::string overlap = R"({"kind": "partition", "variables": ["x", "v"], "boxes": [[[0, 0.50000000000000001], [0, 1]], [[0.5, 1], [0, 1]]], "eta": [0.01, 0.01]})";
  CHECK_THROWS_WITH_AS(parse_problem(edge_problem("[0.1, 0.11]", overlap, false), "."), doctest::Contains("overlap"), ProblemError);
  // The same real written two ways is one edge.
  const std::string same = R"({"kind": "partition", "variables": ["x", "v"], "boxes": [[[0, 0.5], [0, 1]], [[5e-1, 1.0], [0.0, 1e0]]], "eta": [0.01, 0.01]})";
  CHECK_NOTHROW(parse_problem(edge_problem("[0.1, 0.11]", same, false), "."));
}

TEST_CASE("tiling of many boxes is checked in time linear in the grid") {
  // A 30 x 30 x 30 grid (27,000 boxes) over three variables.
  std::string boxes = "[";
  for (int i = 0; i < 30; ++i)
    for (int j = 0; j < 30; ++j)
      for (int k = 0; k < 30; ++k) {
        auto e = [](int n) { return "[" + std::to_string(n / 10.0) + ", " + std::to_string((n + 1) / 10.0) + "]"; };
        boxes += std::string(boxes.size() > 1 ? ", " : "") + "[" + e(i) + ", " + e(j) + ", " + e(k) + "]";
      }
  boxes += "]";
  std::string eta = "[";
  for (int i = 0; i < 27000; ++i) eta += std::string(i ? ", " : "") + "0.01";
  eta += "]";
  const std::string text = R"({"format": "sdcp-problem/1", "variables": ["x", "v", "z"], "locals": ["y"],
    "initial": {"mode": "m", "box": {"x": [0.1, 0.2], "v": [0.1, 0.2], "z": [0.1, 0.2]}}, "steps": 1,
    "modes": {"m": {"update": [{"measure": "y", "expr": "x", "bound": {"kind": "partition", "variables": ["x", "v", "z"], "boxes": )" +
                           boxes + R"(, "eta": )" + eta + R"(}}, {"assign": "x", "expr": "y"}]}}})";
  const Problem p = parse_problem(text, ".");
  CHECK(p.modes[0].update[0].bound.lower.size() == 27000);
  CHECK(reach(p, 1).subsets[0].status == "ok");
}
