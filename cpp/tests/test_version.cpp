// The version a build writes into its results: set by CMake from sdcp/__init__.py / pyproject.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

TEST_CASE("every result says which sdcp version wrote it") {
  const std::string v = sdcp::version;
  CHECK(v != "unknown");  // CMake passed SDCP_VERSION
  CHECK(v.find('.') != std::string::npos);
  const sdcp::Problem p = sdcp::parse_problem(R"({"format": "sdcp-problem/1", "variables": ["x"],
      "initial": {"mode": "m", "box": {"x": [0, 1]}}, "steps": 1,
      "modes": {"m": {"update": [{"assign": "x", "expr": "x + 1"}]}}})", ".");
  const nlohmann::json out = nlohmann::json::parse(sdcp::result_json(p, sdcp::reach(p)));
  CHECK(out["format"] == "sdcp-result/1");
  CHECK(out["sdcp_version"] == v);
}
