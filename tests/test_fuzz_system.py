"""Property-based fuzzing of SYSTEM.json and partition BOUNDS.json through `sdcp verify --system`
(and `sdcp coverage` for the bound): valid files are mutated at random (values replaced by other
JSON values, among them numbers as strings, booleans, decimals no double holds, integers beyond
the doubles, non-ASCII text and reserved words; keys dropped, added or doubled; text cut). Whatever
comes out must be a valid result or one line `sdcp: error: ...` (exit 2): never a traceback, the
input byte for byte unchanged, and no output after a refusal. Small horizons keep it well under a
minute.
"""

from __future__ import annotations

import json
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fuzzing import mutated_json  # noqa: E402
from sdcp.cli import main  # noqa: E402
from sdcp.conformal.bounds import Bounds  # noqa: E402
from sdcp.errors import InputError  # noqa: E402
from sdcp.system import System  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SYSTEM = json.loads((ROOT / "examples" / "byo" / "double_integrator.system.json").read_text())
PARTITION = {"kind": "partition", "variables": ["x", "v"], "domain": [[-2, 2], [-2, 2]],
             "boxes": [[[-2, 0], [-2, 2]], [[0, 2], [-2, 0]], [[0, 2], [0, 2]]], "measured": ["y"], "eta": [0.01, 0.02, 0.01],
             "alpha": 0.05, "horizon": 4}
FUZZ = settings(max_examples=80, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
# Raw JSON text put in place of a value: what json.dumps cannot write (decimals no double holds,
# integers beyond the doubles) and what users get wrong (numbers as strings, booleans, names).
class Raw(str):
    """JSON text to put in as written."""


hostile = st.sampled_from([
    "0.50000000000000001", "1.49999999999999999", "-2.0000000000000001", "1" + "0" * 400, "1e400", "-0.0", "1e-320",
    '"-2"', '"1.0"', "true", "false", "null", '"tmp"', '"lambda"', '"if"', '"vé"', '"x + é"', '"x\\u0000"', "[]", "{}",
    "[-2, 0, 2]", "[[-1, 1]]", "[2, -2]", "[-1e308, 1e308]", "5", "0.1", "2", "-2",
]).map(Raw)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 6) | st.floats(-3, 3, allow_nan=False) | st.text(max_size=5) | hostile,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=2),
    max_leaves=6,
)


def _text(doc: Any) -> str:
    """JSON text of doc with each Raw value put in as written."""
    raws: list[str] = []

    def mark(v: Any) -> Any:
        if isinstance(v, Raw):
            raws.append(str(v))
            return f"@@raw{len(raws) - 1}@@"
        if isinstance(v, dict):
            return {k: mark(x) for k, x in v.items()}
        if isinstance(v, list):
            return [mark(x) for x in v]
        return v

    text = json.dumps(mark(doc), ensure_ascii=False)
    for i, raw in enumerate(raws):
        text = text.replace(f'"@@raw{i}@@"', raw, 1)
    return text


def test_the_mutator_writes_the_hostile_text_as_written() -> None:
    assert _text({"a": [Raw("0.50000000000000001"), Raw('"x + é"')]}) == '{"a": [0.50000000000000001, "x + é"]}'


def _reals(text: str) -> Any:
    """JSON text with every number as the exact real it writes (Decimal)."""
    return json.loads(text, parse_float=Decimal, parse_int=Decimal)


def _run(args: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main([str(a) for a in args])  # an exception escaping main fails the test: it would be a traceback
    return code, capsys.readouterr().err


def _one_line_error(code: int, err: str) -> None:
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    lines = [line for line in err.strip().splitlines() if not line.startswith("sdcp: warning: ")]
    assert len(lines) == 1 and lines[0].startswith("sdcp: error: "), err


def _verify(tmp_path: Path, system: Path, bounds: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    out.unlink(missing_ok=True)
    code, err = _run(["verify", "--system", system, "--bounds", bounds, "--box", "x=0.5,0.6", "--box", "v=0,0", "--steps", 3,
                      "--threads", 1, "--out", out], capsys)
    if code in (0, 3):
        assert json.loads(out.read_text())["format"] == "sdcp-result/1"
    else:
        _one_line_error(code, err)
        assert not out.exists()


@FUZZ
@given(text=mutated_json(SYSTEM, json_values, _text))
def test_fuzz_system_json_through_load_and_verify(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str) -> None:
    system, bounds = tmp_path / "s.json", tmp_path / "b.json"
    system.write_text(text, encoding="utf-8")
    bounds.write_text(json.dumps(PARTITION))
    try:
        loaded = System.load(system)
    except InputError as e:
        assert str(e) and "\n" not in str(e).strip()
    else:  # what Python passes on is the reals written: domains, the safe box
        written = _reals(text)
        assert _reals(json.dumps(loaded.domains.tolist())) == [v["domain"] for v in written["variables"]]
        assert _reals(json.dumps({k: list(v) for k, v in loaded.safe.items()})) == (written.get("safe") or {})
    _verify(tmp_path, system, bounds, capsys)
    assert system.read_text(encoding="utf-8") == text


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Runs of the double integrator with noise within the bound (x, v and the estimate y)."""
    system = System.from_json(SYSTEM, base=ROOT / "examples" / "byo")
    rng = np.random.default_rng(1)
    x0 = np.stack([rng.uniform(-1, 1, 80), rng.uniform(-0.5, 0.5, 80)], axis=1)
    sim = system.simulate(x0, 4, rng.uniform(-0.01, 0.01, (80, 5, 1)))
    path = tmp_path_factory.mktemp("fuzz_system") / "traj.npz"
    system.trajectories(sim).save(path)
    return path


@FUZZ
@given(text=mutated_json(PARTITION, json_values, _text))
def test_fuzz_partition_bounds_through_verify_system_and_coverage(tmp_path: Path, trajectories: Path,
                                                                  capsys: pytest.CaptureFixture[str], text: str) -> None:
    system, bounds = tmp_path / "s.json", tmp_path / "b.json"
    system.write_text(json.dumps(SYSTEM))
    bounds.write_text(text, encoding="utf-8")
    try:
        loaded = Bounds.load(bounds)
    except InputError as e:
        assert str(e) and "\n" not in str(e).strip()
    else:  # what Python passes on to the engine is the reals written
        entry = json.dumps({"domain": loaded.domain.tolist(), "boxes": loaded.boxes.tolist()})
        written = _reals(text)
        assert _reals(entry) == {"domain": written["domain"], "boxes": written["boxes"]}
    _verify(tmp_path, system, bounds, capsys)
    assert bounds.read_text(encoding="utf-8") == text
    code, err = _run(["coverage", "--bounds", bounds, "--trajectories", trajectories], capsys)
    if code not in (0, 1):
        _one_line_error(code, err)
    assert bounds.read_text(encoding="utf-8") == text
