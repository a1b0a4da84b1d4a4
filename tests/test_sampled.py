"""The sampled lower bound for any System: its runs are real, so it lies inside every reach set."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sdcp.conformal.bounds import Bounds
from sdcp.system import System
from sdcp.verify.reach import reach
from sdcp.verify.sampled import sampled_lower_bound, tube_coverage

BYO = Path(__file__).resolve().parents[1] / "examples" / "byo" / "double_integrator.system.json"
BOXES = Bounds("partition", np.array([[0.01], [0.03], [0.02], [0.015]]), 0.05, variables=("x", "v"),
               domain=[[-2, 2], [-2, 2]], boxes=[[[-2, 0], [-2, 2]], [[0, 2], [-2, -0.2]], [[0, 2], [-0.2, 0.1]], [[0, 2], [0.1, 2]]])


def test_lower_bound_inside_the_reach_sets_and_close_to_them() -> None:
    system = System.load(BYO)
    initial = {"x": (0.9, 1.1), "v": (-0.1, 0.1)}
    result = reach(system.problem(BOXES, initial, {"x": 8, "v": 2}, 60, options={"record_branches": False}), threads=2)
    assert result.status == "ok"
    lb = sampled_lower_bound(system, BOXES, initial, 60, samples=2000, seed=1)
    assert lb.runs == 2000 + 4 * 2
    assert (lb.lo >= result.hull[..., 0] - 1e-12).all() and (lb.hi <= result.hull[..., 1] + 1e-12).all()
    gap = result.max_set_size("x") / lb.max_set_size("x")
    assert 1.0 <= gap < 1.3, gap


def test_tube_coverage() -> None:
    hull = np.array([[[0.0, 1.0]], [[0.0, 2.0]], [[np.nan, np.nan]]])  # (T+1=3, n=1, 2)
    states = np.array([[[0.5], [1.5], [9.0]], [[0.5], [2.5], [np.nan]], [[0.5], [1.0], [np.nan]]])
    assert tube_coverage(hull, states, np.array([1, 1, 1])) == 2 / 3
    assert tube_coverage(hull, states, np.array([2, 1, 1])) == 1 / 3  # the NaN step (engine stopped) fails
