"""Partition edges are the reals written, not their nearest doubles (the two false proofs of the
trust review): a state just outside a written edge gets no bound, and boxes that leave a gap
between two numbers with the same nearest double do not tile. Through the Python binding and the
standalone `sdcp-verify` (one reading of a problem), on the JSON text as written (json.dumps would
round the decimals to doubles first, hiding the case)."""

from __future__ import annotations

import json
import subprocess
from fractions import Fraction
from pathlib import Path

import pytest

from sdcp import _core
from conftest import command

VERIFY_BIN = command("sdcp-verify")


def problem(initial: str, bound: str, variables: str = '["x"]', extra_box: str = "", assign: str = "y") -> str:
    """y = x + w, then x = y; stay in [0, 0.2]. Without a bound, y (hence x) can be anything."""
    return ('{"format": "sdcp-problem/1", "variables": ' + variables + ', "locals": ["y"], '
            '"initial": {"mode": "m", "box": {"x": ' + initial + extra_box + '}}, "steps": 3, '
            '"modes": {"m": {"update": [{"measure": "y", "expr": "x", "bound": ' + bound + '}, '
            '{"assign": "x", "expr": "' + assign + '"}]}}, "property": {"kind": "stay", "box": {"x": [0, 0.2]}}}')


REGION = '{"kind": "region", "variable": "x", "edges": [0.1, 0.7], "eta": [0.01]}'
GAP = ('{"kind": "partition", "variables": ["x", "v"], "boxes": [[[0, 0.5], [0, 1]], '
       '[[0.50000000000000001, 1], [0, 1]]], "eta": [0.01, 0.01]}')


def verify(text: str) -> dict:
    return json.loads(_core.verify(text, ".", 1))


def test_a_state_below_a_written_edge_that_is_no_double_is_not_proved() -> None:
    below = "0.09999999999999999167"  # the double just below 0.1, so below the written edge
    assert Fraction(below) < Fraction("0.1") and float(below) != 0.1
    res = verify(problem(f"[{below}, 0.11]", REGION))
    assert res["verdict"] != "proved"
    assert res["status"] == "left_regions"


def test_an_initial_box_written_on_the_edge_is_inside() -> None:
    # [0.1, 0.11] as written lies in the domain [0.1, 0.7], although its enclosure reaches below 0.1;
    # from step 1 on the set has moved inward (x = y + 0.02)
    res = verify(problem("[0.1, 0.11]", REGION, assign="y + 0.02"))
    assert res["status"] == "ok", res.get("subsets", [{}])[0].get("status")


def test_boxes_leaving_a_gap_between_one_double_are_refused() -> None:
    assert float("0.50000000000000001") == 0.5  # the gap is invisible to doubles
    with pytest.raises(ValueError, match="leave a gap"):
        _core.verify(problem("[0.1, 0.11]", GAP, '["x", "v"]', ', "v": [0.1, 0.2]'), ".", 1)


@pytest.mark.skipif(VERIFY_BIN is None, reason="sdcp-verify is not installed beside this Python (pip install .)")
@pytest.mark.parametrize("case", ["below", "gap"])
def test_sdcp_verify_reads_the_same(tmp_path: Path, case: str) -> None:
    text = (problem("[0.09999999999999999167, 0.11]", REGION) if case == "below"
            else problem("[0.1, 0.11]", GAP, '["x", "v"]', ', "v": [0.1, 0.2]'))
    src = tmp_path / "p.json"
    src.write_text(text)
    out = tmp_path / "r.json"
    run = subprocess.run([VERIFY_BIN, str(src), "-o", str(out)], capture_output=True, text=True, timeout=60)
    if case == "gap":
        assert run.returncode != 0 and "leave a gap" in run.stderr and not out.exists()
    else:
        assert json.loads(out.read_text())["verdict"] != "proved"


def test_a_repeated_yaml_key_is_refused_by_the_engine_too(tmp_path: Path) -> None:
    """`sdcp-verify` read a Verisig YAML with two `activations:` sections (the last won) while the
    Python reader refused it: one reading now."""
    yml = ("activations:\n  1: Sigmoid\noffsets:\n  1:\n  - 0.5\nweights:\n  1:\n  - - 1.0\n"
           "activations:\n  1: Tanh\n")
    (tmp_path / "c.yml").write_text(yml)
    text = ('{"format": "sdcp-problem/1", "variables": ["x"], "networks": {"c": {"yaml": "c.yml"}}, '
            '"initial": {"mode": "m", "box": {"x": [0, 1]}}, "steps": 1, '
            '"modes": {"m": {"update": [{"assign": "x", "expr": "c(x)"}]}}}')
    with pytest.raises(ValueError, match="duplicate key 'activations'"):
        _core.verify(text, str(tmp_path), 1)
    from sdcp.mountain_car import load_controller

    with pytest.raises(ValueError):
        load_controller(tmp_path / "c.yml")
