"""The engine and `sdcp-verify` under hostile input: the opp counterexample, exit codes, files.

Each case here was a real failure (issue 10): a false "proved" from opp after a mid-step
shrink-wrap, a crash on deep nesting, a silent exit 0 on a stopped subset, an input overwritten,
a device replaced by a regular file, Ctrl-C ignored.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
import numpy as np

import pytest

from sdcp import _core
from sdcp.world.shipped import controller_path
from conftest import command

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
VERIFY = command("sdcp-verify")
needs_binary = pytest.mark.skipif(VERIFY is None, reason="sdcp-verify is not on PATH (pip install the package)")

OPP_COUNTEREXAMPLE = {
    "format": "sdcp-problem/1", "variables": ["x", "y"],
    "initial": {"mode": "run", "box": {"x": [-1, 1], "y": [-2, -2]}}, "steps": 2,
    "modes": {"run": {"update": [
        {"jump": {"guard": "y >= x + 0.5", "target": "goal"}},
        {"assign": "x", "expr": "x + [-0.1, 0.1]"},
        {"jump": {"guard": "x >= 0.9", "reset": {"x": "0.5", "y": "-3.5"}}},
        {"assign": "y", "expr": "y + x + 3"}]},
        "goal": {"update": []}},
    "property": {"kind": "reach", "mode": "goal"},
    "options": {"model": "verisig", "merge": "opp", "threads": 1},
}


def run_verify(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([VERIFY, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("model", ["verisig", "tight"])
@pytest.mark.parametrize("merge", ["opp", "none", "greedy", "join", "max"])
def test_opp_counterexample_is_not_proved(model: str, merge: str) -> None:
    # The true run x0 = 1, w = 0 is at (0.5, 0) in `run` after step 1 and at (0.5, 3.5) after step 2.
    problem = json.loads(json.dumps(OPP_COUNTEREXAMPLE))
    problem["options"].update(model=model, merge=merge)
    result = json.loads(_core.verify(json.dumps(problem)))
    assert result["verdict"] == "unknown"
    steps = result["subsets"][0]["steps"]

    def holds(k: int, x: float, y: float) -> bool:
        return any(b["mode"] == "run" and b["box"][0][0] <= x <= b["box"][0][1] and b["box"][1][0] <= y <= b["box"][1][1]
                   for b in steps[k]["branches"])
    assert holds(1, 0.5, 0.0) and holds(2, 0.5, 3.5)  # the true run with w = 0


@pytest.mark.parametrize("expr", ["(" * 10000 + "x" + ")" * 10000, "-" * 100000 + "x", "cos(" * 100000 + "x" + ")" * 100000])
def test_deep_expressions_are_a_clear_error_not_a_crash(expr: str) -> None:
    problem = {"format": "sdcp-problem/1", "variables": ["x"], "initial": {"mode": "m", "box": {"x": [0, 1]}},
               "steps": 1, "modes": {"m": {"update": [{"assign": "x", "expr": expr}]}}}
    with pytest.raises(ValueError, match="nested deeper than"):
        _core.verify(json.dumps(problem))


def test_long_flat_sum_is_fast_and_exact() -> None:
    expr = " + ".join(["x"] * 20000)
    problem = {"format": "sdcp-problem/1", "variables": ["x"], "initial": {"mode": "m", "box": {"x": [1, 1]}},
               "steps": 1, "modes": {"m": {"update": [{"assign": "x", "expr": expr}]}}}
    t0 = time.perf_counter()
    result = json.loads(_core.verify(json.dumps(problem)))
    assert time.perf_counter() - t0 < 5.0  # was quadratic: 7 s at 10k terms
    lo, hi = result["steps"][1]["hull"][0]
    assert lo <= 20000.0 <= hi and hi - lo < 1e-6


def test_duplicate_keys_are_refused() -> None:
    text = json.dumps(OPP_COUNTEREXAMPLE).replace('"steps": 2', '"steps": 2, "steps": 50')
    with pytest.raises(ValueError, match='duplicate key "steps"'):
        _core.verify(text)


@needs_binary
def test_stopped_subset_exits_3_with_its_reason(tmp_path: Path) -> None:
    problem = {"format": "sdcp-problem/1", "variables": ["x"], "locals": ["y"],
               "initial": {"mode": "m", "box": {"x": [0, 1]}, "split": {"x": 4}}, "steps": 3,
               "modes": {"m": {"update": [
                   {"measure": "y", "expr": "x", "bound": {"kind": "region", "variable": "x", "edges": [0, 0.6, 1], "eta": [0.01, None]}},
                   {"assign": "x", "expr": "x"}]}}}
    src = tmp_path / "p.json"
    src.write_text(json.dumps(problem))
    r = run_verify(str(src), "-o", str(tmp_path / "r.json"))
    assert r.returncode == 3
    assert r.stderr.count("\n") == 1 and "subset 2: no_bound: step 0" in r.stderr, r.stderr
    result = json.loads((tmp_path / "r.json").read_text())  # the complete result is still written
    assert [s["status"] for s in result["subsets"]] == ["ok", "ok", "no_bound", "no_bound"]


@needs_binary
def test_initial_box_touching_the_regions_is_inside(tmp_path: Path) -> None:
    problem = {"format": "sdcp-problem/1", "variables": ["x"], "locals": ["y"],
               "initial": {"mode": "m", "box": {"x": [0.3, 0.7]}, "split": {"x": 9}}, "steps": 1,
               "modes": {"m": {"update": [
                   {"measure": "y", "expr": "x", "bound": {"kind": "region", "variable": "x", "edges": [0.3, 0.7], "eta": [0.01]}},
                   {"assign": "x", "expr": "x + 0 * y"}]}}}
    (tmp_path / "p.json").write_text(json.dumps(problem))
    r = run_verify(str(tmp_path / "p.json"), "-o", str(tmp_path / "r.json"))
    assert r.returncode == 0, r.stderr


@needs_binary
def test_output_never_replaces_an_input(tmp_path: Path) -> None:
    problem = json.loads((EXAMPLES / "mountain_car.json").read_text())
    controller = tmp_path / "ctrl.yml"
    shutil.copy(controller_path(), controller)  # the shipped controller (the example names ../shared's)
    problem["networks"]["controller"]["yaml"] = "ctrl.yml"
    problem["initial"]["split"] = {"position": 2}
    src = tmp_path / "p.json"
    src.write_text(json.dumps(problem))
    (tmp_path / "link.json").symlink_to(src)
    before = {p: p.read_bytes() for p in (src, controller)}
    for out in (src, tmp_path / "link.json", tmp_path / "." / "p.json", controller):
        r = run_verify(str(src), "-o", str(out))
        assert r.returncode == 2 and "is the input" in r.stderr, (out, r.stderr)
    assert {p: p.read_bytes() for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctrl.yml", "link.json", "p.json"]  # no temporary left


@needs_binary
def test_special_files(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    r = run_verify(str(fifo), "-o", str(tmp_path / "r.json"), timeout=10)  # must not block
    assert r.returncode == 2 and "not a regular file" in r.stderr
    src = tmp_path / "p.json"
    src.write_text(json.dumps(OPP_COUNTEREXAMPLE))
    r = run_verify(str(src), "-o", "/dev/null")
    assert r.returncode == 0, r.stderr
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)  # written to, not replaced


@needs_binary
def test_output_mode_honours_the_umask(tmp_path: Path) -> None:
    src = tmp_path / "p.json"
    src.write_text(json.dumps(OPP_COUNTEREXAMPLE))
    for mask in (0o022, 0o077, 0o002):
        out = tmp_path / f"r{mask:o}.json"
        subprocess.run(["sh", "-c", f'umask {mask:o} && "$0" "$1" -o "$2"', VERIFY, str(src), str(out)], check=True)
        assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask


def slow_problem(tmp_path: Path) -> Path:
    problem = json.loads((EXAMPLES / "mountain_car.json").read_text())
    problem["networks"]["controller"]["yaml"] = str(controller_path())
    problem["initial"]["split"] = {"position": 100000}  # minutes of work
    problem["options"].update(threads=1, record_branches=False)
    path = tmp_path / "slow.json"
    path.write_text(json.dumps(problem))
    return path


@needs_binary
def test_sigint_stops_sdcp_verify_quickly_with_no_output(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    proc = subprocess.Popen([VERIFY, str(slow_problem(tmp_path)), "-o", str(out)], stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)  # the handler is installed before the problem is read; the engine is running by now
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.perf_counter() - t0 < 20.0  # within about a step (the problem is minutes of work); generous for a loaded machine
    assert proc.returncode == 130 and "interrupted" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["slow.json"]


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_sigint_stops_the_binding_quickly(tmp_path: Path) -> None:
    code = ("import sys, pathlib, threading, time; from sdcp import _core\n"
            "p = pathlib.Path(sys.argv[1])\n"
            "threading.Timer(1.0, lambda: print('running', flush=True)).start()  # the engine has started by then\n"
            "try:\n    _core.verify(p.read_text(), str(p.parent), 1)\nexcept KeyboardInterrupt:\n    sys.exit(42)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(slow_problem(tmp_path))], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "running"  # imports done (slow on a loaded machine), engine running
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert time.perf_counter() - t0 < 20.0  # as above: it failed at 5 s under load 8-9
    assert proc.returncode == 42


def test_neuron_slope_option_is_checked_and_both_slopes_hold_a_tanh_loop() -> None:
    # x' = x + 2 tanh(-4 (x + w)) * 0.1 with w in [-0.05, 0.05]: both slopes must contain sampled runs.
    base = {"format": "sdcp-problem/1", "variables": ["x"], "locals": ["y"],
            "initial": {"mode": "m", "box": {"x": [-0.3, 0.3]}}, "steps": 20,
            "networks": {"c": {"layers": [{"weights": [[-4.0]], "biases": [0.0], "activation": "tanh"},
                                          {"weights": [[2.0]], "biases": [0.0], "activation": "linear"}]}},
            "modes": {"m": {"update": [{"assign": "y", "expr": "x + [-0.05, 0.05]"},
                                       {"assign": "x", "expr": "x + c(y) * 0.1"}]}},
            "options": {"record_branches": False, "threads": 1}}
    bad = json.loads(json.dumps(base))
    bad["options"]["neuron_slope"] = "chebyshev"
    with pytest.raises(ValueError, match="neuron_slope.*'min-range' or 'secant'"):
        _core.verify(json.dumps(bad))
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.3, 0.3, 20000)
    x[:2] = [-0.3, 0.3]
    runs = [x.copy()]
    for _ in range(20):
        w = rng.choice([-0.05, 0.05], x.shape) * rng.uniform(0.9, 1.0, x.shape)
        x = x + 2 * np.tanh(-4 * (x + w)) * 0.1
        runs.append(x.copy())
    widths = {}
    for slope in ("min-range", "secant"):
        p = json.loads(json.dumps(base))
        p["options"]["neuron_slope"] = slope
        r = _core.verify_arrays(json.dumps(p), threads=1)
        hull = r["hull"][:, 0]
        assert np.isfinite(hull).all()
        for k, xs in enumerate(runs):
            assert hull[k, 0] <= xs.min() and xs.max() <= hull[k, 1], (slope, k)
        widths[slope] = float(hull[-1, 1] - hull[-1, 0])
    assert widths["secant"] < widths["min-range"]
