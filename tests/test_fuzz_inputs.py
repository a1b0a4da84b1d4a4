"""Property-based fuzzing of every file a user feeds in: PROBLEM.json (the engine in-process and the
sdcp-verify binary), BOUNDS.json (`sdcp verify`, `sdcp coverage`) and TRAJ.npz (`sdcp calibrate`).

Valid files are mutated at random (values replaced by other JSON values, keys dropped, added or
doubled, text cut or bytes flipped, arrays with other dtypes, shapes or NaN). Whatever comes out must
be a valid result or one line `sdcp: error: ...` (exit 2): never a traceback, a crash or a hang, the
input byte for byte unchanged, and no output file after a refusal. Numbers stay small so that a
mutated horizon or subset count cannot turn an example into a long run; the whole file runs in well
under a minute.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fuzzing import mutated_json  # noqa: E402
from sdcp.cli import main  # noqa: E402
from sdcp.conformal.synthetic import make_trajectories  # noqa: E402
from sdcp.errors import InputError  # noqa: E402
from sdcp.verify.problem import mountain_car_problem  # noqa: E402
from sdcp.verify.reach import ReachResult, reach  # noqa: E402
from conftest import command

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT / "models" / "controller.yml"
VERIFY_BIN = command("sdcp-verify")
BOUNDS = {"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.02], "alpha": 0.05,
          "horizon": 8, "initial": [-0.55, -0.45]}
FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 40) | st.floats(-10, 10, allow_nan=False)
    | st.sampled_from([0.0, -0.0, 1e-300, 0.6, -1.2, 0.45]) | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


def _problem() -> dict[str, Any]:
    return mountain_car_problem(CONTROLLER, BOUNDS, (-0.51, -0.49), 2, 4)


def _one_line_error(code: int, err: str) -> None:
    assert "Traceback" not in err and "terminate called" not in err, err
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdcp: error: "), err


@FUZZ
@given(text=mutated_json(_problem(), json_values))
def test_fuzz_problem_through_the_binding(text: str) -> None:
    try:
        doc = json.loads(text)
    except ValueError:
        return  # the binding takes a dict; damaged text goes to the binary below
    try:
        r = reach(doc, threads=1)
    except InputError as e:
        assert str(e) and "\n" not in str(e).strip()
        return
    assert isinstance(r, ReachResult) and r.hull.shape[0] == r.branches.shape[0]


@pytest.mark.skipif(VERIFY_BIN is None, reason="sdcp-verify is not on PATH (pip install .)")
@FUZZ
@given(text=mutated_json(_problem(), json_values))
def test_fuzz_problem_through_sdcp_verify(tmp_path: Path, text: str) -> None:
    problem, out = tmp_path / "p.json", tmp_path / "r.json"
    problem.write_text(text)
    out.unlink(missing_ok=True)
    p = subprocess.run([VERIFY_BIN, str(problem), "-o", str(out), "--threads", "1"], capture_output=True, text=True, timeout=60)
    assert p.returncode >= 0, f"sdcp-verify died by signal {-p.returncode} on {text!r}"
    assert problem.read_text() == text
    if p.returncode == 0 or (p.returncode == 3 and out.exists()):
        assert json.loads(out.read_text())["format"] == "sdcp-result/1"
    else:
        assert "terminate called" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, (text, p.stderr)
        assert not out.exists()


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzz") / "traj.npz"
    make_trajectories(120, horizon=8, seed=3).save(path)
    return path


def _run(args: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main([str(a) for a in args])  # an exception escaping main fails the test: it would be a traceback
    return code, capsys.readouterr().err


@FUZZ
@given(text=mutated_json(BOUNDS, json_values))
def test_fuzz_bounds_through_verify_and_coverage(tmp_path: Path, trajectories: Path, capsys: pytest.CaptureFixture[str], text: str) -> None:
    bounds, out = tmp_path / "b.json", tmp_path / "r.json"
    bounds.write_text(text)
    out.unlink(missing_ok=True)
    code, err = _run(["verify", "--controller", CONTROLLER, "--bounds", bounds, "--subsets", 2, "--steps", 4, "--initial", -0.51, -0.49,
                      "--threads", 1, "--out", out], capsys)
    assert bounds.read_text() == text
    if code in (0, 3):
        assert json.loads(out.read_text())["format"] == "sdcp-result/1"
    else:
        _one_line_error(code, err)
        assert not out.exists()
    code, err = _run(["coverage", "--bounds", bounds, "--trajectories", trajectories], capsys)
    if code not in (0, 1):
        _one_line_error(code, err)


def _mutate_arrays(draw: Any, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    arrays = dict(arrays)
    name = draw(st.sampled_from(sorted(arrays)))
    op = draw(st.sampled_from(["drop", "dtype", "shape", "nan", "value", "meta"]))
    a = arrays[name]
    if op == "drop":
        del arrays[name]
    elif op == "dtype" and a.dtype.kind != "U":
        arrays[name] = a.astype(draw(st.sampled_from([np.float32, np.int8, np.bool_, np.complex64, "U3"])))
    elif op == "shape" and a.ndim:
        arrays[name] = a.reshape(-1)[: draw(st.integers(0, a.size))]
    elif op == "nan" and a.dtype.kind == "f" and a.size:
        b = a.copy().reshape(-1)
        b[draw(st.integers(0, b.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        arrays[name] = b.reshape(a.shape)
    elif op == "value" and a.size and a.dtype.kind in "fi":
        b = a.copy().reshape(-1)
        b[draw(st.integers(0, b.size - 1))] = draw(st.integers(-100, 100))
        arrays[name] = b.reshape(a.shape)
    elif op == "meta":
        arrays["meta"] = np.array(draw(st.sampled_from(["", "{", "[1]", '{"a": 1, "a": 2}', "NaN", '{"initial": "x"}'])))
    return arrays


@FUZZ
@given(data=st.data())
def test_fuzz_trajectories_through_calibrate(tmp_path: Path, trajectories: Path, capsys: pytest.CaptureFixture[str], data: Any) -> None:
    with np.load(trajectories) as f:
        arrays = {k: f[k] for k in f.files}
    for _ in range(data.draw(st.integers(1, 2))):
        arrays = _mutate_arrays(data.draw, arrays)
    path, out = tmp_path / "t.npz", tmp_path / "b.json"
    np.savez(path, **arrays)
    if data.draw(st.integers(0, 4)) == 3:  # now and then damage the archive itself
        raw = bytearray(path.read_bytes())
        for _ in range(data.draw(st.integers(1, 8))):
            raw[data.draw(st.integers(0, len(raw) - 1))] ^= data.draw(st.integers(1, 255))
        path.write_bytes(bytes(raw[: data.draw(st.integers(0, len(raw)))]))
    before = path.read_bytes()
    out.unlink(missing_ok=True)
    method = data.draw(st.sampled_from(["uniform", "state", "union"]))
    regions = ["--regions", 2] if method != "union" else []  # union takes no --regions (refused, not ignored)
    code, err = _run(["calibrate", "--trajectories", path, "--method", method, *regions, "--grid-cells", 18,
                      "--out", out], capsys)
    assert path.read_bytes() == before
    if code == 0:
        assert json.loads(out.read_text())["kind"] in ("region", "time")
    else:
        _one_line_error(code, err)
        assert not out.exists()


# -- the CSV importer (issue 29) ----------------------------------------------------------------------

CSV_HEADER = ["trajectory", "step", "x", "v", "yh", "u"]
CSV_ROWS = [[tid, str(t), f"{0.1 * t + k:.3f}", f"{-0.2 * t:.3f}", f"{0.1 * t + k + 0.01:.3f}", "" if t == length else "0.5"]
            for k, (tid, length) in enumerate([("a", 3), ("b", 1), ("c", 0)]) for t in range(length + 1)]
CSV_CELLS = st.sampled_from(["", " ", "nan", "inf", "-inf", "1e400", "1e-400", "-0", "²", "١", "1_0", "0x10", "1,5", '"',
                             "\x00", "\n", "\ufeff", "-1", "99999999999999999999", "a", "b", "step", "é"]) | st.text(max_size=4)


@st.composite
def mutated_csv(draw: Any) -> bytes:
    """The valid log after 1-3 random edits (cells, rows, header, BOM, line ends), now and then damaged bytes."""
    header, rows = list(CSV_HEADER), [list(r) for r in CSV_ROWS]
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cell", "drop-row", "double-row", "swap-rows", "header", "double-column", "extra-column"]))
        if op == "cell" and rows:
            r, c = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, len(header) - 1))
            rows[r][c] = draw(CSV_CELLS)
        elif op == "drop-row" and rows:
            del rows[draw(st.integers(0, len(rows) - 1))]
        elif op == "double-row" and rows:
            rows.insert(draw(st.integers(0, len(rows))), list(rows[draw(st.integers(0, len(rows) - 1))]))
        elif op == "swap-rows" and len(rows) > 1:
            i, j = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, len(rows) - 1))
            rows[i], rows[j] = rows[j], rows[i]
        elif op == "header":
            header[draw(st.integers(0, len(header) - 1))] = draw(st.sampled_from(CSV_HEADER + ["", " x", "X"]))
        elif op == "double-column":
            c = draw(st.integers(0, len(header) - 1))
            header.append(header[c])
            for row in rows:
                row.append(row[c])
        elif op == "extra-column":
            header.append("note")
            for row in rows:
                row.append(draw(CSV_CELLS))
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    lines = [",".join(header)] + [",".join(r) for r in rows]
    if draw(st.booleans()):
        lines.insert(draw(st.integers(1, len(lines))), "")  # an empty line
    raw = (newline.join(lines) + newline).encode("utf-8")
    if draw(st.integers(0, 5)) == 1:
        raw = b"\xef\xbb\xbf" + raw
    if draw(st.integers(0, 9)) == 7:  # now and then damaged bytes (hypothesis favours 0: not that)
        b = bytearray(raw)
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] = draw(st.integers(0, 255))
        raw = bytes(b[: draw(st.integers(0, len(b)))])
    return raw


@FUZZ
@given(raw=mutated_csv(), domain=st.booleans())
def test_fuzz_csv_through_import_trajectories(tmp_path: Path, capsys: pytest.CaptureFixture[str], raw: bytes, domain: bool) -> None:
    from sdcp.data import load

    path, out = tmp_path / "log.csv", tmp_path / "t.npz"
    path.write_bytes(raw)
    out.unlink(missing_ok=True)
    args = ["import-trajectories", "--csv", path, "--states", "x", "v", "--estimates", "yh=x", "--controls", "u", "--out", out]
    code, err = _run(args + (["--domain", "x=-10,10"] if domain else []), capsys)
    assert path.read_bytes() == raw
    if code == 0:
        t = load(out)  # a valid trajectory file, whatever the log held
        assert t.variables == ("x", "v") and t.n >= 1 and t.meta["trajectory_ids"] and len(t.meta["trajectory_ids"]) == t.n
    else:
        _one_line_error(code, err)
        assert not out.exists()
