"""`sdcp reproduce --system pendulum --quick` end to end, and soundness of the engine on the
pendulum loop under the study's best 2-D bound: 10^4 sampled closed-loop runs stay inside the
engine's subset hulls (tight model with both neuron slopes, and the Verisig-faithful model)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal import Bounds
from sdcp.experiments.pendulum_study import Config, hull_array
from sdcp.world import shipped
from sdcp.system import System, noise_patterns
from sdcp.verify.reach import reach
from figures import captured, find
from soundness import assert_inside_reach_sets

N_SAMPLES = 10_000


FIGURES: list = []  # what the study's figures drew (tests/figures.py)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pendulum_study") / "run"
    with captured() as seen:
        assert main(["reproduce", "--system", "pendulum", "--quick", "--out", str(out), "--jobs", "2", "--no-progress", "--draws", "2"]) == 0
    FIGURES[:] = seen
    return out


def test_quick_study_writes_every_output(run_dir: Path) -> None:
    for name in ("table.md", "table.csv", "summary.json", "error_plane.png", "partition.png", "reach_tubes.png"):
        assert (run_dir / name).stat().st_size > 0, name
    summary = json.loads((run_dir / "summary.json").read_text())
    kinds = {r["kind"] for r in summary["rows"]}
    assert kinds == {"time", "union", "theta", "boxes", "select"}  # select: the partition chosen by its reach set
    assert summary["safe"] == {"theta": [-0.3, 0.3]}
    for r in summary["rows"]:
        assert r["verdict"] in ("proved", "unknown")
        if r["max_set_size"] is not None and r["status"] == "ok":
            assert 0 < r["max_set_size"] < 0.6
        if r["verdict"] == "proved":  # proved means the whole tube lies in the safe box
            hull = np.array(json.loads((run_dir / "reach" / f"{r['name']}.json").read_text())["hull"])
            assert hull[:, 0, 0].min() >= -0.3 and hull[:, 0, 1].max() <= 0.3
    assert summary["best"]["boxes"] is not None
    assert {m["policy"] for m in summary["merge"]} == {"max", "none", "opp"}
    assert summary["timings"]["total_compute_s"] > 0
    table = (run_dir / "table.md").read_text()
    assert "2-D boxes on (theta, theta_dot)" in table and "Time-based baseline" in table


def test_gap_is_never_below_one(run_dir: Path) -> None:
    # The adversarial lower bound is a hull of real runs under the bound: a sound engine contains it.
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["gap"]
    for g in summary["gap"]:
        if g["tight_status"] == "ok":
            assert g["gap_tight"] >= 1 - 1e-9, g
        else:  # the engine lost the set: an infinite size (null in JSON), never a finite claim
            assert g["gap_tight"] is None and g["tight"] is None, g
        # at every step the engine has a set, it holds the sampled runs' theta range
        hull = hull_array(json.loads((run_dir / "reach" / f"{g['name']}.json").read_text())["hull"])[:, 0]
        lower = np.array(json.loads((run_dir / "lower" / f"{g['name']}.json").read_text())["theta"], dtype=float)
        has = np.isfinite(hull).all(axis=1)
        assert has[0] and (hull[has, 0] <= lower[has, 0] + 1e-12).all() and (hull[has, 1] >= lower[has, 1] - 1e-12).all()


def test_tables_are_the_golden_ones(run_dir: Path) -> None:
    """The CLI's quick run (2 draws, --jobs 2) writes tests/test_study.py's golden pendulum tables
    (recorded from the same configuration in one process; the fresh run against them: -m slow)."""
    from test_study import assert_golden, assert_lower_bounds_not_smaller

    assert json.loads((run_dir / "config.json").read_text()) == {"system": "pendulum", **Config.quick_config().to_json()}
    assert_golden(run_dir, "pendulum")
    assert_lower_bounds_not_smaller(run_dir, "pendulum")


def test_rerun_resumes_and_another_config_is_refused(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = (run_dir / "table.md").read_text()
    # the same configuration (its draws included) resumes from the stage files: the same table
    assert main(["reproduce", "--system", "pendulum", "--quick", "--out", str(run_dir), "--no-progress", "--draws", "2"]) == 0
    assert (run_dir / "table.md").read_text() == before
    capsys.readouterr()
    assert main(["reproduce", "--system", "pendulum", "--quick", "--seed", "3", "--out", str(run_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sdcp: error:") and "another configuration" in err and err.count("\n") == 1


def test_draws_and_region_coverage(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["draws"]["seeds"] == [0, 1]
    draw0 = json.loads((run_dir / "draws" / "seed-0.json").read_text())["methods"]
    drawn = [r for r in summary["rows"] if r["kind"] != "select"]  # the selected-by-reach rows are not re-drawn
    for r in drawn:  # draw 0 is the table's own split
        size = r["max_set_size"]
        want = None if size is None or not np.isfinite(size) else pytest.approx(size, rel=1e-12)
        assert draw0[r["name"]]["max_set_size"] == want and draw0[r["name"]]["coverage"] == r["coverage"], r["name"]
    assert {s["name"] for s in summary["draws"]["methods"]} == {r["name"] for r in drawn}
    boxes = [v for k, v in summary["region_coverage"].items() if k.startswith("boxes") and v]
    assert boxes and all(len(p["where"]) == 2 and p["visitors"] >= 0 for v in boxes for p in v)
    table = (run_dir / "table.md").read_text()
    assert "Over 2 re-drawn calibrations" in table and "Per-region test coverage" in table and "exchangeability" in table.split("\n")[0]


def test_figures_axes_and_legends(run_dir: Path) -> None:
    tubes = find(FIGURES, "step k", "theta [rad]")[0]["legend"]
    assert "safe: -0.3 <= theta <= 0.3" in tubes and any(t.startswith("time-based baseline (max width") for t in tubes)
    assert any(t.startswith("2-D boxes on (theta, theta_dot), M=") for t in tubes)
    assert not any(t.startswith(("boxes-M", "theta-M")) for t in tubes)  # no internal ids
    (part,) = [f for f in FIGURES if f[0]["title"].startswith("best 2-D partition")]
    assert (part[0]["xlabel"], part[0]["ylabel"]) == ("theta [rad]", "theta_dot [rad/s]")
    assert part[0]["legend"] == ["100 calibration trajectories (theta, theta_dot)"]
    assert part[1]["ylabel"] == "eta: the box's perception error bound [rad]"
    plane = [f for f in FIGURES if f[0]["xlabel"] == "theta [rad]" and f[0]["title"].startswith("mean perception error")]
    assert plane and plane[0][1]["ylabel"] == "mean |theta_hat - theta| [rad]"
    for name in ("reach_tubes.png", "partition.png", "error_plane.png"):
        assert (run_dir / name).stat().st_size > 10_000


def test_mountain_car_only_options_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--system", "pendulum", "--subsets", "3", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.startswith("sdcp: error: --subsets")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("scale", [1.0, 2.5], ids=["study-bound", "study-boxes-eta-x2.5"])
@pytest.mark.parametrize("model", ["tight-secant", "tight-min-range", "verisig"])
def test_sampled_runs_stay_inside_the_reach_sets(run_dir: Path, model: str, scale: float) -> None:
    # The study's own bound, which the tight model with the secant slope follows to the end and
    # proves, and the same boxes at 2.5 x eta, where the engine loses its sets (checked where they exist).
    summary = json.loads((run_dir / "summary.json").read_text())
    obj = json.loads((run_dir / "bounds" / f"{summary['best']['boxes']}.json").read_text())
    bound = Bounds.from_json({**obj, "eta": (np.asarray(obj["eta"]) * scale).tolist()})
    system = System.load(shipped.system_path("pendulum"))
    c, steps, subsets = Config.quick_config(), 30, {"theta": 2, "theta_dot": 2}
    tight = model.startswith("tight")
    options = {"record_branches": True, **({"neuron_slope": model.removeprefix("tight-")} if tight else {})}
    result = reach(system.problem(bound, c.box(c.verify_initial), subsets, steps, model="tight" if tight else "verisig",
                                  merge="max" if tight else "greedy", options=options), threads=2)
    if model == "tight-secant" and scale == 1:
        assert result.status == "ok" and result.verdict == "proved", result.raw.get("status")
    if result.status != "ok":  # a lost set must be said, never a missed state
        assert result.status in ("left_regions", "no_bound", "domain_error"), result.raw.get("status")
    rng = np.random.default_rng(11)
    k = result.subset_hulls.shape[0]
    assert k == 4
    which = rng.integers(0, k, size=N_SAMPLES)
    init = result.subset_hulls[which, 0]  # (N, n, 2): each run starts in its subset's box
    x0 = rng.uniform(init[..., 0], init[..., 1])
    sim = system.simulate(x0, steps, bounds=bound, scale=noise_patterns(N_SAMPLES, steps + 1, 1, rng))
    boxes = result.subset_hulls[which]  # (N, T+1, n, 2); NaN after a subset stopped
    assert np.isfinite(boxes[:, :2]).all(), "the engine must produce real sets for the first 2 steps at least"
    assert_inside_reach_sets(result, which, sim.states)
    assert sim.alive[np.isfinite(boxes[:, -1]).all(axis=(1, 2))].all()  # where the engine went on, every run had a bound
