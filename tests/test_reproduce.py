"""`sdcp reproduce` end to end on a tiny configuration: the table's invariants and resuming."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import sdcp
from sdcp.conformal import make_splits
from sdcp.data import load
from sdcp.errors import InputError
from sdcp.experiments.reproduce import Config, reproduce
from sdcp.mountain_car.shipped import shipped_models

TINY = Config(n_trajectories=400, steps=30, uniform_regions=(1, 2), searches=("dp",), losses=("etdl",),
              search_regions=(2,), subsets=3, merge_policies=("none", "max"), tube_subsets=4, quick=True)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    reproduce(TINY, out, jobs=1, progress=False, log=lambda _: None)
    return out


def test_outputs_and_baseline_row(run_dir: Path) -> None:
    for name in ("table.md", "table.csv", "summary.json", "perception_errors.png", "reach_tubes.png"):
        assert (run_dir / name).stat().st_size > 0, name
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["baseline"]["max_set_size"] > 0 and math.isfinite(summary["baseline"]["max_set_size"])
    assert "Time-based baseline" in (run_dir / "table.md").read_text()
    assert summary["sdcp_version"] == sdcp.__version__
    shipped = {m["name"]: m["sha256"] for m in shipped_models()}  # the defaults are the shipped models
    assert summary["models"]["controller"]["sha256"] == shipped["controller.yml"]
    assert summary["models"]["perception"]["sha256"] == shipped["perception_62x93.npz"]
    for m in summary["methods"]:
        if m["max_set_size"] is not None:
            assert 0 < m["max_set_size"] < 1.8 and m["avg_time_s"] > 0
    assert {r["policy"] for r in summary["merge"]} == {"none", "max"}
    # The union bound needs ~1,800 calibration trajectories at T = 30: reported as infinite, not dropped.
    assert summary["union"]["max_set_size"] is None


def test_tube_contains_the_test_trajectories_it_claims(run_dir: Path) -> None:
    trajs = load(run_dir / "trajectories.npz")
    test = trajs.subset(make_splits(trajs.n, TINY.seed).test)
    start = test.states[:, 0, 0]
    sel = (start >= TINY.verify_initial[0]) & (start <= TINY.verify_initial[1])
    summary = json.loads((run_dir / "summary.json").read_text())
    checked = 0
    for m in summary["methods"] + [dict(summary["baseline"], name="time")]:
        if m.get("max_set_size") is None:
            continue
        hull = np.array(json.loads((run_dir / "reach" / f"{m['name']}.json").read_text())["hull"])  # (T+1, 2, 2)
        s, valid = test.states[sel], test.valid[sel]
        inside = ((s >= hull[None, :, :, 0]) & (s <= hull[None, :, :, 1])).all(axis=2) | ~valid
        assert inside.all(axis=1).mean() == pytest.approx(m["tube_coverage"])
        checked += 1
    assert checked >= 3 and sel.sum() > 0


def test_resume_reuses_finished_stages(run_dir: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*.json") if p.parent != run_dir}
    reproduce(TINY, run_dir, jobs=1, progress=False, log=lambda _: None)
    after = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*.json") if p.parent != run_dir}
    assert before == after


def test_other_configuration_in_same_folder_is_refused(run_dir: Path) -> None:
    with pytest.raises(InputError, match="another configuration"):
        reproduce(Config(n_trajectories=500, steps=30, quick=True), run_dir, progress=False, log=lambda _: None)


BLUR = dataclasses.replace(TINY, motion_blur=1.0)


@pytest.fixture(scope="module")
def blur_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce-blur")
    reproduce(BLUR, out, jobs=1, progress=False, log=lambda _: None)
    return out


def test_without_motion_blur_the_run_is_unchanged(run_dir: Path) -> None:
    assert "motion_blur" not in json.loads((run_dir / "config.json").read_text())
    assert "motion_blur" not in json.loads((run_dir / "summary.json").read_text())
    assert "Motion blur" not in (run_dir / "table.md").read_text() and not (run_dir / "partition").exists()
    assert load(run_dir / "trajectories.npz").meta["motion_blur"] == 0.0


def test_motion_blur_section(blur_dir: Path) -> None:
    summary = json.loads((blur_dir / "summary.json").read_text())
    assert json.loads((blur_dir / "config.json").read_text())["motion_blur"] == 1.0
    trajs = load(blur_dir / "trajectories.npz")
    assert trajs.meta["motion_blur"] == 1.0
    assert "Motion blur K = 1.0" in (blur_dir / "table.md").read_text()
    assert summary["figures"]["partition_pv"] == "partition_pv.png" and (blur_dir / "partition_pv.png").stat().st_size > 0
    (row,) = summary["motion_blur"]["rows"]
    one, two = row["one_d"], row["two_d"]
    assert row["M"] == 2 and one["name"] == "dp-etdl-M2" and two["name"] == "2d-dp-etdl-M2"
    assert two["bounds"]["kind"] == "partition" and two["bounds"]["variables"] == ["position", "velocity"]
    # The 2-D row's figures recomputed from its files: tube coverage, and the lower bound inside the reach set.
    test = trajs.subset(make_splits(trajs.n, BLUR.seed).test)
    start = test.states[:, 0, 0]
    sel = (start >= BLUR.verify_initial[0]) & (start <= BLUR.verify_initial[1])
    reach = json.loads((blur_dir / "reach" / f"{two['name']}.json").read_text())
    hull = np.array(reach["hull"])
    inside = ((test.states[sel] >= hull[None, :, :, 0]) & (test.states[sel] <= hull[None, :, :, 1])).all(axis=2) | ~test.valid[sel]
    assert inside.all(axis=1).mean() == pytest.approx(two["tube_coverage"]) and two["tube_trajectories"] == int(sel.sum())
    lower = np.array(json.loads((blur_dir / "lower" / f"{two['name']}.json").read_text())["lower"])
    assert np.all(hull[:, 0, 0] <= lower[:, 0]) and np.all(lower[:, 1] <= hull[:, 0, 1])
    assert two["gap"] == pytest.approx(two["max_set_size"] / two["lower_bound"]) and two["gap"] >= 1.0
    assert 0.0 < two["coverage"] <= 1.0 and one["gap"] >= 1.0
