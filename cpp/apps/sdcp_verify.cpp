// sdcp-verify: reachability of a problem file (docs/problem-format.md), JSON in, JSON out.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

namespace {
const char* kUsage =
    "usage: sdcp-verify PROBLEM.json -o RESULT.json [--threads N]\n"
    "\n"
    "Computes per-step reachable boxes of the hybrid automaton in PROBLEM.json (format:\n"
    "docs/problem-format.md) and writes the result JSON (written to a temporary file, then renamed).\n"
    "  -o, --output FILE   result file (required)\n"
    "  --threads N         worker threads over initial subsets (0 = the problem's option, or all cores)\n"
    "  --version           the sdcp version (also in every result, \"sdcp_version\")\n"
    "  -h, --help          this text\n";

int usage_error(const std::string& what) {
  std::fprintf(stderr, "sdcp-verify: error: %s (see --help)\n", what.c_str());
  return 2;
}
}  // namespace

int main(int argc, char** argv) {
  std::string problem_path, output_path;
  int threads = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--version") {
      std::printf("sdcp-verify %s\n", sdcp::version);
      return 0;
    } else if (a == "-o" || a == "--output") {
      if (++i >= argc) return usage_error(a + " needs a file name");
      output_path = argv[i];
    } else if (a == "--threads") {
      if (++i >= argc) return usage_error("--threads needs a number");
      char* end = nullptr;
      const long t = std::strtol(argv[i], &end, 10);
      if (end == argv[i] || *end != '\0' || t < 0 || t > 1024) return usage_error("--threads must be an integer in [0, 1024]");
      threads = static_cast<int>(t);
    } else if (!a.empty() && a[0] == '-') {
      return usage_error("unknown option '" + a + "'");
    } else if (problem_path.empty()) {
      problem_path = a;
    } else {
      return usage_error("more than one problem file given");
    }
  }
  if (problem_path.empty()) return usage_error("no problem file given");
  if (output_path.empty()) return usage_error("no output file given (-o RESULT.json)");
  try {
    std::ifstream in(problem_path, std::ios::binary);
    if (!in) return usage_error("cannot read '" + problem_path + "'");
    std::stringstream ss;
    ss << in.rdbuf();
    const auto slash = problem_path.find_last_of('/');
    const std::string base = slash == std::string::npos ? "." : problem_path.substr(0, slash == 0 ? 1 : slash);
    const std::string result = sdcp::verify_json(ss.str(), base, threads);
    const std::string tmp = output_path + ".tmp";
    {
      std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
      if (!out) return usage_error("cannot write '" + tmp + "'");
      out << result << '\n';
      if (!out.flush()) return usage_error("cannot write '" + tmp + "'");
    }
    if (std::rename(tmp.c_str(), output_path.c_str()) != 0) {
      std::remove(tmp.c_str());
      return usage_error("cannot rename '" + tmp + "' to '" + output_path + "'");
    }
  } catch (const sdcp::ProblemError& e) {
    std::fprintf(stderr, "sdcp-verify: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sdcp-verify: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
