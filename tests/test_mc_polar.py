"""examples/mc_polar.json (POLAR's Mountain Car benchmark) through the engine: every simulated
trajectory of the map (p, v) -> (p + v, v + 0.0015 u - 0.0025 cos(3 p)), u = controller(p, v), from
the initial box stays inside the per-step hulls, and the hulls are within a few percent of the
simulated spread (no noise: the only over-approximation is the engine's)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdcp.mountain_car import load_controller
from sdcp.verify.reach import reach

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "mc_polar.json"
VERISIG = ROOT.parent / "shared" / "reference" / "verisig" / "sig16x16.yml"


@pytest.mark.skipif(not VERISIG.exists(), reason="../shared/reference absent (Verisig controller)")
def test_polar_mountain_car_encloses_the_simulated_map() -> None:
    problem = json.loads(EXAMPLE.read_text())
    problem["networks"]["controller"]["yaml"] = str(VERISIG)
    res = reach(problem, threads=1)
    assert res.status == "ok" and res.verdict == "proved"
    steps = problem["steps"]
    lo, hi = problem["initial"]["box"]["position"]
    controller = load_controller(VERISIG)
    rng = np.random.default_rng(0)
    p = np.concatenate([[lo, hi], rng.uniform(lo, hi, 2000)])
    v = np.zeros_like(p)
    pos, vel = [p], [v]
    for _ in range(steps):
        u = controller(p, v)
        p, v = p + v, v + 0.0015 * u - 0.0025 * np.cos(3 * p)
        pos.append(p)
        vel.append(v)
    for i, traj in enumerate((np.stack(pos), np.stack(vel))):  # (T+1, N)
        box = res.hull[:, i]
        assert np.all((box[:, :1] <= traj) & (traj <= box[:, 1:])), "a simulated state escapes"
    spread = np.stack(pos).max(1) - np.stack(pos).min(1)
    assert res.width("position")[-1] <= 1.05 * spread[-1]
