// One step of the automaton on every branch: its update items in order (assignments, measurements
// with region or box branching, guarded jumps), each item first routed to the outcomes it meets,
// then finished there; the record of boxes per step.
#include "reach_engine.hpp"

#include <algorithm>
#include <cmath>

namespace sdcp::engine {

void SubsetEngine::run(const std::vector<Interval>& initial) {
  Branch b;
  b.mode = p_.initial_mode;
  b.values.assign(p_.value_size(), TaylorModel());
  b.known.assign(p_.value_size(), Interval::entire());
  for (std::size_t i = 0; i < p_.state_size(); ++i) {
    b.known[i] = initial[i];  // the model's range rounds outward; the true points are in the subset
    const auto [c, r] = center_radius(initial[i]);
    if (r == 0.0) b.values[i] = TaylorModel(Interval(c));
    else b.values[i] = TaylorModel::symbol(b.add_symbol(i), c, r);
  }
  // Tight model: the symbols made from here on (per step) stay linear at orders >= 2.
  full_order_symbols_ = static_cast<std::uint32_t>(b.ids.size());
  std::optional<LinearSymbols> linear;
  if (tight() && o_.linear_step_symbols) linear.emplace(full_order_symbols_);
  std::vector<Branch> branches{std::move(b)};
  record(branches);
  for (step_ = 0; step_ < p_.steps; ++step_) {
    if (cancel_ && cancel_->load()) throw Cancelled();
    flowpipe_.clear();
    branches = finish_step(step(std::move(branches)));
    record(branches);
  }
}

// One step of every branch, breadth-first: all branches take item i before any takes item i + 1,
// so those that reach the same outcome of an item can be compared there (opp drops a branch inside
// one shrink-wrapped there). The branches stay in place in `bs` (a split appends its copies);
// returns the finished ones in depth-first order.
std::vector<Branch> SubsetEngine::step(std::vector<Branch> bs) {
  std::vector<Branch> done;
  done.reserve(bs.size());
  for (std::size_t k = 0; k < bs.size(); ++k) {
    bs[k].flowpipe.clear();
    bs[k].family = -1;
    bs[k].path.assign(1, static_cast<std::uint32_t>(k));
  }
  auto point_less = [](const Arrival& x, const Arrival& y) {
    return x.mode != y.mode ? x.mode < y.mode : x.outcome < y.outcome;
  };
  std::vector<bool> drop;
  for (std::size_t i = 0; !bs.empty(); ++i) {
    at_.clear();
    fate_.assign(bs.size(), Fate::gone);
    const std::size_t before = bs.size();
    for (std::size_t k = 0; k < before; ++k) {
      if (i < items(bs[k]).size()) route(bs, k, i, at_);
      else fate_[k] = Fate::done;
    }
    fate_.resize(bs.size(), Fate::gone);
    // Branches at one outcome of one mode's item i go on the same way (stable: each keeps its order).
    if (!std::is_sorted(at_.begin(), at_.end(), point_less)) std::stable_sort(at_.begin(), at_.end(), point_less);
    for (std::size_t g = 0; g < at_.size();) {
      std::size_t e = g + 1;
      while (e < at_.size() && !point_less(at_[g], at_[e])) ++e;
      // Under opp a measurement meeting several regions always splits, so all at one outcome
      // had the same noise bound.
      drop.clear();
      if (o_.merge == Merge::opp && e - g > 1) {
        std::vector<const Branch*> group;
        for (std::size_t a = g; a < e; ++a) group.push_back(&bs[at_[a].branch]);
        drop = inside_wrapped(group);
      }
      for (std::size_t a = g; a < e; ++a)
        if (drop.empty() || !drop[a - g]) fate_[at_[a].branch] = finish_item(bs[at_[a].branch], at_[a], i);
      g = e;
    }
    std::size_t w = 0;  // the branches that go on, kept in place
    for (std::size_t k = 0; k < bs.size(); ++k) {
      if (fate_[k] == Fate::done) done.push_back(std::move(bs[k]));
      if (fate_[k] != Fate::next) continue;
      if (w != k) bs[w] = std::move(bs[k]);
      ++w;
    }
    bs.resize(w);
  }
  if (done.size() > 1) std::sort(done.begin(), done.end(), [](const Branch& x, const Branch& y) { return x.path < y.path; });
  return done;
}

// The first part of item i on branch bs[k]: the outcomes it meets, each restricted to what it
// requires (a split appends copies of it to bs), recorded in `out`. An infeasible part records none.
void SubsetEngine::route(std::vector<Branch>& bs, std::size_t k, std::size_t i, std::vector<Arrival>& out) {
  Branch& b = bs[k];  // valid until bs grows
  const Item& it = items(b)[i];
  b.seq = 0;
  b.wrapped = false;
  const int mode = b.mode;
  switch (it.kind) {
    case Item::Kind::assign:
    case Item::Kind::flow: {
      out.push_back(Arrival{mode, 0, k});
      return;
    }
    case Item::Kind::measure: {
      const Bound& bd = it.bound;
      if (bd.kind != Bound::Kind::partition) {
        const double e = bd.kind == Bound::Kind::time ? bd.eta[static_cast<std::size_t>(step_)] : bd.eta[0];
        if (!std::isfinite(e)) throw NoBound("step " + std::to_string(step_) + " has no bound");
        out.push_back(Arrival{mode, 0, k, e});
        return;
      }
      // The set's box on the partition's axes; it must lie in the domain (else no bound holds).
      const std::size_t dims = bd.variables.size();
      std::vector<Interval>& x = box_buffer_;
      x.clear();
      for (std::size_t a = 0; a < dims; ++a) {
        const auto xa = value_box(b, static_cast<std::size_t>(bd.variables[a]));
        if (!xa) return;  // infeasible branch
        x.push_back(*xa);
      }
      auto describe = [&] {
        std::string d;
        for (std::size_t a = 0; a < dims; ++a) d += (a ? ", " : "") + p_.variables[static_cast<std::size_t>(bd.variables[a])] + " range " + to_string(x[a]);
        return "step " + std::to_string(step_) + ": " + d;
      };
      for (std::size_t a = 0; a < dims; ++a)
        if (!(step_ == 0 && it.initial_in_domain[a]) && !bd.domain[a].contains(x[a]))
          throw LeftRegions(describe() + " leaves the " + (dims == 1 ? "regions' range " : "partition's domain on that axis ") + to_string(bd.domain[a]));
      // Box r is lower < x <= upper on every axis (closed at the domain's lower edge); with
      // inexact edges a box reaches over the rounding of both of its edges.
      std::vector<std::size_t>& met = met_buffer_;
      met.clear();
      for (std::size_t r = 0; r < bd.eta.size(); ++r) {
        bool meets = true;
        for (std::size_t a = 0; a < dims && meets; ++a) {
          const double lo = bd.lower[r][a].lo();
          meets = (bd.at_domain_floor(r, a) ? x[a].hi() >= lo : x[a].hi() > lo) && x[a].lo() <= bd.upper[r][a].hi();
        }
        if (meets) met.push_back(r);
      }
      auto box_eta = [&](std::size_t r) {
        if (std::isfinite(bd.eta[r])) return bd.eta[r];
        std::string box;
        for (std::size_t a = 0; a < dims; ++a) box += (a ? " x " : "") + to_string(Interval(bd.lower[r][a].lo(), bd.upper[r][a].hi()));
        throw NoBound(describe() + " meets " + (dims == 1 ? "region " : "box ") + std::to_string(r) + " (" + box + "), which has no bound");
      };
      const std::uint64_t noise_id = symbol_id(step_, i, b.seq++);
      if (met.size() == 1 || o_.merge == Merge::max) {
        double e = 0.0;
        for (std::size_t r : met) e = std::fmax(e, box_eta(r));
        const auto r = static_cast<std::uint32_t>(met.size() == 1 ? met[0] : bd.eta.size());
        out.push_back(Arrival{mode, r, k, e, noise_id});
        return;
      }
      if (o_.merge == Merge::greedy) {
        shrink_wrap(b);
        if (b.family < 0) b.family = next_family_++;
      }
      const std::uint64_t seq_after = b.seq;
      for (std::size_t m = 0; m < met.size(); ++m) {
        const std::size_t r = met[m];
        const bool own = m + 1 == met.size();  // the last box takes the branch itself
        Branch copy;
        if (!own) copy = bs[k];
        Branch& child = own ? bs[k] : copy;
        bool feasible = true;  // contracted to the box on every axis
        for (std::size_t a = 0; a < dims && feasible; ++a) {
          const auto v = static_cast<std::size_t>(bd.variables[a]);
          const double lo = bd.lower[r][a].lo(), hi = bd.upper[r][a].hi();
          feasible = contract_to(child, v, lo, hi) && restrict(child, v, Interval(lo, hi));
        }
        if (!feasible) continue;
        child.seq = seq_after;
        child.path.push_back(static_cast<std::uint32_t>(m));
        const double e = box_eta(r);
        if (!own) bs.push_back(std::move(copy));
        out.push_back(Arrival{mode, static_cast<std::uint32_t>(r), own ? k : bs.size() - 1, e, noise_id});
      }
      return;
    }
    case Item::Kind::jump: {
      Interval gr;
      if (const auto h = half_line(it.guard, false)) {  // what is known about the variable bounds g too
        // guard_range's one-variable form and value_box, from one range of the variable
        const std::size_t v = h->first;
        const Interval xr = b.values[v].range();
        gr = guard_over(it.guard, v, xr);
        if (!overlaps(xr, b.known[v])) return;  // no true point: the branch is infeasible
        const Interval gk = guard_over(it.guard, v, intersect(xr, b.known[v]));
        if (overlaps(gr, gk)) gr = intersect(gr, gk);
      } else {
        gr = guard_range(b, it.guard);
      }
      // The guard holds where g <= 0 (g < 0 for a strict guard). Outcome 0: it holds, 1: not.
      const bool none = it.guard.strict ? gr.lo() >= 0 : gr.lo() > 0;
      const bool all = it.guard.strict ? gr.hi() < 0 : gr.hi() <= 0;
      if (none || all) {
        out.push_back(Arrival{mode, none ? 1u : 0u, k});
        return;
      }
      if (o_.merge == Merge::greedy) {  // the paper's greedy: shrink-wrap whenever a branch would split
        shrink_wrap(b);
        if (b.family < 0) b.family = next_family_++;
      }
      const TaylorModel gs = guard_model(b, it.guard);  // after greedy's shrink-wrap
      Branch in = b;
      const bool holds = contract(in, gs) && restrict_guard(in, it.guard, false);
      const bool fails = contract(b, -gs) && restrict_guard(b, it.guard, true);
      if (holds) {
        in.path.push_back(0);
        bs.push_back(std::move(in));
        out.push_back(Arrival{mode, 0, bs.size() - 1});
      }
      if (fails) {
        bs[k].path.push_back(1);
        out.push_back(Arrival{mode, 1, k});
      }
      return;
    }
  }
}

// The rest of item i at the outcome a reached: the assignment, the measurement with its noise, the
// jump. Says whether the branch's step ends here or it goes on.
SubsetEngine::Fate SubsetEngine::finish_item(Branch& b, const Arrival& a, std::size_t i) {
  const Item& it = items(b)[i];
  const auto var = static_cast<std::size_t>(it.variable);
  switch (it.kind) {
    case Item::Kind::assign:
      if (it.targets.size() > 1) {
        std::vector<TaylorModel> out = evaluate_outputs(it.expr, env(b, i));
        for (std::size_t t = 0; t < it.targets.size(); ++t) {
          const auto v = static_cast<std::size_t>(it.targets[t]);
          b.values[v] = std::move(out[t]);
          b.known[v] = Interval::entire();
        }
        break;
      }
      b.values[var] = evaluate(it.expr, env(b, i));
      b.known[var] = Interval::entire();
      break;
    case Item::Kind::measure: {
      TaylorModel y = evaluate(it.expr, env(b, i));
      // a time or constant bound's noise symbol comes after the expression's (its sequence number)
      const bool partition = it.bound.kind == Bound::Kind::partition;
      add_noise(b, y, a.eta, partition ? a.noise_id : symbol_id(step_, i, b.seq++));
      b.values[var] = std::move(y);
      b.known[var] = Interval::entire();
      break;
    }
    case Item::Kind::jump:
      if (a.outcome == 0 && apply_jump(b, it, i)) return Fate::done;
      break;
    case Item::Kind::flow:
      apply_flow(b, it, i);
      break;
  }
  return Fate::next;
}

// Applies the resets (simultaneously) and the mode change; true when the step ends here.
bool SubsetEngine::apply_jump(Branch& b, const Item& it, std::size_t i) {
  std::vector<TaylorModel> next;
  for (const auto& [v, e] : it.resets) next.push_back(evaluate(e, env(b, i)));
  for (std::size_t k = 0; k < next.size(); ++k) {
    const auto v = static_cast<std::size_t>(it.resets[k].first);
    b.values[v] = std::move(next[k]);
    b.known[v] = Interval::entire();
  }
  if (it.target_mode >= 0 && it.target_mode != b.mode) {
    b.mode = it.target_mode;
    return true;
  }
  return it.target_mode >= 0;
}

// The flow of item i: the integrated variables' models at the flow's end (truncated to the
// model's order; the tight model turns what that drops into a new symbol), and every state the
// flow passes through into this step's flowpipe box.
void SubsetEngine::apply_flow(Branch& b, const Item& it, std::size_t i) {
  const auto tau = static_cast<std::uint32_t>(b.ids.size());  // no model references it
  std::optional<LinearSymbols> linear;  // time at full order, like the initial set's symbols
  if (tight() && o_.linear_step_symbols) linear.emplace(full_order_symbols_, tau);
  FlowSettings settings = it.flow;
  settings.remainder_symbols = tight();  // the verisig model: the initial set's symbols only
  const FlowResult r = integrate_flow(it.ode, b.values, settings, tau);
  linear.reset();
  if (!r.ok) throw FlowNotValidated("step " + std::to_string(step_) + ": " + it.path + ": " + r.error);
  for (std::uint32_t k = 0; k < r.new_symbols; ++k) b.add_symbol(symbol_id(step_, i, b.seq++));  // tau, tau + 1, ...
  const std::size_t n = p_.state_size();
  std::vector<Interval> pipe(n);
  for (std::size_t v = 0; v < n; ++v) {
    const auto box = value_box(b, v);
    pipe[v] = box ? *box : b.values[v].range();  // held during the flow
  }
  for (std::size_t k = 0; k < it.ode.variables.size(); ++k) {
    const auto v = static_cast<std::size_t>(it.ode.variables[k]);
    pipe[v] = r.hull[k];
    TaylorModel m = r.end[k];
    m.truncate(o_.order);
    if (tight()) m.symbolize_remainder(b.add_symbol(symbol_id(step_, i, b.seq++)));
    b.values[v] = std::move(m);
    b.known[v] = r.end_box[k];  // the end model's range over halves of its symbols (the true value is in it)
  }
  auto join = [n](std::vector<Interval>& into, const std::vector<Interval>& x) {
    if (into.empty()) into = x;
    else for (std::size_t v = 0; v < n; ++v) into[v] = hull(into[v], x[v]);
  };
  join(b.flowpipe, pipe);
  join(flowpipe_, pipe);
}

void SubsetEngine::record(const std::vector<Branch>& bs) {
  std::vector<BranchBox> boxes;
  boxes.reserve(bs.size());
  for (const Branch& b : bs) {
    auto box = box_of(b, p_.state_size());
    if (box) boxes.push_back(BranchBox{b.mode, std::move(*box), b.flowpipe});
  }
  out_.max_branches = std::max(out_.max_branches, static_cast<int>(bs.size()));
  out_.steps.push_back(std::move(boxes));
  out_.flowpipes.push_back(flowpipe_);
}

}  // namespace sdcp::engine
