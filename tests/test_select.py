"""Selection of the partition by the reach set it gives (`sdcp calibrate --select reach`, sdcp.conformal.select)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from sdcp.conformal import Calibration, PartitionCalibration
from sdcp.conformal.bounds import Bounds
from sdcp.conformal.guillotine import decode
from sdcp.conformal.select import Selection, Setting, axes_sets, encode, score_hull
from sdcp.conformal.synthetic import velocity_noise_trajectories
from sdcp.errors import InputError

STEPS = 30
GRID = 10  # candidate edges per axis: coarse, so that a selection takes a second or two


@pytest.fixture(scope="module")
def selected(trajs, setting):
    sel = small(trajs, setting)
    return sel, sel.select()


@pytest.fixture(scope="module")
def trajs():
    return velocity_noise_trajectories(800, STEPS, seed=3)


@pytest.fixture(scope="module")
def setting():
    return Setting.mountain_car(None, (-0.51, -0.49), STEPS, subsets=2)


def small(trajs, setting, **kw):
    opts = dict(regions=(2, 3), searches=["dp"], losses=["el", "etdl"], seed=1, grid_cells=GRID)
    opts.update(kw)
    return Selection(trajs, setting, ["position", "velocity"], **opts)


# ---------------------------------------------------------------- the metric
def test_score_hull_metrics_and_lost_sets():
    hull = np.array([[[0.0, 1.0], [0, 0]], [[0.0, 3.0], [0, 0]], [[1.0, 2.0], [0, 0]]])
    safe = {"x": (-1.0, 2.5)}
    assert score_hull(hull, ["x", "v"], "max-set-size", "x", safe)["value"] == 3.0
    assert score_hull(hull, ["x", "v"], "final-width", "x", safe)["value"] == 1.0
    m = score_hull(hull, ["x", "v"], "margin", "x", safe)
    assert m["value"] == pytest.approx(-0.5) and m["key"] == [0, 0.5]  # leaves the box by 0.5: larger margin is better
    lost = hull.copy()
    lost[2] = np.nan
    s = score_hull(lost, ["x", "v"], "max-set-size", "x", safe)
    assert s["steps_reached"] == 2 and not s["complete"] and s["value"] == 3.0
    # a run that reached every step beats one that lost its set, whatever the widths
    assert score_hull(hull * 10, ["x", "v"], "max-set-size", "x", safe)["key"] < s["key"]


def test_axes_sets_are_together_and_each_alone():
    assert axes_sets(["position", "velocity"]) == [("position", "velocity"), ("position",), ("velocity",)]
    assert axes_sets(["position"]) == [("position",)]


# ---------------------------------------------------------------- cut trees
@pytest.mark.parametrize("g,m", [((30,), 5), ((6, 7), 6), ((4, 3, 5), 7)])
def test_encode_is_the_inverse_of_decode(g, m):
    rng = np.random.default_rng(0)
    for _ in range(30):
        boxes = decode(rng.random((m - 1, len(g) + 2)), g)
        again = decode(encode(boxes, g), g)
        assert sorted(again) == sorted(boxes)


# ---------------------------------------------------------------- the selection
def test_candidates_and_the_choice(selected):
    sel, choice = selected
    names = [c.name for c in sel.candidates()]
    assert len(names) == 3 * 2 * 2 and "dp-el-M2@position+velocity" in names and "dp-etdl-M3@velocity" in names
    scored = [e for e in choice.candidates if e.score is not None]
    assert choice.chosen.key == min(e.key for e in scored)
    assert sel.evaluations == len({(e.candidate.over, tuple(sorted(e.grid_boxes))) for e in scored})  # cached per partition


def test_loss_based_choice_is_calibrated_as_calibrate_does(trajs, selected):
    """Whichever candidate is chosen, its bound is the one `sdcp calibrate` makes with that configuration."""
    from sdcp.conformal.select import Choice

    sel, choice = selected
    for e in [x for x in choice.candidates if x.score is not None]:
        b = sel.calibrate(Choice(e, choice.candidates, None, 0.0))
        c = e.candidate
        if len(c.over) == 1:
            ref = Calibration(trajs, seed=1, variable=c.over[0], domain=trajs.domain(c.over[0]), grid_cells=GRID).state("dp", c.loss, c.regions)
            edges = b.edges if b.kind == "region" else np.append(b.boxes[:, 0, 0], b.boxes[-1, 0, 1])
            assert (b.kind == "region") == (c.over == ("position",))  # Mountain Car takes velocity regions as a partition
            np.testing.assert_array_equal(ref.edges, edges)
        else:
            ref = PartitionCalibration(trajs, list(c.over), regions=(c.regions,), seed=1, grid_cells=GRID).state("dp", c.loss, c.regions)
            np.testing.assert_array_equal(ref.boxes, b.boxes)
        np.testing.assert_array_equal(np.ravel(ref.eta), np.ravel(b.eta))
        assert b.info["coverage"]["fraction"] == ref.info["coverage"]["fraction"]
        s = b.info["selection"]
        assert s["by"] == "reach" and s["chosen"] == c.name and len(s["candidates"]) == 12
        assert s["setting"]["metric"] == "max-set-size" and s["setting"]["steps"] == STEPS
        json.dumps(b.to_json())  # BOUNDS.json holds it


def test_the_choice_never_reads_the_bound_or_test_split(selected, setting):
    """Proposition 2's premise: given the region split, the partition is fixed. Errors of every
    trajectory outside the region split scaled by 5: the same candidates, values and choice."""
    sel, a = selected
    other = velocity_noise_trajectories(800, STEPS, seed=3)
    outside = np.setdiff1d(np.arange(other.n), sel.splits.region)
    other.estimates[outside] = other.states[outside, :, 0] + 5 * (other.estimates[outside] - other.states[outside, :, 0])
    b = small(other, setting).select()
    assert [e.to_json() for e in a.candidates] == [e.to_json() for e in b.candidates]
    assert a.chosen.candidate == b.chosen.candidate


def test_engine_search_is_seeded_and_never_worse(trajs, setting):
    sel = small(trajs, setting, regions=(3,))
    choice = sel.select(budget_s=3.0, engine_search="ga")
    best_loss_based = min(e.key for e in choice.candidates if e.score is not None and not e.candidate.search.startswith("engine"))
    assert choice.chosen.key <= best_loss_based
    runs = choice.engine_search["runs"]
    assert runs and all(r["seeded_with"] >= 1 and r["evaluations"] >= 0 for r in runs)
    b = sel.calibrate(choice)
    assert b.info["selection"]["engine_search"]["budget_s"] == 3.0
    if choice.chosen.candidate.search.startswith("engine"):  # calibrated on the bound split like any partition
        assert b.info["coverage"]["n_test"] == sel.splits.test.size


def test_sa_runs(trajs, setting):
    sel = small(trajs, setting, regions=(3,), losses=["el"])
    choice = sel.select(budget_s=1.0, engine_search="sa")
    assert choice.engine_search["search"] == "sa" and choice.engine_search["runs"][0]["rounds"] >= 1


# ---------------------------------------------------------------- bad input: one line each
def test_bad_settings_are_refused(trajs):
    with pytest.raises(InputError, match="nothing about step"):
        Selection(trajs, Setting.mountain_car(None, (-0.51, -0.49), STEPS + 10), ["position"])
    with pytest.raises(InputError, match="say nothing about the initial set"):
        Selection(trajs, Setting.mountain_car(None, (-0.3, -0.2), STEPS), ["position"])
    with pytest.raises(InputError, match="no candidate partition has a finite bound"):
        Selection(trajs, Setting.mountain_car(None, (-0.51, -0.49), STEPS), ["position"], regions=(60, 80), searches=["dp"]).select()
    with pytest.raises(InputError, match="safe box"):
        Setting.mountain_car(None, (-0.51, -0.49), STEPS, metric="margin")


def _cli(capsys, argv):
    from sdcp.cli import main

    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def traj_file(trajs, tmp_path_factory):
    path = tmp_path_factory.mktemp("sel") / "t.npz"
    trajs.save(path)
    return path


def test_cli_selects_and_writes(capsys, traj_file, tmp_path):
    out = tmp_path / "b.json"
    code, text, err = _cli(capsys, ["calibrate", "--trajectories", str(traj_file), "--select", "reach", "--over", "position", "velocity",
                                    "--regions-range", "2", "3", "--search", "dp", "--steps", str(STEPS), "--select-subsets", "2",
                                    "--grid-cells", str(GRID), "--seed", "1", "--no-progress", "--out", str(out)])
    assert code == 0, err
    assert "selected by reach" in text and "test coverage" in text
    b = Bounds.load(out)
    assert b.info["selection"]["chosen"] == json.loads(out.read_text())["selection"]["chosen"]
    assert b.info["horizon"] == STEPS and b.info["trajectories_sha256"]


@pytest.mark.parametrize("extra,message", [
    (["--steps", "99"], "nothing about step 99"),
    (["--initial", "0.1", "0.2"], "nothing about the initial set"),
    (["--regions-range", "70", "90", "--select-partitions-only"], "no candidate partition has a finite bound"),
    (["--regions", "3"], "--regions-range"),
    (["--regions-range", "4", "2"], "LO must be at most HI"),
    (["--method", "time"], "goes with --method state"),
    (["--box", "position=-0.5,-0.4"], "--box goes with --system"),
    (["--n-weights", "10"], "time baseline's splits"),
    (["--search-option", "generations=3", "--search", "dp", "ga"], "one --search"),
])
def test_cli_bad_selection_is_one_line(capsys, traj_file, tmp_path, extra, message):
    out = tmp_path / "b.json"
    argv = ["calibrate", "--trajectories", str(traj_file), "--select", "reach", "--search", "dp", "--regions-range", "2", "2",
            "--over", "position", "--grid-cells", str(GRID), "--no-progress", "--out", str(out)]
    for flag in ("--regions-range", "--method"):  # a later value wins in argparse: drop the default one
        if flag in extra and flag in argv:
            i = argv.index(flag)
            del argv[i:i + (3 if flag == "--regions-range" else 2)]
    code, text, err = _cli(capsys, argv + extra)
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("flag", [["--select-budget", "5"], ["--steps", "20"], ["--metric", "final-width"], ["--jobs", "2"]])
def test_cli_selection_flags_need_select_reach(capsys, traj_file, tmp_path, flag):
    code, _, err = _cli(capsys, ["calibrate", "--trajectories", str(traj_file), "--out", str(tmp_path / "b.json")] + flag)
    assert code == 2 and "goes with --select reach" in err


# ---------------------------------------------------------------- validity (Proposition 2 unchanged)
@pytest.mark.slow
@pytest.mark.validity
def test_validity_of_selection_by_reach_over_200_redraws():
    """Mean test coverage of the reach-selected bound over 200 re-drawn splits >= 1 - alpha (95 %
    Monte Carlo interval): the selection reads the region split only."""
    from tqdm import tqdm

    alpha, redraws = 0.05, 200
    trajs = velocity_noise_trajectories(1200, 20, seed=11)
    setting = Setting.mountain_car(None, (-0.51, -0.49), 20, subsets=2)
    cov, chosen = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in tqdm(range(1000, 1000 + redraws), desc="re-draws"):
            sel = Selection(trajs, setting, ["position", "velocity"], regions=(2, 3, 4), searches=["dp"], losses=["el", "etdl"],
                            alpha=alpha, seed=seed, grid_cells=12)
            b = sel.calibrate(sel.select())
            cov.append(b.info["coverage"]["fraction"])  # on this draw's test split
            chosen.append(b.info["selection"]["chosen"])
    cov = np.array(cov)
    mean, se = cov.mean(), cov.std(ddof=1) / math.sqrt(redraws)
    print(f"mean coverage {mean:.4f} (s.e. {se:.4f}, min {cov.min():.4f}) over {redraws} re-draws; chosen: "
          f"{ {n: chosen.count(n) for n in sorted(set(chosen))} }")
    assert mean + 1.96 * se >= 1 - alpha
    assert mean >= 1 - alpha - 0.01


@pytest.mark.slow
def test_validity_of_the_baseline_as_selected_over_200_redraws():
    """The baseline's calibration when it is chosen (the region split's weights, C on the bound
    split): mean test coverage over 200 re-drawn splits >= 1 - alpha. With the choice independent
    of the bound split (the fast test above), this is the selected baseline's guarantee."""
    alpha, redraws = 0.05, 200
    trajs = velocity_noise_trajectories(1200, 20, seed=11)
    setting = Setting.mountain_car(None, (-0.51, -0.49), 20, subsets=2)
    cov = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(2000, 2000 + redraws):
            sel = Selection(trajs, setting, ["position"], regions=(2,), searches=["dp"], losses=["el"], alpha=alpha, seed=seed,
                            grid_cells=12, baseline=True)
            cov.append(sel._calibrate_baseline().info["coverage"]["fraction"])
    cov = np.array(cov)
    mean, se = cov.mean(), cov.std(ddof=1) / math.sqrt(redraws)
    print(f"baseline as selected: mean coverage {mean:.4f} (s.e. {se:.4f}, min {cov.min():.4f}) over {redraws} re-draws")
    assert mean + 1.96 * se >= 1 - alpha
    assert mean >= 1 - alpha - 0.01


@pytest.mark.slow  # spawning the workers takes a minute on a loaded 2-core machine
def test_reach_runs_in_worker_processes_give_the_same_choice(trajs, setting):
    from sdcp.cluster import Local

    here = small(trajs, setting, regions=(2,), losses=["el"])
    pool = small(trajs, setting, regions=(2,), losses=["el"], executor=Local(progress=False, jobs=2))
    a, b = here.select(), pool.select()
    assert [e.to_json() for e in a.candidates] == [e.to_json() for e in b.candidates]


@pytest.fixture(scope="module")
def pendulum_file(tmp_path_factory):
    """A pendulum data set from its SYSTEM.json (angle noise growing with the angular speed)."""
    from sdcp.world.shipped import system_path
    from sdcp.system import System

    system = System.load(system_path("pendulum"))
    rng = np.random.default_rng(5)
    x0 = np.stack([rng.uniform(-0.2, 0.2, 600), rng.uniform(-0.3, 0.3, 600)], axis=1)
    sim = system.simulate(x0, 20, lambda x, k: rng.normal(0, 1, (x.shape[0], 1)) * (0.002 + 0.01 * np.abs(x[:, 1:2])))
    path = tmp_path_factory.mktemp("pend") / "p.npz"
    system.trajectories(sim, {"initial": {"theta": [-0.2, 0.2], "theta_dot": [-0.3, 0.3]}}).save(path)
    return path, system_path("pendulum")


def test_cli_any_system_by_its_safe_box_margin(capsys, pendulum_file, tmp_path):
    data, system = pendulum_file
    out = tmp_path / "b.json"
    code, text, err = _cli(capsys, ["calibrate", "--trajectories", str(data), "--select", "reach", "--system", str(system),
                                    "--box", "theta=-0.05,0.05", "--box", "theta_dot=-0.05,0.05", "--over", "theta", "theta_dot",
                                    "--domain", "theta=-0.5,0.5", "--domain", "theta_dot=-1,1", "--metric", "margin",
                                    "--order", "1", "--neuron-slope", "secant", "--regions-range", "2", "3", "--search", "dp",
                                    "--grid-cells", str(GRID), "--select-subsets", "2", "--no-progress", "--out", str(out)])
    assert code == 0, err
    s = json.loads(out.read_text())["selection"]
    assert s["setting"]["metric"] == "margin" and s["setting"]["options"] == {"order": 1, "neuron_slope": "secant"}
    values = [c["value"] for c in s["candidates"] if c["value"] is not None and c["steps_reached"] == 21]
    assert values and s["chosen_value"] == max(values)  # the largest margin to the safe box wins
    # a box outside the data's initial set is one line, nothing written
    code, _, err = _cli(capsys, ["calibrate", "--trajectories", str(data), "--select", "reach", "--system", str(system),
                                 "--box", "theta=0.25,0.3", "--box", "theta_dot=0,0", "--over", "theta", "--no-progress",
                                 "--out", str(tmp_path / "c.json")])
    assert code == 2 and "nothing about the initial set" in err and not (tmp_path / "c.json").exists()


def test_a_search_for_regions_only_skips_the_boxes(trajs, setting):
    sel = small(trajs, setting, searches=["de", "dp"])
    names = [c.name for c in sel.candidates()]
    assert "de-el-M2@position" in names and "de-el-M2@velocity" in names
    assert not any(n.startswith("de-") and "+" in n for n in names) and "dp-el-M2@position+velocity" in names


# ---------------------------------------------------------------- the time-series baseline as a candidate
def test_the_baseline_is_a_candidate_scored_on_the_region_split_and_calibrated_on_the_bound_split(trajs, setting):
    """With baseline=True the time-series bound competes by its reach set: its score uses the
    region split only (weights and C), and when chosen its C comes from the bound split alone with
    the region split's weights - the bound split never enters the choice."""
    from sdcp.conformal.timeseries import time_bound, weights_greedy

    sel = small(trajs, setting, baseline=True)
    choice = sel.select()
    names = [e.candidate.name for e in choice.candidates]
    assert names[-1] == "time-series baseline" and names.count("time-series baseline") == 1
    base = choice.candidates[-1]
    assert base.score is not None and math.isfinite(base.score["value"])
    best_partition = min((e for e in choice.candidates[:-1] if e.score is not None), key=lambda e: e.key)
    assert choice.chosen is (base if base.key < best_partition.key else best_partition)
    # the baseline calibrated by hand on the bound split
    choice.chosen = base
    b = sel.calibrate(choice)
    level = sel._any_calibration.level
    weights = weights_greedy(sel._any_calibration.part("region").errors, level).weights
    eta, _ = time_bound(sel._any_calibration.part("bound").errors, weights, level, warn=False)
    assert b.kind == "time" and np.array_equal(b.eta, eta)
    assert b.info["selection"]["chosen"] == "time-series baseline" and b.info["selection"]["baseline"]
    assert "coverage" in b.info
    # the bound split never enters the choice: errors scaled there leave every score as it was
    import dataclasses

    bound = sel.splits.bound
    est = trajs.estimates.copy()
    est[bound] = trajs.states[bound][..., 0] + 5 * (est[bound] - trajs.states[bound][..., 0])
    c2 = small(dataclasses.replace(trajs, estimates=est), setting, baseline=True).select()
    assert [e.score for e in c2.candidates] == [e.score for e in choice.candidates]


def test_without_baseline_no_time_candidate_and_reproduce_rows_stay_partitions(selected):
    sel, choice = selected
    assert all(e.candidate.search != "time" for e in choice.candidates)
