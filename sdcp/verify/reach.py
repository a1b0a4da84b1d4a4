"""Run the C++ engine on a problem and read its result into NumPy arrays.

What: `reach(problem, threads)` -> `ReachResult` (hulls per step, per subset, branch counts,
timings, verdict); `ReachResult.to_json()` is REACH.json: the engine's `sdcp-result/1` object
(`steps[k].hull`, `max_branches`, `time_s`, ...) with `subsets` = K and the per-subset results under
`subset_results`, plus what the caller adds (`max_set_size`, `lower`, `gap`).
Metric: `max_set_size()` is the paper's "max reachable set size": for every step the width of the
hull of the position intervals of all branches of all subsets, maximised over the steps.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError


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


def reach(problem: dict[str, Any], threads: int = 0, base_dir: str | os.PathLike[str] = ".") -> ReachResult:
    """Run the engine; an inconsistent problem raises InputError with the engine's message."""
    from .. import _core

    try:
        out = _core.verify_arrays(json.dumps(problem, allow_nan=False), str(base_dir), int(threads))
    except ValueError as e:  # the engine reports bad problems as ValueError naming the field
        raise InputError(str(e)) from None
    raw = json.loads(out["result"])
    return ReachResult(raw, list(raw["variables"]), np.asarray(out["hull"]), np.asarray(out["subset_hull"]),
                       np.asarray(out["branches"]).sum(axis=0))
