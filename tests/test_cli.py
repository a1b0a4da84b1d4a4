"""The command lines: --help everywhere; bad input is one line on stderr and a non-zero exit, never a
traceback. Also `sdcp verify` and `sdcp-verify` end to end on a small problem."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sdcp.cli import build_parser, main
from conftest import command

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT / "models" / "controller.yml"
SDCP = [sys.executable, "-m", "sdcp"]
VERIFY_BIN = command("sdcp-verify")


def run(args: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=cwd)


def sdcp(args: list[str], capsys: pytest.CaptureFixture[str]) -> subprocess.CompletedProcess[str]:
    """`sdcp ARGS` in this process (an exception escaping main() fails the test: no traceback reaches users)."""
    try:
        code = main(args)
    except SystemExit as e:  # argparse: --help (0) and usage errors (2)
        code = int(e.code or 0)
    out = capsys.readouterr()
    return subprocess.CompletedProcess(["sdcp", *args], code, out.out, out.err)


def subcommands() -> list[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(action.choices)


def assert_one_line_error(p: subprocess.CompletedProcess[str]) -> None:
    assert p.returncode != 0
    assert "Traceback" not in p.stderr, p.stderr
    lines = [l for l in p.stderr.strip().splitlines() if l.strip()]
    assert len(lines) >= 1
    # argparse prints usage then one error line; sdcp's own errors are one line.
    assert lines[-1].startswith(("sdcp: error:", "usage:")) or "error" in lines[-1], p.stderr


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    names = subcommands()
    assert {"collect", "calibrate", "verify", "reproduce"} <= set(names)
    for name in names:
        p = sdcp([name, "--help"], capsys)
        assert p.returncode == 0, (name, p.stderr)
        assert "usage:" in p.stdout


HEAVY = ("gymnasium", "matplotlib", "onnx", "PIL", "pygame", "ray", "scipy", "torch")


def test_the_parser_imports_no_heavy_library() -> None:
    """`sdcp --help`, every command's argument parsing and `sdcp systems` stay fast: building the full
    parser and listing the worlds import none of the heavy libraries (the other handlers import them;
    the tests that run `sdcp` in a subprocess rely on it). A fresh interpreter: this one has them already."""
    code = ("import contextlib, io, sys; from sdcp.cli import build_parser, main; build_parser()\n"
            "with contextlib.redirect_stdout(io.StringIO()): assert main(['systems']) == 0\n"
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))")
    p = run([sys.executable, "-c", code])
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout


@pytest.mark.parametrize(
    "args",
    [
        ["no-such-command"],
        ["verify", "--controller", "missing.yml", "--bounds", "missing.json", "--out", "x.json"],
        ["verify", "--controller", str(CONTROLLER), "--bounds", "missing.json", "--out", "x.json"],
        ["verify", "--controller", str(CONTROLLER), "--bounds", "BAD", "--out", "x.json", "--subsets", "0"],
        ["verify", "--controller", str(CONTROLLER), "--bounds", "BAD", "--out", "x.json", "--subsets", "many"],
        ["calibrate", "--trajectories", "missing.npz", "--method", "time", "--out", "b.json"],
        ["calibrate", "--trajectories", "missing.npz", "--method", "state", "--alpha", "2", "--out", "b.json"],
        ["collect", "--n", "-3", "--out", "t.npz"],
        ["reproduce", "--quick", "--trajectories", "3", "--out", "r"],
    ],
    ids=lambda a: "_".join(a[:2]),
)
def test_bad_input_is_one_line(tmp_path: Path, args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    bad = tmp_path / "BAD"
    bad.write_text("{ not json")
    monkeypatch.chdir(tmp_path)
    p = sdcp([a if a != "BAD" else str(bad) for a in args], capsys)
    assert_one_line_error(p)


def test_verify_bad_bounds_names_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bounds = tmp_path / "b.json"
    bounds.write_text(json.dumps({"kind": "region", "variable": "position", "edges": [-1.2, 0.0, -0.5, 0.6], "eta": [0.1, 0.1, 0.1], "alpha": 0.05}))
    p = sdcp(["verify", "--controller", str(CONTROLLER), "--bounds", str(bounds), "--out", str(tmp_path / "r.json")], capsys)
    assert_one_line_error(p)
    assert "edges" in p.stderr


def test_sdcp_verify_end_to_end(tmp_path: Path) -> None:
    bounds = tmp_path / "b.json"
    bounds.write_text(json.dumps({"kind": "time", "eta": [0.01] * 21, "alpha": 0.05}))
    out = tmp_path / "reach.json"
    problem = tmp_path / "problem.json"
    p = run(SDCP + ["verify", "--controller", str(CONTROLLER), "--bounds", str(bounds), "--initial", "-0.51", "-0.49",
                    "--subsets", "4", "--steps", "20", "--out", str(out), "--problem-out", str(problem), "--threads", "1"])
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    assert text.count("\n") == 1  # REACH.json is one line (json's C encoder; an indent is 2x slower)
    reach = json.loads(text)
    assert reach["subsets"] == 4 and len(reach["steps"]) == 21 and reach["max_branches"] >= 1 and reach["time_s"] > 0
    assert reach["steps"][0]["hull"][0] == pytest.approx([-0.51, -0.49], abs=1e-12)
    if VERIFY_BIN:  # the standalone binary gives the same hulls on the written problem
        r2 = tmp_path / "r2.json"
        q = run([VERIFY_BIN, str(problem), "-o", str(r2), "--threads", "2"])
        assert q.returncode == 0, q.stderr
        assert [s["hull"] for s in json.loads(r2.read_text())["steps"]] == [s["hull"] for s in reach["steps"]]


def test_sdcp_verify_partition_bound_with_lower_bound(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A (position, velocity) partition BOUNDS.json goes through `sdcp verify`, the gap included."""
    bounds = tmp_path / "b.json"
    bounds.write_text(json.dumps({"kind": "partition", "variables": ["position", "velocity"], "domain": [[-1.2, 0.6], [-0.07, 0.07]],
                                  "boxes": [[[-1.2, -0.5], [-0.07, 0.07]], [[-0.5, 0.6], [-0.07, 0.0]], [[-0.5, 0.6], [0.0, 0.07]]],
                                  "measured": ["y"], "eta": [0.01, 0.004, 0.02], "alpha": 0.05}))
    out = tmp_path / "reach.json"
    p = sdcp(["verify", "--controller", str(CONTROLLER), "--bounds", str(bounds), "--subsets", "2", "--steps", "30",
              "--out", str(out), "--threads", "1", "--lower-bound"], capsys)
    assert p.returncode == 0, p.stderr
    reach = json.loads(out.read_text())
    assert reach["gap"] >= 1.0 and reach["lower_max_set_size"] > 0
    for step in reach["steps"]:
        assert step["hull"][0][0] <= step["lower"][0] <= step["lower"][1] <= step["hull"][0][1]


@pytest.mark.skipif(VERIFY_BIN is None, reason="sdcp-verify is not on PATH (pip install .)")
@pytest.mark.parametrize("content", ["", "{", "[1, 2]", '{"format": "sdcp-problem/1"}', "NaN"])
def test_sdcp_verify_bad_problem_is_one_line(tmp_path: Path, content: str) -> None:
    problem = tmp_path / "p.json"
    problem.write_text(content)
    p = run([VERIFY_BIN, str(problem), "-o", str(tmp_path / "r.json")])
    assert p.returncode != 0
    assert "Traceback" not in p.stderr and "terminate" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "r.json").exists()


@pytest.mark.skipif(VERIFY_BIN is None, reason="sdcp-verify is not on PATH (pip install .)")
@pytest.mark.parametrize("args", [[], ["--threads"], ["x.json", "--threads", "two"], ["x.json", "--bogus"], ["missing.json", "-o", "r.json"]])
def test_sdcp_verify_bad_arguments(tmp_path: Path, args: list[str]) -> None:
    p = run([VERIFY_BIN, *args], cwd=tmp_path)
    assert p.returncode != 0
    assert len(p.stderr.strip().splitlines()) >= 1 and "terminate" not in p.stderr


def test_sdcp_verify_help() -> None:
    if VERIFY_BIN is None:
        pytest.skip("sdcp-verify is not on PATH")
    p = run([VERIFY_BIN, "--help"])
    assert p.returncode == 0 and "PROBLEM" in p.stdout.upper()


def test_verify_takes_the_engine_order_and_neuron_slope(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The pendulum loop under one bound of 0.03 rad: the secant slope follows it to the end and
    # proves it; the min-range slope loses the set (said, exit 3); a wrong value is one line, exit 2.
    from sdcp.world.shipped import system_path

    bounds = tmp_path / "b.json"
    bounds.write_text(json.dumps({"kind": "partition", "variables": ["theta", "theta_dot"], "domain": [[-3.2, 3.2], [-8, 8]],
                                  "boxes": [[[-3.2, 3.2], [-8, 8]]], "eta": [0.03], "alpha": 0.05, "measured": ["y"]}))
    common = ["verify", "--system", str(system_path("pendulum")), "--bounds", str(bounds), "--box", "theta=-0.05,0.05",
              "--box", "theta_dot=-0.05,0.05", "--steps", "40", "--order", "1"]
    verdicts = {}
    for slope in ("secant", "min-range"):
        rc = main([*common, "--neuron-slope", slope, "--out", str(tmp_path / f"{slope}.json")])
        r = json.loads((tmp_path / f"{slope}.json").read_text())
        assert r["options"]["neuron_slope"] == slope and r["options"]["order"] == 1
        verdicts[slope] = (rc, r["status"], r["verdict"])
    assert verdicts["secant"] == (0, "ok", "proved")
    assert verdicts["min-range"][1] == "left_regions" and verdicts["min-range"][2] != "proved"
    capsys.readouterr()
    assert main([*common, "--neuron-slope", "chebyshev", "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()
    err = capsys.readouterr().err
    assert "--neuron-slope" in err and err.count("\n") == 1
