// The result writer: the text nlohmann::json::dump() gives, without building a document.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "sdcp/json_writer.hpp"
#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"

namespace {
std::string ours(double x) {
  std::string s;
  sdcp::append_json_number(s, x);
  return s;
}
std::string theirs(double x) { return nlohmann::json(x).dump(); }
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
}  // namespace

TEST_CASE("json writer: doubles read back exactly, as dump() writes them or in fewer digits") {
  std::vector<double> xs = {1.0, -1.0, 0.5, 0.1, 0.0001, 0.00001, 0.000123, 1e-5, 1e14, 1e15, 1e16, 123456789012345.0,
                            123456789012345.6, 999999999999999.0, 1e21, -2.5e-300, 5e-324, 2.2250738585072014e-308,
                            std::numeric_limits<double>::max(), 3.0, 100.0, 0.016550489751277368, 1.0 / 3.0};
  for (int e = -330; e <= 308; ++e) xs.push_back(std::pow(10.0, e));
  std::mt19937_64 rng(7);
  for (int i = 0; i < 200000; ++i) {  // every binade, random bits
    std::uint64_t bits = rng();
    double x;
    std::memcpy(&x, &bits, sizeof x);
    if (std::isfinite(x)) xs.push_back(x);
  }
  std::uniform_real_distribution<double> unit(-2.0, 2.0);
  for (int i = 0; i < 20000; ++i) xs.push_back(unit(rng));  // the engine's usual magnitudes
  int equal_text = 0;
  for (const double x : xs) {
    const std::string a = ours(x), b = theirs(x);
    CAPTURE(a);
    CAPTURE(b);
    REQUIRE(same_bits(std::strtod(a.c_str(), nullptr), x));
    const bool reads_as_double = a.find_first_of(".e") != std::string::npos;  // never as an integer
    REQUIRE(reads_as_double);
    if (a == b) {
      ++equal_text;
      continue;
    }
    // dump's Grisu2 digits are sometimes not the shortest (or not the nearest): ours are; both read back as x
    REQUIRE(same_bits(std::strtod(b.c_str(), nullptr), x));
    REQUIRE(a.size() <= b.size());
  }
  CHECK(equal_text > static_cast<int>(xs.size() * 9 / 10));
  CHECK(ours(0.0) == "0.0");
  CHECK(ours(-0.0) == "-0.0");
  CHECK(ours(1e15) == theirs(1e15));
  CHECK(ours(123456789012345.0) == "123456789012345.0");
  CHECK(ours(0.0001) == "0.0001");
  CHECK(ours(0.00001) == "1e-05");
  CHECK(ours(std::nan("")) == "null");
  CHECK(ours(-HUGE_VAL) == "null");
}

TEST_CASE("json writer: strings, nesting and separators as dump() writes them") {
  std::string all;
  for (int c = 1; c < 128; ++c) all += static_cast<char>(c);
  all += "\xc3\xa9 \xe2\x82\xac";  // UTF-8 passes as it is
  sdcp::JsonWriter w;
  w.begin_object().key("a").begin_array().end_array().key("b").begin_object().end_object();
  w.key("c").begin_array().integer(-3).number(2.5).boolean(true).boolean(false).null().string(all).begin_array().integer(1).end_array().end_array();
  w.key("d").integer(std::numeric_limits<long long>::max()).end_object();
  nlohmann::json j = {{"a", nlohmann::json::array()}, {"b", nlohmann::json::object()},
                      {"c", {-3, 2.5, true, false, nullptr, all, {1}}}, {"d", std::numeric_limits<long long>::max()}};
  CHECK(w.text() == j.dump());
}

TEST_CASE("result_json: the text an nlohmann document of it dumps (keys sorted), failed subsets included") {
  // Exactly representable numbers, so dump()'s digits are the shortest too and the texts must agree byte for byte.
  const sdcp::Problem p = sdcp::parse_problem(R"({"format": "sdcp-problem/1", "variables": ["x", "v"], "locals": ["y"],
      "initial": {"mode": "a", "box": {"x": [0, 1], "v": [0.5, 0.5]}, "split": {"x": 2}}, "steps": 3,
      "property": {"kind": "stay", "box": {"x": [-10, 10]}},
      "options": {"record_branches": true, "merge": "none"},
      "modes": {"a": {"update": [
          {"measure": "y", "expr": "x", "bound": {"kind": "region", "variable": "x", "edges": [-1, 0.25, 1], "eta": [0.0625, 0.125]}},
          {"assign": "x", "expr": "0.5 * y"},
          {"jump": {"guard": "x >= 0.4", "reset": {"x": "x + 2"}}},
          {"jump": {"guard": "x <= -2", "target": "b"}}]},
        "b": {"update": [{"assign": "x", "expr": "x - 0.25"}]}}})", ".");
  const sdcp::ReachResult r = sdcp::reach(p, 1);
  REQUIRE(r.subsets.size() == 2);
  CHECK(r.subsets[1].status == "left_regions");  // x passes 2: the second subset stops
  const std::string text = sdcp::result_json(p, r);
  nlohmann::json doc = nlohmann::json::parse(text);
  // time_s is a measured double with any digits: compare the rest byte for byte
  doc["time_s"] = 0.5;
  for (auto& s : doc["subsets"]) s["time_s"] = 0.5;
  std::string mine = text;
  auto blank_times = [](std::string t) {
    for (std::size_t at = t.find("\"time_s\":"); at != std::string::npos; at = t.find("\"time_s\":", at + 1)) {
      const std::size_t from = at + 9, to = t.find_first_of(",}", from);
      t.replace(from, to - from, "0.5");
    }
    return t;
  };
  CHECK(blank_times(mine) == doc.dump());
  CHECK(doc["subsets"][1]["error"].is_string());
  CHECK(doc["steps"][1]["hull"].is_array());
  CHECK(doc["steps"][2]["hull"].is_null());  // a step some subset did not reach has no hull
  CHECK(doc["subsets"][1]["steps"][2].dump() == R"({"hull":null,"k":2})");
  CHECK(doc["subsets"][0]["steps"][3]["branches"].size() >= 1);
}
