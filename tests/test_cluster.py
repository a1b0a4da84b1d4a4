"""The execution layer (sdcp.cluster): the same outputs here and on Ray, for any blocks and any
task order; a killed worker is retried; an interrupted run resumes; a bad task fails once.

The Ray tests start one private Ray per module (127.0.0.1, 2 CPUs, no dashboard, a temp dir) and
skip when ray is not importable (pip install '.[ray]')."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from outputs import differences
from sdcp.cli import main
from sdcp.errors import InputError
from sdcp.verify.problem import mountain_car_problem
from sdcp.verify.reach import merge_blocks, reach_block

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT / "models" / "controller.yml"
REGION_BOUND = {"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.02], "alpha": 0.05}
# `sdcp reproduce --quick`, made smaller for CI (the quick run's configurations, fewer trajectories and subsets)
REPRODUCE = ["reproduce", "--quick", "--trajectories", "400", "--subsets", "10", "--jobs", "1", "--no-progress"]


def sdcp(args: list[str]) -> int:
    return main([str(a) for a in args])


def verify_args(bounds: Path, out: Path, subsets: int = 40, steps: int = 30) -> list[Any]:
    return ["verify", "--bounds", bounds, "--subsets", subsets, "--steps", steps, "--out", out, "--threads", "1"]


@pytest.fixture(scope="module")
def bounds_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bounds") / "b.json"
    path.write_text(json.dumps(REGION_BOUND))
    return path


# -- without Ray ------------------------------------------------------------------------------------


def test_blocks_merge_to_the_whole_run_in_any_partition() -> None:
    problem = mountain_car_problem(str(CONTROLLER), REGION_BOUND, (-0.51, -0.49), 12, 25, options={"record_branches": False})
    text = json.dumps(problem)
    whole = reach_block(text, ".", 2, None)
    for cuts in ([0, 12], [0, 5, 12], [0, 1, 2, 7, 11, 12]):
        parts = [reach_block(text, ".", 1, (a, b - a)) for a, b in zip(cuts, cuts[1:])]
        merged = merge_blocks(parts, 0.0, 1)
        for key in ("hull", "subset_hull", "branches"):
            assert np.array_equal(merged[key], whole[key], equal_nan=True), (cuts, key)
        a, b = json.loads(merged["result"]), json.loads(whole["result"])
        for r in (a, b):
            r.pop("time_s"), r.pop("threads")
            for s in r["subsets"]:
                s.pop("time_s")
        assert a == b, cuts


def test_a_block_past_the_last_subset_is_refused() -> None:
    problem = mountain_car_problem(str(CONTROLLER), REGION_BOUND, (-0.51, -0.49), 3, 5)
    with pytest.raises(InputError, match="past the last"):
        reach_block(json.dumps(problem), ".", 1, (3, 1))


def test_cluster_without_ray_names_the_extra(bounds_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert sdcp(verify_args(bounds_file, tmp_path / "r.json") + ["--cluster", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdcp: error:") and "pip install 'sdcp[ray]'" in err[0]
    assert not (tmp_path / "r.json").exists()


def test_an_address_with_no_head_is_one_line_in_seconds(bounds_file: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install '.[ray]')")
    if ray.is_initialized():  # this file starts its private Ray after this test; run alone, none is up
        pytest.skip("a Ray is already initialised in this process")
    t0 = time.monotonic()
    assert sdcp(verify_args(bounds_file, tmp_path / "r.json") + ["--cluster", "127.0.0.1:1"]) == 2
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdcp: error: --cluster 127.0.0.1:1: no Ray head answers there")
    assert not (tmp_path / "r.json").exists()


def test_a_gpu_task_asks_for_a_gpu_only_when_the_cluster_has_one() -> None:
    from sdcp.cluster import task_gpus

    assert task_gpus(gpu=True, cluster_gpus=2) == 1
    assert task_gpus(gpu=True, cluster_gpus=1) == 1
    assert task_gpus(gpu=True, cluster_gpus=0) == 0  # asking a cluster without GPUs for one would never schedule
    assert task_gpus(gpu=False, cluster_gpus=4) == 0


def test_training_stays_on_the_cpu_here_and_where_no_gpu_is_visible(monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from sdcp.world.training import train_task

    seen: list[str] = []

    class Trained:
        def state_arrays(self) -> dict[str, Any]:
            return {}

    def train(device: str, progress: bool) -> tuple[Any, dict]:
        seen.append(device)
        return Trained(), {}

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    train_task(train, {}, 1, False)  # this machine's run: the CPU even with a GPU
    train_task(train, {}, 1, True)  # a task that Ray gave a GPU
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    train_task(train, {}, 1, True)  # a task without one (Ray hides the GPUs from it)
    assert seen == ["cpu", "cuda", "cpu"]


# -- the local process pool (--jobs N) ---------------------------------------------------------------


def test_a_pool_unit_that_fails_fails_the_map_once_with_its_reason() -> None:
    from sdcp.cluster import Local

    problem = json.dumps(mountain_car_problem(str(CONTROLLER), REGION_BOUND, (-0.51, -0.49), 3, 5))
    pool = Local(progress=False, jobs=2)
    with pytest.raises(InputError, match="past the last"):
        pool.map(reach_block, [(problem, ".", 1, (0, 1)), (problem, ".", 1, (3, 1))])
    done: list[int] = []
    parts = pool.map(reach_block, [(problem, ".", 1, (i, 1)) for i in range(3)], done=lambda i, _: done.append(i))
    assert sorted(done) == [0, 1, 2]  # a fresh pool after the failure; results in the items' order:
    assert [json.loads(p["result"])["subsets"][0]["index"] for p in parts] == [0, 1, 2]


LOWER_BOUND = ["--lower-bound", "--seed", "3"]


@pytest.fixture(scope="module")
def local_lower_bound(bounds_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`sdcp verify --lower-bound` in one process (--threads 1): the run the pool and Ray runs must match."""
    folder = tmp_path_factory.mktemp("lower-local")
    assert sdcp(verify_args(bounds_file, folder / "r.json", subsets=10, steps=30) + LOWER_BOUND) == 0
    return folder


def test_verify_lower_bound_is_the_same_in_one_process_and_in_a_pool(local_lower_bound: Path, bounds_file: Path,
                                                                     tmp_path: Path) -> None:
    args = verify_args(bounds_file, tmp_path / "r.json", subsets=10, steps=30)
    assert sdcp(args[:-1] + [2] + LOWER_BOUND) == 0
    assert differences(local_lower_bound, tmp_path) == []


def test_collect_is_the_same_in_one_process_and_in_a_pool(tmp_path: Path) -> None:
    for jobs in (1, 2):
        (tmp_path / str(jobs)).mkdir()  # 1,100 cars: two blocks of collect.BLOCK
        assert sdcp(["collect", "--n", 1100, "--steps", 4, "--out", tmp_path / str(jobs) / "t.npz", "--jobs", jobs]) == 0
    assert differences(tmp_path / "1", tmp_path / "2") == []


def test_sdcp_imports_and_runs_without_ray() -> None:
    code = ("import sys; sys.modules['ray'] = None\n"
            "import sdcp, sdcp.cli, sdcp.cluster, sdcp.verify.reach, sdcp.experiments.reproduce\n"
            "sdcp.cli.build_parser()")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


# -- on a private Ray -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_cluster() -> Any:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install '.[ray]')")
    temp = tempfile.mkdtemp(prefix="sdcp-ray-")  # short: Ray's socket paths must fit in 107 bytes
    info = ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", _temp_dir=temp,
                    logging_level="ERROR", log_to_driver=False)
    yield info
    ray.shutdown()
    shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture(scope="module")
def local_reproduce(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "run"
    assert sdcp(REPRODUCE + ["--out", out]) == 0
    return out


@pytest.mark.slow  # a quick reproduce run first (local_reproduce): python -m pytest -m slow
def test_validity_is_the_same_in_one_process_and_in_a_pool(local_reproduce: Path, tmp_path: Path) -> None:
    args = ["validity", "--trajectories", local_reproduce / "trajectories.npz", "--method", "dp-etdl-M2", "time",
            "--redraws", "25", "--no-progress"]
    (tmp_path / "1").mkdir(), (tmp_path / "2").mkdir()
    assert sdcp(args + ["--out", tmp_path / "1" / "v.json", "--jobs", "1"]) == 0
    assert sdcp(args + ["--out", tmp_path / "2" / "v.json", "--jobs", "2"]) == 0
    assert differences(tmp_path / "1", tmp_path / "2") == []


@pytest.mark.slow  # a quick reproduce run first (local_reproduce): python -m pytest -m slow
def test_interrupted_reproduce_with_a_pool_keeps_complete_files_and_resumes(local_reproduce: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    jobs2 = [a if a != "1" else "2" for a in REPRODUCE]
    p = subprocess.Popen([sys.executable, "-m", "sdcp", *map(str, jobs2), "--out", str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    _interrupt_in_the_bounds_stage(p, out)
    assert sdcp(jobs2 + ["--out", out]) == 0  # resumes from what it kept, the rest in the pool
    assert differences(local_reproduce, out) == []  # the same as --jobs 1
    ran_on = json.loads((out / "summary.json").read_text())["ran_on"]
    assert ran_on["lower"] == {"where": "this machine", "workers": 2}  # a stage the interrupted run never reached


def _interrupt_in_the_bounds_stage(p: subprocess.Popen, out: Path) -> None:
    """Ctrl-C once the first bound configuration's file exists: exit 130, one line, only complete files."""
    deadline = time.monotonic() + 300
    while not (out / "bounds").is_dir() or not any((out / "bounds").glob("*.json")):
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not (out / "summary.json").exists()
    assert _complete_files(out)


def test_train_perception_on_ray_gives_the_same_weights(ray_cluster: Any, tmp_path: Path) -> None:
    tiny = {"mountain_car": ["--resolution", 40, 60, "--epochs", 2, "--positions", 20, "--contrasts", 1],
            "pendulum": ["--system", "pendulum", "--resolution", 32, 32, "--epochs", 1, "--angles", 64]}
    for system, args in tiny.items():
        (tmp_path / system / "local").mkdir(parents=True), (tmp_path / system / "ray").mkdir()
        assert sdcp(["train-perception", *args, "--out", tmp_path / system / "local" / "cnn.npz"]) == 0
        assert sdcp(["train-perception", *args, "--out", tmp_path / system / "ray" / "cnn.npz", "--cluster", "local"]) == 0
        assert differences(tmp_path / system / "local", tmp_path / system / "ray") == [], system
        card = json.loads((tmp_path / system / "ray" / "cnn.json").read_text())
        assert card["device"] == "cpu" and card["ran_on"]["where"] == "ray"


def test_verify_lower_bound_on_ray_matches_local(ray_cluster: Any, local_lower_bound: Path, bounds_file: Path,
                                                 tmp_path: Path) -> None:
    assert sdcp(verify_args(bounds_file, tmp_path / "r.json", subsets=10, steps=30) + LOWER_BOUND + ["--cluster", "local"]) == 0
    assert differences(local_lower_bound, tmp_path) == []
    assert json.loads((tmp_path / "r.json").read_text())["lower_max_set_size"] > 0


def test_verify_on_ray_matches_local(ray_cluster: Any, bounds_file: Path, tmp_path: Path) -> None:
    (tmp_path / "local").mkdir(), (tmp_path / "ray").mkdir()
    assert sdcp(verify_args(bounds_file, tmp_path / "local" / "r.json")) == 0
    assert sdcp(verify_args(bounds_file, tmp_path / "ray" / "r.json") + ["--cluster", "local"]) == 0
    assert differences(tmp_path / "local", tmp_path / "ray") == []


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_reproduce_quick_on_ray_matches_local(ray_cluster: Any, local_reproduce: Path, tmp_path: Path) -> None:
    assert sdcp(REPRODUCE + ["--out", tmp_path / "run", "--cluster", "local"]) == 0
    assert differences(local_reproduce, tmp_path / "run") == []
    ran_on = json.loads((tmp_path / "run" / "summary.json").read_text())["ran_on"]
    assert ran_on["bounds"] == {"where": "ray", "address": "local", "workers": 2, "gpus": 0}


@pytest.mark.slow  # a quick reproduce run first (local_reproduce): python -m pytest -m slow
def test_validity_on_ray_matches_local(ray_cluster: Any, local_reproduce: Path, tmp_path: Path) -> None:
    args = ["validity", "--trajectories", local_reproduce / "trajectories.npz", "--method", "dp-etdl-M2", "uniform-M2",
            "time", "--redraws", "25", "--no-progress"]  # 3 blocks of re-draws, the last one short
    (tmp_path / "local").mkdir(), (tmp_path / "ray").mkdir()
    assert sdcp(args + ["--out", tmp_path / "local" / "v.json"]) == 0
    assert sdcp(args + ["--out", tmp_path / "ray" / "v.json", "--cluster", "local"]) == 0
    assert differences(tmp_path / "local", tmp_path / "ray") == []
    v = json.loads((tmp_path / "ray" / "v.json").read_text())
    assert len(v["coverage"]["time"]) == 25
    assert v["methods"]["time"]["mean"] == pytest.approx(np.mean(v["coverage"]["time"]))


def _task_pids(name: str) -> list[int]:
    """Ray worker processes running a task of function `name` (Ray titles them `ray::NAME`)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (entry / "cmdline").read_bytes().startswith(f"ray::{name}".encode()):
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


def test_a_killed_worker_is_retried_with_identical_results(ray_cluster: Any, bounds_file: Path, tmp_path: Path) -> None:
    if not Path("/proc").is_dir():
        pytest.skip("needs /proc to find the worker's pid")
    (tmp_path / "local").mkdir(), (tmp_path / "ray").mkdir()
    args = verify_args(bounds_file, tmp_path / "ray" / "r.json", subsets=40, steps=90)
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            pids = _task_pids("reach_block")
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.005)

    killer = threading.Thread(target=kill_one)
    killer.start()
    try:
        assert sdcp(args + ["--cluster", "local"]) == 0
    finally:
        killed.append(-1)  # stops the killer if it found nothing
        killer.join()
    assert killed[0] > 0, "no worker was running a block"
    assert sdcp(verify_args(bounds_file, tmp_path / "local" / "r.json", subsets=40, steps=90)) == 0
    assert differences(tmp_path / "local", tmp_path / "ray") == []


def _complete_files(folder: Path) -> list[Path]:
    """Every file in `folder`, each checked to be whole (no temp file of an atomic write left)."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    assert not [p for p in files if p.name.endswith(".tmp")]
    for p in files:
        if p.suffix == ".json":
            json.loads(p.read_text())
    return files


@pytest.mark.slow  # a quick reproduce run first (local_reproduce): python -m pytest -m slow
def test_interrupted_reproduce_keeps_complete_stage_files_and_resumes(ray_cluster: Any, local_reproduce: Path,
                                                                      tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "sdcp", *map(str, REPRODUCE), "--out", str(out), "--cluster",
                          ray_cluster.address_info["address"]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    _interrupt_in_the_bounds_stage(p, out)
    assert sdcp(REPRODUCE + ["--out", out, "--cluster", "local"]) == 0  # resumes from what it kept
    assert differences(local_reproduce, out) == []


def _fails_with_bad_input(record: str) -> None:
    """A task that fails for a real reason, leaving one file per attempt."""
    Path(tempfile.mkstemp(dir=record)[1]).write_text("attempt")
    raise InputError("bad input in a task")


def test_a_task_that_fails_for_a_real_reason_fails_the_run_once(ray_cluster: Any, tmp_path: Path) -> None:
    import ray.cloudpickle

    from sdcp.cluster import RayCluster

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test file
    with pytest.raises(InputError, match="^bad input in a task$"):
        RayCluster("local", progress=False).map(_fails_with_bad_input, [(str(tmp_path),)])
    assert len(list(tmp_path.iterdir())) == 1  # not retried
