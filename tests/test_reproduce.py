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
from sdcp.world.shipped import shipped_models
from figures import captured, find

TINY = Config(n_trajectories=400, steps=30, uniform_regions=(1, 2), searches=("dp",), losses=("etdl",),
              search_regions=(2,), subsets=3, merge_policies=("none", "max"), tube_subsets=4, quick=True)


DRAWS = 3
FIGURES: list = []  # what the run's figures drew (tests/figures.py)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    with captured() as seen:
        reproduce(TINY, out, jobs=1, progress=False, log=lambda _: None, draws=DRAWS)
    FIGURES[:] = seen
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
    reproduce(TINY, run_dir, jobs=1, progress=False, log=lambda _: None, draws=DRAWS)
    after = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*.json") if p.parent != run_dir}
    assert before == after


def test_tables_are_the_golden_ones(run_dir: Path, tmp_path: Path) -> None:
    """The run's tables resumed to 2 draws are tests/test_study.py's golden Mountain Car tables (its
    configuration is TINY with 2 draws): the default set's golden check at the cost of a resume, not
    of another run (the fresh run against them: test_study.py, -m slow)."""
    import shutil

    from test_study import assert_golden, assert_lower_bounds_not_smaller, mountain_car_config

    assert mountain_car_config() == TINY
    shutil.copytree(run_dir, tmp_path / "run")
    reproduce(TINY, tmp_path / "run", jobs=1, progress=False, log=lambda _: None, draws=2)
    assert_golden(tmp_path / "run", "mountain_car")
    assert_lower_bounds_not_smaller(tmp_path / "run", "mountain_car")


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


# -- re-drawn calibrations, per-region coverage, the paper's table, the table's opening ------------


def test_draws_are_paired_with_the_baseline(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["draws"]["seeds"] == [0, 1, 2]
    draws = [json.loads((run_dir / "draws" / f"seed-{s}.json").read_text()) for s in range(DRAWS)]
    main = {m["name"]: m["max_set_size"] for m in summary["methods"]} | {"time": summary["baseline"]["max_set_size"]}
    for name, size in main.items():  # draw 0 is the table's own split: the same bound, the same reach set
        if name not in draws[0]["methods"]:  # a row that is not a bound of the configuration (a selection among them)
            continue
        assert draws[0]["methods"][name]["max_set_size"] == (None if size is None else pytest.approx(size, rel=1e-12)), name
    base = np.array([d["methods"]["time"]["max_set_size"] for d in draws])
    assert len(set(base.tolist())) > 1  # the splits were re-drawn: the baseline's set changes
    checked = 0
    for s in summary["draws"]["methods"]:
        sizes = [d["methods"][s["name"]]["max_set_size"] for d in draws]
        if None in sizes:
            assert s["finite_draws"] == sum(x is not None for x in sizes)
            continue
        ratio = np.array(sizes) / base
        assert s["ratio_mean"] == pytest.approx(ratio.mean()) and s["smaller"] == int((ratio < 1).sum())
        assert s["size_mean"] == pytest.approx(np.mean(sizes)) and s["size_sd"] == pytest.approx(np.std(sizes, ddof=1))
        lo, hi = s["ratio_ci"]
        assert lo <= s["ratio_mean"] <= hi
        assert s["verdict"] == ("smaller" if hi < 1 else "larger" if lo > 1 else "tie")
        cov = [d["methods"][s["name"]]["coverage"] for d in draws]
        assert s["coverage_mean"] == pytest.approx(np.mean(cov))
        checked += 1
    assert checked >= 2
    table = (run_dir / "table.md").read_text()
    assert f"Over {DRAWS} re-drawn calibrations" in table and "| Time-based baseline | 3/3 |" in table


def test_more_draws_reuse_the_finished_ones(run_dir: Path) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in (run_dir / "draws").iterdir()}
    summary = reproduce(TINY, run_dir, jobs=1, progress=False, log=lambda _: None, draws=DRAWS + 1)
    after = {p.name: p.stat().st_mtime_ns for p in (run_dir / "draws").iterdir()}
    assert {k: after[k] for k in before} == before and set(after) - set(before) == {f"seed-{DRAWS}.json"}
    assert summary["draws"]["seeds"] == list(range(DRAWS + 1))
    reproduce(TINY, run_dir, jobs=1, progress=False, log=lambda _: None, draws=DRAWS)  # the folder as the other tests expect


def test_region_coverage_recomputed(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    trajs = load(run_dir / "trajectories.npz")
    test = trajs.subset(make_splits(trajs.n, TINY.seed).test)
    b = json.loads((run_dir / "bounds" / "dp-etdl-M2.json").read_text())
    edges, eta = np.array(b["edges"]), np.array(b["eta"])
    region = np.clip(np.searchsorted(edges, test.positions, side="left") - 1, 0, len(eta) - 1)  # b_{i-1} < p <= b_i
    for i, got in enumerate(summary["region_coverage"]["dp-etdl-M2"]):
        here = test.valid & (region == i)
        visitors = here.any(axis=1)
        bad = (here & (test.errors > eta[i])).any(axis=1)
        assert got["visitors"] == int(visitors.sum()) and got["where"] == [edges[i], edges[i + 1]]
        assert got["coverage"] == pytest.approx(1 - bad[visitors].mean())
    assert summary["region_coverage"]["time"] is None
    assert "Per-region test coverage" in (run_dir / "table.md").read_text()


def test_table_opens_with_what_it_shows_and_assumes(run_dir: Path) -> None:
    first = (run_dir / "table.md").read_text().split("\n\n")[0]
    assert "what these tables show" in first and "exchangeability" in first and "marginal over the calibration draw" in first


def test_paper_table_beside_ours() -> None:
    from sdcp.experiments import paper

    assert not paper.comparable(30, (-0.51, -0.49)) and paper.comparable(90, (-0.51, -0.49))
    rows = [{"name": "time", "max_set_size": 0.0703}, {"name": "ga-etdl-M3", "max_set_size": 0.0696}]
    gaps = [{"name": "time", "verisig": 0.15, "lower_bound": 0.07, "gap_tight": 1.004, "gap_verisig": 2.14}]
    text = paper.markdown(rows, gaps)
    assert "| Time-based baseline | - | 0.225 | 0.0703 | 0.1500 | 0.0700 |" in text
    assert "| GA + ETDL | 3 | 0.203 | 0.0696 | - | - |" in text
    assert f"{0.203 / 0.0696:.1f}-{0.225 / 0.0703:.1f}x" in text and "2.1-2.1x" in text


def test_draws_option_defaults() -> None:
    from sdcp.cli import build_parser
    from sdcp.experiments.commands import DEFAULT_DRAWS, QUICK_DRAWS, draws

    parse = build_parser().parse_args
    assert draws(parse(["reproduce"])) == 0
    assert draws(parse(["reproduce", "--draws"])) == DEFAULT_DRAWS
    assert draws(parse(["reproduce", "--quick", "--draws"])) == QUICK_DRAWS
    assert draws(parse(["reproduce", "--draws", "7"])) == 7
    with pytest.raises(InputError, match="--draws"):
        parse(["reproduce", "--draws", "0"])


# -- figures: written, with the expected axes and legend entries ---------------------------------


def test_reach_tubes_figure_is_widths_with_lower_bounds_and_a_zoom(run_dir: Path) -> None:
    fig = find(FIGURES, "step k", "width of the position set")
    assert len(fig) == 3 and all(a["xlabel"] == "step k" for a in fig)
    full, table, zoom = (a["legend"] for a in fig)
    assert any(t.startswith("best: DP + ETDL M=2 (max ") for t in full) and any(t.startswith("time-based baseline (max") for t in full)
    assert any(t.startswith("spread of ") and "test trajectories" in t for t in full)
    assert any(t.startswith("lower bound of time-based baseline (max") for t in table)
    assert any(t.startswith("lower bound of best: DP + ETDL M=2") for t in table)
    assert fig[2]["title"].startswith("zoom: steps") and zoom == table
    assert (run_dir / "reach_tubes.png").stat().st_size > 10_000


def test_perception_errors_figure_is_quantile_bands(run_dir: Path) -> None:
    fig = find(FIGURES, "position p", "perception error |p_hat - p|")
    assert [a["xlabel"] for a in fig] == ["position p", "time step k"]
    assert fig[0]["legend"] == ["99 % - max", "90 - 99 %", "median - 90 %", "min - median", "median"]
    assert (run_dir / "perception_errors.png").stat().st_size > 10_000


def test_partition_figure(blur_dir: Path, tmp_path: Path) -> None:
    from sdcp.conformal import Bounds
    from sdcp.experiments.figures import plot_partition

    b = Bounds.from_json(json.loads((blur_dir / "partition" / "2d-dp-etdl-M2.json").read_text()))
    trajs = load(blur_dir / "trajectories.npz")
    with captured() as seen:
        plot_partition(b, trajs, tmp_path / "p.png", units={"position": "m", "eta": "m"}, max_trajectories=7)
    (fig,) = seen
    assert fig[0]["xlabel"] == "position [m]" and fig[0]["ylabel"] == "velocity" and fig[0]["legend"] == ["7 test trajectories"]
    assert fig[1]["ylabel"] == "eta: the box's perception error bound [m]"  # the colour bar
    assert (tmp_path / "p.png").stat().st_size > 10_000
