"""Falsification by simulation: runs of the float64 loop (`System.simulate`, DOP853 with the control
held, the states at every integration sub-step) from the initial set's corners, random points and
disturbance extremes (`System.sample_initial`); a run that breaks the property by more than
MARGIN at a recorded state is a witness, and the instance is "violated" by it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..io import write_json, write_npz

# A witness must break the property by more than the float64 run could be off (rtol 1e-10 over a
# horizon of a few seconds is far below this): a near miss is not a counterexample.
MARGIN = 1e-6


@dataclass
class Runs:
    x0: np.ndarray  # (N, n)
    sim: Any  # sdcp.system.Simulation with substates
    violated: np.ndarray  # (N,) bool
    time_s: float


def simulate(system: Any, initial: dict, horizon: float, n: int, seed: int) -> Runs:
    import time

    start = time.perf_counter()
    x0 = system.sample_initial(initial, n, seed)
    sim = system.simulate(x0, system.steps_for(horizon), substeps=True)
    return Runs(x0, sim, sim.violations(MARGIN), time.perf_counter() - start)


def save_witness(runs: Runs, out: Path, stem: str) -> dict[str, Any]:
    """The first violating run as JSON (initial state, samples) and NPZ (samples and sub-steps)."""
    i = int(np.flatnonzero(runs.violated)[0])
    sim = runs.sim
    system = sim.system
    info = {"system": system.name, "variables": list(system.variables), "run": i,
            "initial_state": dict(zip(system.variables, runs.x0[i].tolist())), "property": system.property,
            "times": sim.times.tolist(), "states": sim.states[i].tolist(), "margin": MARGIN,
            "npz": f"{stem}.npz"}
    write_json(out / f"{stem}.json", info)
    write_npz(out / f"{stem}.npz", x0=runs.x0[i], times=sim.times, states=sim.states[i],
              substates=sim.substates[i], subtimes=sim.subtimes, controls=np.asarray(sim.controls[i]))
    return {"run": i, "json": f"{stem}.json", "npz": f"{stem}.npz", "initial_state": info["initial_state"]}
