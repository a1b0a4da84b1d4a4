"""Tube coverage by sampled trajectories, for any closed loop.

What:   `tube_coverage(hull, states, lengths)` is the fraction of trajectories inside a reach tube.
        (The lower bound of any System, which this module held as a sampled search, is
        `sdcp.verify.adversarial.system_lower_bound`: samples, patterns and gradient ascent.)
"""

from __future__ import annotations

import numpy as np


def tube_coverage(hull: np.ndarray, states: np.ndarray, lengths: np.ndarray) -> float:
    """Fraction of trajectories (states (N, T'+1, n), valid up to `lengths`) inside the reach tube
    hull (T+1, n, 2) at every step both have (a NaN hull step, where the engine stopped, fails)."""
    steps = min(hull.shape[0], states.shape[1]) - 1
    t = np.arange(steps + 1)
    valid = t[None, :] <= lengths[:, None]
    x = states[:, : steps + 1]
    lo, hi = hull[None, : steps + 1, :, 0], hull[None, : steps + 1, :, 1]
    inside = ((x >= lo) & (x <= hi)).all(axis=2) | ~valid
    return float(inside.all(axis=1).mean()) if len(states) else float("nan")
