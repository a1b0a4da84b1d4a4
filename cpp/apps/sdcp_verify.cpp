// sdcp-verify: reachability of a problem file (docs/problem-format.md), JSON in, JSON out.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "sdcp/problem.hpp"
#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

namespace {
const char* kUsage =
    "usage: sdcp-verify PROBLEM.json -o RESULT.json [--threads N]\n"
    "\n"
    "Computes per-step reachable boxes of the hybrid automaton in PROBLEM.json (format:\n"
    "docs/problem-format.md) and writes the result JSON (to a temporary file beside it, then renamed,\n"
    "so RESULT.json is complete or untouched; honours the umask).\n"
    "  -o, --output FILE   result file (required; must not be the problem or a file it reads)\n"
    "  --threads N         worker threads over initial subsets (0 = the problem's option, or all cores)\n"
    "  --version           the sdcp version (also in every result, \"sdcp_version\")\n"
    "  -h, --help          this text\n"
    "\n"
    "Exit status: 0 every subset finished (status ok); 3 the result is written but some subset\n"
    "stopped early (left_regions, no_bound, domain_error: the first is named on stderr); 2 bad\n"
    "input or options (nothing written); 130 interrupted (nothing written); 1 internal error.\n";

std::atomic<bool> g_interrupted{false};
extern "C" void on_signal(int) { g_interrupted = true; }

int fail(const std::string& what, int code = 2) {
  std::fprintf(stderr, "sdcp-verify: error: %s\n", what.c_str());
  return code;
}

bool same_file(const struct stat& a, const struct stat& b) { return a.st_dev == b.st_dev && a.st_ino == b.st_ino; }

std::string read_input(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw std::invalid_argument("cannot read '" + path + "': " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw std::invalid_argument("'" + path + "' is not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument("cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Writes text to path: an existing non-regular target (a device, a FIFO) is written in place, never
// replaced; otherwise a temporary file in the same folder (mode 0666 minus the umask) is renamed over it.
void write_output(const std::string& path, const std::string& text) {
  auto write_all = [&](int fd) {
    for (std::size_t done = 0; done < text.size();) {
      const ssize_t w = ::write(fd, text.data() + done, text.size() - done);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      done += static_cast<std::size_t>(w);
    }
    return true;
  };
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) {
    const int fd = ::open(path.c_str(), O_WRONLY);
    if (fd < 0) throw std::runtime_error("cannot write '" + path + "': " + std::strerror(errno));
    const bool ok = write_all(fd);
    ::close(fd);
    if (!ok) throw std::runtime_error("cannot write '" + path + "'");
    return;
  }
  std::string tmpl = path + ".XXXXXX";
  std::vector<char> name(tmpl.begin(), tmpl.end());
  name.push_back('\0');
  const int fd = ::mkstemp(name.data());
  if (fd < 0) throw std::runtime_error("cannot write beside '" + path + "': " + std::strerror(errno));
  const mode_t mask = ::umask(0);
  ::umask(mask);
  const bool ok = ::fchmod(fd, 0666 & ~mask) == 0 && write_all(fd) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok || std::rename(name.data(), path.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    std::remove(name.data());
    throw std::runtime_error("cannot write '" + path + "': " + why);
  }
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
      if (++i >= argc) return fail(a + " needs a file name (see --help)");
      output_path = argv[i];
    } else if (a == "--threads") {
      if (++i >= argc) return fail("--threads needs a number (see --help)");
      char* end = nullptr;
      const long t = std::strtol(argv[i], &end, 10);
      if (end == argv[i] || *end != '\0' || t < 0 || t > 1024) return fail("--threads must be an integer in [0, 1024]");
      threads = static_cast<int>(t);
    } else if (!a.empty() && a[0] == '-') {
      return fail("unknown option '" + a + "' (see --help)");
    } else if (problem_path.empty()) {
      problem_path = a;
    } else {
      return fail("more than one problem file given (see --help)");
    }
  }
  if (problem_path.empty()) return fail("no problem file given (see --help)");
  if (output_path.empty()) return fail("no output file given (-o RESULT.json)");
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  try {
    const std::string text = read_input(problem_path);
    const auto slash = problem_path.find_last_of('/');
    const std::string base = slash == std::string::npos ? "." : problem_path.substr(0, slash == 0 ? 1 : slash);
    const sdcp::Problem p = sdcp::parse_problem(text, base);
    // The output must not replace an input (compared by inode, not by spelling).
    struct stat out {};
    if (::stat(output_path.c_str(), &out) == 0 && S_ISREG(out.st_mode)) {
      std::vector<std::string> inputs{problem_path};
      inputs.insert(inputs.end(), p.input_files.begin(), p.input_files.end());
      for (const std::string& in : inputs) {
        struct stat st {};
        if (::stat(in.c_str(), &st) == 0 && same_file(st, out)) return fail("the output '" + output_path + "' is the input '" + in + "'");
      }
    }
    const sdcp::ReachResult r = sdcp::reach(p, threads, &g_interrupted);
    write_output(output_path, sdcp::result_json(p, r) + "\n");
    for (const sdcp::SubsetResult& s : r.subsets) {
      if (s.status == "ok") continue;
      std::fprintf(stderr, "sdcp-verify: subset %d: %s: %s\n", s.index, s.status.c_str(), s.error.c_str());
      return 3;
    }
  } catch (const sdcp::Cancelled&) {
    std::fprintf(stderr, "sdcp-verify: interrupted\n");
    return 130;
  } catch (const std::invalid_argument& e) {  // ProblemError and unreadable input
    return fail(e.what());
  } catch (const std::exception& e) {
    return fail(e.what(), 1);
  }
  return 0;
}
