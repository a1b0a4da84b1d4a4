"""sdcp.System: SYSTEM.json -> PROBLEM.json and a float64 simulator, for any closed loop.

Mountain Car is one shipped SYSTEM.json; the builder through it gives the same automaton and the
same reach sets as the hand-written builder it replaced (reference problems and hulls stored in
tests/data, made at commit 66f422b).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from sdcp.conformal.bounds import Bounds
from sdcp.errors import InputError
from sdcp.mountain_car import dynamics, load_controller
from sdcp.world.shipped import controller_path, system_path
from sdcp.system import System
from sdcp.verify.problem import mountain_car_problem, mountain_car_system
from sdcp.verify.reach import reach

REFERENCE = Path(__file__).parent / "data" / "mountain_car_reference.json"


@pytest.mark.parametrize("case", range(12))
def test_mountain_car_through_the_system_gives_the_reference_hulls(case: int) -> None:
    ref = json.loads(REFERENCE.read_text())
    c = ref["cases"][case]
    prob = mountain_car_problem(controller_path(), ref[c["bound"]], (-0.51, -0.49), 4, c["steps"], semantics=c["semantics"],
                                model=c["model"], merge=c["merge"], options={"record_branches": False})
    assert prob["networks"]["controller"]["layers"] == [
        {"weights": L.weights.tolist(), "biases": L.biases.tolist(), "activation": L.activation} for L in load_controller(controller_path()).layers]
    assert {k: v for k, v in prob.items() if k not in ("description", "networks")} == c["problem"]  # the same automaton
    r = reach(prob, threads=2)
    assert r.raw["status"] == c["status"]
    # the same sets (up to the engine's rounding: the fast elementary enclosures came later; the tight
    # hulls were re-made after the parallel-symbol merge tightened them, see made_by)
    np.testing.assert_allclose(np.array([s["hull"] for s in r.raw["steps"]]), np.array(c["hulls"]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("semantics", ["simulator", "paper"])
def test_simulate_is_the_world_code(semantics: str) -> None:
    """System.simulate on Mountain Car = the world's own numpy step (sdcp.mountain_car.dynamics)."""
    ctrl = load_controller(controller_path())
    system = mountain_car_system(semantics)
    rng = np.random.default_rng(3)
    n, steps = 500, 90
    x0 = np.stack([rng.uniform(-0.6, -0.4, n), np.zeros(n)], axis=1)
    noise = rng.uniform(-0.02, 0.02, (n, steps + 1, 1))
    sim = system.simulate(x0, steps, noise)
    p, v = x0[:, 0].copy(), x0[:, 1].copy()
    done = np.zeros(n, dtype=bool)
    for k in range(steps):
        u = ctrl(p + noise[:, k, 0], v)
        p2, v2 = dynamics.step(p, v, u, semantics)
        p, v = np.where(done, p, p2), np.where(done, v, v2)
        done |= dynamics.reached_goal(p)
        np.testing.assert_array_equal(sim.states[:, k + 1, 0], p)
        np.testing.assert_array_equal(sim.states[:, k + 1, 1], v)


BYO = Path(__file__).resolve().parents[1] / "examples" / "byo" / "double_integrator.system.json"


def mutated(tmp_path: Path, change) -> Path:
    obj = json.loads(BYO.read_text())
    change(obj)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(obj))
    return path


@pytest.mark.parametrize("change, message", [
    (lambda o: o["update"].append({"assign": "x", "expr": "x + speed"}), "unknown variable 'speed'"),
    (lambda o: o["controller"].update(inputs=["y"]), "maps 2 inputs to 1 outputs, but controller.inputs lists 1"),
    (lambda o: o.update(colour="red"), "unknown key 'colour'"),
    (lambda o: o["variables"][0].update(domain=[1, -1]), "domain must be"),
    (lambda o: o["measured"][0].update(expr="x*v"), "measured expression"),
    (lambda o: o["update"].append({"assign": "x", "expr": "x + [-0.1, 0.1]"}), "only numbers, names"),
    (lambda o: o["update"].append({"jump": {"guard": "x > 1"}}), "needs a guard and a reset"),
    (lambda o: o["controller"].update(network="missing.yml"), "no such file"),
    (lambda o: o["safe"].update(w=[0, 1]), "not a state variable"),
    (lambda o: o["update"].append({"assign": "x", "expr": "(" * 500 + "x" + ")" * 500}), "nested"),
])
def test_bad_system_files_are_one_clear_error(tmp_path: Path, change, message: str) -> None:
    with pytest.raises(InputError, match=re.escape(message)):
        System.load(mutated(tmp_path, change))


def test_verify_a_system_rejects_a_bad_initial_box(tmp_path: Path, capsys) -> None:
    from sdcp.cli import main

    bounds = tmp_path / "b.json"
    Bounds("region", np.array([0.01, 0.02]), 0.05, np.array([-2.0, 0.0, 2.0]), "x").save(bounds)
    base = ["verify", "--system", str(BYO), "--bounds", str(bounds), "--steps", "5", "--out", str(tmp_path / "r.json")]
    assert main(base + ["--box", "x=0.9,1.1"]) == 2
    assert "missing v" in capsys.readouterr().err
    assert main(base + ["--box", "x=0.9,1.1", "--box", "v=-5,0"]) == 2
    assert "initial v" in capsys.readouterr().err
    assert main(base + ["--box", "x=0.9,1.1", "--box", "v=0,0", "--box", "w=0,1"]) == 2
    assert not (tmp_path / "r.json").exists()
    assert main(base + ["--box", "x=0.9,1.1", "--box", "v=0,0", "--split", "x=3"]) == 0
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["subset_count"] == 3 and result["variables"] == ["x", "v"]


def test_pendulum_system_is_the_world_code() -> None:
    """The shipped pendulum SYSTEM.json simulates gymnasium's step (sdcp.pendulum.dynamics) bit for bit."""
    from sdcp.pendulum import dynamics as pend

    system = System.load(system_path("pendulum"))
    ctrl = load_controller(controller_path("pendulum"))
    rng = np.random.default_rng(5)
    n, steps = 400, 60
    x0 = np.stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.3, 0.3, n)], axis=1)
    noise = rng.uniform(-0.03, 0.03, (n, steps + 1, 1))
    sim = system.simulate(x0, steps, noise)
    th, thd = x0[:, 0].copy(), x0[:, 1].copy()
    for k in range(steps):
        th, thd = pend.step(th, thd, ctrl(th + noise[:, k, 0], thd))
        np.testing.assert_array_equal(sim.states[:, k + 1, 0], th)
        np.testing.assert_array_equal(sim.states[:, k + 1, 1], thd)
