"""Mountain Car's adversarial lower bound (a System user of sdcp.verify.adversarial): every witness is a
real trajectory, the search finds known extremes, and the figures are not below today's (before.json)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car import Controller, Layer, dynamics, load_controller
from sdcp.verify.adversarial.noise import eta_numpy as eta_state
from sdcp.verify.adversarial.noise import eta_torch as eta_state_torch
from sdcp.verify.adversarial.search import Best, Model, gradient_unit, pattern_unit, torch_threads
from sdcp.verify.lower_bound import VARIABLES, check_witness, load_bound, lower_bound, mountain_car_system

DATA = Path(__file__).resolve().parent / "data" / "lower_bound"
BEFORE = json.loads((DATA / "before.json").read_text())  # today's figures, measured before the one lower bound


def eta_numpy(bound, p, v, k):
    return eta_state(bound, np.stack(np.broadcast_arrays(np.asarray(p, float), np.asarray(v, float)), axis=-1), k, VARIABLES)


def eta_torch(bound, p, v, k):
    import torch

    return eta_state_torch(bound, torch.stack([p, v], dim=-1), k, VARIABLES)


def mc_model(ctrl, bound, semantics="simulator"):
    return Model(mountain_car_system(ctrl, semantics), [bound], [0])

VERISIG = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "verisig" / "sig16x16.yml"
SEVEN_REGIONS = {
    "kind": "region",
    "variable": "position",
    "edges": [-1.2, -0.9, -0.6, -0.5, -0.4, -0.2, 0.2, 0.6],
    "eta": [0.03, 0.02, 0.01, 0.025, 0.015, 0.02, 0.01],
    "alpha": 0.05,
}
# Boxes over (position, velocity): a guillotine partition, cuts at p = -0.5 and v = 0, then p = -0.3 above v = 0.
PARTITION = {
    "kind": "partition",
    "variables": ["position", "velocity"],
    "domain": [[-1.2, 0.6], [-0.07, 0.07]],
    "boxes": [[[-1.2, -0.5], [-0.07, 0.0]], [[-1.2, -0.5], [0.0, 0.07]], [[-0.5, 0.6], [-0.07, 0.0]],
              [[-0.5, -0.3], [0.0, 0.07]], [[-0.3, 0.6], [0.0, 0.07]]],
    "measured": ["y"],
    "eta": [0.01, 0.03, 0.005, 0.02, 0.012],
    "alpha": 0.05,
}


def constant_time_bound(eta: float, steps: int = 90) -> dict:
    return {"kind": "time", "eta": [eta] * (steps + 1), "alpha": 0.05}


@pytest.fixture(scope="module")
def verisig() -> Controller:
    if not VERISIG.exists():
        pytest.skip(f"reference controller {VERISIG} absent (../shared/reference)")
    return load_controller(VERISIG)


@pytest.fixture(scope="module")
def random_controller() -> Controller:
    """A seeded network of the Mountain Car controller's shape; tests that need no reference files use it."""
    rng = np.random.default_rng(7)
    shapes = [(16, 2), (16, 16), (1, 16)]
    acts = ["sigmoid", "sigmoid", "tanh"]
    return Controller(tuple(Layer(rng.normal(0, 1.5, s), rng.normal(0, 0.3, s[0]), a) for s, a in zip(shapes, acts)))


def eta_at(bounds: dict, p: np.ndarray, v: np.ndarray, k: int) -> np.ndarray:
    """The bound at true states (p, v), step k, written out from the BOUNDS.json rule (independent of the module)."""
    if bounds["kind"] == "time":
        return np.full(p.shape, bounds["eta"][k])
    if bounds["kind"] == "partition":  # lo < x <= hi on each axis, x = lo too at the domain's floor
        out = np.full(p.shape, np.nan)
        x = {"position": p, "velocity": v}
        for box, eta in zip(bounds["boxes"], bounds["eta"]):
            inside = np.ones(p.shape, dtype=bool)
            for name, (lo, hi), (floor, _) in zip(bounds["variables"], box, bounds["domain"]):
                inside &= ((lo < x[name]) | ((x[name] == lo) & (lo == floor))) & (x[name] <= hi)
            assert np.isnan(out[inside]).all(), "boxes overlap"
            out[inside] = eta
        assert not np.isnan(out).any(), f"states outside the partition's domain: {p[np.isnan(out)]}"
        return out
    edges, out = bounds["edges"], np.full(p.shape, np.nan)
    for i, eta in enumerate(bounds["eta"]):
        out[(edges[i] < p) & (p <= edges[i + 1]) | ((i == 0) & (p == edges[0]))] = eta
    assert not np.isnan(out).any(), f"positions outside the bound's edges: {p[np.isnan(out)]}"
    return out


def assert_real(lb, ctrl: Controller, bounds: dict, semantics: str = "simulator") -> None:
    """Replay every witness with the world code; noise within the bound at the region of the replayed
    position at every step; the reported lo/hi are positions of the witnesses."""
    steps = lb.steps
    assert lb.replayed_ok
    assert lb.noise.shape == (lb.initial.shape[0], steps) and lb.states.shape == (lb.initial.shape[0], steps + 1, 2)
    lo0, hi0 = lb.settings["initial"]
    p, v = lb.initial[:, 0].copy(), lb.initial[:, 1].copy()
    assert np.all(v == 0.0) and np.all((lo0 <= p) & (p <= hi0))
    for k in range(steps):
        n = lb.noise[:, k]
        assert np.all(np.abs(n) <= eta_at(bounds, p, v, k)), k
        p, v = dynamics.step(p, v, ctrl(p + n, v), semantics)
        np.testing.assert_allclose(lb.states[:, k + 1, 0], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lb.states[:, k + 1, 1], v, rtol=0, atol=1e-12)
    ks = np.arange(steps + 1)
    np.testing.assert_array_equal(lb.lo, lb.states[lb.low_index, ks, 0])
    np.testing.assert_array_equal(lb.hi, lb.states[lb.high_index, ks, 0])
    assert np.all(lb.lo <= lb.hi)
    assert lb.max_set_size == float(np.max(lb.hi - lb.lo))
    for w in lb.witness_low[:: max(1, steps // 5)] + lb.witness_high[:: max(1, steps // 5)]:
        assert check_witness(ctrl, lb.bound, w, semantics) is None


@pytest.mark.parametrize("bounds", [constant_time_bound(0.02, 40), SEVEN_REGIONS, PARTITION], ids=["time", "region", "partition"])
@pytest.mark.parametrize("semantics", ["simulator", "paper"])
def test_witnesses_are_real(random_controller, bounds, semantics):
    lb = lower_bound(random_controller, bounds, initial=(-0.55, -0.45), subsets=4, steps=40, seed=1,
                     semantics=semantics, budget=10, random_patterns=8)
    assert_real(lb, random_controller, bounds, semantics)
    assert lb.lo[0] == -0.55 and lb.hi[0] == -0.45


def test_zero_noise_is_the_nominal_hull(random_controller):
    """With eta = 0 every trajectory is nominal: lo/hi are exactly the hull of rollouts from the starts."""
    bounds = {"kind": "region", "edges": [-1.2, -0.5, 0.6], "eta": [0.0, 0.0], "alpha": 0.05}
    lb = lower_bound(random_controller, bounds, initial=(-0.52, -0.48), subsets=3, steps=30, budget=3, random_patterns=2)
    assert np.all(lb.noise == 0.0)
    nominal = dynamics.simulate(np.linspace(-0.52, -0.48, 7), random_controller, 30)
    pos = nominal.states[:, :, 0].copy()
    for j, length in enumerate(nominal.lengths):  # simulate stops a car at the goal; the closed loop keeps it there
        pos[j, length + 1 :] = pos[j, length]
    np.testing.assert_allclose(lb.lo, pos.min(axis=0), atol=1e-12)
    np.testing.assert_allclose(lb.hi, pos.max(axis=0), atol=1e-12)


def test_one_region_equals_the_constant_time_bound(random_controller):
    region = {"kind": "region", "variable": "position", "edges": [-1.2, 0.6], "eta": [0.02], "alpha": 0.05}
    args = dict(initial=(-0.55, -0.45), subsets=3, steps=30, seed=3, budget=5, random_patterns=4)
    a = lower_bound(random_controller, region, **args)
    b = lower_bound(random_controller, constant_time_bound(0.02, 30), **args)
    np.testing.assert_array_equal(a.lo, b.lo)
    np.testing.assert_array_equal(a.hi, b.hi)


def test_region_rule_at_the_edges():
    import torch

    bound = load_bound({"kind": "region", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.03], "alpha": 0.05})
    p = np.array([-1.2, -0.8, -0.5, np.nextafter(-0.5, 1.0), 0.6, -1.3, 0.7])
    expected = np.array([0.01, 0.01, 0.01, 0.03, 0.03, 0.0, 0.0])  # outside the edges: noise 0
    np.testing.assert_array_equal(eta_numpy(bound, p, 0.0, 0), expected)
    np.testing.assert_array_equal(eta_torch(bound, torch.from_numpy(p), torch.zeros(p.shape, dtype=torch.float64), 0).numpy(), expected)


def test_same_seed_same_result(random_controller):
    args = dict(initial=(-0.55, -0.45), subsets=2, steps=20, seed=5, budget=3, random_patterns=16)
    a = lower_bound(random_controller, constant_time_bound(0.03, 20), **args)
    b = lower_bound(random_controller, constant_time_bound(0.03, 20), **args)
    np.testing.assert_array_equal(a.noise, b.noise)
    np.testing.assert_array_equal(a.lo, b.lo)


def test_to_json(random_controller, tmp_path):
    lb = lower_bound(random_controller, constant_time_bound(0.02, 10), initial=(-0.5, -0.5), subsets=1, steps=10,
                     budget=2, random_patterns=2)
    doc = json.loads(json.dumps(lb.to_json(witnesses=True), allow_nan=False))
    assert [s["k"] for s in doc["steps"]] == list(range(11))
    assert [s["lower"] for s in doc["steps"]] == [[float(a), float(b)] for a, b in zip(lb.lo, lb.hi)]
    assert doc["max_set_size"] == lb.max_set_size and doc["semantics"] == "simulator"
    assert len(doc["witnesses"]) == lb.initial.shape[0]
    # A path to a BOUNDS.json file works like the dict.
    path = tmp_path / "BOUNDS.json"
    path.write_text(json.dumps(constant_time_bound(0.02, 10)))
    again = lower_bound(random_controller, str(path), initial=(-0.5, -0.5), subsets=1, steps=10, budget=2, random_patterns=2)
    np.testing.assert_array_equal(again.hi, lb.hi)
    lb.save_witnesses(tmp_path / "w.npz")
    with np.load(tmp_path / "w.npz") as z:
        np.testing.assert_array_equal(z["states"], lb.states)
        np.testing.assert_array_equal(z["high_index"], lb.high_index)


@pytest.mark.parametrize(
    "bounds, field",
    [
        ({"kind": "time", "eta": [0.02, float("nan"), 0.02], "alpha": 0.05}, "eta"),
        ({"kind": "time", "eta": [0.02, -0.01, 0.02], "alpha": 0.05}, ">= 0"),
        ({"kind": "time", "eta": [0.02], "alpha": 0.05}, "steps"),
        ({"kind": "time", "eta": [0.02, float("inf"), 0.02], "alpha": 0.05}, "infinite"),
        ({"kind": "region", "edges": [-1.0, 0.6], "eta": [0.02], "alpha": 0.05}, "cover"),
        ({"kind": "region", "edges": [-1.2, 0.5], "eta": [0.02], "alpha": 0.05}, "cover"),
        ({"kind": "region", "edges": [-1.2, 0.0, 0.6], "eta": [0.02], "alpha": 0.05}, "edges"),
        ({"kind": "region", "edges": [-1.2, 0.1, 0.0, 0.6], "eta": [0.02, 0.01, 0.02], "alpha": 0.05}, "increasing"),
        ({"kind": "region", "edges": [-1.2, float("nan"), 0.6], "eta": [0.02, 0.02], "alpha": 0.05}, "edges"),
        ({"kind": "region", "variable": "velocity", "edges": [-1.2, 0.6], "eta": [0.02], "alpha": 0.05}, "variable"),
        ({"kind": "state", "eta": [0.02], "alpha": 0.05}, "kind"),
        ({**PARTITION, "variables": ["position", "speed"]}, "partitions over position and velocity"),
        ({**PARTITION, "domain": [[-1.2, 0.6], [-0.05, 0.07]], "boxes": [[[-1.2, 0.6], [-0.05, 0.07]]], "eta": [0.02]}, "cover"),
        ({**PARTITION, "measured": ["y", "z"], "eta": [[0.01, 0.01]] * 5}, "one quantity"),
        ({**PARTITION, "eta": [0.01, None, 0.005, 0.02, 0.012]}, "every region"),
        ({"kind": "time", "eta": [0.02, 0.02, 0.02], "alpha": 2}, "alpha"),
        ({"kind": "time", "eta": [0.02, 0.02, 0.02]}, "alpha"),
        ([0.02, 0.02], "JSON object"),
    ],
)
def test_bad_bounds(random_controller, bounds, field):
    with pytest.raises(InputError, match=field):
        lower_bound(random_controller, bounds, initial=(-0.5, -0.49), subsets=1, steps=2)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"initial": (-0.4, -0.5)}, "initial"),
        ({"initial": (-1.5, -0.5)}, "initial"),
        ({"initial": (float("nan"), -0.5)}, "initial"),
        ({"initial": "ab"}, "initial"),
        ({"steps": 0}, "steps"),
        ({"subsets": 0}, "subsets"),
        ({"budget": -1}, "budget"),
        ({"semantics": "gym"}, "semantics"),
    ],
)
def test_bad_arguments(random_controller, kwargs, field):
    args = dict(initial=(-0.5, -0.49), subsets=1, steps=2)
    args.update(kwargs)
    with pytest.raises(InputError, match=field):
        lower_bound(random_controller, constant_time_bound(0.02, 2), **args)


def test_bad_controller(tmp_path):
    with pytest.raises(InputError, match="controller"):
        lower_bound(tmp_path / "missing.yml", constant_time_bound(0.02, 2), steps=2)
    with pytest.raises(InputError, match="controller"):
        lower_bound(42, constant_time_bound(0.02, 2), steps=2)


def test_check_witness_rejects_a_fake(random_controller):
    lb = lower_bound(random_controller, constant_time_bound(0.02, 10), initial=(-0.5, -0.5), subsets=1, steps=10,
                     budget=0, random_patterns=2)
    w = lb.witness_high[10]
    too_loud = type(w)(w.initial, w.noise * 1.5 + 0.001, w.states)
    assert "exceeds the bound" in check_witness(random_controller, lb.bound, too_loud, "simulator")
    moved = type(w)(w.initial, w.noise, w.states + np.where(np.arange(11)[:, None] == 10, 1e-6, 0.0))
    assert "differs" in check_witness(random_controller, lb.bound, moved, "simulator")


def test_verisig_constant_bound_target(verisig):
    """Verisig controller, [-0.51, -0.49], 90 steps, eta = 0.02: max set size >= 0.085 (random noise ~0.07)."""
    bounds = constant_time_bound(0.02)
    lb = lower_bound(verisig, bounds, initial=(-0.51, -0.49), subsets=10, steps=90, budget=0, random_patterns=8)
    assert lb.max_set_size >= 0.085
    assert lb.replayed_ok
    for w in lb.witness_low + lb.witness_high:
        assert check_witness(verisig, lb.bound, w, "simulator") is None


def test_gradient_search_recovers_the_pattern_optimum(verisig):
    """From random extremes only (~0.063), 12 projected-gradient iterations reach the switch patterns' 0.0856."""
    model = mc_model(verisig, load_bound(constant_time_bound(0.02), 90))
    best = Best([0], 90, 2, 1)
    rng = np.random.default_rng(0)
    starts = np.linspace(-0.51, -0.49, 5)
    x0 = np.column_stack([np.repeat(starts, 16), np.zeros(80)])
    with torch_threads(1):
        states, applied = model.roll(x0, rng.choice([-1.0, 1.0], size=(80, 90, 1)), None, 90)
    best.update(x0, states, applied)
    assert best.max_set_size < 0.075
    box = np.array([[-0.51, -0.49], [0.0, 0.0]])
    assert gradient_unit(model, box, 90, 12, best, 1).max_set_size >= 0.085


def test_verisig_region_bound(verisig):
    model = mc_model(verisig, load_bound(SEVEN_REGIONS, 90))
    best = pattern_unit(model, np.array([[-0.51, 0.0], [-0.49, 0.0]]), 90, [1], 0, 0, 0, 1)
    lb = lower_bound(verisig, SEVEN_REGIONS, initial=(-0.51, -0.49), subsets=1, steps=90, budget=0, random_patterns=16)
    assert lb.max_set_size >= best.max_set_size - 1e-12
    assert_real(lb, verisig, SEVEN_REGIONS)


def test_inside_the_engine_reach_set(verisig):
    """Consistency with the sound engine: the under-approximation lies inside the over-approximation."""
    from sdcp.verify import problem as problem_mod
    from sdcp.verify import reach as reach_mod

    try:
        prob = problem_mod.mountain_car_problem(verisig, SEVEN_REGIONS, (-0.51, -0.49), 2, 30)
        result = reach_mod.reach(prob)
    except (ImportError, AttributeError, NotImplementedError) as e:
        pytest.skip(f"reachability engine not available: {e}")
    if result.status != "ok":
        pytest.skip(f"engine status {result.status}")
    lb = lower_bound(verisig, SEVEN_REGIONS, initial=(-0.51, -0.49), subsets=2, steps=30, budget=10, random_patterns=8)
    hull = result.hull[:, result.index("position")]
    assert np.all(hull[:, 0] <= lb.lo) and np.all(lb.hi <= hull[:, 1])


def test_partition_rule_at_the_edges():
    """eta_numpy and eta_torch follow box_index's rule: lo < x <= hi, closed at the domain's floor; 0 outside."""
    import torch

    bound = load_bound(PARTITION)
    p = np.array([-1.2, -0.5, -0.5, np.nextafter(-0.5, 1.0), -0.3, -0.3, 0.6, -0.9, -1.3])
    v = np.array([-0.07, 0.0, np.nextafter(0.0, 1.0), 0.0, 0.01, -0.01, 0.07, 0.08, 0.0])
    expected = np.array([0.01, 0.01, 0.03, 0.005, 0.02, 0.005, 0.012, 0.0, 0.0])
    np.testing.assert_array_equal(eta_numpy(bound, p, v, 0), expected)
    np.testing.assert_array_equal(eta_torch(bound, torch.from_numpy(p), torch.from_numpy(v), 0).numpy(), expected)
    inside = expected > 0
    np.testing.assert_array_equal(eta_at(PARTITION, p[inside], v[inside], 0), expected[inside])


def test_one_box_partition_equals_the_constant_time_bound(random_controller):
    box = {"kind": "partition", "variables": ["velocity", "position"], "domain": [[-0.07, 0.07], [-1.2, 0.6]],
           "boxes": [[[-0.07, 0.07], [-1.2, 0.6]]], "measured": ["y"], "eta": [0.02], "alpha": 0.05}
    args = dict(initial=(-0.55, -0.45), subsets=3, steps=30, seed=3, budget=5, random_patterns=4)
    a = lower_bound(random_controller, box, **args)
    b = lower_bound(random_controller, constant_time_bound(0.02, 30), **args)
    np.testing.assert_array_equal(a.lo, b.lo)
    np.testing.assert_array_equal(a.hi, b.hi)


def test_partition_witnesses_inside_the_engine_reach_set():
    """Soundness against the engine with the shipped controller: every replayed witness state (position
    and velocity) of the lower bound under a (p, v) partition lies in the engine's per-step hull."""
    from sdcp.verify.problem import mountain_car_problem
    from sdcp.verify.reach import reach

    ctrl = load_controller()
    result = reach(mountain_car_problem(ctrl, PARTITION, (-0.51, -0.49), 4, 60), threads=1)
    assert result.status == "ok"
    lb = lower_bound(ctrl, PARTITION, initial=(-0.51, -0.49), subsets=4, steps=60, budget=10, random_patterns=8)
    assert_real(lb, ctrl, PARTITION)
    hull = result.hull  # (T+1, variables, 2)
    for name, axis in (("position", 0), ("velocity", 1)):
        h = hull[:, result.index(name)]
        assert np.all(h[None, :, 0] <= lb.states[:, :, axis]) and np.all(lb.states[:, :, axis] <= h[None, :, 1]), name
    assert lb.max_set_size <= result.max_set_size() and lb.max_set_size > 0.5 * result.max_set_size()


def _before(lb_settings: dict, name: str) -> float:
    return BEFORE["mountain_car"][lb_settings][name]


@pytest.mark.parametrize("name", ["mc-dp-etdl-M2", "mc-time"])
def test_reproduce_gap_figures_not_worse_than_before(name):
    """The lower bounds of tests/test_reproduce.py's quick run (its bounds, reproduce's call): at least today's."""
    lb = lower_bound(load_controller(), str(DATA / f"{name}.json"), initial=(-0.51, -0.49), subsets=3, steps=30, seed=0)
    assert lb.replayed_ok
    assert lb.max_set_size >= _before("reproduce_quick", name)


@pytest.mark.slow
@pytest.mark.parametrize("subsets", [20, 200])
@pytest.mark.parametrize("name, bounds", [("time0.02", constant_time_bound(0.02)), ("seven_regions", SEVEN_REGIONS)])
def test_full_gap_figures_not_worse_than_before(name, bounds, subsets):
    """The full run's settings (K 200, T 90, budget 100) and the quick run's K: at least today's figures."""
    lb = lower_bound(load_controller(), bounds, initial=(-0.51, -0.49), subsets=subsets, steps=90, seed=0)
    assert lb.replayed_ok
    assert lb.max_set_size >= _before(f"K{subsets}_T90", name)
