"""Soundness of an analysis, by sampling: every simulated run (float64, `falsify.simulate`) must lie,
at every sample, in the hull of the part of the initial set it starts in, and at every integration
sub-step of period k in that part's flowpipe box of step k + 1. TOL covers the float64 run only."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOL = 1e-9  # relative and absolute: DOP853 at rtol 1e-10 / atol 1e-12 is well inside it


@dataclass
class Check:
    runs: int  # runs started in some part (all of them when the parts cover the initial set)
    states: int  # states compared
    escapes: int  # states outside their box by more than TOL
    worst: float  # the largest excess over a box edge (<= 0: all inside)
    where: str = ""  # the first escape: run, step, variable

    @property
    def ok(self) -> bool:
        return self.escapes == 0 and self.runs > 0


def _boxes(leaf: dict, key: str, steps: int) -> np.ndarray:
    """(steps + 1, n, 2) of a part's step boxes ('hull' or 'flowpipe'); NaN where absent."""
    n = len(leaf["initial"])
    out = np.full((steps + 1, n, 2), np.nan)
    for k, s in enumerate(leaf["steps"][: steps + 1]):
        if s.get(key) is not None:
            out[k] = np.array([[np.nan if v is None else v for v in iv] for iv in s[key]], dtype=float)
    return out


def check(leaves: list[dict], x0: np.ndarray, states: np.ndarray, substates: np.ndarray, variables: tuple[str, ...]) -> Check:
    """x0 (N, n), states (N, T+1, n), substates (N, T, J, n) against the parts' boxes."""
    T = states.shape[1] - 1
    lo0 = np.array([[iv[0] for iv in leaf["initial"]] for leaf in leaves])
    hi0 = np.array([[iv[1] for iv in leaf["initial"]] for leaf in leaves])
    part = np.full(x0.shape[0], -1)
    for j in range(len(leaves)):  # the first part whose initial box holds x0
        inside = (part < 0) & ((x0 >= lo0[j]) & (x0 <= hi0[j])).all(axis=1)
        part[inside] = j
    runs, count, escapes, worst, where = 0, 0, 0, -np.inf, ""
    for j, leaf in enumerate(leaves):
        rows = np.flatnonzero(part == j)
        if rows.size == 0:
            continue
        runs += rows.size
        hull, pipe = _boxes(leaf, "hull", T), _boxes(leaf, "flowpipe", T)
        pts = [(states[rows], hull[None])]  # (R, T+1, n) against (1, T+1, n, 2)
        pts.append((substates[rows], pipe[None, 1:, None]))  # (R, T, J, n) against (1, T, 1, n, 2)
        for x, box in pts:
            lo, hi = box[..., 0], box[..., 1]
            tol = TOL * (1.0 + np.abs(x))
            excess = np.maximum(lo - x, x - hi)  # NaN where the box or the state is absent
            known = np.isfinite(excess)
            count += int(known.sum())
            bad = known & (excess > tol)
            if known.any():
                worst = max(worst, float(np.nanmax(excess)))
            if bad.any() and not where:
                idx = np.argwhere(bad)[0]
                where = f"run {rows[idx[0]]}, step {idx[1] + (0 if x.ndim == 3 else 1)}, {variables[idx[-1]]}"
            escapes += int(bad.sum())
    return Check(runs, count, escapes, worst, where)
