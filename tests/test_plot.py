"""`sdcp plot REACH.json`: engine results of a discrete-time loop (branch boxes, a goal mode) and of
a continuous-time plant (flowpipes), the property box and trajectories drawn; bad input refused."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from figures import captured
from sdcp.cli import main
from sdcp.data import TrajectorySet
from conftest import command

ROOT = Path(__file__).resolve().parents[1]
SDCP_VERIFY = command("sdcp-verify")


def engine(problem: dict, tmp: Path, name: str) -> Path:
    """The standalone engine's RESULT.json (format sdcp-result/1) of `problem`."""
    src, out = tmp / f"{name}.problem.json", tmp / f"{name}.json"
    src.write_text(json.dumps(problem))
    r = subprocess.run([SDCP_VERIFY, str(src), "-o", str(out)], capture_output=True, text=True)
    assert r.returncode in (0, 3), r.stderr
    return out


@pytest.fixture(scope="module")
def mountain_car(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("plot")
    problem = json.loads((ROOT / "examples" / "mountain_car.json").read_text())
    problem["steps"] = 20
    problem["initial"]["split"] = {"position": 4}
    problem["networks"]["controller"]["yaml"] = str(ROOT / "examples" / problem["networks"]["controller"]["yaml"])
    (tmp / "mc.problem.in.json").write_text(json.dumps(problem))
    return engine(problem, tmp, "mc"), tmp / "mc.problem.in.json"


def test_tubes_phase_plane_and_goal(mountain_car: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reach, problem = mountain_car
    with captured() as seen:
        assert main(["plot", str(reach), "--problem", str(problem), "--out", str(tmp_path / "f.png")]) == 0
    (fig,) = seen
    pos, vel, phase, bar = fig
    assert (pos["ylabel"], vel["ylabel"], vel["xlabel"]) == ("position", "velocity", "step k")
    assert pos["legend"][0] == "reach tube (hull per step)" and "goal: position >= 0.45 (beyond this view)" in pos["legend"]
    assert (phase["xlabel"], phase["ylabel"]) == ("position", "velocity") and bar["ylabel"] == "step k"
    boxes = json.loads(reach.read_text())
    n = sum(len(s["branches"]) for sub in boxes["subsets"] for s in sub["steps"])
    assert phase["legend"][0] == f"branch boxes ({n}), shaded by step"
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert "phase plane position x velocity (branch boxes)" in capsys.readouterr().out


def test_flowpipes_and_property_box_and_trajectories(tmp_path: Path) -> None:
    problem = {"format": "sdcp-problem/1", "variables": ["x", "v"], "locals": ["u"],
               "initial": {"mode": "m", "box": {"x": [0.4, 0.6], "v": [-0.1, 0.1]}, "split": {"x": 2}}, "steps": 10,
               "modes": {"m": {"update": [{"assign": "u", "expr": "-0.5 * x - v"},
                                          {"flow": {"odes": {"x": "v", "v": "u"}, "duration": 0.5, "step": 0.05, "order": 3}}]}},
               "property": {"kind": "stay", "box": {"x": [-1, 1]}}, "options": {"record_branches": True}}
    reach = json.loads(engine(problem, tmp_path, "flow").read_text())
    assert any(s.get("flowpipe") for s in reach["steps"])
    reach["conditional_on"] = {"property": {**problem["property"], "text": "stays in x in [-1, 1] for 10 steps"}}
    (tmp_path / "r.json").write_text(json.dumps(reach))
    # trajectories (x, v) from the initial box by the same ODE, sampled each period (a rough Euler: only drawn)
    rng = np.random.default_rng(0)
    s = np.zeros((5, 11, 2))
    s[:, 0] = np.stack([rng.uniform(0.4, 0.6, 5), rng.uniform(-0.1, 0.1, 5)], axis=1)
    for k in range(10):
        x, v = s[:, k, 0], s[:, k, 1]
        s[:, k + 1] = np.stack([x + 0.5 * v, v + 0.5 * (-0.5 * x - v)], axis=1)
    TrajectorySet(s, s[:, :, 0], np.zeros((5, 10)), np.full(5, 10), {"variables": ["x", "v"], "measured": [{"name": "y", "expr": "x"}]}).save(tmp_path / "t.npz")
    with captured() as seen:
        assert main(["plot", str(tmp_path / "r.json"), "--trajectories", str(tmp_path / "t.npz"), "--vars", "x", "v",
                     "--out", str(tmp_path / "f.png")]) == 0
    x, v, phase, _ = seen[0]
    assert x["legend"][:3] == ["reach tube (hull per step)", "flowpipe per step", "5 trajectories from the initial set"]
    assert x["legend"][3] == "property box x in [-1, 1]" and len(v["legend"]) == 3  # near enough: the view widened to it
    assert phase["legend"][1:] == ["flowpipe boxes", "5 trajectories from the initial set", "property: stays in x in [-1, 1] for 10 steps"]


@pytest.mark.parametrize("argv, message", [
    (["--vars", "position", "nope"], "no variable 'nope'"),
    (["--vars", "position", "position"], "two different variables"),
    (["--out", "{tmp}/f.pdf"], "is a PNG"),
    (["--out", "{reach}"], "is the same file as REACH.json"),
])
def test_bad_input_is_one_line(mountain_car: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
                               argv: list[str], message: str) -> None:
    reach, _ = mountain_car
    before = reach.read_bytes()
    args = [a.format(tmp=tmp_path, reach=reach) for a in argv]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "f.png")]
    assert main(["plot", str(reach), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdcp: error: ") and message in err[0]
    assert reach.read_bytes() == before and not (tmp_path / "f.png").exists()


def test_not_a_result(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.json").write_text(json.dumps({"format": "sdcp-problem/1"}))
    assert main(["plot", str(tmp_path / "x.json"), "--out", str(tmp_path / "f.png")]) == 2
    assert "not an sdcp result" in capsys.readouterr().err and not (tmp_path / "f.png").exists()
