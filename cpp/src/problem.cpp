// Problem-file parsing and checking (docs/problem-format.md).
#include "sdcp/problem.hpp"

#include <algorithm>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>

#include "sdcp/json_reader.hpp"
#include <regex>
#include <set>
#include <sstream>

namespace sdcp {

const char* name_of(Model m) { return m == Model::tight ? "tight" : "verisig"; }
const char* name_of(Merge m) {
  switch (m) {
    case Merge::none: return "none";
    case Merge::opp: return "opp";
    case Merge::greedy: return "greedy";
    case Merge::join: return "join";
    case Merge::max: return "max";
  }
  return "?";
}

namespace {
using json = nlohmann::json;

// Messages are one line: control characters from the file (a key with a newline) are escaped.
[[noreturn]] void fail(const std::string& path, const std::string& what) {
  std::string msg;
  for (const char c : path + ": " + what) {
    if (static_cast<unsigned char>(c) >= 0x20 && c != 0x7f) {
      msg += c;
    } else {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", static_cast<unsigned>(static_cast<unsigned char>(c)));
      msg += hex;
    }
  }
  throw ProblemError(msg);
}

void check_keys(const json& j, const std::string& path, std::initializer_list<const char*> allowed) {
  if (!j.is_object()) fail(path, "must be an object");
  for (const auto& [k, v] : j.items()) {
    bool ok = false;
    for (const char* a : allowed) ok = ok || k == a;
    if (!ok) {
      std::string list;
      for (const char* a : allowed) list += std::string(list.empty() ? "" : ", ") + a;
      fail(path + "." + k, "unknown key (allowed: " + list + ")");
    }
  }
}
const json& need(const json& j, const std::string& key, const std::string& path) {
  if (!j.contains(key)) fail(path + "." + key, "missing");
  return j.at(key);
}
double number(const json& j, const std::string& path) {
  if (!j.is_number()) fail(path, "must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) fail(path, "must be finite");
  return v;
}
long integer(const json& j, const std::string& path, long lo, long hi) {
  if (!j.is_number_integer()) {
    if (j.is_number_float() && std::nearbyint(j.get<double>()) == j.get<double>()) {
      // accept 3.0 as 3
    } else {
      fail(path, "must be an integer");
    }
  }
  const double v = j.get<double>();
  if (v < static_cast<double>(lo) || v > static_cast<double>(hi))
    fail(path, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<long>(v);
}
std::string text(const json& j, const std::string& path) {
  if (!j.is_string()) fail(path, "must be a string");
  return j.get<std::string>();
}
std::vector<double> numbers(const json& j, const std::string& path) {
  if (!j.is_array()) fail(path, "must be a list of numbers");
  std::vector<double> out;
  for (std::size_t i = 0; i < j.size(); ++i) out.push_back(number(j[i], path + "[" + std::to_string(i) + "]"));
  return out;
}
// The real number written, enclosed (json_reader.hpp): a bound is rounded up, a set outward.
Interval enclosed(const JsonDocument& doc, const json& j, const std::string& path) {
  number(j, path);
  try {
    return doc.enclosure(j);
  } catch (const std::invalid_argument& e) {
    fail(path, e.what());
  }
}
// [lo, hi] as written: `outward` encloses the real interval (a set that must be covered), else
// the doubles inside it (a set a proof must stay in).
Interval pair(const JsonDocument& doc, const json& j, const std::string& path, bool outward) {
  if (!j.is_array() || j.size() != 2) fail(path, "must be [lo, hi]");
  const Interval lo = enclosed(doc, j[0], path + "[0]"), hi = enclosed(doc, j[1], path + "[1]");
  if (doc.decimal(j[1]) < doc.decimal(j[0])) fail(path, "lo > hi");  // as reals: the same double may be two numbers
  if (outward) return Interval(lo.lo(), hi.hi());
  if (lo.hi() > hi.lo()) fail(path, "lo > hi (after rounding inward)");
  return Interval(lo.hi(), hi.lo());
}
void check_name(const std::string& name, const std::string& path) {
  static const std::regex re("[A-Za-z_][A-Za-z0-9_]*");
  static const std::set<std::string> reserved{"cos", "sin", "exp", "tanh", "sigmoid", "relu"};
  if (!std::regex_match(name, re)) fail(path, "'" + name + "' is not a valid name");
  if (reserved.count(name)) fail(path, "'" + name + "' is a built-in function name");
}
std::string read_file(const std::string& file, const std::string& path) {
  struct stat st {};
  if (::stat(file.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) fail(path, "'" + file + "' is not a regular file");
  std::ifstream in(file, std::ios::binary);
  if (!in) fail(path, "cannot read '" + file + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Network parse_network(const json& j, const std::string& path, const std::string& base_dir, std::vector<std::string>& files) {
  check_keys(j, path, {"yaml", "polar", "layers"});
  if (j.contains("yaml") + j.contains("polar") + j.contains("layers") != 1) fail(path, "give exactly one of 'yaml', 'polar' or 'layers'");
  try {
    for (const char* format : {"yaml", "polar"}) {
      if (!j.contains(format)) continue;
      std::string file = text(j.at(format), path + "." + format);
      if (!file.empty() && file[0] != '/') file = base_dir + "/" + file;
      files.push_back(file);
      const std::string content = read_file(file, path + "." + format);
      return format == std::string("yaml") ? Network::from_verisig_yaml(content) : Network::from_polar_text(content);
    }
    const json& ls = j.at("layers");
    if (!ls.is_array() || ls.empty()) fail(path + ".layers", "must be a non-empty list");
    std::vector<Layer> layers;
    for (std::size_t l = 0; l < ls.size(); ++l) {
      const std::string lp = path + ".layers[" + std::to_string(l) + "]";
      check_keys(ls[l], lp, {"weights", "biases", "activation"});
      Layer L;
      const json& w = need(ls[l], "weights", lp);
      if (!w.is_array()) fail(lp + ".weights", "must be a list of rows");
      for (std::size_t r = 0; r < w.size(); ++r) L.weights.push_back(numbers(w[r], lp + ".weights[" + std::to_string(r) + "]"));
      L.biases = numbers(need(ls[l], "biases", lp), lp + ".biases");
      try {
        L.activation = activation_from_name(text(need(ls[l], "activation", lp), lp + ".activation"));
      } catch (const std::invalid_argument& e) {
        if (dynamic_cast<const ProblemError*>(&e)) throw;
        fail(lp + ".activation", e.what());
      }
      layers.push_back(std::move(L));
    }
    return Network(std::move(layers));
  } catch (const ProblemError&) {
    throw;
  } catch (const std::invalid_argument& e) {
    fail(path, e.what());
  }
}

struct Scope {
  const Problem& p;
  const JsonDocument& doc;
  NameTable names() const {
    NameTable t;
    t.variable = [this](const std::string& n) {
      for (std::size_t i = 0; i < p.variables.size(); ++i) if (p.variables[i] == n) return static_cast<int>(i);
      for (std::size_t i = 0; i < p.locals.size(); ++i) if (p.locals[i] == n) return static_cast<int>(p.variables.size() + i);
      return -1;
    };
    t.network = [this](const std::string& n) {
      for (std::size_t i = 0; i < p.network_names.size(); ++i) if (p.network_names[i] == n) return static_cast<int>(i);
      return -1;
    };
    t.network_inputs = [this](int i) { return p.networks[static_cast<std::size_t>(i)].inputs(); };
    t.network_outputs = [this](int i) { return p.networks[static_cast<std::size_t>(i)].outputs(); };
    return t;
  }
  int variable(const std::string& n) const { return names().variable(n); }
};

Expr parse_expr(const json& j, const std::string& path, const Scope& scope, bool all_outputs = false) {
  try {
    return parse_expression(text(j, path), scope.names(), all_outputs);
  } catch (const ExpressionError& e) {
    fail(path, e.what());
  }
}

Guard parse_guard(const json& j, const std::string& path, const Scope& scope) {
  const std::string g = text(j, path);
  static const std::regex op_re("(<=|>=|<|>)");
  std::smatch m;
  if (!std::regex_search(g, m, op_re)) fail(path, "a guard needs one of < <= > >= (\"" + g + "\")");
  const std::string lhs = m.prefix().str(), rhs = m.suffix().str(), op = m.str(1);
  if (std::regex_search(rhs, op_re)) fail(path, "a guard has exactly one comparison (\"" + g + "\")");
  const std::size_t n = scope.p.value_size();
  Expr l, r;
  try {
    l = parse_expression(lhs, scope.names());
    r = parse_expression(rhs, scope.names());
  } catch (const ExpressionError& e) {
    fail(path, e.what());
  }
  auto fl = linear_form(l, n), fr = linear_form(r, n);
  if (!fl || !fr) fail(path, "a guard must be linear in the variables (\"" + g + "\")");
  // lhs <= rhs  <=>  lhs - rhs <= 0 ; lhs >= rhs  <=>  rhs - lhs <= 0
  const bool less = op[0] == '<';
  Guard out;
  out.text = g;
  out.strict = op.size() == 1;
  out.coeff.resize(n, Interval(0.0));
  for (std::size_t i = 0; i < n; ++i) out.coeff[i] = less ? fl->first[i] - fr->first[i] : fr->first[i] - fl->first[i];
  out.constant = less ? fl->second - fr->second : fr->second - fl->second;
  return out;
}

// A noise bound as written, rounded up; null (no bound: no data were seen there) is +inf where
// `allow_null`, so the engine stops a subset that meets it instead of assuming anything.
double eta_value(const JsonDocument& doc, const json& j, const std::string& path, bool allow_null) {
  if (j.is_null()) {
    if (allow_null) return rounding::kInf;
    fail(path, "must be a number (null, no bound, is allowed only per region or per step)");
  }
  const double e = enclosed(doc, j, path).hi();
  if (e < 0) fail(path, "must be >= 0");
  return e;
}
std::vector<double> etas(const JsonDocument& doc, const json& j, const std::string& path, bool allow_null) {
  if (!j.is_array()) fail(path, "must be a list of numbers");
  std::vector<double> out;
  for (std::size_t i = 0; i < j.size(); ++i) out.push_back(eta_value(doc, j[i], path + "[" + std::to_string(i) + "]", allow_null));
  return out;
}

int state_variable(const json& j, const std::string& path, const Scope& scope) {
  const std::string var = text(j, path);
  const int v = scope.variable(var);
  if (v < 0 || v >= static_cast<int>(scope.p.state_size())) fail(path, "unknown state variable '" + var + "'");
  return v;
}

// Boxes tile their hull exactly, checked on the reals written (two edges with the same nearest
// double are still two edges): every cell of the grid of all their edges lies in exactly one box.
// A gap would be a state with no bound, an overlap two bounds. O(M log M + cells): each box marks
// the grid cells it covers.
using Corners = std::vector<std::vector<Decimal>>;  // [box][axis], the reals written
void check_tiling(const Corners& lower, const Corners& upper, const std::string& path) {
  const std::size_t k = lower.front().size(), M = lower.size();
  std::vector<std::vector<Decimal>> cuts(k);
  for (std::size_t a = 0; a < k; ++a) {
    for (std::size_t i = 0; i < M; ++i) {
      cuts[a].push_back(lower[i][a]);
      cuts[a].push_back(upper[i][a]);
    }
    std::sort(cuts[a].begin(), cuts[a].end());
    cuts[a].erase(std::unique(cuts[a].begin(), cuts[a].end()), cuts[a].end());
  }
  double cells = 1;
  for (const auto& c : cuts) cells *= static_cast<double>(c.size() - 1);
  if (cells > 1e7) fail(path + ".boxes", "more than 10^7 grid cells to check the tiling; use fewer boxes");
  auto index = [&](std::size_t a, const Decimal& x) {
    return static_cast<std::size_t>(std::lower_bound(cuts[a].begin(), cuts[a].end(), x) - cuts[a].begin());
  };
  auto cell_text = [&](const std::vector<std::size_t>& idx) {
    std::string cell;
    for (std::size_t a = 0; a < k; ++a) {
      const Interval lo = decimal_enclosure(cuts[a][idx[a]].text()), hi = decimal_enclosure(cuts[a][idx[a] + 1].text());
      cell += (a ? " x " : "") + to_string(Interval(lo.lo(), hi.hi()));
    }
    return cell;
  };
  std::vector<std::uint8_t> covered(static_cast<std::size_t>(cells), 0);
  std::vector<std::size_t> from(k), to(k), idx(k);
  for (std::size_t i = 0; i < M; ++i) {
    for (std::size_t a = 0; a < k; ++a) {
      from[a] = index(a, lower[i][a]);
      to[a] = index(a, upper[i][a]);
    }
    idx = from;
    for (;;) {  // every cell of box i: idx over [from, to) on each axis
      std::size_t flat = 0;
      for (std::size_t a = k; a-- > 0;) flat = flat * (cuts[a].size() - 1) + idx[a];
      if (covered[flat]) fail(path + ".boxes", "boxes overlap at " + cell_text(idx));
      covered[flat] = 1;
      std::size_t a = 0;
      while (a < k && ++idx[a] >= to[a]) idx[a] = from[a], ++a;
      if (a == k) break;
    }
  }
  std::fill(idx.begin(), idx.end(), 0);
  for (std::size_t flat = 0; flat < covered.size(); ++flat) {
    if (!covered[flat]) {
      std::size_t rest = flat;
      for (std::size_t a = 0; a < k; ++a) idx[a] = rest % (cuts[a].size() - 1), rest /= cuts[a].size() - 1;
      fail(path + ".boxes", "the boxes leave a gap at " + cell_text(idx));
    }
  }
}

// The domain the bound covers, taken inward on each axis (from the lowest edge's enclosure's upper
// end to the highest edge's lower end): a state the engine lets through is then surely inside the
// written domain, where some box's bound holds.
void finish_partition(Bound& b, const std::vector<Interval>& floor, const std::vector<Interval>& ceiling, const std::string& path) {
  const std::size_t k = b.variables.size();
  b.floor = floor;
  b.domain.clear();
  for (std::size_t a = 0; a < k; ++a) {
    if (!(floor[a].hi() <= ceiling[a].lo())) fail(path, "the domain is narrower than the rounding of its edges");
    b.domain.emplace_back(floor[a].hi(), ceiling[a].lo());
  }
  if (b.eta.size() != b.lower.size())
    fail(path + ".eta", "has " + std::to_string(b.eta.size()) + " entries, expected one per " + (k == 1 ? "region" : "box") + " (" + std::to_string(b.lower.size()) + ")");
  bool any = false;
  for (double e : b.eta) any = any || std::isfinite(e);
  if (!any) fail(path + ".eta", std::string("no ") + (k == 1 ? "region" : "box") + " has a bound");
}

Bound parse_bound(const json& j, const std::string& path, const Scope& scope, int steps) {
  if (!j.is_object()) fail(path, "must be an object");
  Bound b;
  const std::string kind = text(need(j, "kind", path), path + ".kind");
  if (kind == "region") {
    b.kind = Bound::Kind::partition;
    b.variables = {state_variable(need(j, "variable", path), path + ".variable", scope)};
    const json& edges = need(j, "edges", path);
    if (!edges.is_array()) fail(path + ".edges", "must be a list of numbers");
    std::vector<Interval> e;
    for (std::size_t i = 0; i < edges.size(); ++i) e.push_back(enclosed(scope.doc, edges[i], path + ".edges[" + std::to_string(i) + "]"));
    if (e.size() < 2) fail(path + ".edges", "needs at least two edges");
    for (std::size_t i = 1; i < e.size(); ++i) {
      if (!(edges[i].get<double>() > edges[i - 1].get<double>())) fail(path + ".edges[" + std::to_string(i) + "]", "edges must be strictly increasing (a region would be empty or the regions would overlap)");
      b.lower.push_back({e[i - 1]});
      b.upper.push_back({e[i]});
    }
    b.eta = etas(scope.doc, need(j, "eta", path), path + ".eta", true);
    b.floor_written = {scope.doc.decimal(edges[0])};
    b.ceiling_written = {scope.doc.decimal(edges[edges.size() - 1])};
    finish_partition(b, {e.front()}, {e.back()}, path);
  } else if (kind == "partition") {
    b.kind = Bound::Kind::partition;
    const json& vars = need(j, "variables", path);
    if (!vars.is_array() || vars.empty()) fail(path + ".variables", "must be a non-empty list of state variables");
    for (std::size_t a = 0; a < vars.size(); ++a) {
      const int v = state_variable(vars[a], path + ".variables[" + std::to_string(a) + "]", scope);
      for (int w : b.variables) if (w == v) fail(path + ".variables[" + std::to_string(a) + "]", "variable named twice");
      b.variables.push_back(v);
    }
    const std::size_t k = b.variables.size();
    const json& boxes = need(j, "boxes", path);
    if (!boxes.is_array() || boxes.empty()) fail(path + ".boxes", "must be a non-empty list of boxes");
    Corners given_lo, given_hi;
    for (std::size_t i = 0; i < boxes.size(); ++i) {
      const std::string bp = path + ".boxes[" + std::to_string(i) + "]";
      if (!boxes[i].is_array() || boxes[i].size() != k) fail(bp, "must be a list of " + std::to_string(k) + " intervals [lo, hi], one per variable");
      std::vector<Interval> lo, hi;
      given_lo.emplace_back();
      given_hi.emplace_back();
      for (std::size_t a = 0; a < k; ++a) {
        const std::string ap = bp + "[" + std::to_string(a) + "]";
        if (!boxes[i][a].is_array() || boxes[i][a].size() != 2) fail(ap, "must be [lo, hi]");
        lo.push_back(enclosed(scope.doc, boxes[i][a][0], ap + "[0]"));
        hi.push_back(enclosed(scope.doc, boxes[i][a][1], ap + "[1]"));
        given_lo.back().push_back(scope.doc.decimal(boxes[i][a][0]));
        given_hi.back().push_back(scope.doc.decimal(boxes[i][a][1]));
        if (!(given_lo.back().back() < given_hi.back().back())) fail(ap, "a box needs lo < hi");
      }
      b.lower.push_back(std::move(lo));
      b.upper.push_back(std::move(hi));
    }
    b.eta = etas(scope.doc, need(j, "eta", path), path + ".eta", true);
    check_tiling(given_lo, given_hi, path);
    // The tiling is exact, so the lowest and highest edges on each axis are the hull's.
    std::vector<Interval> floor(k), ceiling(k);
    for (std::size_t a = 0; a < k; ++a) {
      std::size_t lo_box = 0, hi_box = 0;
      for (std::size_t i = 1; i < given_lo.size(); ++i) {
        if (given_lo[i][a] < given_lo[lo_box][a]) lo_box = i;
        if (given_hi[hi_box][a] < given_hi[i][a]) hi_box = i;
      }
      floor[a] = b.lower[lo_box][a];
      ceiling[a] = b.upper[hi_box][a];
      b.floor_written.push_back(given_lo[lo_box][a]);
      b.ceiling_written.push_back(given_hi[hi_box][a]);
    }
    finish_partition(b, floor, ceiling, path);
  } else if (kind == "time") {
    b.kind = Bound::Kind::time;
    b.eta = etas(scope.doc, need(j, "eta", path), path + ".eta", true);
    if (static_cast<int>(b.eta.size()) < steps)
      fail(path + ".eta", "has " + std::to_string(b.eta.size()) + " entries, the problem has " + std::to_string(steps) + " steps");
  } else if (kind == "constant") {
    b.kind = Bound::Kind::constant;
    b.eta = {eta_value(scope.doc, need(j, "eta", path), path + ".eta", false)};
  } else {
    fail(path + ".kind", "must be 'region', 'partition', 'time' or 'constant'");
  }
  return b;
}

// Locals must be assigned before they are read within a step (they hold nothing at its start).
void check_reads(const Expr& e, const std::vector<bool>& defined, const Problem& p, const std::string& path) {
  std::vector<int> used;
  e.variables(used);
  for (int v : used) {
    if (!defined[static_cast<std::size_t>(v)])
      fail(path, "reads local '" + p.locals[static_cast<std::size_t>(v) - p.state_size()] + "' before it is assigned in this step");
  }
}

// {"odes": {var: expr}, "duration": d, "step": h | "adaptive", "tolerance": tol, "order": k}:
// x' = f(x) over state variables, every other value held (the control over the period).
void parse_flow(const json& j, const std::string& path, const Scope& scope, const std::vector<bool>& defined, Item& item) {
  if (!j.is_object()) fail(path, "must be an object with 'odes', 'duration' and 'step'");
  check_keys(j, path, {"odes", "duration", "step", "tolerance", "min_step", "max_step", "order", "max_halvings", "precondition"});
  const Problem& p = scope.p;
  const json& odes = need(j, "odes", path);
  if (!odes.is_object() || odes.empty()) fail(path + ".odes", "must be an object state variable -> derivative expression");
  for (const auto& [name, e] : odes.items()) {
    const std::string ep = path + ".odes." + name;
    const int v = scope.variable(name);
    if (v < 0 || v >= static_cast<int>(p.state_size())) fail(ep, "'" + name + "' is not a state variable (only states have derivatives)");
    Expr ex = parse_expr(e, ep, scope);
    // The right-hand side is a function of the values: no network (a held control is a value the
    // update computed before) and no interval constant (a disturbance is a state with derivative 0).
    std::function<void(const Expr&)> plain = [&](const Expr& x) {
      if (x.kind == Expr::Kind::call) fail(ep, "no network calls inside an ODE: compute the control before the flow item and hold it");
      if (x.kind == Expr::Kind::interval) fail(ep, "no interval constants inside an ODE: a bounded disturbance is a state with derivative 0 and an interval initial value");
      for (const Expr& a : x.args) plain(a);
    };
    plain(ex);
    check_reads(ex, defined, p, ep);
    item.ode.variables.push_back(v);
    item.ode.rhs.push_back(std::move(ex));
  }
  const Interval duration = enclosed(scope.doc, need(j, "duration", path), path + ".duration");
  if (!(duration.lo() > 0)) fail(path + ".duration", "must be > 0");
  item.flow.duration = duration;
  const json& st = need(j, "step", path);
  if (st.is_string()) {
    if (st.get<std::string>() != "adaptive") fail(path + ".step", "must be a number or \"adaptive\"");
    item.flow.adaptive = true;
    item.flow.step = duration.hi() / 8;
    if (!j.contains("tolerance")) fail(path + ".tolerance", "missing (adaptive steps need the remainder growth per step aimed at)");
    // the step stays in [min_step, max_step] (Flow*'s adaptive range); at min_step a validated
    // step is taken even when its remainder exceeds the tolerance (it is sound, only wider)
    if (j.contains("max_step")) {
      item.flow.step = number(j.at("max_step"), path + ".max_step");
      if (!(item.flow.step > 0) || item.flow.step > duration.hi()) fail(path + ".max_step", "must be > 0 and at most the duration");
    }
    item.flow.max_step = item.flow.step;
    if (j.contains("min_step")) {
      item.flow.min_step = number(j.at("min_step"), path + ".min_step");
      if (!(item.flow.min_step > 0) || item.flow.min_step > item.flow.step) fail(path + ".min_step", "must be > 0 and at most max_step");
    }
  } else {
    for (const char* k : {"min_step", "max_step"})
      if (j.contains(k)) fail(path + "." + k, "applies to \"step\": \"adaptive\" only");
    item.flow.step = number(st, path + ".step");
    if (!(item.flow.step > 0)) fail(path + ".step", "must be > 0");
    if (item.flow.step > duration.hi()) fail(path + ".step", "is longer than the duration");
    if (duration.hi() / item.flow.step > 1e7) fail(path + ".step", "more than 10^7 integration steps per flow");
  }
  if (j.contains("tolerance")) {
    if (!item.flow.adaptive) fail(path + ".tolerance", "applies to \"step\": \"adaptive\" only");
    item.flow.tolerance = number(j.at("tolerance"), path + ".tolerance");
    if (!(item.flow.tolerance > 0)) fail(path + ".tolerance", "must be > 0");
  }
  // Order 1 (total degree) cannot hold a product of the state's symbols and time: every step's
  // dependence on the initial state would go into the remainder (the flowpipe widens and soon fails).
  if (j.contains("order")) item.flow.order = static_cast<int>(integer(j.at("order"), path + ".order", 2, kMaxOrder));
  if (j.contains("max_halvings")) item.flow.max_halvings = static_cast<int>(integer(j.at("max_halvings"), path + ".max_halvings", 0, 40));
  // Preconditioned steps (FlowSettings::precondition): by default with adaptive steps, whose long
  // steps they keep tight; fixed short steps are as tight without and cheaper.
  item.flow.precondition = item.flow.adaptive;
  if (j.contains("precondition")) {
    if (!j.at("precondition").is_boolean()) fail(path + ".precondition", "must be true or false");
    item.flow.precondition = j.at("precondition").get<bool>();
  }
}

// The property: reach (a mode, or a box at a time), stay (a box and/or a half-space, in a time
// window), avoid (never meets a box and/or a half-space). Boxes a proof must stay in are taken
// inward, boxes it must avoid outward (the real sets written).
Property parse_property(const json& pr, const std::string& PP, const Scope& scope, bool any_flow) {
  const Problem& p = scope.p;
  Property prop;
  if (!pr.is_object()) fail(PP, "must be an object with a 'kind'");
  const std::string kind = text(need(pr, "kind", PP), PP + ".kind");
  if (kind == "reach") {
    prop.kind = Property::Kind::reach;
    check_keys(pr, PP, {"kind", "mode", "box", "halfspace", "at"});
    if (pr.contains("mode")) {
      if (pr.contains("box") || pr.contains("halfspace") || pr.contains("at")) fail(PP, "a reach property names a mode or a box/half-space with 'at', not both");
      const std::string m = text(pr.at("mode"), PP + ".mode");
      for (std::size_t i = 0; i < p.modes.size(); ++i) if (p.modes[i].name == m) prop.mode = static_cast<int>(i);
      if (prop.mode < 0) fail(PP + ".mode", "unknown mode '" + m + "'");
      return prop;
    }
    if (!pr.contains("box") && !pr.contains("halfspace")) fail(PP, "a reach property needs a 'mode', or a 'box' or 'halfspace' with 'at'");
    const json& aj = need(pr, "at", PP);
    const Interval at = enclosed(scope.doc, aj, PP + ".at");
    if (at.lo() < 0) fail(PP + ".at", "must be >= 0");
    if (!std::isfinite(p.period)) fail(PP, "times need one control period, but the flow items have different durations");
    const Decimal period = any_flow ? *p.period_written : *Decimal::read("1");
    if (period.times(static_cast<std::uint64_t>(p.steps)) < scope.doc.decimal(aj))  // as reals: no set is computed after it
      fail(PP + ".at", "is after the last step (" + period.times(static_cast<std::uint64_t>(p.steps)).text() + ")");
    const double k = at.mid() / p.period;
    const auto nearest = static_cast<std::uint64_t>(std::llround(k));
    if (period.times(nearest) == scope.doc.decimal(aj)) {
      prop.at_sample = static_cast<std::size_t>(nearest);  // exactly k periods
    } else {
      if (!any_flow) fail(PP + ".at", "without a flow item, times are step counts: an integer");
      // between samples; near one (rounding could put it on either side), both of its neighbours
      if (std::fabs(k - static_cast<double>(nearest)) < 1e-6) {
        if (nearest >= 1) prop.at_flowpipes.push_back(static_cast<std::size_t>(nearest));
        if (static_cast<long>(nearest) + 1 <= p.steps) prop.at_flowpipes.push_back(static_cast<std::size_t>(nearest) + 1);
      } else {
        prop.at_flowpipes.push_back(static_cast<std::size_t>(std::ceil(k)));
      }
    }
  } else if (kind == "stay" || kind == "avoid") {
    prop.kind = kind == "stay" ? Property::Kind::stay : Property::Kind::avoid;
    check_keys(pr, PP, {"kind", "box", "halfspace", "over", "from", "to"});
    if (!pr.contains("box") && !pr.contains("halfspace")) fail(PP, "needs a 'box' or a 'halfspace'");
    prop.over_flowpipe = any_flow;
    if (pr.contains("over")) {
      const std::string over = text(pr.at("over"), PP + ".over");
      if (over != "samples" && over != "flowpipe") fail(PP + ".over", "must be 'samples' or 'flowpipe'");
      if (over == "flowpipe" && !any_flow) fail(PP + ".over", "'flowpipe' needs a mode with a flow item");
      prop.over_flowpipe = over == "flowpipe";
    }
    // The window is widened to the rounding of its ends (more instants checked, never fewer).
    if (pr.contains("from")) prop.from = enclosed(scope.doc, pr.at("from"), PP + ".from").lo();
    if (pr.contains("to")) prop.to = enclosed(scope.doc, pr.at("to"), PP + ".to").hi();
    if (prop.from < 0 || prop.to < prop.from) fail(PP, "needs 0 <= from <= to");
    // A window end that is exactly a sample (as reals): the flowpipe that only touches the window
    // there meets it at that sample alone, which the sample's own check covers.
    // Only where the sample is the flow's end (start): no item after (before) a flow writes a state.
    bool ends_at_sample = true, starts_at_sample = true;
    for (const Mode& m : p.modes) {
      std::size_t flow_at = m.update.size();
      for (std::size_t i = 0; i < m.update.size(); ++i) if (m.update[i].kind == Item::Kind::flow) flow_at = std::min(flow_at, i);
      if (flow_at == m.update.size()) continue;
      for (std::size_t i = 0; i < m.update.size(); ++i) {
        const Item& it = m.update[i];
        bool writes = false;
        if (it.kind == Item::Kind::assign) for (int v : it.targets) writes = writes || v < static_cast<int>(p.state_size());
        if (it.kind == Item::Kind::measure) writes = it.variable < static_cast<int>(p.state_size());
        if (it.kind == Item::Kind::jump) for (const auto& r : it.resets) writes = writes || r.first < static_cast<int>(p.state_size());
        if (it.kind == Item::Kind::flow && i > flow_at) writes = true;  // a second flow: the first one's end is no sample
        if (writes && i < flow_at) starts_at_sample = false;
        if (writes && i > flow_at) ends_at_sample = false;
      }
    }
    if (std::isfinite(p.period) && any_flow) {
      const Decimal period = *p.period_written;
      auto sample_at = [&](const char* key) -> std::optional<std::size_t> {
        if (!pr.contains(key)) return std::nullopt;
        const Decimal d = scope.doc.decimal(pr.at(key));
        const double k = enclosed(scope.doc, pr.at(key), PP + "." + key).mid() / p.period;
        if (!(k >= 0.0 && k < 1e15)) return std::nullopt;
        const auto nearest = static_cast<std::uint64_t>(std::llround(k));
        if (period.times(nearest) == d) return static_cast<std::size_t>(nearest);
        return std::nullopt;
      };
      if (ends_at_sample) prop.from_sample = sample_at("from");
      if (starts_at_sample) prop.to_sample = sample_at("to");
    }
  } else {
    fail(PP + ".kind", "must be 'reach', 'stay' or 'avoid'");
  }
  if ((pr.contains("from") || pr.contains("to")) && !std::isfinite(p.period))
    fail(PP, "times need one control period, but the flow items have different durations");
  const bool outward = prop.kind == Property::Kind::avoid;
  prop.box.assign(p.state_size(), std::nullopt);
  if (pr.contains("box")) {
    const json& b = pr.at("box");
    if (!b.is_object() || b.empty()) fail(PP + ".box", "must be an object variable -> [lo, hi]");
    for (const auto& [name, v] : b.items()) {
      const int i = scope.variable(name);
      if (i < 0 || i >= static_cast<int>(p.state_size())) fail(PP + ".box." + name, "unknown state variable '" + name + "'");
      prop.box[static_cast<std::size_t>(i)] = pair(scope.doc, v, PP + ".box." + name, outward);
    }
  }
  if (pr.contains("halfspace")) {
    const json& h = pr.at("halfspace");
    const std::string HP = PP + ".halfspace";
    if (!h.is_object()) fail(HP, "must be {\"coeffs\": {variable: c}, \"rhs\": r} (sum c x <= r)");
    check_keys(h, HP, {"coeffs", "rhs"});
    Halfspace hs;
    hs.coeff.assign(p.state_size(), Interval(0.0));
    const json& c = need(h, "coeffs", HP);
    if (!c.is_object() || c.empty()) fail(HP + ".coeffs", "must be an object state variable -> number");
    for (const auto& [name, v] : c.items()) {
      const int i = scope.variable(name);
      if (i < 0 || i >= static_cast<int>(p.state_size())) fail(HP + ".coeffs." + name, "unknown state variable '" + name + "'");
      hs.coeff[static_cast<std::size_t>(i)] = enclosed(scope.doc, v, HP + ".coeffs." + name);
    }
    hs.rhs = enclosed(scope.doc, need(h, "rhs", HP), HP + ".rhs");
    prop.halfspace = hs;
  }
  return prop;
}

}  // namespace

std::vector<std::vector<Interval>> Problem::subsets() const {
  std::vector<std::vector<Interval>> out{initial_box};
  for (int v : split_order) {
    const auto vi = static_cast<std::size_t>(v);
    const int n = split[vi];
    std::vector<std::vector<Interval>> next;
    for (const auto& box : out) {
      const Interval x = box[vi];
      for (int i = 0; i < n; ++i) {
        // Edges in interval arithmetic; each part takes the outer rounding of its edges, so the
        // parts cover [lo, hi] (the end points themselves are exact).
        auto edge = [&](int k) {
          if (k == 0) return Interval(x.lo());
          if (k == n) return Interval(x.hi());
          return Interval(x.lo()) + (Interval(x.hi()) - Interval(x.lo())) * Interval(k) / Interval(n);
        };
        auto b = box;
        b[vi] = Interval(edge(i).lo(), std::fmax(edge(i).lo(), edge(i + 1).hi()));
        next.push_back(b);
      }
    }
    out = std::move(next);
  }
  return out;
}

Problem parse_problem(const std::string& json_text, const std::string& base_dir) {
  std::unique_ptr<JsonDocument> doc;
  try {
    doc = std::make_unique<JsonDocument>(json_text);
  } catch (const std::invalid_argument& e) {
    fail("problem", std::string("invalid JSON: ") + e.what());
  }
  const json& j = doc->root();
  const std::string P = "problem";
  check_keys(j, P, {"format", "description", "variables", "locals", "initial", "steps", "modes", "networks", "property", "options"});
  if (text(need(j, "format", P), P + ".format") != "sdcp-problem/1") fail(P + ".format", "must be \"sdcp-problem/1\"");
  Problem p;
  std::set<std::string> seen;
  auto names = [&](const char* key, std::vector<std::string>& out, bool required) {
    if (!j.contains(key)) {
      if (required) fail(P + "." + key, "missing");
      return;
    }
    const json& a = j.at(key);
    if (!a.is_array()) fail(P + "." + key, "must be a list of names");
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string path = P + "." + key + "[" + std::to_string(i) + "]";
      const std::string n = text(a[i], path);
      check_name(n, path);
      if (!seen.insert(n).second) fail(path, "duplicate name '" + n + "'");
      out.push_back(n);
    }
  };
  names("variables", p.variables, true);
  if (p.variables.empty()) fail(P + ".variables", "needs at least one state variable");
  names("locals", p.locals, false);
  p.steps = static_cast<int>(integer(need(j, "steps", P), P + ".steps", 0, 1000000));

  if (j.contains("networks")) {
    const json& nets = j.at("networks");
    if (!nets.is_object()) fail(P + ".networks", "must be an object name -> network");
    for (const auto& [name, nj] : nets.items()) {
      const std::string path = P + ".networks." + name;
      check_name(name, path);
      if (!seen.insert(name).second) fail(path, "name '" + name + "' is already used");
      Network net = parse_network(nj, path, base_dir, p.input_files);
      p.network_names.push_back(name);
      p.networks.push_back(std::move(net));
    }
  }

  // Modes (names first, so jumps can name any mode).
  const json& modes = need(j, "modes", P);
  if (!modes.is_object() || modes.empty()) fail(P + ".modes", "must be a non-empty object name -> {update: [...]}");
  for (const auto& [name, mj] : modes.items()) {
    check_name(name, P + ".modes." + name);
    p.modes.push_back(Mode{name, {}});
  }
  auto mode_index = [&](const std::string& n) {
    for (std::size_t i = 0; i < p.modes.size(); ++i) if (p.modes[i].name == n) return static_cast<int>(i);
    return -1;
  };

  // Initial set.
  const json& init = need(j, "initial", P);
  const std::string IP = P + ".initial";
  check_keys(init, IP, {"mode", "box", "split"});
  const std::string m0 = text(need(init, "mode", IP), IP + ".mode");
  p.initial_mode = mode_index(m0);
  if (p.initial_mode < 0) fail(IP + ".mode", "unknown mode '" + m0 + "'");
  const json& box = need(init, "box", IP);
  if (!box.is_object()) fail(IP + ".box", "must be an object variable -> [lo, hi]");
  Scope scope{p, *doc};
  p.initial_box.assign(p.state_size(), Interval(0.0));
  std::vector<bool> given(p.state_size(), false);
  std::vector<std::pair<Decimal, Decimal>> initial_written(p.state_size());  // the box's reals
  for (const auto& [name, v] : box.items()) {
    const int i = scope.variable(name);
    if (i < 0 || i >= static_cast<int>(p.state_size())) fail(IP + ".box." + name, "unknown state variable '" + name + "'");
    p.initial_box[static_cast<std::size_t>(i)] = pair(*doc, v, IP + ".box." + name, true);
    initial_written[static_cast<std::size_t>(i)] = {doc->decimal(v[0]), doc->decimal(v[1])};
    given[static_cast<std::size_t>(i)] = true;
  }
  for (std::size_t i = 0; i < given.size(); ++i) if (!given[i]) fail(IP + ".box", "missing state variable '" + p.variables[i] + "'");
  p.split.assign(p.state_size(), 1);
  if (init.contains("split")) {
    const json& s = init.at("split");
    if (!s.is_object()) fail(IP + ".split", "must be an object variable -> count");
    for (const auto& [name, v] : s.items()) {
      const int i = scope.variable(name);
      if (i < 0 || i >= static_cast<int>(p.state_size())) fail(IP + ".split." + name, "unknown state variable '" + name + "'");
      p.split[static_cast<std::size_t>(i)] = static_cast<int>(integer(v, IP + ".split." + name, 1, 10000000));
      p.split_order.push_back(i);
    }
    long total = 1;
    for (int c : p.split) {
      total *= c;
      if (total > 10000000) fail(IP + ".split", "more than 10,000,000 subsets");
    }
  }
  {  // the result holds a box per subset, step and variable (more with branches): say so up front
    double subsets = 1;
    for (int c : p.split) subsets *= c;
    const double need = subsets * (p.steps + 1.0) * static_cast<double>(p.state_size()) * 120.0;  // bytes, JSON text included
    const double have = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGE_SIZE));
    if (have > 0 && need > 0.5 * have) {
      char msg[256];
      std::snprintf(msg, sizeof msg, "%.0f subsets x %d steps need about %.1f GiB for the result, more than half of this machine's %.1f GiB: use fewer subsets or steps",
                    subsets, p.steps + 1, need / 1073741824.0, have / 1073741824.0);
      fail(IP + ".split", msg);
    }
  }

  // Update lists.
  bool any_flow = false;
  for (auto& mode : p.modes) {
    const std::string MP = P + ".modes." + mode.name;
    const json& mj = modes.at(mode.name);
    check_keys(mj, MP, {"update"});
    const json& up = need(mj, "update", MP);
    if (!up.is_array()) fail(MP + ".update", "must be a list");
    std::vector<bool> defined(p.value_size(), false);
    for (std::size_t i = 0; i < p.state_size(); ++i) defined[i] = true;
    const bool initial_mode = &mode == &p.modes[static_cast<std::size_t>(p.initial_mode)];
    std::vector<bool> written(p.state_size(), false);  // assigned earlier in this update
    for (std::size_t k = 0; k < up.size(); ++k) {
      const std::string IPth = MP + ".update[" + std::to_string(k) + "]";
      const json& it = up[k];
      Item item;
      item.path = IPth;
      auto target = [&](const json& v, const std::string& path) {
        const std::string n = text(v, path);
        const int i = scope.variable(n);
        if (i < 0) fail(path, "unknown variable '" + n + "'");
        return i;
      };
      if (it.is_object() && it.contains("assign")) {
        check_keys(it, IPth, {"assign", "expr"});
        item.kind = Item::Kind::assign;
        const json& as = it.at("assign");
        if (as.is_array()) {  // every output of one network call: ["u1", "u2"] = net(...)
          if (as.empty()) fail(IPth + ".assign", "must name at least one variable");
          for (std::size_t t = 0; t < as.size(); ++t) {
            const int v = target(as[t], IPth + ".assign[" + std::to_string(t) + "]");
            for (int w : item.targets) if (w == v) fail(IPth + ".assign", "names '" + text(as[t], IPth) + "' twice");
            item.targets.push_back(v);
          }
          item.expr = parse_expr(need(it, "expr", IPth), IPth + ".expr", scope, true);
          if (item.expr.kind != Expr::Kind::call || item.expr.output >= 0)
            fail(IPth + ".expr", "an assignment of several variables takes one network call without an index, net(...)");
          if (item.expr.outputs != item.targets.size())
            fail(IPth + ".assign", "names " + std::to_string(item.targets.size()) + " variable(s), the network has " +
                                       std::to_string(item.expr.outputs) + " output(s)");
        } else {
          item.targets = {target(as, IPth + ".assign")};
          item.expr = parse_expr(need(it, "expr", IPth), IPth + ".expr", scope);
        }
        item.variable = item.targets.front();
        check_reads(item.expr, defined, p, IPth + ".expr");
        for (int v : item.targets) {
          if (v < static_cast<int>(p.state_size())) written[static_cast<std::size_t>(v)] = true;
          defined[static_cast<std::size_t>(v)] = true;
        }
      } else if (it.is_object() && it.contains("measure")) {
        check_keys(it, IPth, {"measure", "expr", "bound"});
        item.kind = Item::Kind::measure;
        item.variable = target(it.at("measure"), IPth + ".measure");
        item.expr = parse_expr(need(it, "expr", IPth), IPth + ".expr", scope);
        check_reads(item.expr, defined, p, IPth + ".expr");
        item.bound = parse_bound(need(it, "bound", IPth), IPth + ".bound", scope, p.steps);
        for (std::size_t a = 0; a < item.bound.variables.size(); ++a) {
          const auto v = static_cast<std::size_t>(item.bound.variables[a]);
          item.initial_in_domain.push_back(initial_mode && !written[v] && !(initial_written[v].first < item.bound.floor_written[a]) &&
                                           !(item.bound.ceiling_written[a] < initial_written[v].second));
        }
        defined[static_cast<std::size_t>(item.variable)] = true;
        if (item.variable < static_cast<int>(p.state_size())) written[static_cast<std::size_t>(item.variable)] = true;
      } else if (it.is_object() && it.contains("jump")) {
        check_keys(it, IPth, {"jump"});
        const json& jj = it.at("jump");
        const std::string JP = IPth + ".jump";
        check_keys(jj, JP, {"guard", "reset", "target"});
        item.kind = Item::Kind::jump;
        item.guard = parse_guard(need(jj, "guard", JP), JP + ".guard", scope);
        for (std::size_t v = 0; v < p.value_size(); ++v) {
          if (!defined[v] && item.guard.coeff[v] != Interval(0.0))
            fail(JP + ".guard", "reads local '" + p.locals[v - p.state_size()] + "' before it is assigned in this step");
        }
        if (jj.contains("reset")) {
          const json& r = jj.at("reset");
          if (!r.is_object()) fail(JP + ".reset", "must be an object variable -> expression");
          for (const auto& [name, e] : r.items()) {
            const int v = scope.variable(name);
            if (v < 0) fail(JP + ".reset." + name, "unknown variable '" + name + "'");
            if (v < static_cast<int>(p.state_size())) written[static_cast<std::size_t>(v)] = true;  // conservative: a reset ends the step
            Expr ex = parse_expr(e, JP + ".reset." + name, scope);
            check_reads(ex, defined, p, JP + ".reset." + name);
            item.resets.emplace_back(v, std::move(ex));
          }
        }
        if (jj.contains("target")) {
          const std::string t = text(jj.at("target"), JP + ".target");
          item.target_mode = mode_index(t);
          if (item.target_mode < 0) fail(JP + ".target", "unknown mode '" + t + "'");
        }
        if (item.resets.empty() && item.target_mode < 0) fail(JP, "a jump needs a reset or a target");
      } else if (it.is_object() && it.contains("flow")) {
        check_keys(it, IPth, {"flow"});
        item.kind = Item::Kind::flow;
        parse_flow(it.at("flow"), IPth + ".flow", scope, defined, item);
        for (int v : item.ode.variables) written[static_cast<std::size_t>(v)] = true;
        // one control period for the property's times (several different flows, as reals: no time scale)
        const Decimal d = doc->decimal(it.at("flow").at("duration"));
        if (!any_flow) {
          p.period = item.flow.duration.mid();
          p.period_written = d;
        } else if (!p.period_written || !(*p.period_written == d)) {
          p.period = std::nan("");
          p.period_written.reset();
        }
        any_flow = true;
      } else {
        fail(IPth, "must be an object with 'assign', 'measure', 'jump' or 'flow'");
      }
      mode.update.push_back(std::move(item));
    }
  }

  if (j.contains("property")) {
    p.property = parse_property(j.at("property"), P + ".property", scope, any_flow);
  }

  Options& o = p.options;
  bool order_given = false, merge_given = false;
  if (j.contains("options")) {
    const json& oj = j.at("options");
    const std::string OP = P + ".options";
    check_keys(oj, OP, {"model", "order", "neuron_slope", "max_symbols", "linear_step_symbols", "shrink_wrap", "merge", "max_branches", "record_branches", "threads"});
    if (oj.contains("model")) {
      const std::string m = text(oj.at("model"), OP + ".model");
      if (m == "tight") o.model = Model::tight;
      else if (m == "verisig") o.model = Model::verisig;
      else fail(OP + ".model", "must be 'tight' or 'verisig'");
    }
    if (oj.contains("order")) {
      o.order = static_cast<int>(integer(oj.at("order"), OP + ".order", 1, kMaxOrder));
      order_given = true;
    }
    if (oj.contains("neuron_slope")) {
      const std::string s = text(oj.at("neuron_slope"), OP + ".neuron_slope");
      if (s == "min-range") o.neuron_slope = NeuronSlope::min_range;
      else if (s == "secant") o.neuron_slope = NeuronSlope::secant;
      else fail(OP + ".neuron_slope", "must be 'min-range' or 'secant'");
    }
    if (oj.contains("max_symbols")) o.max_symbols = static_cast<int>(integer(oj.at("max_symbols"), OP + ".max_symbols", 4, 100000));
    if (oj.contains("shrink_wrap")) {
      const json& s = oj.at("shrink_wrap");
      check_keys(s, OP + ".shrink_wrap", {"remainder_abs", "remainder_rel"});
      if (s.contains("remainder_abs")) o.shrink_wrap_abs = number(s.at("remainder_abs"), OP + ".shrink_wrap.remainder_abs");
      if (s.contains("remainder_rel")) o.shrink_wrap_rel = number(s.at("remainder_rel"), OP + ".shrink_wrap.remainder_rel");
      if (o.shrink_wrap_abs < 0 || o.shrink_wrap_rel < 0) fail(OP + ".shrink_wrap", "thresholds must be >= 0");
    }
    if (oj.contains("merge")) {
      const std::string m = text(oj.at("merge"), OP + ".merge");
      const std::pair<const char*, Merge> all[] = {{"none", Merge::none}, {"opp", Merge::opp}, {"greedy", Merge::greedy},
                                                   {"join", Merge::join}, {"max", Merge::max}};
      bool found = false;
      for (const auto& [n, v] : all) if (m == n) { o.merge = v; found = true; }
      merge_given = true;
      if (!found) fail(OP + ".merge", "must be one of none, opp, greedy, join, max");
    }
    if (oj.contains("max_branches")) o.max_branches = static_cast<int>(integer(oj.at("max_branches"), OP + ".max_branches", 1, 10000000));
    if (oj.contains("linear_step_symbols")) {
      if (!oj.at("linear_step_symbols").is_boolean()) fail(OP + ".linear_step_symbols", "must be true or false");
      o.linear_step_symbols = oj.at("linear_step_symbols").get<bool>();
    }
    if (oj.contains("record_branches")) {
      if (!oj.at("record_branches").is_boolean()) fail(OP + ".record_branches", "must be true or false");
      o.record_branches = oj.at("record_branches").get<bool>();
    }
    if (oj.contains("threads")) o.threads = static_cast<int>(integer(oj.at("threads"), OP + ".threads", 0, 1024));
  }
  if (!order_given) o.order = o.model == Model::tight ? 1 : 3;
  // opp only acts on shrink-wrapped branches, which the tight model (almost) never has; in the
  // verisig model opp keeps hundreds of branches a subset (only end-of-step wraps may drop), so
  // greedy, the paper's other policy, is the default there.
  if (!merge_given) o.merge = o.model == Model::tight ? Merge::max : Merge::greedy;
  return p;
}

}  // namespace sdcp
