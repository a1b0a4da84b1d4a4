// The documented result JSON of a reach run (docs/problem-format.md, "Result").
#include <optional>

#include "sdcp/json_writer.hpp"
#include "sdcp/reach.hpp"
#include "sdcp/version.hpp"

namespace sdcp {

namespace {
void put_box(JsonWriter& w, const std::vector<Interval>& box) {
  w.begin_array();
  for (const Interval& x : box) w.begin_array().number(x.lo()).number(x.hi()).end_array();
  w.end_array();
}

// h becomes the hull of h and box (box itself when h is none yet).
void join_into(std::optional<std::vector<Interval>>& h, const std::vector<Interval>& box) {
  if (!h) {
    h = box;
    return;
  }
  for (std::size_t v = 0; v < box.size(); ++v) (*h)[v] = hull((*h)[v], box[v]);
}
}  // namespace

// Written as it goes (200 subsets hold ~20 k step objects), every object's keys in alphabetical
// order: the text an nlohmann document of the same values dumps.
std::string result_json(const Problem& p, const ReachResult& r) {
  const Options& o = p.options;
  const std::size_t K = static_cast<std::size_t>(p.steps) + 1;
  // A subset's step k is missing when it stopped before it (or failed with nothing kept there).
  auto missing = [&](const SubsetResult& s, std::size_t k) { return k >= s.steps.size() || (s.steps[k].empty() && s.status != "ok"); };
  std::string status = "ok", verdict = p.property.kind == Property::Kind::none ? "none" : "proved";
  int max_branches = 0, cap_hits = 0, wraps = 0;
  std::vector<std::vector<std::optional<std::vector<Interval>>>> hulls;  // [subset][step]
  std::vector<std::optional<std::vector<Interval>>> hull_all(K), pipe_all(K);
  const bool flows = p.has_flow();
  std::vector<bool> complete(K, true);
  std::vector<long long> branch_count(K, 0);
  for (const SubsetResult& s : r.subsets) {
    if (status == "ok" && s.status != "ok") status = s.status;
    if (s.verdict != "proved" && verdict == "proved") verdict = "unknown";
    max_branches = std::max(max_branches, s.max_branches);
    cap_hits += s.branch_cap_hits;
    wraps += s.shrink_wraps;
    auto& mine = hulls.emplace_back(K);
    for (std::size_t k = 0; k < K; ++k) {
      if (missing(s, k)) {
        complete[k] = false;
        continue;
      }
      branch_count[k] += static_cast<long long>(s.steps[k].size());
      for (const BranchBox& b : s.steps[k]) join_into(mine[k], b.box);  // none when no branch was kept
      if (mine[k]) join_into(hull_all[k], *mine[k]);
      if (k < s.flowpipes.size() && !s.flowpipes[k].empty()) join_into(pipe_all[k], s.flowpipes[k]);
    }
  }
  auto put_hull = [](JsonWriter& w, const std::optional<std::vector<Interval>>& h) {
    if (h) put_box(w, *h);
    else w.null();
  };

  JsonWriter w;
  w.begin_object().key("branch_cap_hits").integer(cap_hits).key("format").string("sdcp-result/1");
  w.key("max_branches").integer(max_branches).key("model").string(name_of(o.model)).key("modes").begin_array();
  for (const Mode& m : p.modes) w.string(m.name);
  w.end_array().key("options").begin_object();
  w.key("linear_step_symbols").boolean(o.linear_step_symbols);
  w.key("max_branches").integer(o.max_branches).key("max_symbols").integer(o.max_symbols);
  w.key("merge").string(name_of(o.merge)).key("model").string(name_of(o.model));
  w.key("neuron_slope").string(o.neuron_slope == NeuronSlope::secant ? "secant" : "min-range");
  w.key("order").integer(o.order).key("record_branches").boolean(o.record_branches);
  w.key("shrink_wrap").begin_object().key("remainder_abs").number(o.shrink_wrap_abs);
  w.key("remainder_rel").number(o.shrink_wrap_rel).end_object().end_object();
  w.key("sdcp_version").string(version).key("shrink_wraps").integer(wraps).key("status").string(status);
  w.key("steps").begin_array();
  for (std::size_t k = 0; k < K; ++k) {
    w.begin_object().key("branches").integer(branch_count[k]);
    if (flows) {
      w.key("flowpipe");
      put_hull(w, complete[k] ? pipe_all[k] : std::nullopt);
    }
    w.key("hull");
    put_hull(w, complete[k] ? hull_all[k] : std::nullopt);
    w.key("k").integer(static_cast<long long>(k)).end_object();
  }
  w.end_array().key("steps_count").integer(p.steps).key("subset_count").integer(static_cast<long long>(r.subsets.size()));
  w.key("subsets").begin_array();
  for (std::size_t i = 0; i < r.subsets.size(); ++i) {
    const SubsetResult& s = r.subsets[i];
    w.begin_object().key("branch_cap_hits").integer(s.branch_cap_hits).key("error");
    if (s.error.empty()) w.null();
    else w.string(s.error);
    w.key("index").integer(s.index).key("initial");
    put_box(w, s.initial);
    w.key("max_branches").integer(s.max_branches).key("shrink_wraps").integer(s.shrink_wraps);
    w.key("status").string(s.status).key("steps").begin_array();
    for (std::size_t k = 0; k < K; ++k) {
      w.begin_object();
      if (!missing(s, k)) {
        w.key("branch_count").integer(static_cast<long long>(s.steps[k].size()));
        if (o.record_branches) {
          w.key("branches").begin_array();
          for (const BranchBox& b : s.steps[k]) {
            w.begin_object().key("box");
            put_box(w, b.box);
            if (flows) {
              w.key("flowpipe");
              if (b.flowpipe.empty()) w.null();
              else put_box(w, b.flowpipe);
            }
            w.key("mode").string(p.modes[static_cast<std::size_t>(b.mode)].name).end_object();
          }
          w.end_array();
        }
        if (flows) {
          w.key("flowpipe");
          if (k < s.flowpipes.size() && !s.flowpipes[k].empty()) put_box(w, s.flowpipes[k]);
          else w.null();
        }
      }
      w.key("hull");
      put_hull(w, hulls[i][k]);
      w.key("k").integer(static_cast<long long>(k)).end_object();
    }
    w.end_array().key("time_s").number(s.time_s).key("verdict").string(s.verdict).end_object();
  }
  w.end_array().key("threads").integer(r.threads).key("time_s").number(r.time_s).key("variables").begin_array();
  for (const std::string& v : p.variables) w.string(v);
  w.end_array().key("verdict").string(status == "ok" ? verdict : "unknown").end_object();
  return w.take();
}

std::string verify_json(const std::string& problem_json, const std::string& base_dir, int threads) {
  const Problem p = parse_problem(problem_json, base_dir);
  return result_json(p, reach(p, threads));
}

}  // namespace sdcp
