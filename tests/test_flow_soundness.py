"""Soundness of validated flowpipes (the `flow` item), by sampling against high-precision solutions.

1. ODEs (linear with a known solution, Van der Pol, Brusselator, Lotka-Volterra, a pendulum with
   sin, a stiff-ish one with time as a state): points from the corners, faces and inside of the
   initial box are solved with mpmath's Taylor-series `odefun` (20 digits; 30 in the slow sweep); at each sampling
   instant the point must be in the set's box and, at times inside each period, in that period's
   flowpipe box. 0 escapes, reported per ODE, with and without preconditioned steps.
2. Closed loops with a flow item (both engine models, every merge policy, a region bound on a
   perceived position): the double integrator x' = v, v' = u with u = -k1 y - k2 v held over the
   period and y = x + w, w from the region of the true x. Its flow is solved exactly (a quadratic
   in t), so the reference needs no integrator; noise is extreme, uniform, one sign throughout or
   one sign switch. Fixed steps, preconditioned ones (each step from the set's box, composed
   afterwards) and adaptive ones.
Tolerance: 1e-12 for the float64 replay of the closed loop only.
"""

from __future__ import annotations

import itertools
import json

import mpmath
import numpy as np
import pytest

from sdcp import _core

ODES = {
    # name: (variables, derivatives (sdcp expressions), mpmath derivative, box, period, samples, step, order)
    "linear": (["x", "y"], {"x": "-x + y", "y": "-2 * y"},
               lambda t, z: [-z[0] + z[1], -2 * z[1]], [[0.9, 1.1], [-0.2, 0.2]], 0.5, 4, 0.05, 5),
    "van der pol": (["x", "y"], {"x": "y", "y": "(1 - x^2) * y - x"},
                    lambda t, z: [z[1], (1 - z[0] ** 2) * z[1] - z[0]], [[1.25, 1.55], [2.35, 2.45]], 0.25, 4, 0.02, 5),
    "brusselator": (["x", "y"], {"x": "1 + x^2 * y - 2.5 * x", "y": "1.5 * x - x^2 * y"},
                    lambda t, z: [1 + z[0] ** 2 * z[1] - mpmath.mpf("2.5") * z[0], mpmath.mpf("1.5") * z[0] - z[0] ** 2 * z[1]],
                    [[0.8, 1.0], [0.0, 0.2]], 0.25, 4, 0.02, 5),
    "lotka-volterra": (["x", "y"], {"x": "1.5 * x - x * y", "y": "-3 * y + x * y"},
                       lambda t, z: [mpmath.mpf("1.5") * z[0] - z[0] * z[1], -3 * z[1] + z[0] * z[1]],
                       [[4.8, 5.2], [1.8, 2.2]], 0.25, 4, 0.01, 5),
    "pendulum": (["x", "y"], {"x": "y", "y": "-sin(x)"}, lambda t, z: [z[1], -mpmath.sin(z[0])],
                 [[0.9, 1.1], [-0.1, 0.1]], 0.5, 4, 0.05, 5),
    "stiff-ish": (["x", "t"], {"x": "-50 * (x - cos(t))", "t": "1"}, lambda t, z: [-50 * (z[0] - mpmath.cos(z[1])), 1],
                  [[0.9, 1.1], [0.0, 0.0]], 0.1, 4, 0.01, 5),
}


def flow_problem(variables, odes, box, period, samples, step, order, model="tight", precondition=False) -> str:
    return json.dumps({
        "format": "sdcp-problem/1", "variables": variables,
        "initial": {"mode": "m", "box": dict(zip(variables, box))}, "steps": samples,
        "modes": {"m": {"update": [{"flow": {"odes": odes, "duration": period, "step": step, "order": order,
                                             "precondition": precondition}}]}},
        "options": {"model": model}})


def sample_points(box, n_random: int, rng) -> list[list[float]]:
    lo, hi = np.array(box, dtype=float).T
    corners = [list(c) for c in itertools.product(*[(a, b) for a, b in box])]
    faces = []
    for i in range(len(box)):  # a random point on each face
        for edge in (lo[i], hi[i]):
            p = rng.uniform(lo, hi)
            p[i] = edge
            faces.append(list(p))
    inside = [list(rng.uniform(lo, hi)) for _ in range(n_random)]
    return corners + faces + inside


def escapes_of(name: str, model: str, n_random: int, inner_times: int = 5, digits: int = 20, precondition: bool = False) -> int:
    variables, odes, f, box, period, samples, step, order = ODES[name]
    res = json.loads(_core.verify(flow_problem(variables, odes, box, period, samples, step, order, model, precondition), ".", 1))
    assert res["status"] == "ok", res["subsets"][0]["error"]
    steps = res["steps"]
    rng = np.random.default_rng(11)
    mpmath.mp.dps = digits
    bad = 0
    inner = np.linspace(0.0, 1.0, inner_times)
    for x0 in sample_points(box, n_random, rng):
        sol = mpmath.odefun(f, 0, [mpmath.mpf(v) for v in x0])
        for k in range(samples + 1):
            z = sol(k * mpmath.mpf(period)) if k else x0
            hull = steps[k]["hull"]
            bad += sum(not (hull[i][0] <= float(z[i]) <= hull[i][1]) for i in range(len(variables)))
            if k == 0:
                continue
            pipe = steps[k]["flowpipe"]
            for s in inner:
                zt = sol((k - 1 + mpmath.mpf(s)) * mpmath.mpf(period))
                bad += sum(not (pipe[i][0] <= float(zt[i]) <= pipe[i][1]) for i in range(len(variables)))
    return bad


# one ODE in the default run, every one with -m slow (a long sweep); with and without
# preconditioned steps (each step from the set's box, composed afterwards)
@pytest.mark.parametrize("precondition", [False, True])
@pytest.mark.parametrize("name", [n if n == "van der pol" else pytest.param(n, marks=pytest.mark.slow) for n in ODES])
def test_no_high_precision_solution_escapes_the_flowpipe(name: str, precondition: bool) -> None:
    assert escapes_of(name, "tight", n_random=1, precondition=precondition) == 0, f"{name}: escapes"


@pytest.mark.slow
@pytest.mark.parametrize("precondition", [False, True])
@pytest.mark.parametrize("model", ["tight", "verisig"])
@pytest.mark.parametrize("name", list(ODES))
def test_no_high_precision_solution_escapes_the_flowpipe_long(name: str, model: str, precondition: bool) -> None:
    assert escapes_of(name, model, n_random=40, inner_times=11, digits=30, precondition=precondition) == 0, \
        f"{name} ({model}, precondition {precondition}): escapes"


# -- closed loops with a flow item -------------------------------------------------------------

K1, K2, PERIOD, STEPS = 2.0, 3.0, 0.1, 12
EDGES, ETA = [-1.0, 0.45, 0.55, 2.0], [0.02, 0.01, 0.03]


FLOWS = {"fixed": {"step": 0.05}, "preconditioned": {"step": 0.05, "precondition": True},
         "adaptive": {"step": "adaptive", "tolerance": 1e-5}}  # adaptive: preconditioned by default


def loop_problem(model: str, merge: str, subsets: int, flow: str = "fixed") -> str:
    return json.dumps({
        "format": "sdcp-problem/1", "variables": ["x", "v"], "locals": ["y", "u"],
        "initial": {"mode": "m", "box": {"x": [0.4, 0.6], "v": [-0.1, 0.1]}, "split": {"x": subsets}},
        "steps": STEPS,
        "modes": {"m": {"update": [
            {"measure": "y", "expr": "x", "bound": {"kind": "region", "variable": "x", "edges": EDGES, "eta": ETA}},
            {"assign": "u", "expr": f"-{K1} * y - {K2} * v"},
            {"flow": {"odes": {"x": "v", "v": "u"}, "duration": PERIOD, "order": 3, **FLOWS[flow]}}]}},
        "options": {"model": model, "merge": merge, "record_branches": True}})


def region_eta(x: np.ndarray) -> np.ndarray:
    """The bound of the region the true x is in (b_{i-1} < x <= b_i, the first closed)."""
    i = np.clip(np.searchsorted(EDGES, x, side="left"), 1, len(ETA))
    return np.asarray(ETA)[i - 1]


def noise_scales(n: int, steps: int, rng) -> np.ndarray:
    kind = rng.integers(0, 4, size=n)
    s = rng.uniform(-1, 1, size=(n, steps))
    extreme = rng.choice([-1.0, 1.0], size=(n, steps))
    sign = rng.choice([-1.0, 1.0], size=(n, 1))
    switch = rng.integers(0, steps, size=(n, 1))
    one_sign = np.repeat(sign, steps, axis=1)
    switched = np.where(np.arange(steps)[None, :] < switch, sign, -sign)
    k = kind[:, None]
    return np.select([k == 0, k == 1, k == 2, k == 3], [extreme, s, one_sign, switched])


@pytest.mark.parametrize("flow", list(FLOWS))
@pytest.mark.parametrize("model, merge", [(m, p) for m in ("tight", "verisig") for p in ("none", "opp", "greedy", "join", "max")])
def test_no_closed_loop_trajectory_escapes_a_flow_loop(model: str, merge: str, flow: str) -> None:
    subsets = 4
    res = json.loads(_core.verify(loop_problem(model, merge, subsets, flow), ".", 2))
    assert res["status"] in ("ok", "left_regions"), res["status"]
    rng = np.random.default_rng(5)
    n = 4000
    which = rng.integers(0, subsets, size=n)
    init = np.array([s["initial"] for s in res["subsets"]])[which]  # (n, 2, 2)
    x = rng.uniform(init[:, 0, 0], init[:, 0, 1])
    v = rng.uniform(init[:, 1, 0], init[:, 1, 1])
    scale = noise_scales(n, STEPS, rng)
    tol = 1e-12
    taus = np.linspace(0.0, PERIOD, 7)
    checked = 0
    for k in range(STEPS):
        y = x + scale[:, k] * region_eta(x)
        u = -K1 * y - K2 * v
        xs = x[:, None] + v[:, None] * taus + 0.5 * u[:, None] * taus ** 2  # exact within the period
        vs = v[:, None] + u[:, None] * taus
        x, v = xs[:, -1], vs[:, -1]
        for j in range(n):
            sub = res["subsets"][which[j]]
            step = sub["steps"][k + 1]
            if step.get("flowpipe") is None:  # only a subset that stopped (left the regions) makes no claim
                assert sub["status"] != "ok", (k, j, "an ok subset without a flowpipe")
                continue
            checked += 1
            pipe = step["flowpipe"]
            assert pipe[0][0] - tol <= xs[j].min() and xs[j].max() <= pipe[0][1] + tol, (k, j, "x flowpipe")
            assert pipe[1][0] - tol <= vs[j].min() and vs[j].max() <= pipe[1][1] + tol, (k, j, "v flowpipe")
            inside = any(b["box"][0][0] - tol <= x[j] <= b["box"][0][1] + tol and b["box"][1][0] - tol <= v[j] <= b["box"][1][1] + tol
                         for b in step["branches"])
            assert inside, (k, j, "in no branch box")
    assert checked >= n * STEPS // 2, f"only {checked} of {n * STEPS} states were checked"


def test_flowpipes_survive_the_split_into_blocks() -> None:
    """The cluster layer merges per-block results: the flowpipe boxes (and the verdict over them)
    must be those of one run over all subsets."""
    from sdcp.verify.reach import ReachResult, merge_blocks, reach, reach_block

    text = loop_problem("tight", "max", 4)
    problem = json.loads(text)
    problem["property"] = {"kind": "stay", "box": {"x": [-1, 2]}}
    text = json.dumps(problem)
    whole = reach_block(text, ".", 1, None)
    merged = merge_blocks([reach_block(text, ".", 1, (0, 2)), reach_block(text, ".", 1, (2, 2))], 0.0, 1)
    one, two = json.loads(whole["result"]), json.loads(merged["result"])
    assert [s["flowpipe"] for s in one["steps"]] == [s["flowpipe"] for s in two["steps"]]
    assert one["verdict"] == two["verdict"] == "proved"
    result = reach(problem, threads=1)
    assert isinstance(result, ReachResult)
    pipe = result.flowpipe
    assert pipe.shape == (STEPS + 1, 2, 2) and np.isnan(pipe[0]).all() and np.isfinite(pipe[1:]).all()
