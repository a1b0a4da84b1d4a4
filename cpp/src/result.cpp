// The documented result JSON of a reach run (docs/problem-format.md, "Result").
#include <optional>
#include <nlohmann/json.hpp>

#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

namespace sdcp {

namespace {
nlohmann::json box_json(const std::vector<Interval>& box) {
  nlohmann::json a = nlohmann::json::array();
  for (const Interval& x : box) a.push_back({x.lo(), x.hi()});
  return a;
}
}  // namespace

std::string result_json(const Problem& p, const ReachResult& r) {
  using nlohmann::json;
  const Options& o = p.options;
  json out;
  out["format"] = "sdcp-result/1";
  out["sdcp_version"] = version;
  out["model"] = name_of(o.model);
  out["options"] = {{"model", name_of(o.model)}, {"order", o.order},
                    {"neuron_slope", o.neuron_slope == NeuronSlope::secant ? "secant" : "min-range"}, {"max_symbols", o.max_symbols},
                    {"shrink_wrap", {{"remainder_abs", o.shrink_wrap_abs}, {"remainder_rel", o.shrink_wrap_rel}}},
                    {"merge", name_of(o.merge)}, {"max_branches", o.max_branches}, {"record_branches", o.record_branches}};
  out["variables"] = p.variables;
  out["modes"] = json::array();
  for (const Mode& m : p.modes) out["modes"].push_back(m.name);
  out["steps_count"] = p.steps;
  out["subset_count"] = r.subsets.size();
  std::string status = "ok", verdict = p.property.kind == Property::Kind::none ? "none" : "proved";
  int max_branches = 0, cap_hits = 0, wraps = 0;
  json subsets = json::array();
  const std::size_t K = static_cast<std::size_t>(p.steps) + 1;
  std::vector<std::optional<std::vector<Interval>>> hull_all(K);
  std::vector<bool> complete(K, true);
  std::vector<long> branch_count(K, 0);
  for (const SubsetResult& s : r.subsets) {
    if (status == "ok" && s.status != "ok") status = s.status;
    if (s.verdict != "proved" && verdict == "proved") verdict = "unknown";
    max_branches = std::max(max_branches, s.max_branches);
    cap_hits += s.branch_cap_hits;
    wraps += s.shrink_wraps;
    json js;
    js["index"] = s.index;
    js["initial"] = box_json(s.initial);
    js["status"] = s.status;
    js["error"] = s.error.empty() ? json(nullptr) : json(s.error);
    js["verdict"] = s.verdict;
    js["time_s"] = s.time_s;
    js["max_branches"] = s.max_branches;
    js["branch_cap_hits"] = s.branch_cap_hits;
    js["shrink_wraps"] = s.shrink_wraps;
    json steps = json::array();
    for (std::size_t k = 0; k < K; ++k) {
      json st;
      st["k"] = k;
      if (k >= s.steps.size() || (s.steps[k].empty() && s.status != "ok")) {
        st["hull"] = nullptr;
        complete[k] = false;
        steps.push_back(st);
        continue;
      }
      std::optional<std::vector<Interval>> h;
      json brs = json::array();
      for (const BranchBox& b : s.steps[k]) {
        if (!h) h = b.box;
        else for (std::size_t v = 0; v < b.box.size(); ++v) (*h)[v] = hull((*h)[v], b.box[v]);
        if (o.record_branches) brs.push_back({{"mode", p.modes[static_cast<std::size_t>(b.mode)].name}, {"box", box_json(b.box)}});
      }
      branch_count[k] += static_cast<long>(s.steps[k].size());
      st["hull"] = h ? box_json(*h) : json(nullptr);
      st["branch_count"] = s.steps[k].size();
      if (o.record_branches) st["branches"] = brs;
      if (h) {
        if (!hull_all[k]) hull_all[k] = h;
        else for (std::size_t v = 0; v < h->size(); ++v) (*hull_all[k])[v] = hull((*hull_all[k])[v], (*h)[v]);
      }
      steps.push_back(st);
    }
    js["steps"] = steps;
    subsets.push_back(js);
  }
  json steps = json::array();
  for (std::size_t k = 0; k < K; ++k) {
    json st;
    st["k"] = k;
    st["hull"] = complete[k] && hull_all[k] ? box_json(*hull_all[k]) : json(nullptr);
    st["branches"] = branch_count[k];
    steps.push_back(st);
  }
  out["steps"] = steps;
  out["max_branches"] = max_branches;
  out["branch_cap_hits"] = cap_hits;
  out["shrink_wraps"] = wraps;
  out["time_s"] = r.time_s;
  out["threads"] = r.threads;
  out["verdict"] = status == "ok" ? verdict : "unknown";
  out["status"] = status;
  out["subsets"] = subsets;
  return out.dump();
}

std::string verify_json(const std::string& problem_json, const std::string& base_dir, int threads) {
  const Problem p = parse_problem(problem_json, base_dir);
  return result_json(p, reach(p, threads));
}

}  // namespace sdcp
