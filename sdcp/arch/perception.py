"""Perception on an ARCH plant (issue 30, section 4): the paper's method on a sampled-data loop.

One perception setting of the suite (suite.json's `perception` list, all of it data): an instance,
the state variables the controller perceives instead of reading them (x -> x_hat = x + w, a
`measured` quantity of the derived System), a seeded state-dependent sensor noise
w = sigma(x) z, sigma(x) = base + sum_v c_v |v| (z standard normal or uniform in [-1, 1], one draw
per perceived quantity and step, made by `System.simulate`), and the calibration: N closed-loop
runs from the calibration set (default the instance's initial set), the paper's seeded splits, the
time-series baseline (sdcp.conformal.timeseries through `Calibration.time`), 1-D regions over one
state variable and 2-D boxes over two (DP + ETDL, M regions each). Per bound: its coverage on the
held-out test split, the engine's verdict on the benchmark's property from the instance's initial
set (`reach.analyse`, flowpipes between samples, bisection where unknown, the bound checked by
`Bounds.check_use`), the max set size of one variable (one engine call on the instance's split),
and the soundness check: closed-loop runs under the bound at its extremes (`noise_patterns`)
inside the analysis's flowpipe boxes at every integration sub-step. The bounds (`made`), their
coverage, labels, numbers and table head are the study pipeline's (sdcp.experiments.study); the
driver (`run_setting`) is this module's: the section is part of `sdcp arch`'s table.md and
summary.json, not a study run folder.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..experiments.study import Method, _fmt, coverage_fields, finite_or_none, header, made, row_label
from ..io import interval, number, read_json

DISTRIBUTIONS = ("gaussian", "uniform")
G = ".4g"  # the section's number format (the study pipeline's _fmt with this spec)
_KEYS = {"instance", "perceive", "noise", "initial", "trajectories", "alpha", "seed", "line", "plane", "regions", "domains",
         "size", "check_samples"}


@dataclass(frozen=True)
class Noise:
    """w = sigma(x) z, sigma(x) = base + sum_v c_v |v|; z ~ N(0, 1) or U[-1, 1] per quantity and step."""

    distribution: str
    base: float
    abs: tuple[tuple[str, float], ...]

    def text(self, quantities: tuple[str, ...]) -> str:
        sigma = " + ".join([f"{self.base:g}"] + [f"{c:g} |{v}|" for v, c in self.abs])
        z = "N(0, 1)" if self.distribution == "gaussian" else "U[-1, 1]"
        return f"w = ({sigma}) z, z ~ {z} per step, independent for {', '.join(quantities)}"

    def model(self, variables: tuple[str, ...], m: int, seed: int) -> Any:
        """noise(x, k) -> (N, m) for System.simulate, seeded."""
        rng = np.random.default_rng([0xA7C4, int(seed)])
        cols = [(variables.index(v), c) for v, c in self.abs]

        def draw(x: np.ndarray, k: int) -> np.ndarray:
            sigma = np.full(x.shape[0], self.base) + sum((c * np.abs(x[:, i]) for i, c in cols), np.zeros(x.shape[0]))
            z = rng.standard_normal((x.shape[0], m)) if self.distribution == "gaussian" else rng.uniform(-1.0, 1.0, (x.shape[0], m))
            return sigma[:, None] * z
        return draw


@dataclass(frozen=True)
class Setting:
    """One `perception` entry of suite.json."""

    instance: str  # BENCHMARK/INSTANCE
    perceive: tuple[tuple[str, str], ...]  # (state variable, its estimate's name): the controller reads the estimate
    noise: Noise
    trajectories: int
    alpha: float
    seed: int
    line: str  # the 1-D regions' variable
    plane: tuple[str, str]  # the 2-D boxes' variables
    regions: tuple[int, ...]
    domains: dict[str, tuple[float, float]]
    size: str  # the variable whose max set size is reported
    check_samples: int
    initial: dict[str, tuple[float, float]] | None = None  # the calibration set (None: the instance's initial set)

    @property
    def quantities(self) -> tuple[str, ...]:
        return tuple(q for _, q in self.perceive)


def load_settings(path: Path) -> list[Setting]:
    """The suite file's `perception` list (empty when it has none)."""
    obj = read_json(path, "suite file", exact=True)
    items = obj.get("perception", []) if isinstance(obj, dict) else []
    what = f"suite file {path}: perception"
    if not isinstance(items, list):
        raise InputError(f"{what} must be a list of settings")
    return [_setting(e, f"{what}[{i}]") for i, e in enumerate(items)]


def _setting(e: Any, where: str) -> Setting:
    need = {"instance", "perceive", "noise", "trajectories", "line", "plane", "regions", "domains"}
    if not isinstance(e, dict) or not need <= set(e) or not set(e) <= _KEYS:
        raise InputError(f"{where} must have {', '.join(sorted(need))} (optional: alpha, seed, initial, size, check_samples); "
                         f"got {sorted(e) if isinstance(e, dict) else type(e).__name__}")
    if not isinstance(e["instance"], str) or "/" not in e["instance"]:
        raise InputError(f"{where}.instance must be BENCHMARK/INSTANCE, got {e['instance']!r}")
    p = e["perceive"]
    if not isinstance(p, dict) or not p or not all(isinstance(k, str) and isinstance(v, str) and v for k, v in p.items()):
        raise InputError(f"{where}.perceive must be {{state variable: name of its estimate}}")
    n = e["noise"]
    if not isinstance(n, dict) or not {"distribution", "base"} <= set(n) or not set(n) <= {"distribution", "base", "abs"} \
            or n["distribution"] not in DISTRIBUTIONS or not isinstance(n.get("abs", {}), dict):
        raise InputError(f"{where}.noise must be {{\"distribution\": {' or '.join(DISTRIBUTIONS)}, \"base\": s0, "
                         "\"abs\": {state variable: c}}: sigma = s0 + sum c |variable|")
    base = number(n["base"], f"{where}.noise.base")
    coeffs = tuple((v, number(c, f"{where}.noise.abs.{v}")) for v, c in n.get("abs", {}).items())
    if not (math.isfinite(base) and base >= 0) or not all(math.isfinite(c) and c >= 0 for _, c in coeffs) or base + sum(c for _, c in coeffs) <= 0:
        raise InputError(f"{where}.noise: base and abs coefficients must be finite, >= 0, not all 0")
    count = e["trajectories"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 20:
        raise InputError(f"{where}.trajectories must be an integer >= 20, got {count!r}")
    alpha = number(e.get("alpha", 0.05), f"{where}.alpha")
    if not 0 < alpha < 1:
        raise InputError(f"{where}.alpha must lie in (0, 1), got {alpha!r}")
    plane = e["plane"]
    if not (isinstance(plane, list) and len(plane) == 2 and all(isinstance(v, str) for v in plane) and plane[0] != plane[1]):
        raise InputError(f"{where}.plane must be two distinct state variables")
    regions = e["regions"]
    if not isinstance(regions, list) or not regions or not all(isinstance(m, int) and not isinstance(m, bool) and m >= 1 for m in regions):
        raise InputError(f"{where}.regions must be a non-empty list of positive integers (M)")
    if not isinstance(e["domains"], dict):
        raise InputError(f"{where}.domains must be {{state variable: [lo, hi]}}")
    domains = {v: interval(b, f"{where}.domains.{v}") for v, b in e["domains"].items()}
    for v in (e["line"], *plane):
        if v not in domains:
            raise InputError(f"{where}.domains needs {v!r} (a partition variable)")
    initial = e.get("initial")
    if initial is not None and (not isinstance(initial, dict) or not initial):
        raise InputError(f"{where}.initial must be {{variable: [lo, hi]}} (the calibration set)")
    seed, checks = e.get("seed", 0), e.get("check_samples", 200)
    for key, v in (("seed", seed), ("check_samples", checks)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InputError(f"{where}.{key} must be a non-negative integer, got {v!r}")
    size = e.get("size", next(iter(p)))
    return Setting(e["instance"], tuple(p.items()), Noise(n["distribution"], base, coeffs), count, alpha, seed, e["line"],
                   (plane[0], plane[1]), tuple(sorted(set(regions))), domains, size, checks,
                   None if initial is None else {v: interval(b, f"{where}.initial.{v}", point=True) for v, b in initial.items()})


def perceived_system(inst: Any, networks: Path, setting: Setting) -> Any:
    """The instance's System with the perceived variables read through `measured` estimates."""
    from ..system import System

    plain = inst.load(networks)  # checks the network file and the system as the suite does
    obj = copy.deepcopy(read_json(inst.system_path, "system file", exact=True))
    where = f"perception of {inst.key}"
    if obj.get("measured"):
        raise InputError(f"{where}: {inst.system_path.name} already perceives {[q['name'] for q in obj['measured']]}")
    inputs = obj["controller"]["inputs"]
    for v, q in setting.perceive:
        plain.index(v)
        if v not in inputs:
            raise InputError(f"{where}: the controller does not read {v!r} (its inputs: {', '.join(inputs)}), so it cannot perceive it")
    swap = dict(setting.perceive)
    obj["measured"] = [{"name": q, "expr": v} for v, q in setting.perceive]
    obj["controller"]["inputs"] = [swap.get(e, e) for e in inputs]
    system = System.from_json(obj, base=inst.system_path.parent, controller=plain.controller, what=f"{where} ({inst.system_path})")
    for v in (setting.line, *setting.plane, setting.size, *(v for v, _ in setting.noise.abs)):
        system.index(v)
    if setting.initial is not None:  # the bounds say nothing about runs from outside their data's set
        cal, ver = system.initial_box(setting.initial), system.initial_box(inst.initial)
        if not ((cal[:, 0] <= ver[:, 0]) & (ver[:, 1] <= cal[:, 1])).all():
            raise InputError(f"{where}: the calibration set 'initial' must contain the instance's initial set")
    return system


def methods(s: Setting) -> list[Method]:
    """The time baseline, 1-D regions on s.line and 2-D boxes on s.plane (the studies' Method: kind time | line | plane)."""
    line, plane = f"1-D regions on {s.line} (DP + ETDL)", f"2-D boxes on ({s.plane[0]}, {s.plane[1]}) (DP + ETDL)"
    return [Method("time"), *(Method("line", regions=m, text=line) for m in s.regions),
            *(Method("plane", regions=m, text=plane) for m in s.regions)]


def calibration_data(system: Any, s: Setting, initial: dict[str, tuple[float, float]], steps: int) -> Any:
    """N seeded runs from the calibration set under the noise model, as a TrajectorySet whose meta
    records the set and the controller (what its bounds are valid for)."""
    full = system.initial_box(s.initial or initial)
    # i.i.d. uniform starts (no corners): calibration and deployment runs must be exchangeable
    x0 = np.random.default_rng([0xA7C5, s.seed]).uniform(full[:, 0], full[:, 1], size=(s.trajectories, full.shape[0]))
    sim = system.simulate(x0, steps, s.noise.model(system.variables, len(s.perceive), s.seed))
    return system.trajectories(sim, {"initial": {v: [float(lo), float(hi)] for v, (lo, hi) in zip(system.variables, full)},
                                     "seed": s.seed, "noise": s.noise.text(s.quantities)})


def calibrate(trajs: Any, s: Setting) -> dict[str, Any]:
    """name -> (Bounds or None, {coverage, coverage_ci, reason}) for every method, one split seed."""
    from ..conformal import Calibration, PartitionCalibration

    line = Calibration(trajs, alpha=s.alpha, seed=s.seed, variable=s.line, domain=s.domains[s.line])
    plane = PartitionCalibration(trajs, list(s.plane), regions=s.regions, alpha=s.alpha, seed=s.seed,
                                 domains={v: s.domains[v] for v in s.plane})

    def make(m: Method) -> tuple[Any, Any]:
        if m.kind == "plane":
            return plane.state("dp", "etdl", m.regions), plane
        b = line.time(allow_infinite=True) if m.kind == "time" else line.state("dp", "etdl", m.regions, allow_infinite=True)
        b.variable = s.line  # Calibration's bounds name the position; these regions are over s.line
        return b, line

    out = {}
    for m in methods(s):
        b, cal, none = made(lambda m=m: make(m))  # no bound (too few trajectories, infinite): no coverage, never a success
        if b is None:
            out[m.name] = (None, {k: none[k] for k in ("reason", "coverage", "coverage_ci")})
            continue
        rep = cal.coverage(b)
        out[m.name] = (b, {"reason": "", **coverage_fields(rep), "test_trajectories": int(rep.n)})
    return out


def max_set_size(system: Any, bound: Any, inst: Any, variable: str, threads: int) -> dict[str, Any]:
    """One engine call from the instance's initial set (its split): status, verdict, the max over
    the steps of the hull width of `variable` (inf where the engine lost the set)."""
    from ..verify.reach import reach

    r = reach(system.problem(bound, inst.initial, subsets=inst.split or 1, steps=system.steps_for(inst.horizon)), threads=threads)
    return {"status": r.status, "size_verdict": r.verdict, "max_set_size": finite_or_none(r.max_set_size(variable))}


def sampled_check(system: Any, bound: Any, leaves: list[dict[str, Any]], inst: Any, n: int, seed: int) -> dict[str, Any]:
    """n runs from the initial set under the bound at its extremes (noise_patterns: random signs,
    uniform, constant sign, one switch; scale x eta at the visited state), inside the flowpipe boxes
    of the part they start in at every integration sub-step."""
    from ..system import noise_patterns
    from .check import check

    steps = system.steps_for(inst.horizon)
    x0 = system.sample_initial(inst.initial, n, seed)
    scale = noise_patterns(n, steps + 1, len(system.measured), np.random.default_rng([0xA7C6, seed]))
    sim = system.simulate(x0, steps, bounds=bound, scale=scale, substeps=True)
    c = check(leaves, x0, sim.states, sim.substates, system.variables)
    return {"runs": c.runs, "states": c.states, "escapes": c.escapes, "worst_excess": c.worst, "where": c.where,
            "stopped": int((~sim.alive).sum()), "violating": int(sim.violations(1e-6).sum()), "seed": seed}


def run_setting(s: Setting, inst: Any, networks: Path, args: Any, progress: bool = True) -> dict[str, Any]:
    """The section's data for one setting: the calibration, then per method its bound, coverage,
    verdict, set size and sampled check."""
    from tqdm import tqdm

    from . import reach

    system = perceived_system(inst, networks, s)
    steps = system.steps_for(inst.horizon)
    t0 = time.perf_counter()
    trajs = calibration_data(system, s, inst.initial, steps)
    sim_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    bounds = calibrate(trajs, s)
    cal_s = time.perf_counter() - t0
    rows = []
    for m in tqdm(methods(s), desc=f"perception {inst.key}", unit="bound", disable=None if progress else True):
        b, info = bounds[m.name]
        row: dict[str, Any] = {"name": m.name, "label": m.label, "kind": m.kind, "M": m.regions, **info}
        if b is None:
            row.update(verdict="unknown", status="no bound", max_set_size=None)
            rows.append(row)
            continue
        row["bound"] = b.to_json()
        a = reach.analyse(system, inst.initial, inst.horizon, inst.split, bounds=b, threads=args.threads,
                          budget_s=args.budget, max_depth=args.max_depth)
        row.update(verdict=a.verdict, reason=a.reason, parts=len(a.leaves), time_s=a.time_s, cpu_s=a.cpu_s,
                   **max_set_size(system, b, inst, s.size, args.threads))
        row["eta_max"] = float(np.nanmax(np.where(np.isfinite(b.eta), b.eta, np.nan)))
        if s.check_samples:
            row["check"] = sampled_check(system, b, a.leaves, inst, s.check_samples, s.seed + 1)
        rows.append(row)
    return {"instance": inst.key, "perceive": dict(s.perceive), "noise": s.noise.text(s.quantities),
            "calibration_initial": {v: list(b) for v, b in (s.initial or inst.initial).items()},
            "verify_initial": {v: list(b) for v, b in inst.initial.items()}, "property": system.property,
            "trajectories": s.trajectories, "alpha": s.alpha, "seed": s.seed, "steps": steps, "size_variable": s.size,
            "regions": list(s.regions), "line": s.line, "plane": list(s.plane), "domains": {v: list(d) for v, d in s.domains.items()},
            "simulate_s": sim_s, "calibrate_s": cal_s, "rows": rows, "comparison": compare(rows)}


def compare(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The time baseline against the best (smallest max set size) verified state-dependent bound."""
    base = next((r for r in rows if r["kind"] == "time"), None)
    state = [r for r in rows if r["kind"] != "time" and r.get("max_set_size") is not None]
    best = min(state, key=lambda r: (r["verdict"] != "verified", r["max_set_size"]), default=None)
    out: dict[str, Any] = {"baseline": base["name"] if base else None, "best_state": best["name"] if best else None}
    if base and best and base.get("max_set_size") and best.get("max_set_size") is not None:
        out["size_ratio"] = best["max_set_size"] / base["max_set_size"]  # < 1: the state-dependent set is smaller
    out["verified"] = sorted(r["name"] for r in rows if r["verdict"] == "verified")
    return out


def markdown(sections: list[dict[str, Any]]) -> str:
    lines: list[str] = []
    for sec in sections:
        init = ", ".join(f"{v} in [{lo:g}, {hi:g}]" for v, (lo, hi) in sec["verify_initial"].items())
        cal = ", ".join(f"{v} in [{lo:g}, {hi:g}]" for v, (lo, hi) in sec["calibration_initial"].items())
        seen = ", ".join(f"{q} = {v} + w" for v, q in sec["perceive"].items())
        lines += [f"## Perception on an ARCH plant: {sec['instance']}", "",
                  f"The controller reads {seen} instead of the true state; {sec['noise']} (seed {sec['seed']}). "
                  f"Calibration: {sec['trajectories']} closed-loop runs of {sec['steps']} steps from {cal}, the paper's splits "
                  f"(half test), alpha = {sec['alpha']:g}. Each bound is verified by the engine on the sampled-data loop "
                  f"(flowpipes between samples, bisection where unknown) from {init} with the benchmark's property "
                  f"{json.dumps(sec['property'])}; max set size: the widest {sec['size_variable']} hull over the steps (one engine call). "
                  "Coverage: held-out test runs within the bound at every step (95 % Clopper-Pearson). Sampled check: runs under "
                  "the bound at its extremes inside the flowpipe boxes at every integration sub-step.", "",
                  *header("bounds", "M", "coverage", "coverage 95% CI", "largest eta", f"max {sec['size_variable']} set size", "verdict",
                          "parts", "analysis (s)", "sampled runs (escapes)")]
        for r in sec["rows"]:
            ci = r["coverage_ci"]
            chk = r.get("check")
            lines.append(f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['coverage'], G)} | [{_fmt(ci[0], G)}, {_fmt(ci[1], G)}] | "
                         f"{_fmt(r.get('eta_max'), G)} | {_fmt(r['max_set_size'], G)} | **{r['verdict']}** | {r.get('parts', '-')} | "
                         f"{_fmt(r.get('time_s'), '.3g')} | {'-' if not chk else str(chk['runs']) + ' (' + str(chk['escapes']) + ')'} |")
        c = sec["comparison"]
        if c.get("size_ratio") is not None:
            word = "smaller" if c["size_ratio"] < 1 else "not smaller"
            lines += ["", f"Best state-dependent bound {c['best_state']}: max set size {c['size_ratio']:.3f} x the time baseline's ({word})."]
        notes = [f"- {row_label(r)}: {r['reason']}" for r in sec["rows"] if r.get("reason")]
        if notes:
            lines += ["", "Not verified / no bound:", *notes]
        lines.append("")
    return "\n".join(lines)
