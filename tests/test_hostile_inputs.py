"""Issue 29, section 4 (SYSTEM.json, partition BOUNDS.json, search options, flags): each defect of
the hostile-input sweep with its exact reproducer. Bad input is one line `sdcp: error: ...` naming
the field, exit 2, no traceback; typed numbers are numbers, never strings or booleans; an option
that does not apply is refused, not ignored; a written edge reaches the engine as the real written
(or is refused), and the tiling check takes O(B 2^k log B), not (distinct edges)^k memory."""

from __future__ import annotations

import copy
import itertools
import json
import re
import subprocess
import sys
import time
import tracemalloc
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal.bounds import Bounds
from sdcp.conformal.boxes import validate_partition
from sdcp.conformal.synthetic import make_trajectories
from sdcp.errors import InputError
from sdcp.io import number, parse_json
from sdcp.system import System

ROOT = Path(__file__).resolve().parents[1]
BYO = ROOT / "examples" / "byo" / "double_integrator.system.json"
SDCP = Path(sys.executable).with_name("sdcp")  # the command beside the running Python
# hand-written bounds here record no horizon: that warning is section 2's, tested there
pytestmark = pytest.mark.filterwarnings("ignore:.*writer's claim")


def system_obj() -> dict[str, Any]:
    return json.loads(BYO.read_text())


def write(path: Path, obj: Any) -> Path:
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj, ensure_ascii=False), encoding="utf-8")
    return path


def partition(boxes: Any, eta: Any, measured: tuple[str, ...] = ("y",), domain: Any = None, **extra: Any) -> dict[str, Any]:
    return {"kind": "partition", "variables": ["x", "v"], "domain": domain or [[-2, 2], [-2, 2]], "boxes": boxes,
            "measured": list(measured), "eta": eta, "alpha": 0.05, **extra}


HALVES = [[[-2, 0], [-2, 2]], [[0, 2], [-2, 2]]]


def run(args: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main([str(a) for a in args])  # an exception escaping main fails the test: it would be a traceback
    out, err = capsys.readouterr()
    return code, out, err


def refused(result: tuple[int, str, str], *needles: str) -> str:
    code, _, err = result
    lines = [line for line in err.strip().splitlines() if not line.startswith("sdcp: warning: ")]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("sdcp: error: "), (code, err)
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def verify_system(tmp_path: Path, system: Path, bounds: Path, *extra: Any) -> list[Any]:
    return ["verify", "--system", system, "--bounds", bounds, "--box", "x=0.5,0.6", "--box", "v=0,0", "--steps", 3,
            "--threads", 1, "--out", tmp_path / "r.json", *extra]


# ---------------------------------------------------------------- two measured quantities


def test_a_system_with_two_measured_quantities_loads_and_verifies_with_a_two_column_partition(tmp_path: Path, capsys) -> None:
    obj = system_obj()
    obj["measured"].append({"name": "z", "expr": "v"})  # the reproducer: any second quantity
    path = write(tmp_path / "two.json", obj)
    system = System.load(path)  # was: "perceives 2 quantities: give ... a partition bound with 2 columns"
    assert system.quantity_names == ("y", "z")
    bounds = write(tmp_path / "p2.json", partition(HALVES, [[0.01, 0.02], [0.01, 0.02]], measured=("y", "z")))
    problem = system.problem(Bounds.load(bounds), {"x": (0.5, 0.6), "v": (0, 0)}, steps=3)
    measures = [u for u in problem["modes"]["run"]["update"] if "measure" in u]
    assert [m["measure"] for m in measures] == ["y", "z"]
    assert [m["bound"]["eta"] for m in measures] == [[0.01, 0.01], [0.02, 0.02]]
    code, out, err = run(verify_system(tmp_path, path, bounds), capsys)
    assert code == 0 and "verdict proved" in out, (out, err)


# ---------------------------------------------------------------- tracebacks -> one line


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("hostile") / "traj.npz"
    make_trajectories(600, horizon=8, seed=3, motion_blur=0.02).save(path)
    return path


@pytest.mark.parametrize("over, search", [*((None, s) for s in ("dp", "ga", "sa", "de", "uniform")),
                                          *(("position velocity", s) for s in ("dp", "ga", "sa", "uniform"))])
def test_search_option_seed_is_refused_on_every_search(tmp_path: Path, trajectories: Path, capsys, over: str | None, search: str) -> None:
    args = ["calibrate", "--trajectories", trajectories, "--regions", 2, "--search", search, "--search-option", "seed=5",
            "--out", tmp_path / "b.json", *(["--over", *over.split()] if over else [])]
    refused(run(args, capsys), "seed", "--seed")  # was: TypeError: run_search() got multiple values for argument 'seed'
    assert not (tmp_path / "b.json").exists()


@pytest.mark.parametrize("over", [None, "position velocity"])
def test_sa_t_start_infinity_is_refused_and_1e308_runs(tmp_path: Path, trajectories: Path, capsys, over: str | None) -> None:
    base = ["calibrate", "--trajectories", trajectories, "--regions", 2, "--search", "sa", "--out", tmp_path / "b.json",
            *(["--over", *over.split()] if over else [])]
    for value in ("Infinity", "NaN"):
        refused(run(base + ["--search-option", f"t_start={value}"], capsys), "t_start", "finite")
    # 1e308 overflowed the move size (OverflowError); a short schedule keeps this test fast
    code, out, err = run(base + ["--search-option", "t_start=1e308", "--search-option", "cooling=0.5",
                                 "--search-option", "proposals_per_level=1"], capsys)
    assert code == 0, err


def test_partition_horizon_as_a_string_is_refused_by_verify_system(tmp_path: Path, capsys) -> None:
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02], horizon="5"))
    refused(run(verify_system(tmp_path, BYO, bounds), capsys), "horizon", '"5"')  # was: TypeError in check_use


@pytest.mark.parametrize("key, value, needle", [
    ("locals", 5, "'locals' must be a list"),
    ("measured", 5, "'measured' must be a list"),
    ("update", 5, "'update' must be a list"),
    ("safe", [[-1, 1]], "'safe' must be a box"),
])
def test_system_fields_of_the_wrong_type_are_one_line(tmp_path: Path, capsys, key: str, value: Any, needle: str) -> None:
    obj = system_obj()
    obj[key] = value
    system = write(tmp_path / "s.json", obj)
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02]))
    refused(run(verify_system(tmp_path, system, bounds), capsys), needle)  # were TypeError / AttributeError


def test_the_sdcp_command_prints_one_line_for_a_bad_system(tmp_path: Path) -> None:
    """The real process: exit 2, one line, no traceback (the command beside this Python)."""
    obj = system_obj()
    obj["locals"] = 5
    system = write(tmp_path / "s.json", obj)
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02]))
    cmd = [str(SDCP)] if SDCP.exists() else [sys.executable, "-m", "sdcp"]
    p = subprocess.run(cmd + [str(a) for a in verify_system(tmp_path, system, bounds)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and p.stderr.startswith("sdcp: error: ") and "locals" in p.stderr, p.stderr


# ---------------------------------------------------------------- memory: the tiling check


def _grid_boxes(n: int, k: int) -> np.ndarray:
    g = np.linspace(-1.0, 1.0, n + 1)
    return np.array([[[g[i], g[i + 1]] for i in idx] for idx in itertools.product(range(n), repeat=k)])


def _guillotine(rng: np.random.Generator, k: int, cuts: int, uniform: bool) -> np.ndarray:
    boxes = [np.array([[0.0, 1.0]] * k)]
    for _ in range(cuts):
        b = boxes.pop(int(rng.integers(len(boxes))))
        a = int(rng.integers(k))
        c = rng.uniform(b[a, 0], b[a, 1]) if uniform else float(rng.choice(np.linspace(b[a, 0], b[a, 1], 5)[1:-1]))
        lo, hi = b.copy(), b.copy()
        lo[a, 1] = hi[a, 0] = c
        boxes += [lo, hi]
    return np.array(boxes)


def test_tiling_check_of_27000_boxes_in_3d_takes_little_memory() -> None:
    dom = [[0.0, 1.0]] * 3
    for boxes in (_grid_boxes(30, 3) * 0.5 + 0.5, _guillotine(np.random.default_rng(0), 3, 26999, uniform=True)):
        assert boxes.shape == (27000, 3, 2)
        tracemalloc.start()
        t0 = time.perf_counter()
        validate_partition(dom, boxes, 3)  # distinct cut values: the cell grid took (distinct edges)^3 cells (5 GiB and more)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 100e6 and elapsed < 10, (peak, elapsed)
    with pytest.raises(InputError, match="overlap"):
        validate_partition(dom, np.concatenate([boxes, boxes[:1]]), 3)
    with pytest.raises(InputError, match="gap"):
        validate_partition(dom, boxes[1:], 3)


def _tiles_by_cells(dom: np.ndarray, boxes: np.ndarray) -> bool:
    """The reference: every elementary cell of the grid of all edges in exactly one box."""
    k = dom.shape[0]
    cuts = [np.unique(np.concatenate([boxes[:, a, :].ravel(), dom[a]])) for a in range(k)]
    count = np.zeros(tuple(c.size - 1 for c in cuts), dtype=np.int64)
    for b in boxes:
        count[tuple(slice(np.searchsorted(cuts[a], b[a, 0]), np.searchsorted(cuts[a], b[a, 1])) for a in range(k))] += 1
    return bool((count == 1).all())


def test_tiling_check_agrees_with_the_cell_grid_on_random_partitions() -> None:
    rng = np.random.default_rng(29)
    for _ in range(1500):
        k = int(rng.integers(1, 4))
        dom = np.array([[0.0, 1.0]] * k)
        boxes = _guillotine(rng, k, int(rng.integers(0, 8)), uniform=False)
        change = int(rng.integers(0, 5))
        if change == 1 and len(boxes) > 1:
            boxes = np.delete(boxes, int(rng.integers(len(boxes))), axis=0)  # a gap
        elif change == 2:
            boxes = np.concatenate([boxes, boxes[[int(rng.integers(len(boxes)))]]])  # a double cover
        elif change == 3:  # one edge moved
            i, a, e = int(rng.integers(len(boxes))), int(rng.integers(k)), int(rng.integers(2))
            boxes[i, a, e] = np.clip(boxes[i, a, e] + rng.choice([-0.125, 0.125]), 0.0, 1.0)
            if boxes[i, a, 0] >= boxes[i, a, 1]:
                continue
        elif change == 4 and len(boxes) > 1:
            boxes[int(rng.integers(len(boxes)))] = boxes[int(rng.integers(len(boxes)))]
        try:
            validate_partition(dom, boxes, k)
            ok = True
        except InputError as e:
            assert "overlap" in str(e) or "gap" in str(e), str(e)
            ok = False
        assert ok == _tiles_by_cells(dom, boxes), boxes.tolist()


# ---------------------------------------------------------------- silent coercion


@pytest.mark.parametrize("field, change", [
    ("domain[0][0]", lambda p: p["domain"][0].__setitem__(0, "-2")),
    ("domain[1][1]", lambda p: p["domain"][1].__setitem__(1, True)),
    ("boxes[0][0][1]", lambda p: p["boxes"][0][0].__setitem__(1, "0")),
    ("boxes[1][1][0]", lambda p: p["boxes"][1][1].__setitem__(0, False)),
])
def test_partition_domain_and_boxes_take_numbers_only(tmp_path: Path, capsys, field: str, change) -> None:
    obj = partition(copy.deepcopy(HALVES), [0.01, 0.02])
    change(obj)
    path = write(tmp_path / "p.json", obj)
    with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        Bounds.load(path)
    refused(run(verify_system(tmp_path, BYO, path), capsys), field, "must be a number")


def test_validate_partition_refuses_strings_and_booleans_given_from_python() -> None:
    with pytest.raises(InputError, match="numbers"):
        validate_partition([["-2", 0.5]], [[["-2", 0.5]]], 1)  # numpy would read "-2" as -2.0
    with pytest.raises(InputError, match="numbers"):
        validate_partition([[0, 1]], [[[False, True]]], 1)


@pytest.mark.parametrize("where, value", [("weights", "1.0"), ("weights", True), ("biases", "1.0"), ("biases", True)])
def test_system_inline_weights_and_biases_take_numbers_only(tmp_path: Path, where: str, value: Any) -> None:
    obj = system_obj()
    layer = obj["controller"]["network"]["layers"][0]
    if where == "weights":
        layer["weights"][0][0] = value
    else:
        layer["biases"][0] = value
    with pytest.raises(InputError, match=rf"controller\.network\.layers\[0\]\.{where}\[0\].* must be a number"):
        System.load(write(tmp_path / "s.json", obj))


def test_locals_as_a_string_is_not_a_list_of_its_letters(tmp_path: Path) -> None:
    obj = system_obj()
    obj["locals"] = "tmp"  # was: three locals t, m, p
    with pytest.raises(InputError, match="'locals' must be a list of names"):
        System.load(write(tmp_path / "s.json", obj))


# ---------------------------------------------------------------- options that do not apply


def test_split_naming_a_variable_twice_is_refused(tmp_path: Path, capsys) -> None:
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02]))
    refused(run(verify_system(tmp_path, BYO, bounds, "--split", "x=2", "--split", "x=3"), capsys), "--split", "x", "twice")


def test_reproduce_pendulum_refuses_motion_blur(tmp_path: Path, capsys) -> None:
    refused(run(["reproduce", "--system", "pendulum", "--motion-blur", 1, "--out", tmp_path / "out"], capsys), "--motion-blur")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("method, option, applies", [
    ("uniform", ["--search-option", "generations=3"], False), ("uniform", ["--search", "ga"], False),
    ("uniform", ["--regions", 2], True),
    ("time", ["--search-option", "generations=3"], False), ("time", ["--search", "ga"], False), ("time", ["--regions", 2], False),
    ("union", ["--regions", 2], False),
])
def test_calibrate_refuses_what_the_method_does_not_use(tmp_path: Path, trajectories: Path, capsys, method: str,
                                                        option: list, applies: bool) -> None:
    result = run(["calibrate", "--trajectories", trajectories, "--method", method, *option, "--out", tmp_path / "b.json"], capsys)
    if applies:
        assert result[0] == 0, result[2]
    else:
        refused(result, str(option[0]), f"--method {method}")


def test_a_search_option_given_twice_is_refused(tmp_path: Path, trajectories: Path, capsys) -> None:
    refused(run(["calibrate", "--trajectories", trajectories, "--search", "ga", "--search-option", "generations=3",
                 "--search-option", "generations=4", "--out", tmp_path / "b.json"], capsys), "generations", "twice")


# ---------------------------------------------------------------- messages


@pytest.mark.parametrize("field, change", [
    ("variables[0].domain", lambda o: o["variables"][0].__setitem__("domain", [-2, 0, 2])),
    ("controller.saturation", lambda o: o["controller"].__setitem__("saturation", [-1, 0, 1])),
    ("safe.x", lambda o: o["safe"].__setitem__("x", [-1.5, 0, 1.5])),
])
def test_three_numbers_for_an_interval_name_the_field(tmp_path: Path, field: str, change) -> None:
    obj = system_obj()
    change(obj)
    with pytest.raises(InputError, match=re.escape(field) + r" must be \[lo, hi\] \(two numbers\)"):  # was "too many values to unpack"
        System.load(write(tmp_path / "s.json", obj))


@pytest.mark.parametrize("name", ["lambda", "if", "None"])
def test_a_reserved_word_as_a_state_name_is_refused_at_the_name(tmp_path: Path, name: str) -> None:
    obj = system_obj()
    obj["variables"][1]["name"] = name
    obj["controller"]["inputs"] = ["y", name]
    obj["update"] = [{"assign": "x", "expr": f"x + 0.1*{name}"}, {"assign": name, "expr": f"{name} + 0.1*u"}]
    with pytest.raises(InputError, match=rf"variables\[1\]\.name: '{name}' is not a valid variable name"):
        System.load(write(tmp_path / "s.json", obj))  # was: "cannot read the expression"


def test_a_non_ascii_character_in_an_expression_is_printed_whole(tmp_path: Path) -> None:
    obj = system_obj()
    obj["update"][0]["expr"] = "x + 0.1*vé"
    path = write(tmp_path / "s.json", obj)
    with pytest.raises(InputError) as e:
        System.load(path)
    assert "update[0].expr" in str(e.value) and "'é'" in str(e.value) and "U+00E9" in str(e.value)
    assert "codec" not in str(e.value)  # was: 'utf-8' codec can't decode byte 0xc3 (the engine's message cut in a character)
    cmd = [str(SDCP)] if SDCP.exists() else [sys.executable, "-m", "sdcp"]
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02]))
    p = subprocess.run(cmd + [str(a) for a in verify_system(tmp_path, path, bounds)], capture_output=True, timeout=120)
    err = p.stderr.decode("utf-8")  # valid UTF-8: the character, not a broken byte
    assert p.returncode == 2 and "'é'" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("over", [None, "position velocity"])
def test_a_domain_of_infinite_width_is_one_line(tmp_path: Path, trajectories: Path, capsys, over: str | None) -> None:
    line = refused(run(["calibrate", "--trajectories", trajectories, "--domain", "position=-1e308,1e308", "--out", tmp_path / "b.json",
                        *(["--over", *over.split()] if over else [])], capsys), "--domain", "width")
    assert "coordinates" not in line
    # the same domain through the Python API (no argparse): one InputError naming it
    from sdcp.conformal.partition import PartitionCalibration
    from sdcp.data import load

    with pytest.raises(InputError, match="width"):
        PartitionCalibration(load(trajectories), ["position", "velocity"], regions=(2,), domains={"position": (-1e308, 1e308)})


def test_a_huge_integer_is_one_line(tmp_path: Path, capsys) -> None:
    refused(run(["verify", "--bounds", tmp_path / "b.json", "--subsets", "9" * 400, "--out", tmp_path / "r.json"], capsys), "--subsets")
    bounds = write(tmp_path / "p.json", '{"kind": "time", "eta": [' + "9" * 400 + '], "alpha": 0.05}')
    with pytest.raises(InputError, match=r"eta\[0\]"):  # float() of it was an OverflowError
        Bounds.load(bounds)


# ---------------------------------------------------------------- written edges are the reals written


NOT_A_DOUBLE = "0.50000000000000001"  # its nearest double is 0.5: Python would pass on another real


def test_partition_boxes_with_a_gap_no_double_sees_are_refused(tmp_path: Path, capsys) -> None:
    text = json.dumps(partition([[[-2, 0.5], [-2, 2]], [["EDGE", 2], [-2, 2]]], [0.01, 0.02])).replace('"EDGE"', NOT_A_DOUBLE)
    path = write(tmp_path / "p.json", text)
    with pytest.raises(InputError, match=r"boxes\[1\]\[0\]\[0\]: 0\.50000000000000001 has more digits than a double holds"):
        Bounds.load(path)
    refused(run(verify_system(tmp_path, BYO, path), capsys), NOT_A_DOUBLE)
    assert path.read_text() == text


@pytest.mark.parametrize("field, text", [
    ("edges[1]", '{"kind": "region", "variable": "x", "edges": [-2, EDGE, 2], "eta": [0.01, 0.02], "alpha": 0.05}'),
    ("domain[0][1]", '{"kind": "partition", "variables": ["x"], "domain": [[-2, EDGE]], "boxes": [[[-2, EDGE]]], "eta": [0.01], "alpha": 0.05}'),
    # passed on too: a bound the engine would read smaller, a recorded initial set compared with the box
    ("eta[1]", '{"kind": "region", "variable": "x", "edges": [-2, 0, 2], "eta": [0.01, EDGE], "alpha": 0.05}'),
    ("eta[0][0]", '{"kind": "partition", "variables": ["x"], "domain": [[-2, 2]], "boxes": [[[-2, 2]]], "eta": [EDGE], "alpha": 0.05}'),
    ("initial[0]", '{"kind": "time", "eta": [0.01], "alpha": 0.05, "initial": [EDGE, 0.6]}'),
])
def test_bound_edges_that_no_double_holds_are_refused(tmp_path: Path, field: str, text: str) -> None:
    with pytest.raises(InputError, match=re.escape(field)):
        Bounds.load(write(tmp_path / "b.json", text.replace("EDGE", NOT_A_DOUBLE)))


@pytest.mark.parametrize("field, change", [
    ("variables[0].domain[1]", lambda o: o["variables"][0].__setitem__("domain", [-2, "EDGE"])),
    ("safe.x[1]", lambda o: o["safe"].__setitem__("x", [-1.5, "EDGE"])),
    ("controller.saturation[1]", lambda o: o["controller"].__setitem__("saturation", [-1, "EDGE"])),
])
def test_system_edges_that_no_double_holds_are_refused(tmp_path: Path, field: str, change) -> None:
    obj = system_obj()
    change(obj)
    path = write(tmp_path / "s.json", json.dumps(obj).replace('"EDGE"', "1.49999999999999999"))  # nearest double 1.5: outside
    with pytest.raises(InputError, match=re.escape(field) + ": 1.49999999999999999 has more digits"):
        System.load(path)


def test_a_box_on_the_command_line_that_no_double_holds_is_refused(tmp_path: Path, capsys) -> None:
    bounds = write(tmp_path / "p.json", partition(HALVES, [0.01, 0.02]))
    args = verify_system(tmp_path, BYO, bounds)
    args[args.index("x=0.5,0.6")] = "x=0.09999999999999999167,0.6"  # the double is 0.1: above the written real
    refused(run(args, capsys), "--box", "0.09999999999999999167", "more digits than a double holds")


def test_decimals_that_are_no_doubles_but_their_shortest_form_pass_through_unchanged(tmp_path: Path) -> None:
    """0.1 is no double, but Python writes its double as "0.1" again: the engine reads the real written."""
    text = json.dumps(partition([[[-2, 0.1], [-2, 2]], [[0.1, 2], [-2, 2]]], [0.01, 0.02], domain=[[-2, 2], [-2.0e0, 2]]))
    bounds = Bounds.load(write(tmp_path / "p.json", text.replace("0.1", "1e-1", 1)))  # another spelling of the same real
    system = System.load(BYO)
    problem = json.dumps(system.problem(bounds, {"x": (0.5, 0.6), "v": (0, 0)}, steps=2))
    entry = json.loads(problem, parse_float=Decimal)["modes"]["run"]["update"][0]["bound"]
    assert entry["boxes"][0][0][1] == entry["boxes"][1][0][0] == Decimal("0.1")


def test_every_accepted_decimal_is_passed_on_as_the_same_real() -> None:
    """The rule behind `exact`: a number is accepted iff the text Python writes for it is the same
    real; every number of at most 15 significant digits is."""
    rng = np.random.default_rng(5)
    for _ in range(3000):
        digits = "".join(str(d) for d in rng.integers(0, 10, int(rng.integers(1, 22))))
        text = f"{'-' if rng.random() < 0.5 else ''}{digits[0]}.{digits[1:] or '0'}e{int(rng.integers(-30, 30))}"
        try:
            x = number_exact(text)
        except InputError:
            assert Decimal(repr(float(text))) != Decimal(text) and len(digits.strip("0")) > 15, text
            continue
        assert Decimal(json.dumps(x)) == Decimal(text), text


def number_exact(text: str) -> float:
    return number(parse_json(f"[{text}]", exact=True)[0], "x", exact=True)
