"""Run the C++ engine on a problem and read its result into NumPy arrays.

What: `reach(problem, threads, executor=)` -> `ReachResult` (hulls per step, per subset, branch counts,
timings, verdict); `ReachResult.to_json()` is REACH.json: the engine's `sdcp-result/1` object
(`steps[k].hull`, `max_branches`, `time_s`, ...) with `subsets` = K and the per-subset results under
`subset_results`, plus what the caller adds (`max_set_size`, `lower`, `gap`).
Metric: `max_set_size()` is the paper's "max reachable set size": for every step the width of the
hull of the position intervals of all branches of all subsets, maximised over the steps.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..cluster import Local, RayCluster

# Smallest block of subsets a task takes: at ~15 ms a subset (tight model) a task of 10 is long
# against Ray's per-task cost (benchmarks/BENCHMARKS.md, "cluster overhead").
MIN_BLOCK = 10


@dataclass
class ReachResult:
    """The engine's result; arrays are (T+1, n_vars, 2) [lo, hi] boxes (NaN where a subset failed)."""

    raw: dict[str, Any]
    variables: list[str]
    hull: np.ndarray
    subset_hulls: np.ndarray  # (K, T+1, n_vars, 2)
    branches: np.ndarray  # (T+1,) total branch count per step
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.raw.get("status", "ok"))

    @property
    def verdict(self) -> str:
        return str(self.raw.get("verdict", "none"))

    @property
    def time_s(self) -> float:
        return float(self.raw["time_s"])

    @property
    def max_branches(self) -> int:
        return int(self.raw["max_branches"])

    @property
    def flowpipe(self) -> np.ndarray | None:
        """(T+1, n_vars, 2): per step k, a box of every state the flows into sample k passed
        through (all subsets; NaN at k = 0 and where a step has none); None without a flow item."""
        steps = self.raw.get("steps") or []
        if not steps or "flowpipe" not in steps[0]:
            return None
        nan = [[np.nan, np.nan]] * len(self.variables)
        return np.array([s["flowpipe"] if s["flowpipe"] is not None else nan for s in steps], dtype=float)

    def index(self, variable: str) -> int:
        if variable not in self.variables:
            raise InputError(f"unknown variable {variable!r}; the result has {self.variables}")
        return self.variables.index(variable)

    def width(self, variable: str = "position") -> np.ndarray:
        """(T+1,) width of the hull over all branches and subsets of `variable` at every step."""
        i = self.index(variable)
        return self.hull[:, i, 1] - self.hull[:, i, 0]

    def max_set_size(self, variable: str = "position") -> float:
        """Max over steps of the hull width (inf when some step failed: the set is unbounded)."""
        w = self.width(variable)
        return float("inf") if np.isnan(w).any() else float(w.max())

    def avg_time_per_subset(self) -> float:
        subsets = self.raw.get("subsets") or []
        times = [s["time_s"] for s in subsets if s.get("time_s") is not None]
        return float(np.mean(times)) if times else self.time_s

    def to_json(self) -> dict[str, Any]:
        """REACH.json: the engine's result with `subsets` = K (the per-subset results move to
        `subset_results`), as the verify contract has it."""
        out = dict(self.raw)
        out["subset_results"] = out.pop("subsets", [])
        out["subsets"] = int(out.get("subset_count", len(out["subset_results"])))
        out.update(self.extra)
        return out


def reach_block(problem_json: str, base_dir: str, threads: int, block: tuple[int, int] | None) -> dict[str, Any]:
    """One unit of work: the engine on subsets first .. first + count - 1 of the problem (None: all),
    where the caller runs (a Ray worker included); the result JSON text and the hull arrays."""
    from .. import _core

    try:
        return dict(_core.verify_arrays(problem_json, str(base_dir), int(threads), block))
    except ValueError as e:  # the engine reports bad problems as ValueError naming the field
        raise InputError(str(e)) from None


def subset_count(problem: dict[str, Any]) -> int | None:
    """K, the number of initial subsets the engine makes from `initial.split` (None when the split is
    malformed: the engine then names the problem)."""
    try:
        k = math.prod(int(n) for n in (problem["initial"].get("split") or {}).values())
    except (TypeError, ValueError, AttributeError, KeyError):
        return None
    return k if k >= 1 else None


def merge_blocks(parts: list[dict[str, Any]], time_s: float, threads: int) -> dict[str, Any]:
    """The engine's result for all subsets from its results for consecutive blocks of them: the
    same aggregates as result_json (cpp/src/reach.cpp) makes over one block. Hulls are min / max,
    exact in any order, so the merge is bit-identical to one run; only timings differ."""
    raws = [json.loads(p["result"]) for p in parts]
    raw = dict(raws[0])
    raw["subsets"] = [s for r in raws for s in r["subsets"]]
    raw["subset_count"] = len(raw["subsets"])
    raw["status"] = next((r["status"] for r in raws if r["status"] != "ok"), "ok")
    verdicts = {r["verdict"] for r in raws}
    raw["verdict"] = "unknown" if "unknown" in verdicts else "proved" if verdicts == {"proved"} else "none"
    raw["max_branches"] = max(r["max_branches"] for r in raws)
    for key in ("branch_cap_hits", "shrink_wraps"):
        raw[key] = sum(r[key] for r in raws)
    steps = []
    for k, step in enumerate(raws[0]["steps"]):
        hulls = [r["steps"][k]["hull"] for r in raws]
        hull = None if any(h is None for h in hulls) else [
            [min(h[v][0] for h in hulls), max(h[v][1] for h in hulls)] for v in range(len(hulls[0]))]
        merged = {"k": step["k"], "hull": hull, "branches": sum(r["steps"][k]["branches"] for r in raws)}
        if "flowpipe" in step:  # a problem with a flow item: the hull of the blocks' flowpipe boxes, the same rule
            pipes = [r["steps"][k]["flowpipe"] for r in raws]
            merged["flowpipe"] = None if any(f is None for f in pipes) else [
                [min(f[v][0] for f in pipes), max(f[v][1] for f in pipes)] for v in range(len(pipes[0]))]
        steps.append(merged)
    raw["steps"] = steps
    raw["time_s"], raw["threads"] = time_s, threads
    lo = np.minimum.reduce([np.asarray(p["hull"])[..., 0] for p in parts])  # NaN (a failed subset) wins, as in C++
    hi = np.maximum.reduce([np.asarray(p["hull"])[..., 1] for p in parts])
    return {"result": json.dumps(raw), "hull": np.stack([lo, hi], axis=-1),
            "subset_hull": np.concatenate([p["subset_hull"] for p in parts]),
            "branches": np.concatenate([p["branches"] for p in parts])}


def reach(problem: dict[str, Any], threads: int = 0, base_dir: str | os.PathLike[str] = ".",
          executor: Local | RayCluster | None = None) -> ReachResult:
    """Run the engine; an inconsistent problem raises InputError with the engine's message.
    On a cluster the subsets go out in blocks (each a task on the serialised problem) and the
    blocks' results are merged: the same result as one local run."""
    from ..cluster import Local

    text = json.dumps(problem, allow_nan=False)
    k = subset_count(problem)
    ex = executor or Local(progress=False)
    here = isinstance(ex, Local)  # here one block, the engine's own threads; on a cluster one thread a task
    blocks = [None] if k is None else ex.blocks(k, min_size=MIN_BLOCK)
    t0 = time.perf_counter()
    shared = ex.put(text)
    parts = ex.map(reach_block, [(shared, str(base_dir), threads if here else 1, b) for b in blocks], desc="" if here else "reach blocks")
    out = parts[0] if len(parts) == 1 else merge_blocks(parts, time.perf_counter() - t0, ex.workers)
    raw = json.loads(out["result"])
    return ReachResult(raw, list(raw["variables"]), np.asarray(out["hull"]), np.asarray(out["subset_hull"]),
                       np.asarray(out["branches"]).sum(axis=0))
