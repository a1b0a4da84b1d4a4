"""Issue 29, section 4: files, hangs, memory, CSV and messages under hostile input.

Each defect of the issue has a test with its exact reproducer: an output that is a link to the
input, a side file (a model's card) that would replace another file or land in /dev, a FIFO or a
talking-but-not-Ray port that would hang, .npz files whose headers lie, sizes that would exhaust
memory, CSV quirks, misleading messages. Then a sweep: every `sdcp` command that takes a path, with
that path a link to another input, a FIFO, a directory and a device, run as its own process under a
timeout: refused in one line or written in place, never hung, never an input lost.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import stat
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal.synthetic import make_trajectories
from sdcp.csv_import import read_csv
from sdcp.data import load
from sdcp.errors import InputError
from sdcp.io import read_npz, side_output, write_json
from conftest import command

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
# The sdcp of the running Python (not whatever `sdcp` is first on PATH).
SDCP = [sys.executable, "-m", "sdcp"]
REGION = {"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.02], "alpha": 0.05}
CSV = "trajectory,step,x,yh\na,0,0.1,0.2\na,1,0.2,0.3\nb,0,0.3,0.3\n"
IMPORT = ["import-trajectories", "--states", "x", "--estimates", "yh=x"]
GiB = 2**30


def sdcp(args: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main([str(a) for a in args])  # an exception escaping main fails the test: it would be a traceback
    out = capsys.readouterr()
    return code, out.out, out.err


def run(args: list[Any], cwd: Path, timeout: float = 120, **kw: Any) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(SDCP + [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env, **kw)


def one_error(code: int, err: str, *words: str) -> str:
    """Exit 2 and exactly one `sdcp: error:` line (progress bars and `sdcp: warning:` lines aside), no traceback."""
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    errors = [line[line.index("sdcp: error:"):] for line in re.split(r"[\r\n]+", err) if "sdcp: error:" in line]
    assert len(errors) == 1 and err.count("sdcp: error:") == 1, err
    for w in words:
        assert w in errors[0], (w, errors[0])
    return errors[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    """The bytes of every regular file (not links) in `folder`, by name."""
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and not p.is_symlink()}


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    (tmp_path / "log.csv").write_text(CSV)
    shutil.copy(MODELS / "controller.yml", tmp_path / "ctrl.yml")
    make_trajectories(60, horizon=8, seed=1).save(tmp_path / "traj.npz")
    write_json(tmp_path / "bounds.json", REGION)
    return tmp_path


# -- data loss and files ----------------------------------------------------------------------


def test_import_out_linked_to_the_csv_is_refused(work: Path) -> None:
    # ln -s log.csv T.npz; sdcp import-trajectories --csv log.csv ... --out T.npz
    (work / "T.npz").symlink_to("log.csv")
    p = run([*IMPORT, "--csv", "log.csv", "--out", "T.npz"], work)
    one_error(p.returncode, p.stderr, "same file as --csv")
    assert (work / "log.csv").read_text() == CSV and (work / "T.npz").is_symlink()
    # a hard link is the same file too
    os.link(work / "log.csv", work / "hard.npz")
    p = run([*IMPORT, "--csv", "log.csv", "--out", "hard.npz"], work)
    one_error(p.returncode, p.stderr, "same file as --csv")
    assert (work / "log.csv").read_text() == CSV


def test_side_output_rules(tmp_path: Path) -> None:
    out = tmp_path / "m.npz"
    assert side_output(out, tmp_path / "m.json", "sdcp train-perception") == tmp_path / "m.json"  # nothing there yet
    write_json(tmp_path / "m.json", {"command": "sdcp train-perception --resolution 62 93"})
    assert side_output(out, tmp_path / "m.json", "sdcp train-perception") == tmp_path / "m.json"  # its own old card
    with pytest.raises(InputError, match="not a card written by `sdcp train-controller`"):
        side_output(out, tmp_path / "m.json", "sdcp train-controller")
    for other in ('{"kind": "region"}', "[1]", "not json", ""):
        (tmp_path / "b.json").write_text(other)
        with pytest.raises(InputError, match="b.json exists and is not a card"):
            side_output(tmp_path / "b.npz", tmp_path / "b.json", "sdcp train-perception")
    os.mkfifo(tmp_path / "f.json")  # refused without opening it (it would block)
    with pytest.raises(InputError, match="not a card"):
        side_output(tmp_path / "f.npz", tmp_path / "f.json", "sdcp train-perception")
    assert side_output(os.devnull, os.devnull + ".json", "sdcp train-perception") is None
    os.mkfifo(tmp_path / "out.npz")
    assert side_output(tmp_path / "out.npz", tmp_path / "out.json", "sdcp train-perception") is None


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
@pytest.mark.parametrize("system", ["mountain_car", "pendulum"])
def test_train_perception_never_replaces_another_file_with_its_card(work: Path, system: str,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    small = (["--epochs", 1, "--positions", 10, "--contrasts", 1] if system == "mountain_car"
             else ["--resolution", 32, 32, "--epochs", 1, "--angles", 20])
    args = ["train-perception", "--system", system, *small]
    # sdcp train-perception --out bounds.npz beside a BOUNDS.json: refused before training, bounds.json kept
    before = (work / "bounds.json").read_bytes()
    one_error(*sdcp([*args, "--out", work / "bounds.npz"], capsys)[::2], "bounds.json exists and is not a card")
    assert (work / "bounds.json").read_bytes() == before and not (work / "bounds.npz").exists()
    # --out /dev/null: the weights go to /dev/null, the card nowhere (as root it was a new file /dev/null.json)
    existed = os.path.lexists(os.devnull + ".json")
    code, _, err = sdcp([*args, "--out", os.devnull], capsys)
    assert code == 0, err
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode) and os.path.lexists(os.devnull + ".json") == existed
    # a fresh --out, then again: its own card is replaced
    for _ in range(2):
        code, _, err = sdcp([*args, "--out", work / "cnn.npz"], capsys)
        assert code == 0, err
        assert json.loads((work / "cnn.json").read_text())["command"].startswith("sdcp train-perception")


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
@pytest.mark.parametrize("system", ["mountain_car", "pendulum"])
def test_train_controller_card_is_checked_before_training(work: Path, system: str) -> None:
    (work / "c.json").write_text('{"kind": "region"}')
    p = run(["train-controller", "--system", system, "--epochs", 1, "--out", "c.yml"], work, timeout=60)
    one_error(p.returncode, p.stderr, "c.json exists and is not a card written by `sdcp train-controller`")
    assert (work / "c.json").read_text() == '{"kind": "region"}' and not (work / "c.yml").exists()


# -- hangs -------------------------------------------------------------------------------------


def test_import_from_a_fifo_is_refused_not_read(work: Path) -> None:
    os.mkfifo(work / "log.fifo")
    p = run([*IMPORT, "--csv", "log.fifo", "--out", "t.npz"], work, timeout=60)
    one_error(p.returncode, p.stderr, "log.fifo", "not a regular file")
    assert not (work / "t.npz").exists()
    with pytest.raises(InputError, match="not a regular file"):
        read_csv(str(work / "log.fifo"), ["x"], [("yh", "x")])


class _Listener:
    """A TCP port on 127.0.0.1 that accepts connections and then says `reply` (b"": nothing)."""

    def __init__(self, reply: bytes) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.reply:
                try:
                    conn.recv(64)
                    conn.sendall(self.reply)
                except OSError:
                    pass

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("reply", [b"", b"HTTP/1.1 400 Bad Request\r\n\r\n"], ids=["silent", "http1"])
def test_a_port_that_is_not_ray_is_refused_in_seconds(reply: bytes, monkeypatch: pytest.MonkeyPatch) -> None:
    from sdcp.cluster import _check_reachable

    monkeypatch.setattr("sdcp.cluster.CONNECT_TIMEOUT_S", 1.0)  # the silent port waits for it
    listener = _Listener(reply)
    try:
        t0 = time.monotonic()
        with pytest.raises(InputError, match="something accepts connections there but is not a Ray head"):
            _check_reachable(f"127.0.0.1:{listener.port}")
        with pytest.raises(InputError, match="not a Ray head"):
            _check_reachable(f"ray://127.0.0.1:{listener.port}")
        assert time.monotonic() - t0 < 10
    finally:
        listener.close()


def test_verify_on_a_port_that_is_not_ray_is_one_line_in_seconds(work: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed (pip install '.[ray]')")
    listener = _Listener(b"")
    try:
        t0 = time.monotonic()
        p = run(["verify", "--controller", "ctrl.yml", "--bounds", "bounds.json", "--subsets", 2, "--steps", 4,
                 "--out", "r.json", "--cluster", f"127.0.0.1:{listener.port}"], work, timeout=60)
        assert time.monotonic() - t0 < 30
        one_error(p.returncode, p.stderr, f"--cluster 127.0.0.1:{listener.port}", "not a Ray head")
        assert not (work / "r.json").exists()
    finally:
        listener.close()


@pytest.mark.slow
def test_a_real_ray_head_passes_the_handshake() -> None:
    """The handshake is what a Ray head (its GCS, a gRPC server) answers: checked on a real one."""
    pytest.importorskip("ray")
    code = ("import ray, tempfile, sys; from sdcp.cluster import _check_reachable\n"
            "ray.init(num_cpus=1, include_dashboard=False, logging_level='ERROR', _temp_dir=tempfile.mkdtemp(prefix='r'))\n"
            "_check_reachable(ray.get_runtime_context().gcs_address); ray.shutdown(); print('passed')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "passed" in p.stdout, p.stderr[-2000:]


def test_ray_start_that_times_out_is_one_line(work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray is already initialised in this process")

    def timed_out(*args: Any, **kwargs: Any) -> None:  # what ray._private.node raises under load
        raise Exception("The current node timed out during startup. This could happen because some of the raylet "
                        "failed to startup or the GCS has become overloaded.")

    monkeypatch.setattr(ray, "init", timed_out)
    monkeypatch.setattr(ray, "shutdown", lambda: None)
    code, _, err = sdcp(["verify", "--controller", work / "ctrl.yml", "--bounds", work / "bounds.json", "--subsets", 2,
                         "--steps", 4, "--out", work / "r.json", "--cluster", "local"], capsys)
    one_error(code, err, "--cluster local: could not start a private Ray", "timed out during startup")
    assert not (work / "r.json").exists()


# -- tracebacks -> one line ------------------------------------------------------------------------


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_npz_outputs_to_dev_null_are_written_in_place(work: Path) -> None:
    p = run([*IMPORT, "--csv", "log.csv", "--out", os.devnull], work)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    pytest.importorskip("torch")
    p = run(["collect", "--n", 2, "--steps", 2, "--out", os.devnull], work)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)


def _lying(good: Path, bad: Path, member: str, shape: str) -> Path:
    """`good` with the header of `member` claiming `shape` (same data)."""
    with zipfile.ZipFile(good) as z:
        items = {i.filename: z.read(i) for i in z.infolist()}
    data = items[member]
    header_end = data.index(b"\n") + 1
    header = data[:header_end].decode("latin1")
    new = re.sub(r"'shape': \([^)]*\)", f"'shape': {shape}", header)
    new = new.rstrip().ljust(len(header) - 1) + "\n"  # same header length: only the claim changes
    assert len(new) == len(header)
    items[member] = new.encode("latin1") + data[header_end:]
    with zipfile.ZipFile(bad, "w") as z:
        for name, content in items.items():
            z.writestr(name, content)
    return bad


@pytest.mark.parametrize("shape", ["(60, 9000, 2)", "(10000000000000, 9, 2)", "(60, 2, 2)", "(-60, 9, 2)"],
                         ids=["larger", "huge", "smaller", "negative"])
def test_npz_header_that_lies_about_its_shape(work: Path, shape: str, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _lying(work / "traj.npz", work / "bad.npz", "states.npy", shape)
    with pytest.raises(InputError, match="'states' says shape"):
        read_npz(bad, "trajectory file")
    before = bad.read_bytes()
    one_error(*sdcp(["calibrate", "--trajectories", bad, "--method", "uniform", "--out", work / "b.json"], capsys)[::2],
              "trajectory file", "bad.npz", "says shape")
    one_error(*sdcp(["coverage", "--bounds", work / "bounds.json", "--trajectories", bad], capsys)[::2], "says shape")
    assert bad.read_bytes() == before and not (work / "b.json").exists()


def _with_meta(work: Path, change: dict[str, Any]) -> Path:
    with np.load(work / "traj.npz") as f:
        arrays = {k: f[k] for k in f.files}
    meta = {**json.loads(str(arrays["meta"])), **change}
    path = work / "meta.npz"
    np.savez(path, **{**arrays, "meta": np.array(json.dumps(meta))})
    return path


@pytest.mark.parametrize("domains", [None, [[-1.2, 0.6]], "x", {"position": [True, 0.6]}, {"position": [-1.2, False]},
                                     {"position": [0, True]}], ids=["null", "list", "text", "bool-lo", "bool-hi", "bool-one"])
def test_npz_meta_domains_must_be_an_object_of_numbers(work: Path, domains: Any, capsys: pytest.CaptureFixture[str]) -> None:
    path = _with_meta(work, {"domains": domains})
    with pytest.raises(InputError, match="domain"):
        load(path)
    one_error(*sdcp(["calibrate", "--trajectories", path, "--method", "uniform", "--out", work / "b.json"], capsys)[::2],
              "meta.npz", "domain")
    assert not (work / "b.json").exists()


def test_npz_meta_domains_of_numbers_still_load(work: Path) -> None:
    assert load(_with_meta(work, {"domains": {"position": [-1.2, 0.6]}})).domain("position") == (-1.2, 0.6)


def ragged_csv(path: Path) -> Path:
    """The issue's reproducer: one trajectory of 30,000 steps and 30,000 of one step, 850 KB of text,
    13.4 GiB as the padded arrays of a trajectory file."""
    rows = ["trajectory,step,x,yh"] + [f"L,{t},0,0.2" for t in range(30000)] + [f"s{i},0,0,0.1" for i in range(30000)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_ragged_csv_is_refused_up_front(work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    csv = ragged_csv(work / "ragged.csv")
    assert 800_000 < csv.stat().st_size < 900_000
    monkeypatch.setattr("sdcp.resources.available_memory", lambda: 8 * GiB)  # a laptop; the arrays alone are 13.4 GiB
    t0 = time.monotonic()
    line = one_error(*sdcp([*IMPORT, "--csv", csv, "--out", work / "t.npz"], capsys)[::2],
                     "ragged.csv", "30001 trajectories, each padded to the longest (29999 steps", "GiB of memory")
    assert time.monotonic() - t0 < 20 and not (work / "t.npz").exists()
    needed = float(re.search(r"need about ([\d.e+]+) GiB", line).group(1))
    assert needed >= 13.4  # at least the arrays themselves


def test_small_ragged_csv_is_padded(work: Path) -> None:
    t = read_csv(str(work / "log.csv"), ["x"], [("yh", "x")])
    assert t.lengths.tolist() == [1, 0] and np.isnan(t.states[1, 1, 0]) and t.states[0, 1, 0] == 0.2


def test_alpha_split_sizes_checked_up_front(work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    make_trajectories(1000, horizon=30, seed=1).save(work / "big.npz")
    monkeypatch.setattr("sdcp.resources.available_memory", lambda: 8 * GiB)
    t0 = time.monotonic()
    one_error(*sdcp(["calibrate", "--trajectories", work / "big.npz", "--alpha-split", "optimized", "--split-units", 100000,
                     "--out", work / "b.json"], capsys)[::2], "--split-units", "GiB of memory")
    assert time.monotonic() - t0 < 30 and not (work / "b.json").exists()
    # the default split needs little
    code, _, err = sdcp(["calibrate", "--trajectories", work / "big.npz", "--alpha-split", "optimized", "--out", work / "b.json"], capsys)
    assert code == 0, err


@pytest.mark.parametrize("system", ["mountain_car", "pendulum"])
@pytest.mark.parametrize("args, words", [
    (["--resolution", 100000, 100000], ["--resolution 100000 100000", "GiB of memory"]),
    (["--lr", "1e300"], ["--lr", "(0, 1]"]),
    (["--lr", "2"], ["--lr", "(0, 1]"]),
], ids=["resolution", "lr-1e300", "lr-2"])
def test_train_perception_sizes_and_rates_checked_up_front(work: Path, system: str, args: list[Any], words: list[str],
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    t0 = time.monotonic()
    one_error(*sdcp(["train-perception", "--system", system, *args, "--out", work / "cnn.npz"], capsys)[::2], *words)
    assert time.monotonic() - t0 < 20 and not (work / "cnn.npz").exists()


def test_diverged_training_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("torch")
    from sdcp.mountain_car.perception import Architecture, PerceptionCNN
    from sdcp.world.training import train_where

    def diverging(**options: Any) -> tuple[PerceptionCNN, dict]:
        cnn = PerceptionCNN(Architecture.at(62, 93))
        for p in cnn.module.parameters():
            p.data.fill_(float("nan"))
        return cnn, {}

    with pytest.raises(InputError, match="training diverged.*lower --lr"):
        train_where(None, diverging, PerceptionCNN(Architecture.at(62, 93)), 1, lr=0.9)


# -- CSV importer ------------------------------------------------------------------------------------


def test_csv_duplicate_column_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "dup.csv").write_text("trajectory,step,x,yh,x\na,0,0.1,0.2,5\n")
    one_error(*sdcp([*IMPORT, "--csv", work / "dup.csv", "--out", work / "t.npz"], capsys)[::2],
              "dup.csv", "column 'x' appears 2 times")
    assert not (work / "t.npz").exists()
    # a repeated column that is not used is no ambiguity
    (work / "extra.csv").write_text("trajectory,step,x,yh,note,note\na,0,0.1,0.2,p,q\n")
    assert read_csv(str(work / "extra.csv"), ["x"], [("yh", "x")]).n == 1


def test_csv_byte_order_mark_is_accepted(work: Path) -> None:
    (work / "bom.csv").write_bytes(b"\xef\xbb\xbf" + CSV.encode())
    a, b = read_csv(str(work / "bom.csv"), ["x"], [("yh", "x")]), read_csv(str(work / "log.csv"), ["x"], [("yh", "x")])
    assert np.array_equal(a.states, b.states, equal_nan=True) and a.meta["trajectory_ids"] == ["a", "b"]


@pytest.mark.parametrize("cell, column, words", [
    ("²", "step", ["line 3", "step must be a non-negative integer", "'²'"]),
    ("١", "step", ["line 3", "step must be a non-negative integer"]),
    ("١", "x", ["line 3 column x", "not a number"]),
    ("1_0", "x", ["line 3 column x", "not a number"]),
    ("nan", "x", ["line 3 column x", "not a finite number"]),
], ids=["superscript-step", "arabic-step", "arabic-number", "underscore", "nan"])
def test_csv_bad_cells_name_file_and_line(work: Path, cell: str, column: str, words: list[str],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    row = {"step": "1", "x": "0.2", **{column: cell}}
    (work / "bad.csv").write_text(f"trajectory,step,x,yh\na,0,0.1,0.2\na,{row['step']},{row['x']},0.3\n", encoding="utf-8")
    one_error(*sdcp([*IMPORT, "--csv", work / "bad.csv", "--out", work / "t.npz"], capsys)[::2], "bad.csv", *words)
    assert not (work / "t.npz").exists()


def test_csv_line_numbers_count_lines_not_rows(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "q.csv").write_text('trajectory,step,x,yh\n"a\nb",0,0.1,0.2\na,zero,0.1,0.2\n')
    one_error(*sdcp([*IMPORT, "--csv", work / "q.csv", "--out", work / "t.npz"], capsys)[::2], "q.csv line 4")


def test_csv_reader_errors_are_one_line(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "huge.csv").write_text("trajectory,step,x,yh\na,0,0.1," + "9" * 200_000 + "\n")  # beyond csv's field limit
    one_error(*sdcp([*IMPORT, "--csv", work / "huge.csv", "--out", work / "t.npz"], capsys)[::2], "huge.csv line")
    (work / "gap.csv").write_text("trajectory,step,x,yh\na,1,0.1,0.2\na,5,0.1,0.2\n")
    one_error(*sdcp([*IMPORT, "--csv", work / "gap.csv", "--out", work / "t.npz"], capsys)[::2], "misses step 0")


# -- messages ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("system", ["mountain_car", "pendulum"])
def test_nan_perception_weights_are_named(work: Path, system: str, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    src = MODELS / ("perception_62x93.npz" if system == "mountain_car" else "pendulum_perception_64x64.npz")
    with np.load(src) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["fc2_bias"] = arrays["fc2_bias"] * np.nan
    np.savez(work / "nan.npz", **arrays)
    extra = ["--motion-blur", 1] if system == "mountain_car" else []
    one_error(*sdcp(["collect", "--system", system, "--n", 2, "--steps", 3, *extra, "--perception", work / "nan.npz",
                     "--out", work / "t.npz"], capsys)[::2], "perception weights", "nan.npz", "fc2.bias", "non-finite")
    assert not (work / "t.npz").exists()


@pytest.mark.parametrize("resolution", [[100000, 100000], [3, 4, 5], [1.5, 2.0], [0, 4]])
def test_perception_weights_resolution_is_checked_before_the_network_is_built(work: Path, resolution: list[Any]) -> None:
    pytest.importorskip("torch")
    from sdcp.mountain_car.perception import load_perception
    from sdcp.pendulum.perception import load_perception as load_pendulum

    for src, loader in ((MODELS / "perception_62x93.npz", load_perception), (MODELS / "pendulum_perception_64x64.npz", load_pendulum)):
        with np.load(src) as f:
            arrays = {k: f[k] for k in f.files}
        np.savez(work / "r.npz", **{**arrays, "resolution": np.array(resolution)})
        with pytest.raises(InputError, match="perception weights .*r.npz"):
            loader(work / "r.npz")


def test_closed_pipe_exits_quietly(tmp_path: Path) -> None:
    """`sdcp models | head -1`: the reader has gone before sdcp writes; no "Broken pipe" message."""
    read, write = os.pipe()
    os.close(read)  # the reader has left: every write meets EPIPE
    try:
        p = subprocess.run(SDCP + ["models"], stdout=write, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert p.stderr == "" and p.returncode == 141, (p.returncode, p.stderr)
    # and through a real `head -1`
    p = subprocess.run(f"{' '.join(SDCP)} models | head -1", shell=True, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stderr == "" and p.stdout.count("\n") == 1, p.stderr


# -- the sweep: every command that takes a path -------------------------------------------------------

# Each command with fast arguments; "<name" is an input (a file of the work folder), ">name" an output.
COMMANDS: dict[str, list[Any]] = {
    "import-trajectories": [*IMPORT, "--csv", "<log.csv", "--out", ">t.npz"],
    "calibrate": ["calibrate", "--trajectories", "<traj.npz", "--method", "uniform", "--out", ">b.json"],
    "coverage": ["coverage", "--bounds", "<bounds.json", "--trajectories", "<traj.npz", "--out", ">cov.json"],
    "validity": ["validity", "--trajectories", "<traj.npz", "--method", "time", "--redraws", 2, "--no-progress", "--out", ">v.json"],
    "plot-bounds": ["plot-bounds", "--trajectories", "<traj.npz", "--bounds", "<bounds.json", "--out", ">pb.png"],
    "perception-figure": ["perception-figure", "<traj.npz", "--out", ">fig.png"],
    "verify": ["verify", "--controller", "<ctrl.yml", "--bounds", "<bounds.json", "--subsets", 2, "--steps", 4, "--threads", 1,
               "--out", ">r.json", "--problem-out", ">p.json"],
    "verify-system": ["verify", "--system", "<sys.json", "--controller", "<ctrl.yml", "--bounds", "<bounds.json",
                      "--box", "position=-0.51,-0.49", "--box", "velocity=0,0", "--steps", 4, "--out", ">rs.json"],
    "collect": ["collect", "--n", 2, "--steps", 2, "--controller", "<ctrl.yml", "--perception", "<cnn.npz", "--out", ">c.npz",
                "--figure", ">c.png"],
    "train-perception": ["train-perception", "--epochs", 1, "--positions", 10, "--contrasts", 1, "--out", ">tp.npz"],
    "train-perception-pendulum": ["train-perception", "--system", "pendulum", "--resolution", 32, 32, "--epochs", 1,
                                  "--angles", 20, "--out", ">pp.npz"],
    # training a controller takes a minute: only its refusals, which come first
    "train-controller": ["train-controller", "--epochs", 1, "--out", ">tc.yml"],
    "train-controller-pendulum": ["train-controller", "--system", "pendulum", "--epochs", 1, "--perception", "<pcnn.npz",
                                  "--out", ">ptc.yml"],
    # a run of reproduce takes minutes: only the paths it must refuse before any work
    "reproduce": ["reproduce", "--quick", "--controller", "<ctrl.yml", "--perception", "<cnn.npz", "--out", ">rep"],
}
KINDS = ["link", "fifo", "dir", "device"]
# (command, slot, kind) that would run the whole command (minutes) rather than be refused first
LONG = {("train-controller", ">tc.yml", "fifo"), ("train-controller", ">tc.yml", "device"), ("train-controller", ">tc.yml", "link"),
        ("train-controller-pendulum", ">ptc.yml", "fifo"), ("train-controller-pendulum", ">ptc.yml", "device"),
        ("reproduce", ">rep", "dir")}
FAST = {"import-trajectories", "calibrate", "coverage"}  # run without -m slow too


def _cases() -> list[Any]:
    out = []
    for name, argv in COMMANDS.items():
        for slot in [a for a in argv if isinstance(a, str) and a[:1] in "<>"]:
            for kind in KINDS:
                if (name, slot, kind) in LONG:
                    continue
                marks = [] if name in FAST else [pytest.mark.slow]
                out.append(pytest.param(name, slot, kind, id=f"{name}:{slot[1:]}:{kind}", marks=marks))
    return out


@pytest.fixture(scope="module")
def sweep_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("sweep-src")
    (src / "log.csv").write_text(CSV)
    shutil.copy(MODELS / "controller.yml", src / "ctrl.yml")
    shutil.copy(MODELS / "perception_62x93.npz", src / "cnn.npz")
    shutil.copy(MODELS / "pendulum_perception_64x64.npz", src / "pcnn.npz")
    shutil.copy(MODELS / "mountain_car.system.json", src / "sys.json")
    make_trajectories(60, horizon=8, seed=1).save(src / "traj.npz")
    write_json(src / "bounds.json", {**REGION, "horizon": 8, "initial": [-0.55, -0.45]})
    return src


class _FifoReader:
    """Reads whatever is written into a FIFO, without ever blocking (opened non-blocking)."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        self.data = bytearray()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while not self.stop.is_set():
            try:
                chunk = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                chunk = b""
            if chunk:
                self.data += chunk
            else:
                time.sleep(0.01)

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        os.close(self.fd)


@pytest.mark.parametrize("name, slot, kind", _cases())
def test_every_path_hostile(sweep_files: Path, tmp_path: Path, name: str, slot: str, kind: str) -> None:
    if name.startswith(("train", "collect", "reproduce")) or name == "perception-figure":
        pytest.importorskip("torch")
    work = tmp_path
    for f in sweep_files.iterdir():
        shutil.copy(f, work / f.name)
    argv = COMMANDS[name]
    inputs = [a[1:] for a in argv if isinstance(a, str) and a[:1] == "<"]
    target = work / ("hostile" + Path(slot[1:]).suffix)
    if kind == "link":  # an output linked to an input; an input linked to another input
        others = [i for i in inputs if i != slot[1:]] or (["traj.npz"] if slot[1:] != "traj.npz" else ["ctrl.yml"])
        target.symlink_to(others[0])
    elif kind == "fifo":
        os.mkfifo(target)
    elif kind == "dir":
        target.mkdir()
    else:
        target = Path(os.devnull)
    args = [str(target) if a == slot else (a[1:] if isinstance(a, str) and a[:1] in "<>" else a) for a in argv]
    before = snapshot(work)
    devnull_side = os.path.lexists(os.devnull + ".json")
    reader = _FifoReader(target) if kind == "fifo" and slot[0] == ">" else None
    try:
        p = run(args, work, timeout=180)  # a hang fails here (subprocess.TimeoutExpired)
    finally:
        if reader is not None:
            reader.close()
    assert "Traceback" not in p.stderr and p.returncode in (0, 1, 2, 3), (p.returncode, p.stderr[-3000:])
    if p.returncode == 2:
        one_error(p.returncode, p.stderr)
    is_input = slot[0] == "<"
    if is_input and kind in ("fifo", "dir", "device"):
        assert p.returncode == 2, "a special input must be refused"
    if not is_input and (kind == "dir" or (kind == "link" and inputs)):
        assert p.returncode == 2, "an output that is a folder, or a link to an input, must be refused"
    # never an input lost: every file that was there is unchanged, unless the output was a link to a
    # file that is not an input of this command (then it was written through the link, in place)
    written = {os.path.basename(os.path.realpath(target))} if kind == "link" and not is_input and not inputs else set()
    after = snapshot(work)
    for f, data in before.items():
        if f not in written:
            assert after.get(f) == data, f"{f} changed or vanished"
    if kind == "link":
        assert target.is_symlink()
    if kind == "device":
        assert stat.S_ISCHR(os.stat(os.devnull).st_mode) and os.path.lexists(os.devnull + ".json") == devnull_side


def test_sdcp_verify_paths_are_hostile_too(tmp_path: Path) -> None:
    """The standalone verifier: an output that is the input (by a link or itself) is refused, a FIFO
    or a directory as the problem is refused without hanging, /dev/null takes the result."""
    import os

    verify_bin = command("sdcp-verify")
    if verify_bin is None:
        pytest.skip("sdcp-verify is not installed beside this Python")
    problem = tmp_path / "p.json"
    problem.write_text(json.dumps({"format": "sdcp-problem/1", "variables": ["x"], "initial": {"mode": "m", "box": {"x": [0, 1]}},
                                   "steps": 2, "modes": {"m": {"update": [{"assign": "x", "expr": "x / 2"}]}}}))
    original = problem.read_bytes()
    (tmp_path / "link.json").symlink_to(problem)
    os.mkfifo(tmp_path / "fifo.json")

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([verify_bin, *args], capture_output=True, text=True, timeout=30, cwd=tmp_path)

    for out in ("link.json", "p.json"):
        r = run("p.json", "-o", out)
        assert r.returncode == 2 and "is the input" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    for bad in ("fifo.json", "."):
        r = run(bad, "-o", "out.json")
        assert r.returncode == 2 and "not a regular file" in r.stderr and not (tmp_path / "out.json").exists()
    assert run("p.json", "-o", "/dev/null").returncode == 0 and Path("/dev/null").is_char_device()
    assert problem.read_bytes() == original
