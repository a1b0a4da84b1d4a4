// The verdict of a subset: whether its reach sets (the boxes at the samples, the flowpipe boxes
// between them) show the problem's property. Boxes only: "proved" needs every recorded box to
// pass, so an over-approximation never proves what a true state could break.
#include <cmath>

#include "reach_engine.hpp"

namespace sdcp::engine {

namespace {
Interval form(const Halfspace& h, const std::vector<Interval>& x) {
  Interval s(0.0);
  for (std::size_t v = 0; v < x.size(); ++v)
    if (h.coeff[v] != Interval(0.0)) s += h.coeff[v] * x[v];
  return s;
}
// Every point of x is in the property's set (the box, taken inward, and the half-space).
bool inside(const Property& pr, const std::vector<Interval>& x) {
  for (std::size_t v = 0; v < x.size(); ++v)
    if (pr.box[v] && !pr.box[v]->contains(x[v])) return false;
  return !pr.halfspace || form(*pr.halfspace, x).hi() <= pr.halfspace->rhs.lo();
}
// No point of x is in the avoided set (the box, taken outward, intersected with the half-space).
bool misses(const Property& pr, const std::vector<Interval>& x) {
  for (std::size_t v = 0; v < x.size(); ++v)
    if (pr.box[v] && (x[v].hi() < pr.box[v]->lo() || x[v].lo() > pr.box[v]->hi())) return true;
  return pr.halfspace && form(*pr.halfspace, x).lo() > pr.halfspace->rhs.hi();
}
}  // namespace

std::string verdict_of(const Problem& p, const SubsetResult& s) {
  const Property& pr = p.property;
  if (pr.kind == Property::Kind::none) return "none";
  if (s.status != "ok") return "unknown";
  const double T = p.period, slack = 1e-9 * T;  // sample k is at k T; the window is widened, never narrowed
  if (pr.kind == Property::Kind::reach) {
    if (pr.mode >= 0) {
      for (const BranchBox& b : s.steps.back()) if (b.mode != pr.mode) return "unknown";
      return "proved";
    }
    if (pr.at_sample) {
      const std::size_t k = *pr.at_sample;
      if (k >= s.steps.size() || s.steps[k].empty()) return "unknown";
      for (const BranchBox& b : s.steps[k]) if (!inside(pr, b.box)) return "unknown";
      return "proved";
    }
    for (std::size_t k : pr.at_flowpipes)  // between samples: every flowpipe that may hold the time
      if (k >= s.flowpipes.size() || s.flowpipes[k].empty() || !inside(pr, s.flowpipes[k])) return "unknown";
    return "proved";
  }
  const bool stay = pr.kind == Property::Kind::stay;
  auto holds = [&](const std::vector<Interval>& x) { return stay ? inside(pr, x) : misses(pr, x); };
  for (std::size_t k = 0; k < s.steps.size(); ++k) {
    const double t = static_cast<double>(k) * T;
    if (t >= pr.from - slack && t <= pr.to + slack)
      for (const BranchBox& b : s.steps[k]) if (!holds(b.box)) return "unknown";
    // the flowpipe into sample k covers [(k - 1) T, k T]; one that meets the window only at a
    // sample that is an end of it (exactly, as reals) is that sample's set there, checked above
    const bool touches_only = (pr.from_sample && *pr.from_sample == k) || (pr.to_sample && *pr.to_sample + 1 == k);
    if (pr.over_flowpipe && k >= 1 && k < s.flowpipes.size() && !s.flowpipes[k].empty() && t - T <= pr.to + slack &&
        t >= pr.from - slack && !touches_only)
      if (!holds(s.flowpipes[k])) return "unknown";
  }
  return "proved";
}

}  // namespace sdcp::engine
