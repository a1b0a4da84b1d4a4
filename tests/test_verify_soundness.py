"""Soundness of the reach sets by sampling: no trajectory of the abstract closed loop escapes.

For each case (controller x bound kind x engine model and merge policy) the engine computes per-subset, per-step
boxes; 10,000 trajectories (initial position uniform in a subset, velocity 0) are replayed with the
independent world code (`sdcp.mountain_car`), with the noise n_k = s_k e(p_k) drawn independently
at every step: s_k = +-1 (extremes) for half of them, uniform in [-1, 1] for the other half, plus
the adversarial patterns of DESIGN.md (the same sign every step, one sign switch at a random step).
Every sampled state must lie in its subset's box at every step the engine produced a box for, and
in the box of at least one of that subset's branches there (the reach set is the union of the
branches; the subset's box is only their hull). The only tolerance is for the float64 replay itself
(1e-12, far below any set width here): the engine encloses the real-valued trajectory, the replay
rounds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sdcp.mountain_car import Controller, Layer, load_controller
from sdcp.verify.lower_bound import load_bound, replay
from sdcp.verify.problem import mountain_car_problem
from sdcp.verify.reach import reach
from soundness import TOL, assert_inside_reach_sets

VERISIG = Path(__file__).resolve().parents[2] / "shared" / "reference" / "verisig" / "sig16x16.yml"
N_SAMPLES = 10_000

REGION_BOUND = {"kind": "region", "variable": "position", "edges": [-1.2, -0.75, -0.55, -0.47, -0.35, -0.1, 0.25, 0.6],
                "eta": [0.03, 0.012, 0.02, 0.008, 0.015, 0.025, 0.01], "alpha": 0.05}
TIME_BOUND = {"kind": "time", "eta": list(0.02 + 0.01 * np.sin(np.arange(91) / 7.0)), "alpha": 0.05}


def random_controller(seed: int) -> Controller:
    """A random 2 -> 16 sigmoid -> 16 sigmoid -> 1 tanh network (inputs scaled like position, velocity)."""
    rng = np.random.default_rng(seed)
    w1 = rng.normal(0, 1, (16, 2)) * np.array([2.0, 30.0])
    layers = (Layer(w1, rng.normal(0, 0.5, 16), "sigmoid"),
              Layer(rng.normal(0, 0.7, (16, 16)), rng.normal(0, 0.5, 16), "sigmoid"),
              Layer(rng.normal(0, 0.7, (1, 16)), rng.normal(0, 0.3, 1), "tanh"))
    return Controller(layers, source=f"random seed {seed}")


def controllers() -> list:
    cases = [pytest.param(lambda: random_controller(3), id="random3"), pytest.param(lambda: random_controller(11), id="random11")]
    cases.append(pytest.param(lambda: load_controller(VERISIG), id="verisig",
                              marks=pytest.mark.skipif(not VERISIG.exists(), reason="../shared/reference absent")))
    return cases


def noise_scales(n: int, steps: int, rng: np.random.Generator) -> np.ndarray:
    """(n, steps) scales in [-1, 1]: extremes, uniform, constant sign, one switch."""
    q = n // 4
    extremes = rng.choice([-1.0, 1.0], size=(q, steps))
    uniform = rng.uniform(-1.0, 1.0, size=(n - 3 * q, steps))
    sign = rng.choice([-1.0, 1.0], size=(q, 1)) * np.ones((q, steps))
    switch_at = rng.integers(0, steps, size=(q, 1))
    first = rng.choice([-1.0, 1.0], size=(q, 1))
    switch = np.where(np.arange(steps)[None, :] < switch_at, first, -first)
    return np.concatenate([extremes, uniform, sign, switch])


@pytest.mark.parametrize("make_controller", controllers())
@pytest.mark.parametrize("bounds", [REGION_BOUND, TIME_BOUND], ids=["region", "time"])
# the tight model without merging and with the default merge in the default run; the rest with -m slow (a long sweep)
@pytest.mark.parametrize("model, merge", [(m, p) if (m, p) in {("tight", "none"), ("tight", "max")} else pytest.param(m, p, marks=pytest.mark.slow)
                                          for m in ("tight", "verisig") for p in ("none", "opp", "greedy", "join", "max")])
def test_no_sampled_trajectory_escapes(make_controller, bounds, model, merge) -> None:
    ctrl = make_controller()
    steps, subsets, lo, hi = 90, 4, -0.51, -0.49
    result = reach(mountain_car_problem(ctrl, bounds, (lo, hi), subsets, steps, model=model, merge=merge,
                                        options={"record_branches": True}), threads=2)
    if result.status != "ok":
        # The loose Verisig-faithful model may blow up on a wild random controller; it must then say
        # so (a subset stops with status left_regions) and never give a box that misses a state.
        assert model == "verisig" and result.status == "left_regions", result.raw.get("status")
    rng = np.random.default_rng(2024)
    which = rng.integers(0, subsets, size=N_SAMPLES)
    init = result.subset_hulls[which, 0, 0]  # each trajectory starts in its subset's initial box
    p0 = rng.uniform(init[:, 0], init[:, 1])
    states, noise = replay(ctrl, load_bound(bounds, steps), p0, noise_scales(N_SAMPLES, steps, rng), "simulator")
    produced = np.isfinite(result.subset_hulls[which]).all(axis=(2, 3))
    assert produced[:, :40].all(), "the engine must produce real sets for the first 40 steps at least"
    assert_inside_reach_sets(result, which, states, TOL)
    # The global hull contains every subset's box where all subsets have one (engine bookkeeping).
    full = np.isfinite(result.subset_hulls).all(axis=(0, 2, 3))
    assert full[:40].all()
    lo, hi = result.subset_hulls[..., 0][:, full], result.subset_hulls[..., 1][:, full]  # (K, F, n)
    assert np.all(result.hull[full][..., 0] <= lo.min(axis=0))
    assert np.all(result.hull[full][..., 1] >= hi.max(axis=0))


@pytest.mark.parametrize("make_controller", controllers()[:1] + controllers()[2:])
@pytest.mark.parametrize("bounds", [REGION_BOUND, TIME_BOUND], ids=["region", "time"])
@pytest.mark.parametrize("merge", ["none", "opp", "greedy", "join", "max"])
@pytest.mark.parametrize("order", [3])
def test_no_sampled_trajectory_escapes_at_high_order(make_controller, bounds, merge, order) -> None:
    """The tight model at order >= 2 keeps the per-step symbols linear (LinearSymbols): the same
    sampling check at order 3."""
    ctrl = make_controller()
    steps, subsets, lo, hi = 90, 4, -0.51, -0.49
    result = reach(mountain_car_problem(ctrl, bounds, (lo, hi), subsets, steps, model="tight", merge=merge,
                                        options={"record_branches": True, "order": order}), threads=2)
    assert result.status == "ok", result.raw.get("status")
    rng = np.random.default_rng(99)
    which = rng.integers(0, subsets, size=N_SAMPLES)
    init = result.subset_hulls[which, 0, 0]
    p0 = rng.uniform(init[:, 0], init[:, 1])
    states, _ = replay(ctrl, load_bound(bounds, steps), p0, noise_scales(N_SAMPLES, steps, rng), "simulator")
    assert_inside_reach_sets(result, which, states, TOL)
