"""The reach analysis of one instance: the engine (`System.problem` + `sdcp._core.verify`) on the
initial set; where a subset's verdict is unknown it is bisected (the next variable of nonzero
width in the state's order, round-robin by depth) and its halves are run again, until every part is
proved or the budget (time, depth) is spent. "verified" needs every part proved; nothing else is
inferred from a part that stays unknown (an over-approximation never refutes)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core


@dataclass
class Analysis:
    verdict: str  # "verified" | "unknown"
    leaves: list[dict[str, Any]]  # the engine's subset results that make up the answer (each with 'initial')
    time_s: float
    cpu_s: float  # process CPU time (all engine threads): less sensitive to a loaded machine
    problems: int  # engine calls
    max_depth: int  # deepest bisection used
    reason: str = ""  # why not verified: the first failing part, its status and widths
    options: dict[str, Any] = field(default_factory=dict)  # the engine's resolved options
    period: float = 1.0


def _fails(pr: dict[str, Any], system: Any, box: np.ndarray) -> str:
    """What of the property a box (n, 2) breaks, '' if nothing (the engine's test, in doubles: a
    diagnostic only; the verdict is the engine's)."""
    reasons = []
    for v, (lo, hi) in (pr.get("box") or {}).items():
        x = box[system.index(v)]
        if pr["kind"] != "avoid" and not (lo <= x[0] and x[1] <= hi):
            reasons.append(f"{v} [{x[0]:.6g}, {x[1]:.6g}] not in [{lo:g}, {hi:g}]")
        if pr["kind"] == "avoid" and not (x[1] < lo or x[0] > hi):
            reasons.append(f"{v} [{x[0]:.6g}, {x[1]:.6g}] meets [{lo:g}, {hi:g}]")
    if "halfspace" in pr:
        h = pr["halfspace"]
        hi = sum(max(c * box[system.index(v)][0], c * box[system.index(v)][1]) for v, c in h["coeffs"].items())
        lo = sum(min(c * box[system.index(v)][0], c * box[system.index(v)][1]) for v, c in h["coeffs"].items())
        if pr["kind"] != "avoid" and hi > h["rhs"]:
            reasons.append(f"half-space sum up to {hi:.6g} > {h['rhs']:g}")
        if pr["kind"] == "avoid" and lo <= h["rhs"]:
            reasons.append(f"half-space sum down to {lo:.6g} <= {h['rhs']:g}")
    if pr["kind"] == "avoid":  # the avoided set is box and half-space together: met only if all are
        return "; ".join(reasons) if len(reasons) == len(pr.get("box") or {}) + ("halfspace" in pr) else ""
    return "; ".join(reasons)


def _why(system: Any, leaf: dict[str, Any]) -> str:
    """The failing part, measured: its status and error, or the first sample / flowpipe box that
    breaks the property (the engine's rule: flowpipe k covers [(k-1) T, k T] and is checked when
    that period meets the property's window, its ends included)."""
    box = ", ".join(f"{v} [{lo:.6g}, {hi:.6g}]" for v, (lo, hi) in zip(system.variables, leaf["initial"]))
    if leaf["status"] != "ok":
        return f"part {{{box}}}: {leaf['status']}: {leaf.get('error') or ''}".strip()
    pr, P, eps = system.property or {}, system.period, 1e-9 * system.period
    for k, s in enumerate(leaf["steps"]):
        t = k * P
        if pr.get("kind") == "reach":
            judged = [("sample", s["hull"])] if abs(t - pr["at"]) <= eps else (
                [("flowpipe", s["flowpipe"])] if k and (k - 1) * P - eps <= pr["at"] <= t + eps else [])
        else:
            lo_t, hi_t = pr.get("from", 0.0), pr.get("to", float("inf"))
            judged = [("sample", s["hull"])] if lo_t - eps <= t <= hi_t + eps else []
            if k and s.get("flowpipe") is not None and pr.get("over") != "samples" and t >= lo_t - eps and t - P <= hi_t + eps:
                judged.append(("flowpipe", s["flowpipe"]))
        for what, b in judged:
            why = _fails(pr, system, np.array(b, dtype=float))
            if why:
                span = f"t = {t:g}" if what == "sample" else f"t in [{t - P:g}, {t:g}]"
                return f"part {{{box}}}: step {k} {what} ({span}): {why}"
    return f"part {{{box}}}: property not shown (no box found breaking it in doubles: a rounding edge)"


def analyse(system: Any, initial: dict[str, tuple[float, float]], horizon: float, split: dict[str, int] | None = None, *,
            threads: int = 0, budget_s: float = 300.0, max_depth: int = 10, options: dict[str, Any] | None = None,
            bounds: Any = None) -> Analysis:
    """bounds: the perception bounds of a system that perceives (System.problem's; None for one that reads the true state)."""
    start, cpu = time.perf_counter(), time.process_time()
    steps = system.steps_for(horizon)
    box0 = system.initial_box(initial)
    order = [v for i, v in enumerate(system.variables) if box0[i, 1] > box0[i, 0]]
    pending: list[tuple[dict[str, Any], Any, int]] = [({v: list(box0[i]) for i, v in enumerate(system.variables)}, split or 1, 0)]
    leaves: list[dict[str, Any]] = []
    problems, deepest, failed, resolved = 0, 0, None, {}
    while pending:
        box, parts, depth = pending.pop(0)
        problem = system.problem(bounds, box, subsets=parts, steps=steps, options=options)
        result = json.loads(_core.verify(json.dumps(problem), ".", threads))
        problems += 1
        resolved = result["options"]
        deepest = max(deepest, depth)
        for s in result["subsets"]:
            if s["verdict"] == "proved":
                leaves.append(s)
                continue
            over = time.perf_counter() - start > budget_s
            if s["status"] in ("ok", "flow_not_validated") and order and depth < max_depth and not over:
                v = order[depth % len(order)]
                # the engine reports its part's box rounded outward: clipped to the initial set (the
                # parts still cover it), so that a part never leaves the set its bounds were made for
                part = {n: [max(float(b[0]), box0[i, 0]), min(float(b[1]), box0[i, 1])]
                        for i, (n, b) in enumerate(zip(system.variables, s["initial"]))}
                pending.append((part, {v: 2}, depth + 1))
            else:  # the budget is spent (or a part cannot be helped by splitting): unknown, stop here
                failed = s
                leaves.append(s)
                pending.clear()
                break
    return Analysis("unknown" if failed else "verified", leaves, time.perf_counter() - start,
                    time.process_time() - cpu, problems, deepest,
                    _why(system, failed) if failed else "", resolved, system.period)
