"""Lower bounds and tube coverage by sampling, for any closed loop (`sdcp.System`).

What:   `sampled_lower_bound(system, bounds, initial, steps)` runs the closed loop from points of the
        initial box (its corners and uniform draws) with noise patterns inside the bound at the
        visited state (extremes, uniform, one sign throughout, one sign switch: DESIGN.md section 5)
        and returns the per-step hull of those real runs: a certain under-approximation of the
        true reachable set, so `engine width / lower width` bounds the tool's over-approximation.
        `tube_coverage(hull, trajectories)` is the fraction of trajectories inside a reach tube.
Sound:  every run is a trajectory of the abstract closed loop (noise within the bound of the box,
        region or step the true state is in); runs that meet a state without a bound are dropped.
        Mountain Car has a stronger search (gradient steps, `sdcp.verify.lower_bound`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..system import System, noise_patterns


@dataclass(frozen=True)
class SampledLowerBound:
    lo: np.ndarray  # (T+1, n) per step and state variable; NaN where no run got there
    hi: np.ndarray
    runs: int  # runs that stayed where the bound has a value
    variables: tuple[str, ...]

    def max_set_size(self, variable: str | None = None) -> float:
        i = 0 if variable is None else self.variables.index(variable)
        return float(np.nanmax(self.hi[:, i] - self.lo[:, i]))


def sampled_lower_bound(system: System, bounds: Any, initial: Mapping[str, Sequence[float]], steps: int,
                        samples: int = 4000, seed: int = 0) -> SampledLowerBound:
    """Hull of `samples` real runs (plus the initial box's corners under each constant-sign noise)."""
    if samples < 4:
        raise InputError(f"samples must be at least 4, got {samples}")
    rng = np.random.default_rng(seed)
    box = np.array([initial[v] for v in system.variables], dtype=np.float64)  # (n, 2)
    n, m = box.shape[0], len(system.measured)
    corners = np.array(np.meshgrid(*box, indexing="ij")).reshape(n, -1).T  # (2^n, n)
    signs = np.array(np.meshgrid(*([[-1.0, 1.0]] * m), indexing="ij")).reshape(m, -1).T  # (2^m, m)
    x_corner = np.repeat(corners, len(signs), axis=0)
    s_corner = np.broadcast_to(np.tile(signs, (len(corners), 1))[:, None, :], (len(x_corner), steps + 1, m))
    x0 = np.concatenate([x_corner, box[:, 0] + (box[:, 1] - box[:, 0]) * rng.uniform(size=(samples, n))])
    scale = np.concatenate([s_corner, noise_patterns(samples, steps + 1, m, rng)])
    sim = system.simulate(x0, steps, bounds=bounds, scale=scale)
    states = sim.states[sim.alive]
    if states.shape[0] == 0:
        raise InputError("no sampled run stayed where the bound has a value")
    with np.errstate(all="ignore"):
        return SampledLowerBound(np.nanmin(states, axis=0), np.nanmax(states, axis=0), int(states.shape[0]), system.variables)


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
