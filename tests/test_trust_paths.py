"""Issue 29, sections 2 and 3: a bound is never used beyond its data, on every path; a result says
what was proved and what it is conditional on. Each test failed before the fix it names."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal import Bounds, Calibration
from sdcp.conformal.validity import redraw_validity
from sdcp.data import TrajectorySet, load
from sdcp.errors import ClaimWarning, InputError
from sdcp.mountain_car import load_controller
from sdcp.world.shipped import controller_path, system_path
from sdcp.system import System
from sdcp.verify.problem import mountain_car_problem

ROOT = Path(__file__).resolve().parents[1]
DI = ROOT / "examples" / "byo" / "double_integrator.system.json"  # safe box x in [-1.5, 1.5]
DI_START = {"x": [0.9, 1.1], "v": [0.0, 0.0]}


def cli(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def simulated(system: System, n: int, steps: int, start: dict[str, list[float]], seed: int, noise: float) -> TrajectorySet:
    """Closed-loop data of a System, with its initial box recorded as the collectors record it."""
    rng = np.random.default_rng(seed)
    x0 = np.stack([rng.uniform(*start[v], n) for v in system.variables], axis=1)
    sim = system.simulate(x0, steps, rng.uniform(-noise, noise, (n, steps + 1, len(system.measured))))
    return system.trajectories(sim, {"initial": start})


@pytest.fixture(scope="module")
def di(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30-step double-integrator data and its partition bound from `sdcp calibrate --over x v`."""
    folder = tmp_path_factory.mktemp("di")
    simulated(System.load(DI), 400, 30, DI_START, 0, 0.01).save(folder / "t.npz")
    assert main(["calibrate", "--trajectories", str(folder / "t.npz"), "--over", "x", "v", "--regions", "2",
                 "--grid-cells", "4", "--out", str(folder / "part.json")]) == 0
    return folder


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Trajectories of the shipped pendulum SYSTEM.json with the pendulum collector's meta (no position)."""
    folder = tmp_path_factory.mktemp("pendulum")
    t = simulated(System.load(system_path("pendulum")), 400, 5, {"theta": [-0.2, 0.2], "theta_dot": [-0.3, 0.3]}, 1, 0.02)
    assert "position" not in t.variables
    t.save(folder / "t.npz")
    return folder


def verify_di(di: Path, *extra: object, out: str = "r.json") -> list[object]:
    (di / out).unlink(missing_ok=True)
    return ["verify", "--system", DI, "--bounds", di / "part.json", "--box", "x=0.9,1.1", "--box", "v=0,0",
            "--out", di / out, *extra]


# -- 2. bounds are never used beyond their data -------------------------------------------------------


def test_partition_bound_records_horizon_initial_and_controller(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = json.loads((di / "part.json").read_text())
    assert raw["kind"] == "partition" and raw["horizon"] == 30 and raw["initial"] == DI_START
    assert raw["controller_sha256"] == System.load(DI).controller.sha256
    assert raw["trajectories_sha256"] == hashlib.sha256((di / "t.npz").read_bytes()).hexdigest()
    # 200 steps from 30-step data: refused (it was proved before)
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 200))
    assert rc == 2 and err.count("\n") == 1 and "made from data of 30 steps" in err and not (di / "r.json").exists()
    # another controller: refused (it was accepted before)
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 20, "--controller", controller_path()))
    assert rc == 2 and "measured with controller sha256" in err and not (di / "r.json").exists()
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 20))
    assert rc == 0 and err == "", err  # a calibrated bound: nothing rests on the user's word


def test_initial_set_outside_the_data_is_refused_through_system(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys, "verify", "--system", DI, "--bounds", di / "part.json", "--box", "x=0.5,1.1", "--box", "v=0,0",
                       "--steps", 20, "--out", di / "refused.json")
    assert rc == 2 and "starting with x in [0.9, 1.1], they say nothing about the initial set x in [0.5, 1.1]" in err
    assert not (di / "refused.json").exists()


RECORDS = {"horizon": 30, "initial": {"x": [0.9, 1.1], "v": [0.0, 0.0]}}


@pytest.mark.parametrize("kind", ["region", "time", "partition"])
def test_one_initial_set_check_for_every_kind(kind: str) -> None:
    """Region, time and partition bounds all go through System.problem's one check."""
    system = System.load(DI)
    info = {**RECORDS, "controller_sha256": system.controller.sha256}
    bound = {"region": Bounds("region", np.array([0.01, 0.01]), 0.05, np.array([-2.0, 0.0, 2.0]), "x", info=info),
             "time": Bounds("time", np.full(31, 0.01), 0.05, info=info),
             "partition": Bounds("partition", np.array([0.01]), 0.05, info=info, variables=("x",), domain=[[-2, 2]],
                                 boxes=[[[-2, 2]]])}[kind]
    system.problem(bound, {"x": (0.95, 1.0), "v": (0.0, 0.0)}, 1, 30)
    with pytest.raises(InputError, match=r"starting with v in \[0.0, 0.0\], they say nothing about the initial set v in \[0.0, 0.1\]"):
        system.problem(bound, {"x": (0.95, 1.0), "v": (0.0, 0.1)}, 1, 30)
    with pytest.raises(InputError, match="made from data of 30 steps"):
        system.problem(bound, {"x": (0.95, 1.0), "v": (0.0, 0.0)}, 1, 31)


def test_mountain_car_initial_check_is_the_same_check() -> None:
    ctrl = load_controller(controller_path())
    b = Bounds("region", np.array([0.01, 0.02]), 0.05, np.array([-1.2, -0.5, 0.6]),
               info={"horizon": 90, "initial": [-0.55, -0.45], "controller_sha256": ctrl.sha256})
    mountain_car_problem(ctrl, b, (-0.51, -0.49), 2, 90)
    with pytest.raises(InputError, match=r"starting with position in \[-0.55, -0.45\]"):
        mountain_car_problem(ctrl, b, (-0.6, -0.49), 2, 90)
    # a Mountain Car bound says nothing about a system without a position
    with pytest.raises(InputError, match="the initial box has no position"):
        System.load(system_path("pendulum")).problem(
            Bounds("time", np.full(91, 0.01), 0.05, info={"initial": [-0.55, -0.45]}), {"theta": (0, 0.1), "theta_dot": (0, 0)}, 1, 5)


def test_null_bound_is_no_coverage(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An all-null bound covered everything (coverage 1.0, exit 0); now it covers nothing."""
    raw = json.loads((di / "part.json").read_text())
    (di / "null.json").write_text(json.dumps({**raw, "eta": [None] * len(raw["eta"])}))
    rc, out, err = cli(capsys, "coverage", "--bounds", di / "null.json", "--trajectories", di / "t.npz", "--out", di / "c.json")
    report = json.loads((di / "c.json").read_text())
    assert rc == 1 and out.startswith("no bound:") and "coverage 1" not in out
    assert report["fraction"] == 0.0 and report["no_bound"] == report["n_test"] == 400
    # one null box of two: the trajectories that meet it are not covered, and the line says so
    (di / "half.json").write_text(json.dumps({**raw, "eta": [None, raw["eta"][1]]}))
    rc, out, err = cli(capsys, "coverage", "--bounds", di / "half.json", "--trajectories", di / "t.npz", "--out", di / "c.json")
    report = json.loads((di / "c.json").read_text())
    assert report["no_bound"] > 0 and report["covered"] <= report["n_test"] - report["no_bound"]
    assert "without a bound (null: no data seen there), counted as not covered" in out


def test_validity_of_a_union_bound_with_no_bound_is_not_a_success(pendulum: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--method union on too few trajectories: mean 1.0 before; now 'no bound', exit 1."""
    t = load(pendulum / "t.npz").subset(np.arange(100))  # 50 calibration trajectories; union needs 6/0.05 - 1 = 119
    t.save(pendulum / "few.npz")
    rc, out, err = cli(capsys, "validity", "--trajectories", pendulum / "few.npz", "--method", "union", "--redraws", 2,
                       "--no-progress", "--out", pendulum / "v.json")
    assert rc == 1 and out.startswith("union: no bound on any of the 2 re-draws") and "1.0000" not in out
    assert json.loads((pendulum / "v.json").read_text())["methods"]["union"]["no_bound_redraws"] == 2


def test_reproduce_tables_show_no_coverage_for_an_infinite_bound() -> None:
    from sdcp.conformal.synthetic import make_trajectories
    from sdcp.experiments import pendulum_study
    from sdcp.experiments.reproduce import Config, Method, _row, bound_configuration, table_markdown

    cal = Calibration(make_trajectories(200, 30, 0), seed=0)  # union needs 619 calibration trajectories
    obj = bound_configuration(cal, Method("union"))
    assert obj["infinite"] and obj["coverage"] is None
    text = table_markdown([_row(Method("union"), obj, None, (float("nan"), 0))], Config())
    row = next(line for line in text.splitlines() if line.startswith("| Union bound | - |"))
    assert "(infinite bound)" in row and "1.0000" not in row and "| - | [-, -] |" in row
    # the assumption, once, at the head of both studies' tables
    assert text.count("under exchangeability of calibration and deployment trajectories") == 1
    assert text.splitlines()[0].startswith("Every reach set below contains the deployment trajectories")
    c = pendulum_study.Config()
    pend = pendulum_study.table_markdown([], [], [], c, {"theta": (-0.3, 0.3)})
    assert pend.count("with probability >= 0.95") == 1


def test_hand_written_bound_warns_that_its_validity_is_a_claim(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    hand = di / "hand.json"
    hand.write_text(json.dumps({"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.01], "alpha": 0.05}))
    rc, out, err = cli(capsys, "verify", "--bounds", hand, "--subsets", 2, "--steps", 10, "--out", di / "mc.json")
    assert rc == 0 and err.count("\n") == 1 and err.startswith("sdcp: warning: ")
    assert "records no horizon, initial set, controller" in err and "claim" in err
    assert json.loads((di / "mc.json").read_text())["conditional_on"]["claims"] == [err[len("sdcp: warning: "):].strip()]
    # through --system too
    (di / "hand_x.json").write_text(json.dumps({"kind": "region", "variable": "x", "edges": [-2, 0, 2], "eta": [0.01, 0.01], "alpha": 0.05}))
    rc, out, err = cli(capsys, "verify", "--system", DI, "--bounds", di / "hand_x.json", "--box", "x=0.9,1.1", "--box", "v=0,0",
                       "--steps", 5, "--out", di / "r.json")
    assert rc == 0 and err.count("\n") == 1 and "writer's claim" in err
    # a refused run prints its one error line alone
    rc, out, err = cli(capsys, "verify", "--bounds", hand, "--subsets", 2, "--steps", 10, "--order", 99, "--out", di / "mc2.json")
    assert rc == 2 and err.count("\n") == 1 and err.startswith("sdcp: error: ")
    # and through the Python API, as a warning
    with pytest.warns(ClaimWarning, match="writer's claim"):
        System.load(DI).problem(Bounds.load(di / "hand_x.json"), DI_START, 1, 5)


# -- 3. what a result says ------------------------------------------------------------------------------


def test_verify_prints_what_was_proved_and_with_which_probability(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 20))
    numbers, verdict = out.strip().splitlines()
    assert "max set size of x " in numbers and numbers.endswith("verdict proved")
    assert verdict == ("proved: from x in [0.9, 1.1] and v in [0, 0], the closed loop stays in x in [-1.5, 1.5] for 20 steps, "
                       "with probability >= 0.95 (1 - alpha, alpha = 0.05) over the calibration data, under exchangeability "
                       "of calibration and deployment trajectories")
    mc = di / "hand_mc.json"
    Bounds("region", np.array([0.01, 0.01]), 0.05, np.array([-1.2, -0.3, 0.6])).save(mc)
    rc, out, err = cli(capsys, "verify", "--bounds", mc, "--subsets", 2, "--steps", 90, "--out", di / "mc.json")
    assert rc == 0 and "max set size of position " in out
    assert "proved: from position in [-0.51, -0.49] and velocity in [0, 0], the closed loop reaches the goal (position >= 0.45) " \
           "within 90 steps and stays there, with probability >= 0.95" in out


def test_reach_json_records_what_the_proof_is_conditional_on(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 20, "--problem-out", di / "p.json"))
    assert rc == 0, err
    c = json.loads((di / "r.json").read_text())["conditional_on"]
    sha = lambda p: hashlib.sha256(Path(p).read_bytes()).hexdigest()  # noqa: E731
    assert c["alpha"] == 0.05 and c["probability"] == 0.95 and "exchangeability" in c["guarantee"]
    b = c["bounds"]
    assert (b["kind"], b["sha256"], b["horizon"], b["initial"]) == ("partition", sha(di / "part.json"), 30, DI_START)
    assert b["trajectories_sha256"] == sha(di / "t.npz") and b["n_trajectories"] == 400
    assert c["system"] == {"file": str(DI), "sha256": sha(DI)} and c["problem_sha256"] == sha(di / "p.json")
    assert c["controller_sha256"] == System.load(DI).controller.sha256 == b["controller_sha256"]
    assert c["property"] == {"kind": "stay", "box": {"x": [-1.5, 1.5]}, "text": "stays in x in [-1.5, 1.5] for 20 steps"}
    assert c["steps"] == 20 and c["initial"] == {"x": [0.9, 1.1], "v": [0.0, 0.0]} and c["claims"] == []
    from sdcp import __version__
    assert c["sdcp_version"] == __version__


# -- 4. related defects -----------------------------------------------------------------------------------


def test_validity_refuses_fewer_than_two_redraws(pendulum: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys, "validity", "--trajectories", pendulum / "t.npz", "--method", "time", "--redraws", 1,
                       "--out", pendulum / "one.json")
    assert rc == 2 and err.count("\n") == 1 and "--redraws: must be an integer >= 2" in err and not (pendulum / "one.json").exists()
    with pytest.raises(InputError, match="redraws must be an integer >= 2"):
        redraw_validity(load(pendulum / "t.npz"), ["time"], 1)


def test_verify_system_refuses_mountain_car_options_and_applies_subsets(di: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for extra, word in ((["--initial", 0.9, 1.0], "--initial goes with Mountain Car"),
                        (["--semantics", "paper"], "--semantics goes with Mountain Car"),
                        (["--subsets", 2, "--split", "v=2"], "--subsets K (equal parts of the first state variable) or --split")):
        rc, out, err = cli(capsys, *verify_di(di, "--steps", 5, *extra))
        assert rc == 2 and err.count("\n") == 1 and word in err, err
    assert not (di / "r.json").exists()
    rc, out, err = cli(capsys, *verify_di(di, "--steps", 5, "--subsets", 3))
    result = json.loads((di / "r.json").read_text())
    assert rc == 0 and result["subset_count"] == 3 and out.startswith("3 subsets x 5 steps")
    edges = [x for s in result["subset_results"] for x in s["initial"][0]]  # K equal parts of x, the first variable
    assert edges == pytest.approx([0.9, 0.9 + 0.2 / 3, 0.9 + 0.2 / 3, 1.1 - 0.2 / 3, 1.1 - 0.2 / 3, 1.1])


def test_time_and_union_bounds_validity_and_coverage_on_any_trajectory_file(pendulum: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The pendulum's own data (no position): every step-indexed path works; the errors agree."""
    t = pendulum / "t.npz"
    for method in ("time", "union"):
        rc, out, err = cli(capsys, "calibrate", "--trajectories", t, "--method", method, "--out", pendulum / f"{method}.json")
        assert rc == 0, err
        raw = json.loads((pendulum / f"{method}.json").read_text())
        assert raw["horizon"] == 5 and raw["initial"] == {"theta": [-0.2, 0.2], "theta_dot": [-0.3, 0.3]}
        rc, out, err = cli(capsys, "coverage", "--bounds", pendulum / f"{method}.json", "--trajectories", t)
        assert rc in (0, 1) and out.startswith("coverage 0.") and err == "", err
    rc, out, err = cli(capsys, "validity", "--trajectories", t, "--method", "time", "union", "--redraws", 2, "--no-progress",
                       "--out", pendulum / "v.json")
    assert rc in (0, 1) and out.startswith("time: mean coverage") and "union: mean coverage" in out, err
    # regions need a state variable, named with --over; a step-indexed bound takes none: the messages agree
    rc, out, err = cli(capsys, "calibrate", "--trajectories", t, "--out", pendulum / "s.json")
    assert rc == 2 and "name the state variables to partition with --over" in err
    rc, out, err = cli(capsys, "calibrate", "--trajectories", t, "--method", "time", "--over", "theta", "--out", pendulum / "s.json")
    assert rc == 2 and "takes one measured quantity and no --over: its bound is indexed by step" in err
    rc, out, err = cli(capsys, "validity", "--trajectories", t, "--method", "uniform-M2", "--redraws", 2, "--out", pendulum / "v.json")
    assert rc == 2 and "name the state variable of the regions with --over" in err
    rc, out, err = cli(capsys, "validity", "--trajectories", t, "--method", "uniform-M2", "--over", "theta", "--redraws", 2,
                       "--no-progress", "--out", pendulum / "v.json")
    assert rc in (0, 1) and out.startswith("uniform-M2: ") and math.isfinite(json.loads((pendulum / "v.json").read_text())["methods"]["uniform-M2"]["mean"])


def test_null_partition_bound_is_named_as_no_data_seen() -> None:
    b = Bounds("partition", np.array([0.01, np.inf]), 0.05, variables=("x",), domain=[[0, 2]], boxes=[[[0, 1]], [[1, 2]]],
               info={"visits": [10, 0]})
    assert b.unbounded() == "no bound in box(es) [2] (null: no calibration trajectory visited them, no data seen there)"
    b.info.clear()
    assert "infinite at step" not in b.unbounded() and b.unbounded().startswith("no bound in box(es) 2 (null: no data seen there")
