"""Bad input never gives a traceback, never loses a user's file, and bounds are never used beyond
their data (issue 10, Python half). Every bad input: one line `sdcp: error: ...`, exit 2, nothing
written, inputs byte for byte unchanged."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal.bounds import Bounds
from sdcp.conformal.synthetic import make_trajectories
from sdcp.data import load
from sdcp.errors import InputError
from sdcp.io import atomic_write, check_paths, read_json, read_npz, write_json, write_text
from sdcp.world.controller import from_yaml, load_controller, to_yaml

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT / "models" / "controller.yml"
REGION = {"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.02], "alpha": 0.05}


def sdcp(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_refused(code: int, out: str, err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("sdcp: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


def snapshot(*paths: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths}


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    """A folder with a controller copy, a 30-step trajectory file and a region BOUNDS.json."""
    shutil.copy(CONTROLLER, tmp_path / "ctrl.yml")
    make_trajectories(400, horizon=30, seed=1).save(tmp_path / "traj.npz")
    write_json(tmp_path / "bounds.json", REGION)
    return tmp_path


# -- 1. damaged .npz files --------------------------------------------------------------------


def _damage(kind: str, good: Path, bad: Path) -> Path:
    data = good.read_bytes()
    if kind == "devnull":
        return Path(os.devnull)
    if kind == "empty":
        bad.write_bytes(b"")
    elif kind == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif kind == "corrupt-member":  # flip bytes inside the first member's deflate stream
        with zipfile.ZipFile(good) as z:
            info = z.infolist()[0]
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 8
        b = bytearray(data)
        for i in range(start, min(start + 64, start + info.compress_size - 1)):
            b[i] ^= 0xFF
        bad.write_bytes(bytes(b))
    elif kind == "npy":
        np.save(bad.with_suffix(".npy"), np.zeros(3))
        bad.with_suffix(".npy").rename(bad)
    return bad


DAMAGE = ["empty", "devnull", "truncated", "corrupt-member", "npy"]


@pytest.mark.parametrize("kind", DAMAGE)
def test_damaged_trajectory_file(work: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _damage(kind, work / "traj.npz", work / "bad.npz")
    with pytest.raises(InputError, match="trajectory file"):
        load(bad)
    assert_refused(*sdcp(["calibrate", "--trajectories", bad, "--method", "uniform", "--out", work / "b.json"], capsys), "trajectory file")
    assert_refused(*sdcp(["coverage", "--bounds", work / "bounds.json", "--trajectories", bad], capsys))
    assert not (work / "b.json").exists()


@pytest.mark.parametrize("kind", DAMAGE)
def test_damaged_perception_weights(work: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    from sdcp.mountain_car.perception import load_perception

    pytest.importorskip("torch")
    bad = _damage(kind, work / "traj.npz", work / "cnn.npz")
    with pytest.raises(InputError, match="perception weights"):
        load_perception(bad)
    assert_refused(*sdcp(["collect", "--n", 2, "--steps", 2, "--perception", bad, "--out", work / "t.npz"], capsys), "perception weights")
    assert not (work / "t.npz").exists()


@pytest.mark.parametrize("kind", ["truncated", "empty"])
def test_damaged_cached_stage_of_reproduce(tmp_path: Path, kind: str) -> None:
    from sdcp.experiments.reproduce import Config, Run

    run = Run(Config.quick_config(), tmp_path / "run", progress=False)
    good = tmp_path / "good.npz"
    make_trajectories(20, horizon=5).save(good)
    _damage(kind, good, tmp_path / "run" / "trajectories.npz")
    with pytest.raises(InputError, match="trajectories.npz"):
        run.trajectories()


def test_trajectory_arrays_must_be_real_numbers(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with np.load(work / "traj.npz") as f:
        arrays = {k: f[k] for k in f.files}
    for name, value in (("complex", arrays["estimates"].astype(np.complex128) + 1j),
                        ("text", arrays["estimates"].astype(str))):
        path = work / f"{name}.npz"
        np.savez(path, **{**arrays, "estimates": value})
        assert_refused(*sdcp(["calibrate", "--trajectories", path, "--method", "uniform", "--out", work / "b.json"], capsys),
                       "estimates must be a real number array")


# -- 2. other tracebacks ------------------------------------------------------------------------


def test_collect_device_checked_first(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch = pytest.importorskip("torch")
    assert_refused(*sdcp(["collect", "--n", 2, "--device", "bogus", "--out", work / "t.npz"], capsys), "--device bogus")
    if not torch.cuda.is_available():
        assert_refused(*sdcp(["collect", "--n", 2, "--device", "cuda", "--out", work / "t.npz"], capsys), "--device cuda")
    assert not (work / "t.npz").exists()


def test_sizes_beyond_memory_are_refused_up_front(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(*sdcp(["collect", "--n", 1_000_000_000, "--out", work / "t.npz"], capsys), "GiB of memory")
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "bounds.json", "--subsets", 10_000_000,
                          "--out", work / "r.json"], capsys), "GiB of memory")
    assert not (work / "t.npz").exists() and not (work / "r.json").exists()


def test_onnx_constant_scalar_and_list_forms(tmp_path: Path) -> None:
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    from sdcp.verify.onnx import load_onnx

    w1 = np.array([[0.5, -1.0], [2.0, 0.25]])  # out x in
    w2 = np.array([[1.5, -0.5]])
    nodes = [
        helper.make_node("Constant", [], ["w1"], value=numpy_helper.from_array(w1.T.astype(np.float32))),
        helper.make_node("Constant", [], ["b1"], value_floats=[0.1, -0.2]),
        helper.make_node("Constant", [], ["w2"], value=numpy_helper.from_array(w2.T.astype(np.float32))),
        helper.make_node("Constant", [], ["b2"], value_float=0.75),
        helper.make_node("Constant", [], ["b3"], value_int=2),
        helper.make_node("Constant", [], ["b1b"], value_ints=[1, -1]),
        helper.make_node("MatMul", ["x", "w1"], ["m1"]),
        helper.make_node("Add", ["m1", "b1"], ["z1a"]),
        helper.make_node("Add", ["z1a", "b1b"], ["z1"]),
        helper.make_node("Sigmoid", ["z1"], ["a1"]),
        helper.make_node("MatMul", ["a1", "w2"], ["m2"]),
        helper.make_node("Add", ["m2", "b2"], ["z2a"]),
        helper.make_node("Add", ["z2a", "b3"], ["z2"]),
        helper.make_node("Tanh", ["z2"], ["u"]),
    ]
    graph = helper.make_graph(nodes, "c", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 2])],
                              [helper.make_tensor_value_info("u", TensorProto.FLOAT, [None, 1])])
    path = tmp_path / "c.onnx"
    onnx.save(helper.make_model(graph), str(path))
    ctrl = load_onnx(path)
    np.testing.assert_allclose(ctrl.layers[0].biases, [1.1, -1.2], rtol=1e-6)
    np.testing.assert_allclose(ctrl.layers[1].biases, [2.75], rtol=1e-6)
    np.testing.assert_allclose(ctrl.layers[1].weights, w2, rtol=1e-6)


def test_special_files_are_refused_not_read(work: Path) -> None:
    """A FIFO as input would block forever: refused before it is opened (in a subprocess, so a
    regression times out instead of hanging the suite)."""
    fifo = work / "fifo"
    os.mkfifo(fifo)
    for args in (["verify", "--controller", work / "ctrl.yml", "--bounds", fifo, "--out", work / "r.json"],
                 ["verify", "--controller", fifo, "--bounds", work / "bounds.json", "--out", work / "r.json"],
                 ["calibrate", "--trajectories", fifo, "--out", work / "b.json"]):
        p = subprocess.run([sys.executable, "-m", "sdcp", *map(str, args)], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and "not a regular file" in p.stderr, p.stderr
    for reader in (read_json, read_npz, load_controller):
        with pytest.raises(InputError, match="not a regular file"):
            reader(fifo)
    with pytest.raises(InputError, match="a directory"):
        read_json(work)


# -- 3. verify: exit 3 names the first failing subset --------------------------------------------


def test_verify_failing_subset_exits_3_with_reason(work: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import sdcp.verify.commands as commands
    from sdcp.verify.reach import reach

    def failing(problem, threads=0, **kw):
        r = reach(problem, threads, **kw)
        r.raw["status"] = "left_regions"
        r.raw["subsets"][1].update(status="left_regions", error="step 3: position range [0.59, 0.62] leaves the regions [-1.2, 0.6]")
        return r

    monkeypatch.setattr(commands, "reach", failing)
    code, out, err = sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "bounds.json", "--subsets", 3,
                           "--steps", 5, "--out", work / "r.json"], capsys)
    assert code == 3
    claim, failed = err.strip().splitlines()  # the hand-written bound's claim, then the failing subset
    assert claim.startswith("sdcp: warning: ") and "records no horizon" in claim
    assert failed == "sdcp: subset 1: left_regions: step 3: position range [0.59, 0.62] leaves the regions [-1.2, 0.6]"
    doc = json.loads((work / "r.json").read_text())
    assert [s["status"] for s in doc["subset_results"]] == ["ok", "left_regions", "ok"]


def test_verify_help_documents_exit_3(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "Exit status" in text and "3 the engine finished but some subset did not" in text


# -- 4. initial sets in the position domain ---------------------------------------------------------


@pytest.mark.parametrize("initial", [["5", "6"], ["-0.4", "-0.5"], ["-1.3", "-0.5"], ["nan", "0"]])
def test_initial_set_in_the_domain(work: Path, initial: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(*sdcp(["collect", "--n", 2, "--initial", *initial, "--out", work / "t.npz"], capsys))
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "bounds.json", "--initial", *initial,
                          "--out", work / "r.json"], capsys))
    assert not (work / "t.npz").exists() and not (work / "r.json").exists()


# -- 5. no silent coercion -----------------------------------------------------------------------


@pytest.mark.parametrize("change", [{"eta": [True, False]}, {"eta": "0.1"}, {"eta": ["0.01", 0.02]}, {"alpha": "0.05"},
                                    {"alpha": True}, {"edges": [-1.2, "-0.5", 0.6]}, {"kind": 3}, {"variable": 1}])
def test_bounds_numbers_are_json_numbers(work: Path, change: dict, capsys: pytest.CaptureFixture[str]) -> None:
    write_json(work / "b.json", {**REGION, **change})
    before = snapshot(work / "b.json")
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "b.json", "--out", work / "r.json"], capsys))
    assert_refused(*sdcp(["coverage", "--bounds", work / "b.json", "--trajectories", work / "traj.npz"], capsys))
    assert snapshot(work / "b.json") == before and not (work / "r.json").exists()


@pytest.mark.parametrize("args", [
    ["calibrate", "--trajectories", "T", "--method", "time", "--milp-time-limit", "-1", "--out", "b.json"],
    ["calibrate", "--trajectories", "T", "--method", "time", "--milp-time-limit", "nan", "--out", "b.json"],
    ["verify", "--controller", "C", "--bounds", "B", "--threads", "-1", "--out", "r.json"],
    ["verify", "--controller", "C", "--bounds", "B", "--steps", "-1", "--out", "r.json"],
    ["reproduce", "--jobs", "-5", "--out", "r"],
    ["collect", "--n", "2", "--threads", "-1", "--out", "t.npz"],
    ["collect", "--n", "2", "--blur", "inf", "--out", "t.npz"],
])
def test_negative_counts_are_refused(work: Path, args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(work)
    subst = {"T": "traj.npz", "C": "ctrl.yml", "B": "bounds.json"}
    assert_refused(*sdcp([subst.get(a, a) for a in args], capsys), "argument")
    assert sorted(p.name for p in work.iterdir()) == ["bounds.json", "ctrl.yml", "traj.npz"]


# -- 6. duplicate keys, NaN in JSON ----------------------------------------------------------------


def test_json_duplicate_keys_and_nan_are_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "dup.json").write_text('{"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], '
                                   '"eta": [0.5, 0.5], "eta": [0.01, 0.02], "alpha": 0.05}')
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "dup.json", "--out", work / "r.json"], capsys),
                   "duplicate key 'eta'")
    assert_refused(*sdcp(["coverage", "--bounds", work / "dup.json", "--trajectories", work / "traj.npz"], capsys), "duplicate key")
    (work / "nan.json").write_text('{"kind": "time", "eta": [NaN, 0.1], "alpha": 0.05}')
    with pytest.raises(InputError, match="NaN is not a JSON number"):
        read_json(work / "nan.json")
    (work / "deep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(InputError, match="nested too deeply"):
        read_json(work / "deep.json")


# -- 7. network YAML numbers -------------------------------------------------------------------------


@pytest.fixture(params=["SafeLoader", "CSafeLoader"])
def yaml_parser(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Network files read on PyYAML's own parser and on libyaml's (used where PyYAML has it): the same rules."""
    import yaml

    from sdcp.world import controller

    if not hasattr(yaml, request.param):
        pytest.skip("PyYAML was built without libyaml")
    monkeypatch.setattr(controller, "_NetworkLoader", controller._network_loader(getattr(yaml, request.param)))


def _yaml_with_first_offset(text: str) -> str:
    doc = to_yaml(load_controller(CONTROLLER))
    lines = doc.splitlines()
    i = next(i for i, l in enumerate(lines) if l.startswith("offsets:")) + 2  # "offsets:", "  1:", "  - value"
    lines[i] = lines[i].split("-")[0] + "- " + text
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("text", ["010", "-01.5", "0x1f", "0o10", "1:30", ".inf", "-.inf", ".nan", "1_000", "+1", "'0.5'", "true", "1e999"])
def test_yaml_numbers_other_than_plain_decimals_are_refused(text: str, yaml_parser: None) -> None:
    with pytest.raises(InputError, match="controller file"):
        from_yaml(_yaml_with_first_offset(text))


@pytest.mark.parametrize("text, value", [("0", 0.0), ("0.5", 0.5), ("-0.5", -0.5), ("-0", 0.0), ("1e-3", 1e-3), ("2.5E+2", 250.0)])
def test_yaml_plain_decimals_read_as_written(text: str, value: float, yaml_parser: None) -> None:
    assert from_yaml(_yaml_with_first_offset(text)).layers[0].biases[0] == value


def test_shipped_controller_reads_the_same_as_plain_yaml(yaml_parser: None) -> None:
    import yaml

    text = CONTROLLER.read_text()
    ours, plain = load_controller(CONTROLLER), yaml.safe_load(text)
    for i, layer in enumerate(ours.layers, 1):
        assert np.array_equal(layer.weights, np.array(plain["weights"][i], dtype=np.float64).reshape(layer.weights.shape))
    with pytest.raises(InputError, match="duplicate key"):
        from_yaml(text + "weights: {}\n")
    for deep in ("[" * 100_000 + "]" * 100_000, "a:\n" + "".join(" " * i + "- b:\n" for i in range(1, 3000))):
        with pytest.raises(InputError, match="not valid YAML"):
            from_yaml(deep)


# -- 8. nothing a user gave is lost -------------------------------------------------------------------


def test_outputs_never_overwrite_inputs(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    os.link(work / "bounds.json", work / "hardlink.json")
    inputs = snapshot(work / "ctrl.yml", work / "traj.npz", work / "bounds.json")
    C, T, B = work / "ctrl.yml", work / "traj.npz", work / "bounds.json"
    spelled = Path(f"{work}/./sub/../traj.npz")
    (work / "sub").mkdir()
    cases = [
        ["collect", "--n", 2, "--controller", C, "--out", C],
        ["collect", "--n", 2, "--controller", C, "--out", work / "t.npz", "--figure", C],
        ["collect", "--n", 2, "--out", work / "t.npz", "--figure", work / "t.npz"],
        ["calibrate", "--trajectories", T, "--method", "uniform", "--out", spelled],
        ["coverage", "--bounds", B, "--trajectories", T, "--out", work / "hardlink.json"],
        ["verify", "--controller", C, "--bounds", B, "--out", B],
        ["verify", "--controller", C, "--bounds", B, "--out", C],
        ["verify", "--controller", C, "--bounds", B, "--out", work / "r.json", "--problem-out", B],
        ["verify", "--controller", C, "--bounds", B, "--out", work / "r.json", "--problem-out", work / "r.json"],
        ["perception-figure", T, "--out", T],
        ["plot-bounds", "--trajectories", T, "--bounds", B, "--out", B],
        ["reproduce", "--quick", "--controller", C, "--out", work],
    ]
    for args in cases:
        assert_refused(*sdcp(args, capsys), "same file" if args[0] != "reproduce" else "inside the output folder")
    assert snapshot(*inputs) == inputs
    assert sorted(p.name for p in work.iterdir()) == ["bounds.json", "ctrl.yml", "hardlink.json", "sub", "traj.npz"]


def test_check_paths_by_file_not_by_spelling(tmp_path: Path) -> None:
    (tmp_path / "a").write_text("x")
    os.symlink(tmp_path / "a", tmp_path / "link")
    with pytest.raises(InputError, match="same file"):
        check_paths([("--in", tmp_path / "a")], [("--out", tmp_path / "link")])
    with pytest.raises(InputError, match="another output"):
        check_paths([], [("--out", tmp_path / "new"), ("--figure", tmp_path / "." / "new")])
    check_paths([("--in", tmp_path / "a")], [("--out", tmp_path / "b"), ("--figure", None)])


def test_atomic_write_honours_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        write_text(tmp_path / "a.txt", "x")
        assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o640
        os.umask(0o002)
        write_json(tmp_path / "a.txt", {})
        assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o664
    finally:
        os.umask(old)


def test_write_json_nulls_non_finite_numbers_anywhere(tmp_path: Path) -> None:
    finite = {"a": [1.5, (2, 3.0)], "b": {"c": np.float64(0.25), "d": None, "e": "x"}}
    for indent in (2, None):
        write_json(tmp_path / "f.json", finite, indent=indent)
        assert (tmp_path / "f.json").read_text() == json.dumps(finite, indent=indent) + "\n"
    bad = {"a": [1.5, (float("nan"), 3.0)], "b": {"c": np.float64("-inf"), "d": [[float("inf")]]}, "e": 2}
    write_json(tmp_path / "g.json", bad)
    assert json.loads((tmp_path / "g.json").read_text()) == {"a": [1.5, [None, 3.0]], "b": {"c": None, "d": [[None]]}, "e": 2}


def test_atomic_write_keeps_special_files_and_links(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    write_text(fifo, "through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"] and stat.S_ISFIFO(os.stat(fifo).st_mode)
    (tmp_path / "target").write_text("old")
    os.symlink(tmp_path / "target", tmp_path / "link")
    atomic_write(tmp_path / "link", lambda f: f.write(b"new"))
    assert (tmp_path / "link").is_symlink() and (tmp_path / "target").read_text() == "new"


# -- 9. bounds are never used beyond the data that made them --------------------------------------------


def test_unvisited_regions_have_no_bound(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Uniform M = 7 on 30-step data from [-0.55, 0.18]: regions 1, 2 and 7 were never visited."""
    code, out, err = sdcp(["calibrate", "--trajectories", work / "traj.npz", "--method", "uniform", "--regions", 7,
                           "--out", work / "u7.json"], capsys)
    assert code == 0, err
    assert "no_bound" in err and err.startswith("sdcp: warning:")
    doc = json.loads((work / "u7.json").read_text())
    assert doc["horizon"] == 30
    assert [v == 0 for v in doc["visits"]] == [e is None for e in doc["eta"]] == [True, True, False, False, False, False, True]
    assert all(e > 0 for e in doc["eta"] if e is not None)
    # the old rule, on request, with a warning
    code, out, err = sdcp(["calibrate", "--trajectories", work / "traj.npz", "--method", "uniform", "--regions", 7,
                           "--unvisited", "assume-zero", "--out", work / "z7.json"], capsys)
    assert code == 0 and "assume-zero" in err and "eta 0" in err
    assert json.loads((work / "z7.json").read_text())["eta"][0] == 0.0
    # a horizon beyond the data's is refused before any work
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "u7.json", "--steps", 90,
                          "--out", work / "r.json"], capsys), "made from data of 30 steps")
    # the adversarial search needs a bound everywhere: refused up front
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "u7.json", "--steps", 20,
                          "--lower-bound", "--out", work / "r.json"], capsys), "needs a bound in every region")
    assert not (work / "r.json").exists()


def test_problem_passes_null_for_a_region_without_bound() -> None:
    from sdcp.verify.problem import mountain_car_problem

    bound = {**REGION, "eta": [None, 0.02]}
    p = mountain_car_problem(CONTROLLER, bound, (-0.51, -0.49), 2, 5)
    assert p["modes"]["run"]["update"][0]["bound"]["eta"] == [None, 0.02]
    with pytest.raises(InputError, match="no region has a bound"):
        mountain_car_problem(CONTROLLER, {**REGION, "eta": [None, None]}, (-0.51, -0.49), 2, 5)
    with pytest.raises(InputError, match="finite value at every step"):
        mountain_car_problem(CONTROLLER, {"kind": "time", "eta": [0.1, None, 0.1], "alpha": 0.05}, (-0.51, -0.49), 2, 2)
    mountain_car_problem(CONTROLLER, {"kind": "time", "eta": [0.1, 0.1, None], "alpha": 0.05}, (-0.51, -0.49), 2, 2)


def test_engine_ends_a_subset_in_a_region_without_bound(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Engine contract: null eta = no bound; a branch meeting it ends its subset with status no_bound. The verification set starts in region 2 ([-0.5, 0.6]) of this bound: null."""
    write_json(work / "b.json", {**REGION, "eta": [0.01, None]})
    code, out, err = sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "b.json", "--subsets", 2,
                           "--steps", 5, "--initial", -0.45, -0.44, "--out", work / "r.json"], capsys)
    assert code == 3 and err.strip().splitlines()[-1].startswith("sdcp: subset 0: no_bound:"), err
    assert json.loads((work / "r.json").read_text())["subset_results"][0]["status"] == "no_bound"


def test_bounds_record_what_they_are_valid_for(tmp_path: Path) -> None:
    from sdcp.conformal import calibrate

    trajs = make_trajectories(400, horizon=30, seed=1)
    trajs = type(trajs)(trajs.states, trajs.estimates, trajs.controls, trajs.lengths,
                        {"initial": [-0.55, -0.45], "controller": {"sha256": "c" * 64}, "perception": {"sha256": "p" * 64}})
    b = calibrate(trajs, "uniform", regions=3)
    assert (b.info["horizon"], b.info["initial"]) == (30, [-0.55, -0.45])
    assert (b.info["controller_sha256"], b.info["perception_sha256"]) == ("c" * 64, "p" * 64)
    b.check_use(30, (-0.51, -0.49), "c" * 64)
    with pytest.raises(InputError, match="made from data of 30 steps"):
        b.check_use(31)
    with pytest.raises(InputError, match="initial set"):
        b.check_use(10, (-0.6, -0.5))
    with pytest.raises(InputError, match="controller"):
        b.check_use(10, None, "d" * 64)
    # and the file round-trips it
    b.save(tmp_path / "b.json")
    assert Bounds.load(tmp_path / "b.json").info["visits"] == b.info["visits"]


def test_no_partial_output(work: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """A refusal writes nothing: an output that is a directory is refused before the first file, and
    --problem-out is written only once the engine accepted the problem."""
    import sdcp.verify.commands as commands

    (work / "dir").mkdir()
    assert_refused(*sdcp(["collect", "--n", 2, "--steps", 2, "--out", work / "t.npz", "--figure", work / "dir"], capsys), "is a directory")

    def refuse(problem, threads=0, **kw):
        raise InputError("problem.steps: the engine says no")

    monkeypatch.setattr(commands, "reach", refuse)
    assert_refused(*sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "bounds.json", "--subsets", 2, "--steps", 3,
                          "--out", work / "r.json", "--problem-out", work / "p.json"], capsys), "the engine says no")
    assert not (work / "t.npz").exists() and not (work / "p.json").exists() and not (work / "r.json").exists()


def test_reproduce_sizes_checked_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(*sdcp(["reproduce", "--trajectories", 1_000_000_000, "--out", tmp_path / "r"], capsys), "GiB of memory")
    assert_refused(*sdcp(["reproduce", "--subsets", 100_000_000, "--out", tmp_path / "r"], capsys), "GiB of memory")
    assert not (tmp_path / "r").exists()
