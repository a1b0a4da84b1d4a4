"""Soundness of reach sets under partition bounds (boxes over position and velocity), by sampling.

For each case (controller x engine model x merge policy) the engine computes per-subset boxes; 10,000
closed-loop runs of the same System (`System.simulate`, float64) start in their subset, with noise
s_k e(x_k) where e is the bound of the box the TRUE state is in and s_k is extreme, uniform, one sign
throughout, or one sign switch. Every sampled state must lie in its subset's box at every step the
engine produced one, and in the box of one of its branches there (tolerance 1e-12 for the float64
replay only).
"""

from __future__ import annotations

import numpy as np
import pytest

from sdcp.conformal.bounds import Bounds
from sdcp.mountain_car import Controller, Layer
from sdcp.world.shipped import controller_path
from sdcp.system import noise_patterns
from sdcp.verify.problem import mountain_car_problem, mountain_car_system
from sdcp.verify.reach import reach
from soundness import assert_inside_reach_sets

PARTITION = Bounds("partition", np.array([[0.02], [0.01], [0.03], [0.015], [0.025]]), 0.05,
                   variables=("position", "velocity"), domain=[[-1.2, 0.6], [-0.07, 0.07]],
                   boxes=[[[-1.2, -0.55], [-0.07, 0.07]], [[-0.55, -0.45], [-0.07, 0.0]], [[-0.55, -0.45], [0.0, 0.07]],
                          [[-0.45, 0.6], [-0.07, 0.01]], [[-0.45, 0.6], [0.01, 0.07]]])
N_SAMPLES = 10_000


def random_controller(seed: int) -> Controller:
    rng = np.random.default_rng(seed)
    w1 = rng.normal(0, 1, (16, 2)) * np.array([2.0, 30.0])
    return Controller((Layer(w1, rng.normal(0, 0.5, 16), "sigmoid"),
                       Layer(rng.normal(0, 0.7, (16, 16)), rng.normal(0, 0.5, 16), "sigmoid"),
                       Layer(rng.normal(0, 0.7, (1, 16)), rng.normal(0, 0.3, 1), "tanh")), source=f"random seed {seed}")


@pytest.mark.parametrize("make_controller", [lambda: None, lambda: random_controller(3)], ids=["shipped", "random3"])
@pytest.mark.parametrize("model, merge", [(m, p) for m in ("tight", "verisig") for p in ("none", "opp", "greedy", "join", "max")])
def test_no_sampled_trajectory_escapes_a_partition_bound(make_controller, model: str, merge: str) -> None:
    from sdcp.mountain_car import load_controller

    ctrl = make_controller() or load_controller(controller_path())
    steps, subsets = 60, 4
    result = reach(mountain_car_problem(ctrl, PARTITION, (-0.51, -0.49), subsets, steps, model=model, merge=merge,
                                        options={"record_branches": True, "max_branches": 256}), threads=2)
    if result.status != "ok":  # the loose model may leave the domain: it must say so, never miss a state
        assert result.status in ("left_regions", "no_bound"), result.raw.get("status")
    system = mountain_car_system(controller=ctrl)
    rng = np.random.default_rng(7)
    which = rng.integers(0, subsets, size=N_SAMPLES)
    init = result.subset_hulls[which, 0, 0]
    x0 = np.stack([rng.uniform(init[:, 0], init[:, 1]), np.zeros(N_SAMPLES)], axis=1)
    sim = system.simulate(x0, steps, bounds=PARTITION, scale=noise_patterns(N_SAMPLES, steps + 1, 1, rng))
    boxes = result.subset_hulls[which]  # (N, T+1, n, 2); NaN after a subset stopped
    assert np.isfinite(boxes[:, :20]).all(), "the engine must produce real sets for the first 20 steps at least"
    assert_inside_reach_sets(result, which, sim.states)
    # the engine stops a subset exactly where a run may leave the partition's domain or meet no bound
    assert sim.alive[np.isfinite(boxes[:, -1]).all(axis=(1, 2))].all()


def test_the_partition_edges_above_are_decimals_no_double_holds() -> None:
    """The engine reads a written edge as the real number written (json text "-0.55" is -0.55, not
    its double): the soundness runs above are over partitions whose edges are such decimals."""
    import json
    from fractions import Fraction

    from sdcp.mountain_car import load_controller

    problem = mountain_car_problem(load_controller(controller_path()), PARTITION, (-0.51, -0.49), 1, 1)
    bound = next(it["bound"] for m in problem["modes"].values() for it in m["update"] if "measure" in it)
    text = json.dumps(bound["boxes"])
    edges = {e for box in bound["boxes"] for lo_hi in box for e in lo_hi}
    inexact = [e for e in edges if Fraction(repr(e)) != Fraction(e)]
    assert len(inexact) >= 5 and all(repr(e) in text for e in inexact)
