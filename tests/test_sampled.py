"""The lower bound of any System (sdcp.verify.adversarial): its runs are real, so it lies inside
every reach set; it holds the sampled runs, so it is never below a sampled bound (the pendulum's
figures of before.json); tube coverage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdcp.conformal.bounds import Bounds
from sdcp.errors import InputError
from sdcp.world.shipped import system_path
from sdcp.system import System
from sdcp.verify.adversarial import check_witness, system_lower_bound
from sdcp.verify.adversarial.search import Model
from sdcp.verify.reach import reach
from sdcp.verify.sampled import tube_coverage

BYO = Path(__file__).resolve().parents[1] / "examples" / "byo" / "double_integrator.system.json"
DATA = Path(__file__).resolve().parent / "data" / "lower_bound"
BEFORE = json.loads((DATA / "before.json").read_text())["pendulum"]
BOXES = Bounds("partition", np.array([[0.01], [0.03], [0.02], [0.015]]), 0.05, variables=("x", "v"),
               domain=[[-2, 2], [-2, 2]], boxes=[[[-2, 0], [-2, 2]], [[0, 2], [-2, -0.2]], [[0, 2], [-0.2, 0.1]], [[0, 2], [0.1, 2]]])
PENDULUM_BOX = {"theta": [-0.05, 0.05], "theta_dot": [-0.05, 0.05]}


def test_lower_bound_inside_the_reach_sets_and_close_to_them() -> None:
    system = System.load(BYO)
    initial = {"x": (0.9, 1.1), "v": (-0.1, 0.1)}
    result = reach(system.problem(BOXES, initial, {"x": 8, "v": 2}, 60, options={"record_branches": False}), threads=2)
    assert result.status == "ok"
    lb = system_lower_bound(system, BOXES, initial, 60, subsets={"x": 2, "v": 1}, budget=10, random_patterns=4)
    assert lb.replayed_ok and lb.settings["closed_loop"] == "torch"
    assert lb.max_replay_deviation < 1e-12  # the torch loop is the simulator's loop
    assert (lb.lo >= result.hull[..., 0] - 1e-12).all() and (lb.hi <= result.hull[..., 1] + 1e-12).all()
    assert (lb.states >= result.hull[None, ..., 0] - 1e-12).all() and (lb.states <= result.hull[None, ..., 1] + 1e-12).all()
    gap = result.max_set_size("x") / lb.max_set_size("x")
    assert 1.0 <= gap < 1.3, gap


def test_witnesses_replay_and_a_fake_is_refused() -> None:
    system = System.load(BYO)
    initial = {"x": (0.9, 1.1), "v": (-0.1, 0.1)}
    lb = system_lower_bound(system, BOXES, initial, 20, budget=3, random_patterns=2, samples=40, seed=3)
    model, box = Model(system, [BOXES], [0, 1]), np.array([initial["x"], initial["v"]])
    ks = np.arange(21)[:, None]
    np.testing.assert_array_equal(lb.lo, lb.states[lb.low_index, ks, np.arange(2)])
    np.testing.assert_array_equal(lb.hi, lb.states[lb.high_index, ks, np.arange(2)])
    for i in range(lb.initial.shape[0]):
        assert check_witness(model, box, lb.witness(i)) is None
    w = lb.witness(int(lb.high_index[20, 0]))
    loud = type(w)(w.initial, w.noise * 1.5 + 0.001, w.states)
    assert "exceeds the bound" in check_witness(model, box, loud)
    moved = type(w)(w.initial, w.noise, w.states + 1e-6)
    assert "differs" in check_witness(model, box, moved)
    outside = type(w)(w.initial + 1.0, w.noise, w.states)
    assert "outside" in check_witness(model, box, outside)
    again = system_lower_bound(system, BOXES, initial, 20, budget=3, random_patterns=2, samples=40, seed=3)
    np.testing.assert_array_equal(again.hi, lb.hi)  # seeded


def test_a_flow_runs_through_the_simulator_with_finite_differences() -> None:
    """Torch cannot follow scipy's integrator: the same search through System.simulate, gradient by finite differences."""
    obj = json.loads(BYO.read_text())
    del obj["update"]
    obj["flow"] = {"odes": {"x": "v", "v": "u"}, "period": 0.1, "step": 0.1, "order": 3}
    system = System.from_json(obj)
    initial = {"x": (0.9, 1.1), "v": (-0.1, 0.1)}
    bound = {"kind": "time", "eta": [0.03] * 11, "alpha": 0.05}
    lb = system_lower_bound(system, bound, initial, 10, budget=3, random_patterns=2)
    assert lb.replayed_ok and lb.settings["closed_loop"].startswith("float64 simulator, finite differences")
    assert lb.stages["gradient"] >= lb.stages["patterns"] > 0.2
    model, box = Model(system, [system._bounds_per_quantity(bound)[0]], [0, 1]), np.array([initial["x"], initial["v"]])
    assert all(check_witness(model, box, lb.witness(i)) is None for i in range(lb.initial.shape[0]))


def test_bad_arguments() -> None:
    system = System.load(BYO)
    initial = {"x": (0.9, 1.1), "v": (-0.1, 0.1)}
    for kwargs, field in (({"budget": -1}, "budget"), ({"subsets": {"x": 0}}, "subsets"), ({"samples": -3}, "samples"),
                          ({"targets": ("y",)}, "not a state variable")):
        with pytest.raises(InputError, match=field):
            system_lower_bound(system, BOXES, initial, 5, **kwargs)
    with pytest.raises(InputError, match="initial"):
        system_lower_bound(system, BOXES, {"x": (0.9, 1.1)}, 5)
    with pytest.raises(InputError, match="'position', which is not a state variable"):
        system_lower_bound(system, {"kind": "region", "variable": "position", "edges": [-2, 2], "eta": [0.1], "alpha": 0.05}, initial, 5)


@pytest.mark.parametrize("name", ["pendulum-theta-M2"] + [pytest.param(n, marks=pytest.mark.slow) for n in
                                                           ("pendulum-boxes-M2", "pendulum-boxes-M4", "pendulum-theta-M4", "pendulum-time")])
def test_pendulum_gap_figures_at_least_the_sampled_ones(name) -> None:
    """The quick pendulum study's bounds and call: max theta set size and last-step spread >= the sampled bound's."""
    system = System.load(system_path("pendulum"))
    bound = json.loads((DATA / f"{name}.json").read_text())
    lb = system_lower_bound(system, bound, PENDULUM_BOX, 40, subsets={"theta": 1, "theta_dot": 1}, targets=("theta",),
                            samples=1000, seed=0, budget=10)
    assert lb.replayed_ok
    assert lb.max_set_size("theta") >= BEFORE[name]["max_set_size"]
    assert lb.hi[-1, 0] - lb.lo[-1, 0] >= BEFORE[name]["last_spread"]


def test_tube_coverage() -> None:
    hull = np.array([[[0.0, 1.0]], [[0.0, 2.0]], [[np.nan, np.nan]]])  # (T+1=3, n=1, 2)
    states = np.array([[[0.5], [1.5], [9.0]], [[0.5], [2.5], [np.nan]], [[0.5], [1.0], [np.nan]]])
    assert tube_coverage(hull, states, np.array([1, 1, 1])) == 2 / 3
    assert tube_coverage(hull, states, np.array([2, 1, 1])) == 1 / 3  # the NaN step (engine stopped) fails
