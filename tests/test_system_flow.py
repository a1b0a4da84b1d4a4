"""SYSTEM.json for sampled-data loops: `flow`, `controller.outputs`, `disturbances`, `property`.

1. The problem a flow system builds (item order: controller, post-processing, saturation, flow,
   update) and its horizon from the property's time, as the reals written.
2. System.simulate's flow against closed forms (a double integrator with the control held: a
   quadratic in t) and a run solved on its own with tighter tolerances.
3. Soundness end to end: the engine's flowpipe boxes hold the simulated states at every recorded
   sub-step, in the ARCH setting (true state) and the sdcp one (a region bound on a perceived
   state under extreme, uniform and switching noise), with a disturbance.
4. Falsification: Simulation.violations on runs that do and do not break each property kind.
5. Bad input: one clear InputError each.
The multi-output tests wait for the engine's multi-output networks (skipped with a reason before).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from sdcp import _core
from sdcp.conformal.bounds import Bounds
from sdcp.errors import InputError
from sdcp.system import System, noise_patterns
from sdcp.verify.reach import reach

ARCH = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp"

# a 2 -> 4 tanh -> 1 linear controller that stabilises the double integrator x' = v, v' = u
NET = {"layers": [{"weights": [[0.8, 0.3], [-0.5, 0.9], [0.2, -0.7], [1.1, 0.4]], "biases": [0.05, -0.1, 0.0, 0.1], "activation": "tanh"},
                  {"weights": [[-0.9, -0.4, 0.3, -0.8]], "biases": [0.02], "activation": "linear"}]}


def loop(**changes) -> dict:
    obj = {"format": "sdcp-system/1", "name": "di",
           "variables": [{"name": "x", "domain": [-3, 3]}, {"name": "v", "domain": [-3, 3]}],
           "controller": {"network": NET, "inputs": ["x", "v"], "outputs": [{"name": "u", "scale": 2, "offset": -0.1, "saturation": [-1.5, 1.5]}]},
           "flow": {"odes": {"x": "v", "v": "u"}, "period": 0.2, "step": 0.05, "order": 4},
           "property": {"kind": "stay", "box": {"x": [-2.5, 2.5]}, "to": 2.0}}
    obj.update(changes)
    return obj


def multi_output_engine() -> bool:
    p = {"format": "sdcp-problem/1", "variables": ["x"], "locals": ["a", "b"], "initial": {"mode": "m", "box": {"x": [0, 1]}}, "steps": 0,
         "networks": {"n": {"layers": [{"weights": [[1.0], [2.0]], "biases": [0, 0], "activation": "tanh"}]}},
         "modes": {"m": {"update": [{"assign": ["a", "b"], "expr": "n(x)"}]}}}
    try:
        _core.verify(json.dumps(p))
        return True
    except ValueError:
        return False


needs_multi = pytest.mark.skipif(not multi_output_engine(), reason="the engine does not take multi-output networks yet (lead's C++ part)")


def inside(states: np.ndarray, boxes: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """states (..., n) against boxes broadcastable to (..., n, 2); NaN states count as inside."""
    ok = (states >= boxes[..., 0] - tol) & (states <= boxes[..., 1] + tol)
    return ok | np.isnan(states)


def test_a_flow_system_builds_the_items_in_the_step_order_and_its_horizon() -> None:
    s = System.from_json(loop())
    p = s.problem(None, {"x": [0.9, 1.0], "v": [-0.1, 0.0]})
    assert p["steps"] == 10  # to = 2.0 at period 0.2: as reals, not 2.0 / 0.2 = 9.999...
    assert p["modes"]["run"]["update"] == [
        {"assign": "u", "expr": "controller(x, v)"},
        {"assign": "u", "expr": "2 * u - 0.1"},
        {"jump": {"guard": "u > 1.5", "reset": {"u": "1.5"}}},
        {"jump": {"guard": "u < -1.5", "reset": {"u": "-1.5"}}},
        {"flow": {"odes": {"x": "v", "v": "u"}, "duration": 0.2, "step": 0.05, "order": 4}}]
    assert p["property"] == {"kind": "stay", "box": {"x": [-2.5, 2.5]}, "to": 2.0}
    assert p["locals"] == ["u"]
    assert s.problem(None, {"x": [0.9, 1.0], "v": [-0.1, 0.0]}, horizon=0.5)["steps"] == 3  # the sample at or after it
    pend = System.from_json(loop(flow={"odes": {"x": "v", "v": "u"}, "period": 0.05, "step": 0.05},
                                 property={"kind": "stay", "box": {"x": [0, 1]}, "from": 0.5, "to": 1}))
    assert pend.steps_for() == 20  # 1 / 0.05 as reals


def test_simulate_matches_the_held_control_closed_form() -> None:
    """x' = v, v' = u, u held: x(t) = x + v t + u t^2 / 2, v(t) = v + u t, at every sub-step."""
    s = System.from_json(loop())
    x0 = s.sample_initial({"x": [0.5, 1.5], "v": [-0.5, 0.5]}, 64, seed=4)
    sim = s.simulate(x0, 10, substeps=True)
    assert sim.substates.shape == (64, 10, 5, 2) and np.allclose(sim.subtimes, [0, 0.05, 0.1, 0.15, 0.2])
    t = sim.subtimes
    for k in range(10):
        x, v, u = sim.states[:, k, 0], sim.states[:, k, 1], sim.controls[:, k]
        np.testing.assert_allclose(sim.substates[:, k, :, 0], x[:, None] + v[:, None] * t + u[:, None] * t**2 / 2, rtol=0, atol=1e-11)
        np.testing.assert_allclose(sim.substates[:, k, :, 1], v[:, None] + u[:, None] * t, rtol=0, atol=1e-11)
        np.testing.assert_array_equal(sim.substates[:, k, -1], sim.states[:, k + 1])
        raw = s.controller.forward_all(sim.states[:, k])[:, 0]
        np.testing.assert_allclose(u, np.clip(2 * raw - 0.1, -1.5, 1.5), rtol=0, atol=1e-15)
    assert np.abs(sim.controls).max() == 1.5  # the saturation acts on some runs


def test_batched_runs_meet_the_tolerance_of_a_run_solved_alone() -> None:
    """A nonlinear flow (a pendulum): 2000 runs in batches against each run by solve_ivp at 1e-13."""
    from scipy.integrate import solve_ivp

    s = System.from_json(loop(flow={"odes": {"x": "v", "v": "-4*sin(x) + u"}, "period": 0.5, "step": 0.05}, property=None))
    x0 = s.sample_initial({"x": [-1, 1], "v": [-1, 1]}, 2000, seed=5)
    sim = s.simulate(x0, 4)
    worst = 0.0
    for i in range(0, 2000, 97):
        z = x0[i].copy()
        for k in range(4):
            u = np.clip(2 * s.controller.forward_all(z[None])[0, 0] - 0.1, -1.5, 1.5)
            z = solve_ivp(lambda t, y: [y[1], -4 * np.sin(y[0]) + u], (0, 0.5), z, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
        worst = max(worst, np.abs(z - sim.states[i, -1]).max())
    assert worst < 1e-8


def flowpipe_escapes(system: System, problem: dict, x0: np.ndarray, **simulate) -> tuple[int, int]:
    """(escapes, states checked): every sample in its hull, every sub-step in its flowpipe."""
    r = reach(problem, threads=2)
    assert r.status == "ok", r.raw["subsets"][0]["error"]
    sim = system.simulate(x0, problem["steps"], substeps=True, **simulate)
    fp = r.flowpipe[1:]  # flowpipe k + 1 covers the period from sample k
    bad = (~inside(sim.states, r.hull[None])).any(axis=2).sum() + (~inside(sim.substates, fp[None, :, None])).any(axis=3).sum()
    checked = np.isfinite(sim.states).all(axis=2).sum() + np.isfinite(sim.substates).all(axis=3).sum()
    return int(bad), int(checked)


def test_flowpipes_hold_the_true_state_loop() -> None:
    s = System.from_json(loop())
    init = {"x": [0.9, 1.0], "v": [-0.1, 0.0]}
    p = s.problem(None, init)
    escapes, checked = flowpipe_escapes(s, p, s.sample_initial(init, 300, seed=1))
    assert escapes == 0 and checked >= 300 * 10 * 6
    assert reach(p, threads=2).verdict == "proved"


def test_flowpipes_hold_a_perceived_loop_under_a_region_bound() -> None:
    """The sdcp setting on a sampled-data plant: y = x + w, |w| <= eta(region of the true x)."""
    s = System.from_json(loop(measured=[{"name": "y", "expr": "x"}], controller={**loop()["controller"], "inputs": ["y", "v"]}))
    bound = Bounds("region", np.array([0.02, 0.05, 0.03]), 0.1, variable="x", edges=np.array([-3.0, 0.0, 0.5, 3.0]))
    init = {"x": [0.9, 1.0], "v": [-0.1, 0.0]}
    with pytest.warns(Warning, match="claim"):  # a bound made here records no data it came from
        p = s.problem(bound, init, steps=10)
    assert p["modes"]["run"]["update"][0]["measure"] == "y"
    x0 = s.sample_initial(init, 200, seed=2)
    scale = noise_patterns(200, 11, 1, np.random.default_rng(3))
    escapes, checked = flowpipe_escapes(s, p, x0, bounds=bound, scale=scale)
    assert escapes == 0 and checked >= 200 * 10 * 6


def test_a_disturbance_is_a_constant_state_in_the_initial_box() -> None:
    s = System.from_json(loop(disturbances=[{"name": "w", "range": [-0.01, 0.01]}],
                              flow={"odes": {"x": "v", "v": "u + w"}, "period": 0.2, "step": 0.05}))
    assert s.variables == ("x", "v", "w") and s.disturbances == ("w",)
    init = {"x": [0.9, 1.0], "v": [-0.1, 0.0]}
    p = s.problem(None, init)
    assert p["initial"]["box"]["w"] == [-0.01, 0.01] and p["initial"]["split"] == {"x": 1}
    assert "w" not in p["modes"]["run"]["update"][-1]["flow"]["odes"]  # held by the flow: derivative 0
    x0 = s.sample_initial(init, 200, seed=6)
    assert np.isin(x0[::2, 2][16:], [-0.01, 0.01]).all()  # every other random point at an extreme
    assert {tuple(c) for c in x0[:8]} == {(a, b, c) for a in (0.9, 1.0) for b in (-0.1, 0.0) for c in (-0.01, 0.01)}
    escapes, _ = flowpipe_escapes(s, p, x0)
    assert escapes == 0
    sim = s.simulate(x0, 3)
    np.testing.assert_array_equal(sim.states[:, :, 2], np.repeat(x0[:, 2:3], 4, axis=1))
    with pytest.raises(InputError, match=r"initial w \[-0.5, 0.5\] must satisfy"):
        s.problem(None, {**init, "w": [-0.5, 0.5]})


def test_violations_find_the_runs_that_break_each_property_kind() -> None:
    base = loop(controller={"network": {"layers": [{"weights": [[0.0, 0.0]], "biases": [0.0], "activation": "linear"}]},
                            "inputs": ["x", "v"], "output": "u"})  # u = 0: x(t) = x0 + v0 t exactly
    x0 = np.array([[0.0, 1.0], [0.0, 0.5], [0.0, -1.0]])
    # x(t) = v0 t up to t = 1.2: run 0 to 1.2, run 1 to 0.6, run 2 to -1.2; recorded every 0.05
    cases = [({"kind": "stay", "box": {"x": [-1, 1.05]}}, [True, False, True]),
             ({"kind": "stay", "box": {"x": [-1.01, 1.05]}, "to": 1.0}, [False, False, False]),
             ({"kind": "stay", "box": {"x": [-0.97, 5]}, "from": 0.5}, [False, False, True]),
             ({"kind": "avoid", "box": {"x": [0.55, 0.65]}}, [True, True, False]),  # run 1 reaches 0.6 at t = 1.2
             ({"kind": "avoid", "box": {"x": [0.52, 0.53]}, "over": "samples"}, [False, False, False]),
             ({"kind": "avoid", "box": {"x": [0.52, 0.53]}}, [False, True, False]),  # run 1: 0.525 at t = 1.05, between samples
             ({"kind": "reach", "box": {"x": [0.45, 0.55]}, "at": 1.0}, [True, False, True]),
             ({"kind": "reach", "box": {"x": [0.53, 0.57]}, "at": 1.1}, [True, False, True]),  # inside a period
             ({"kind": "reach", "halfspace": {"coeffs": {"x": 1, "v": 1}, "rhs": 0.5}, "at": 1.2}, [True, True, False])]
    for prop, expect in cases:
        s = System.from_json({**base, "property": prop})
        sim = s.simulate(x0, 6, substeps=4)
        assert sim.violations().tolist() == expect, prop
    s = System.from_json({**base, "property": {"kind": "stay", "box": {"x": [-1, 1.05]}}})
    assert s.simulate(x0, 6).violations(margin=0.17).tolist() == [False, False, True]  # by 0.15 and 0.2
    s = System.from_json({**base, "property": None, "safe": {"x": [-1.1, 1.19]}})  # the safe box: flowpipes too, as the engine
    assert s.simulate(x0, 5, substeps=4).violations().tolist() == [False, False, False]  # to t = 1.0 only
    assert s.simulate(x0, 6, substeps=4).violations().tolist() == [True, False, True]


def test_the_arch_tora_instance_verifies_and_holds_its_runs() -> None:
    net = ARCH / "TORA" / "TORA_sigmoid_controller.polar"
    if not net.exists():
        pytest.skip("../shared/reference/arch-comp absent")
    obj = {"format": "sdcp-system/1", "name": "tora",
           "variables": [{"name": f"x{i}", "domain": [-2, 2]} for i in range(1, 5)],
           "controller": {"network": str(net), "inputs": ["x1", "x2", "x3", "x4"], "outputs": [{"name": "u", "scale": 11}]},
           "flow": {"odes": {"x1": "x2", "x2": "-x1 + 0.1*sin(x3)", "x3": "x4", "x4": "u"}, "period": 0.5, "step": 0.05, "order": 5},
           "property": {"kind": "reach", "box": {"x1": [-0.1, 0.2], "x2": [-0.9, -0.6]}, "at": 5.0}}
    s = System.from_json(obj)
    init = {"x1": [-0.77, -0.75], "x2": [-0.45, -0.43], "x3": [0.51, 0.54], "x4": [-0.3, -0.28]}
    p = s.problem(None, init)
    assert p["steps"] == 10 and reach(p, threads=2).verdict == "proved"
    x0 = s.sample_initial(init, 100, seed=7)
    escapes, _ = flowpipe_escapes(s, p, x0)
    assert escapes == 0 and not s.simulate(x0, 10, substeps=True).violations().any()


@needs_multi
def test_several_outputs_are_one_network_call_and_simulate_alike() -> None:
    net = {"layers": [{"weights": [[0.8, 0.3], [-0.5, 0.9], [0.2, -0.7]], "biases": [0.05, -0.1, 0.0], "activation": "tanh"},
                      {"weights": [[-0.9, -0.4, 0.3], [0.5, -0.6, 0.2]], "biases": [0.02, 0.0], "activation": "linear"}]}
    s = System.from_json(loop(controller={"network": net, "inputs": ["x", "v"],
                                          "outputs": [{"name": "u1", "saturation": [-1, 1]}, {"name": "u2", "scale": 0.5, "offset": 0.25}]},
                              flow={"odes": {"x": "v + 0.1*u2", "v": "u1"}, "period": 0.2, "step": 0.05}))
    init = {"x": [0.9, 1.0], "v": [-0.1, 0.0]}
    p = s.problem(None, init)
    upd = p["modes"]["run"]["update"]
    assert upd[0] == {"assign": ["u1", "u2"], "expr": "controller(x, v)"} and sum("controller" in json.dumps(i) for i in upd) == 1
    assert {"assign": "u2", "expr": "0.5 * u2 + 0.25"} in upd
    x0 = s.sample_initial(init, 200, seed=8)
    escapes, _ = flowpipe_escapes(s, p, x0)
    assert escapes == 0
    sim = s.simulate(x0, 2)
    raw = s.controller.forward_all(x0)
    np.testing.assert_allclose(sim.controls[:, 0], np.stack([np.clip(raw[:, 0], -1, 1), 0.5 * raw[:, 1] + 0.25], axis=1), atol=1e-15)


BAD = [
    (lambda o: o["flow"]["odes"].update(z="1"), "flow.odes names 'z', which is not a state variable"),
    (lambda o: o.update(disturbances=[{"name": "w", "range": [-1, 1]}]) or o["flow"]["odes"].update(w="0"), "'w' is a disturbance"),
    (lambda o: o["flow"]["odes"].update(x="v + q"), "unknown variable 'q'"),
    (lambda o: o["flow"].update(period=0), r"flow.period \(the control period\) must be a positive number"),
    (lambda o: o["flow"].update(period=-0.2), "must be a positive number"),
    (lambda o: o["flow"].update(step=0.5), r"flow.step must be a number in \(0, period"),
    (lambda o: o["flow"].update(step="adaptive"), "needs a 'tolerance'"),
    (lambda o: o["flow"].update(order=1), r"flow.order must be an integer in \[2, 8\]"),
    (lambda o: o["flow"].update(precondition="yes"), "flow.precondition must be true or false"),
    (lambda o: o["flow"].pop("step"), "'flow' must be"),
    (lambda o: o["controller"]["outputs"].append({"name": "u2"}), "maps 2 inputs to 1 outputs, but controller.inputs lists 2 and controller.outputs 2"),
    (lambda o: o["controller"].update(output="u"), "'outputs', or 'output' and 'saturation', not both"),
    (lambda o: o["controller"]["outputs"][0].update(gain=2), r"controller.outputs\[0\] must be"),
    (lambda o: o["controller"]["outputs"][0].update(scale="11"), r"controller.outputs\[0\].scale must be a number"),
    (lambda o: o["controller"]["outputs"][0].update(name="x"), "names must be unique"),
    (lambda o: o["property"]["box"].update(q=[0, 1]), "property.box names 'q'"),
    (lambda o: o["property"].update(at=1.0), "unknown key 'at' for kind 'stay'"),
    (lambda o: o.update(property={"kind": "reach", "box": {"x": [0, 1]}}), "needs 'at'"),
    (lambda o: o.update(property={"kind": "stay", "box": {"x": [0, 1]}, "from": 2, "to": 1}), "from <= to"),
    (lambda o: o.update(property={"kind": "eventually"}), "reach, stay or avoid"),
    (lambda o: o.update(measured=[]), "leave it out"),
    (lambda o: o.update(disturbances=[{"name": "w", "range": [1, -1]}]), r"disturbances\[0\].range must be"),
]


@pytest.mark.parametrize("case", range(len(BAD)))
def test_bad_flow_systems_are_one_clear_error(case: int) -> None:
    change, message = BAD[case]
    obj = copy.deepcopy(loop())
    change(obj)
    with pytest.raises(InputError, match=message):
        System.from_json(obj)


def test_bad_uses_are_one_clear_error() -> None:
    s = System.from_json(loop(property=None))
    init = {"x": [0.9, 1.0], "v": [-0.1, 0.0]}
    with pytest.raises(InputError, match="perceives nothing"):
        s.problem(Bounds("time", np.zeros(5), 0.1), init, steps=3)
    with pytest.raises(InputError, match="give steps"):
        s.problem(None, init)
    with pytest.raises(InputError, match="not both"):
        s.problem(None, init, steps=3, horizon=1.0)
    with pytest.raises(InputError, match="substeps"):
        s.simulate(np.zeros((1, 2)), 1, substeps=0)
    with pytest.raises(InputError, match=r"x0 must have shape \(N, 2\)"):
        s.simulate(np.zeros((1, 3)), 1)
    with pytest.raises(InputError, match="no property"):
        s.simulate(np.zeros((1, 2)), 1).violations()


@pytest.mark.skipif(not ARCH.exists(), reason="../shared/reference/arch-comp absent")
def test_a_network_whose_outputs_the_system_does_not_name_is_refused() -> None:
    obj = loop(controller={"network": str(ARCH / "Unicycle" / "Unicycle_controller.polar"), "inputs": ["x", "v", "x", "v"],
                           "outputs": [{"name": "u"}]})
    with pytest.raises(InputError, match="maps 4 inputs to 2 outputs, but controller.inputs lists 4 and controller.outputs 1"):
        System.from_json(obj)


def test_sdcp_verify_runs_a_perceived_sampled_data_loop(tmp_path: Path, capsys) -> None:
    """The sdcp setting through the command line: a region bound on y = x + w, the horizon from the property."""
    from sdcp.cli import main

    system = tmp_path / "di.system.json"
    system.write_text(json.dumps(loop(measured=[{"name": "y", "expr": "x"}], controller={**loop()["controller"], "inputs": ["y", "v"]})))
    bounds = tmp_path / "bounds.json"
    bounds.write_text(json.dumps({"kind": "region", "variable": "x", "edges": [-3, 0, 0.5, 3], "eta": [0.02, 0.05, 0.03], "alpha": 0.1}))
    out = tmp_path / "reach.json"
    rc = main(["verify", "--system", str(system), "--bounds", str(bounds), "--box", "x=0.9,1.0", "--box", "v=-0.1,0",
               "--threads", "2", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    result = json.loads(out.read_text())
    assert result["steps_count"] == 10 and result["verdict"] == "proved"  # to = 2.0 over period 0.2
    assert all(s["flowpipe"] is not None for s in result["steps"][1:])
    assert "proved" in text and "x in [-2.5, 2.5]" in text


def test_adaptive_flow_steps_reach_the_engine_and_bad_ranges_are_refused() -> None:
    """flow.min_step / max_step (adaptive only) go to the problem's flow item as written."""
    flow = {"odes": {"x": "v", "v": "u"}, "period": 0.2, "step": "adaptive", "tolerance": 1e-6, "min_step": 0.01, "max_step": 0.1}
    system = System.from_json(loop(flow=flow))
    item = [i for i in system.problem(None, {"x": (0.9, 1.0), "v": (-0.1, 0.0)}, 1, 2)["modes"]["run"]["update"] if "flow" in i][0]
    assert item["flow"]["min_step"] == 0.01 and item["flow"]["max_step"] == 0.1
    assert "precondition" not in item["flow"]  # the engine's default (adaptive: preconditioned)
    item = [i for i in System.from_json(loop(flow={**flow, "precondition": False})).problem(
        None, {"x": (0.9, 1.0), "v": (-0.1, 0.0)}, 1, 2)["modes"]["run"]["update"] if "flow" in i][0]
    assert item["flow"]["precondition"] is False
    for bad, text in [({"min_step": 0.2, "max_step": 0.1}, "at most max_step"), ({"max_step": 0.3}, "max_step must be a number in"),
                      ({"step": 0.05, "tolerance": None, "min_step": 0.01}, "adaptive")]:
        f = {k: v for k, v in {**flow, **bad}.items() if v is not None}
        with pytest.raises(InputError, match=text):
            System.from_json(loop(flow=f))


def test_sdcp_verify_runs_a_true_state_loop_without_bounds(tmp_path: Path, capsys) -> None:
    """The ARCH setting through the command line: no measured quantity, no --bounds; the guarantee
    is for every initial state (no probability); a perceiving system without --bounds is refused."""
    from sdcp.cli import main

    system = tmp_path / "di.system.json"
    system.write_text(json.dumps(loop()))
    out = tmp_path / "reach.json"
    rc = main(["verify", "--system", str(system), "--box", "x=0.9,1.0", "--box", "v=-0.1,0", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    result = json.loads(out.read_text())
    assert result["verdict"] == "proved" and result["conditional_on"]["bounds"] is None
    assert result["conditional_on"]["probability"] == 1.0 and result["conditional_on"]["alpha"] is None
    assert "for every initial state in the box" in text and "probability" not in text
    perceived = tmp_path / "p.system.json"
    perceived.write_text(json.dumps(loop(measured=[{"name": "y", "expr": "x"}], controller={**loop()["controller"], "inputs": ["y", "v"]})))
    out2 = tmp_path / "reach2.json"
    assert main(["verify", "--system", str(perceived), "--box", "x=0.9,1.0", "--box", "v=-0.1,0", "--out", str(out2)]) == 2
    assert "--bounds is required" in capsys.readouterr().err and not out2.exists()
    assert main(["verify", "--out", str(out2)]) == 2  # Mountain Car perceives its position
    assert "--bounds is required" in capsys.readouterr().err and not out2.exists()


def test_fuzz_flow_system_json_is_a_system_or_one_clear_error(tmp_path: Path) -> None:
    """Mutated sampled-data SYSTEM.json (outputs, disturbance, flow, property): it loads, builds a
    problem and simulates, or is one InputError line; never another exception."""
    pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, given, settings

    from fuzzing import mutated_json
    from test_fuzz_system import _text, json_values

    doc = loop(disturbances=[{"name": "w", "range": [-0.01, 0.01]}], flow={"odes": {"x": "v", "v": "u + w"}, "period": 0.2, "step": 0.1},
               property={"kind": "avoid", "box": {"x": [2, 3]}, "halfspace": {"coeffs": {"x": 1, "v": 1}, "rhs": 4}, "from": 0.2, "to": 0.4})

    @settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(text=mutated_json(doc, json_values, _text))
    def check(text: str) -> None:
        path = tmp_path / "s.json"
        path.write_text(text, encoding="utf-8")
        try:
            s = System.load(path)
            init = {v: [float(lo), float(lo) + 0.1 * (hi - lo)] for v, (lo, hi) in zip(s.variables, s.domains)}
            s.problem(None if not s.measured else Bounds("time", np.full(3, 0.01), 0.1), init, steps=2)
            sim = s.simulate(s.sample_initial(init, 4), 2, None if not s.measured else np.zeros((4, 3, len(s.measured))),
                             substeps=bool(s.flow))
            if s.property is not None or s.safe or s.goal:
                sim.violations()
        except InputError as e:
            assert str(e) and "\n" not in str(e).strip()

    check()
