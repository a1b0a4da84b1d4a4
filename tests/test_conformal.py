"""Unit tests of sdcp.conformal: quantile, regions, losses, searches, baselines, bounds, coverage, CLI."""

from __future__ import annotations

import itertools
import json
import math
import warnings
from fractions import Fraction

import numpy as np
import pytest

from sdcp.cli import main as cli_main
from sdcp.conformal import (
    Bounds,
    Calibration,
    InfiniteBoundWarning,
    RegionProblem,
    calibrate,
    clopper_pearson,
    conformal_quantile,
    conformal_rank,
    coverage,
    direct_loss,
    from_arrays,
    make_objective,
    make_splits,
    region_index,
    region_scores,
    regional_bound,
    required_samples,
    run_search,
    union_bound,
    validate_edges,
    weights_greedy,
    weights_milp,
)
from sdcp.conformal.search import search_brute_force
from sdcp.conformal.synthetic import make_trajectories
from sdcp.conformal.timeseries import weight_floor, weights_objective
from sdcp.errors import InputError


@pytest.fixture(scope="module")
def traj():
    return make_trajectories(1200, 60, seed=7)


@pytest.fixture(scope="module")
def cal(traj):
    return Calibration(traj, alpha=0.05, seed=3)


# ---------------------------------------------------------------- scalar quantile
def test_rank_is_exact_and_matches_definition():
    assert conformal_rank(19, Fraction(1, 20)) == 19  # 20 * 0.95 = 19 exactly: no rounding up
    assert conformal_rank(18, Fraction(1, 20)) == 19
    assert required_samples(0.05) == 19
    assert required_samples(0.05 / 7) == 139
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 300))
        a = float(rng.choice([0.01, 0.05, 0.1, 0.2, 0.37]))
        s = rng.random(n)
        k = math.ceil((n + 1) * (1 - Fraction(str(a))))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InfiniteBoundWarning)
            q = conformal_quantile(s, a)
        assert q == (np.sort(s)[k - 1] if k <= n else math.inf)


def test_quantile_infinite_with_warning_naming_the_count():
    with pytest.warns(InfiniteBoundWarning, match="needs at least 19 scores, got 18"):
        assert conformal_quantile(np.arange(18.0), 0.05) == math.inf
    assert conformal_quantile(np.arange(19.0), 0.05) == 18.0


@pytest.mark.parametrize("alpha", [0.0, 1.0, -0.1, 1.5, float("nan"), "x"])
def test_alpha_outside_unit_interval_is_an_input_error(alpha, traj):
    with pytest.raises(InputError, match="alpha"):
        conformal_quantile(np.ones(5), alpha)
    with pytest.raises(InputError, match="alpha"):
        calibrate(traj, "state", alpha=alpha)


def test_coverage_guarantee_of_the_scalar_quantile_by_simulation():
    rng = np.random.default_rng(1)
    n, a, hits = 40, 0.1, 0
    for _ in range(4000):
        s = rng.exponential(size=n + 1)
        hits += s[-1] <= conformal_quantile(s[:-1], a)
    # E[coverage] = k/(n+1) = 37/41 = 0.902; 4000 draws: sd 0.005
    assert abs(hits / 4000 - 37 / 41) < 0.02


# ---------------------------------------------------------------- regions
def test_edge_rule():
    edges = np.array([-1.2, -0.5, 0.1, 0.6])
    p = np.array([-1.2, -1.0, -0.5, np.nextafter(-0.5, 1), 0.1, 0.35, 0.6, -1.3, 0.7])
    assert region_index(p, edges).tolist() == [0, 0, 0, 1, 1, 2, 2, -1, -1]


@pytest.mark.parametrize("edges", [[-1.2, -0.5, -0.5, 0.6], [-1.2, 0.0, -0.3, 0.6], [0.3], [-1.2, np.nan, 0.6]])
def test_edges_not_increasing_is_an_input_error(edges):
    with pytest.raises(InputError, match="edges"):
        validate_edges(edges)
    with pytest.raises(InputError, match="edges"):
        Bounds("region", np.ones(max(len(edges) - 1, 1)), 0.05, np.array(edges))


def test_region_scores_and_unvisited_modes():
    pos = np.array([[-1.0, -0.9, 0.2, np.nan], [-1.0, -1.1, -1.15, -1.0]])
    err = np.array([[0.1, 0.3, 0.2, np.nan], [0.05, 0.04, 0.02, 0.01]])
    s = from_arrays(pos, err)
    scores, visited = region_scores(s, np.array([-1.2, -0.5, 0.6]))
    assert scores.tolist() == [[0.3, 0.2], [0.05, 0.0]]
    assert visited.tolist() == [[True, True], [True, False]]
    # alpha = 0.5, M = 1 region of 2 scores: k = ceil(3 * 0.5) = 2
    assert regional_bound(s, np.array([-1.2, 0.6]), 0.5).tolist() == [0.3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InfiniteBoundWarning)
        # M = 2 at 0.5: level 0.25, k = ceil(3 * 0.75) = 3 > 2: infinite either way
        assert np.isinf(regional_bound(s, np.array([-1.2, -0.5, 0.6]), 0.5)).all()
        # omit: region 2 has one visitor; level 0.9/2 = 0.45 -> k = ceil(2 * 0.55) = 2 > 1
        eta = regional_bound(s, np.array([-1.2, -0.5, 0.6]), 0.9, unvisited="omit")
    assert eta[0] == 0.3 and np.isinf(eta[1])


def test_bad_trajectory_arrays_are_input_errors():
    pos = np.zeros((3, 4))
    err = np.full((3, 4), 0.01)
    bad = err.copy()
    bad[1, 2] = np.nan
    with pytest.raises(InputError, match="NaN.*trajectory 1, step 2"):
        from_arrays(pos, bad, np.array([3, 3, 3]))
    with pytest.raises(InputError, match="length 0"):
        from_arrays(pos, err, np.array([3, 0, 3]))
    with pytest.raises(InputError, match="negative"):
        from_arrays(pos, -err)
    with pytest.raises(InputError, match="N = 0"):
        from_arrays(np.zeros((0, 4)), np.zeros((0, 4)))


def test_length_zero_trajectory_in_a_trajectory_set_is_an_input_error(traj):
    from sdcp.data import TrajectorySet

    sub = traj.subset(np.arange(50))
    states, est, ctl, lengths = sub.states.copy(), sub.estimates.copy(), sub.controls.copy(), sub.lengths.copy()
    states[4, 1:], est[4, 1:], ctl[4, :], lengths[4] = np.nan, np.nan, np.nan, 0
    with pytest.raises(InputError, match="trajectory 4 has length 0"):
        calibrate(TrajectorySet(states, est, ctl, lengths), "uniform", regions=1)


# ---------------------------------------------------------------- losses and the precomputed table
@pytest.mark.parametrize("unvisited", ["zero", "omit"])
@pytest.mark.parametrize("loss", ["el", "el-code", "etdl"])
def test_table_loss_equals_direct_loss(traj, loss, unvisited):
    s = Calibration(traj, seed=0).part("region")
    grid = np.linspace(-1.2, 0.6, 31)
    prob = RegionProblem.build(s, grid, unvisited)
    rng = np.random.default_rng(5)
    for m in (1, 2, 3, 5):
        obj = make_objective(prob, loss, m, 0.05)
        for _ in range(5):
            idx = np.concatenate([[0], np.sort(rng.choice(np.arange(1, 30), m - 1, replace=False)), [30]])
            want = direct_loss(s, grid[idx], loss, [Fraction(1, 20) / m] * m, unvisited=unvisited)
            got = float(obj.loss(idx))
            assert got == pytest.approx(want, rel=1e-12) or (math.isinf(got) and math.isinf(want))


def test_loss_formulas_by_hand():
    # 2 trajectories, 3 steps each, one region: n = 6 steps, eta = the max (alpha = 0.5, k = 2 of 2)
    pos = np.full((2, 3), -0.5)
    err = np.array([[0.1, 0.2, 0.3], [0.0, 0.5, 0.1]])
    s = from_arrays(pos, err)
    edges = np.array([-1.2, 0.6])
    lv = [Fraction(1, 2)]
    assert direct_loss(s, edges, "el", lv) == pytest.approx(1.0 * 6 * 0.5)  # w = 1, 6 steps x eta
    assert direct_loss(s, edges, "el-code", lv) == pytest.approx(1.0 * 0.5)
    assert direct_loss(s, edges, "etdl", lv) == pytest.approx(0.5 * 2 * (1 + 0.9 + 0.81))
    assert direct_loss(s, edges, "etdl", lv, decay=0.5) == pytest.approx(0.5 * 2 * (1 + 0.5 + 0.25))


# ---------------------------------------------------------------- searches
@pytest.mark.parametrize("unvisited", ["zero", "omit"])
@pytest.mark.parametrize("loss", ["el", "el-code", "etdl"])
def test_dp_equals_brute_force_on_small_grids(traj, loss, unvisited):
    s = Calibration(traj, seed=1).part("region")
    prob = RegionProblem.build(s, np.linspace(-1.2, 0.6, 13), unvisited)
    for m in (1, 2, 3, 4, 5):
        obj = make_objective(prob, loss, m, 0.05)
        dp, bf = run_search("dp", obj), search_brute_force(obj)
        assert dp.loss == pytest.approx(bf.loss, rel=1e-12)
        assert float(obj.loss(dp.idx)) == dp.loss


def test_dp_with_alpha_split_equals_brute_force_and_beats_bonferroni(traj):
    s = Calibration(traj, seed=2).part("region")
    prob = RegionProblem.build(s, np.linspace(-1.2, 0.6, 11))
    for m in (2, 3):
        split = make_objective(prob, "etdl", m, 0.05, split_units=3)
        bonf = make_objective(prob, "etdl", m, 0.05)
        dp, bf = run_search("dp", split), search_brute_force(split)
        assert dp.loss == pytest.approx(bf.loss, rel=1e-12)
        assert sum(dp.levels) == Fraction(1, 20)
        assert dp.loss <= run_search("dp", bonf).loss + 1e-12
        # the knapsack's split beats every other split of the units for these edges
        for units in itertools.product(range(1, 3 * m), repeat=m):
            if sum(units) == 3 * m:
                c3 = split.cost3()
                total = sum(c3[q, dp.idx[i], dp.idx[i + 1]] for i, q in enumerate(units))
                assert dp.loss <= total + 1e-12


@pytest.mark.parametrize("loss", ["el", "etdl"])
def test_dp_is_at_most_every_other_search(cal, loss):
    for m in (2, 4, 6):
        obj = make_objective(cal.problem, loss, m, 0.05)
        dp = run_search("dp", obj)
        for name in ("ga", "sa", "de", "uniform"):
            other = run_search(name, obj, seed=11)
            assert dp.loss <= other.loss + 1e-12 * abs(other.loss), name
            assert np.all(np.diff(other.idx) > 0) and other.idx[0] == 0 and other.idx[-1] == cal.problem.cells


def test_searches_are_seeded(cal):
    obj = make_objective(cal.problem, "etdl", 5, 0.05)
    for name in ("ga", "sa", "de"):
        a, b = run_search(name, obj, seed=4), run_search(name, obj, seed=4)
        assert a.idx.tolist() == b.idx.tolist() and a.evaluations == b.evaluations


@pytest.mark.parametrize("search, options, match", [
    ("ga", {"bogus": 1}, "no setting 'bogus'"),
    ("sa", {"cooling": "fast"}, "must be a float"),
    ("sa", {"cooling": 1.5}, "0 < cooling < 1"),
    ("ga", {"population": 1}, "population > elite"),
    ("de", {"maxiter": 0}, "maxiter >= 1"),
    ("de", {"updating": "lazy"}, "immediate"),
    ("dp", {"maxiter": 3}, "no setting"),
])
def test_bad_search_settings_are_input_errors(cal, search, options, match):
    with pytest.raises(InputError, match=match):
        cal.state(search, "etdl", 3, search_options=options)


def test_sa_paper_variant_only_improves(cal):
    obj = make_objective(cal.problem, "el", 4, 0.05)
    res = run_search("sa", obj, seed=1, acceptance="improvements", cooling=0.9, proposals_per_level=10, move_scale=0.5)
    assert res.settings["acceptance"] == "improvements"
    assert res.loss <= run_search("uniform", obj).loss  # it starts there and never accepts worse


def test_ga_and_sa_find_the_optimum_on_a_moderate_grid(cal):
    # Real optimisers: on the 90-cell grid they should reach the DP optimum within 1 %.
    for m in (3, 5):
        obj = make_objective(cal.problem, "etdl", m, 0.05)
        best = run_search("dp", obj).loss
        for name in ("ga", "sa"):
            assert run_search(name, obj, seed=0).loss <= 1.01 * best, name


# ---------------------------------------------------------------- calibration and bounds
def test_splits_paper_proportions_disjoint_and_seeded():
    sp = make_splits(4000, seed=5)
    assert sp.sizes() == {"region": 500, "bound": 1500, "test": 2000, "weights": 100, "time_bound": 1900}
    assert len(set(sp.test) | set(sp.region) | set(sp.bound)) == 4000
    assert not set(sp.weights) & set(sp.time_bound) and not set(sp.time_calibration) & set(sp.test)
    assert make_splits(4000, seed=5).test.tolist() == sp.test.tolist()
    assert make_splits(4000, seed=6).test.tolist() != sp.test.tolist()
    with pytest.raises(InputError, match="exceeds"):
        make_splits(100, n_test=50, n_region=30, n_bound=30)


def test_state_bound_uses_the_bound_split(cal):
    b = cal.state("dp", "etdl", 3)
    assert b.info["splits"]["bound"] == cal.splits.bound.size
    want = regional_bound(cal.part("bound"), b.edges, 0.05)
    assert b.eta.tolist() == want.tolist()
    assert b.info["region_alpha"] == pytest.approx([0.05 / 3] * 3)
    assert 0.9 < b.info["coverage"]["fraction"] <= 1


def test_optimized_alpha_split_sums_to_alpha(cal):
    b = cal.state("dp", "etdl", 3, alpha_split="optimized", split_units=4)
    assert sum(b.info["region_alpha"]) == pytest.approx(0.05)
    assert b.info["loss"] <= cal.state("dp", "etdl", 3).info["loss"] + 1e-12


def test_m_too_large_for_the_data_is_an_input_error(traj):
    small = Calibration(traj, seed=0, n_test=600, n_region=100, n_bound=500)
    with pytest.raises(InputError, match=r"M = 7 regions .* need at least 139 trajectories"):
        small.state("dp", "etdl", 7)
    with pytest.raises(InputError, match="exceeds the 10 cells"):
        Calibration(traj, seed=0, grid_cells=10).state("dp", "etdl", 11)


def test_bounds_json_round_trip_and_engine_format(cal, tmp_path):
    b = cal.state("ga", "el", 4)
    path = tmp_path / "b.json"
    b.save(path)
    obj = json.loads(path.read_text())
    assert obj["kind"] == "region" and obj["variable"] == "position" and obj["alpha"] == 0.05
    assert obj["edges"][0] == -1.2 and obj["edges"][-1] == 0.6 and len(obj["eta"]) == 4
    assert obj["loss_name"] == "el" and obj["search"] == "ga" and "search_settings" in obj and "splits" in obj
    back = Bounds.load(path)
    assert back.eta.tolist() == b.eta.tolist() and back.edges.tolist() == b.edges.tolist()
    t = cal.time()
    t.save(tmp_path / "t.json")
    obj = json.loads((tmp_path / "t.json").read_text())
    assert obj["kind"] == "time" and len(obj["eta"]) == cal.samples.horizon + 1
    lb = pytest.importorskip("sdcp.verify.lower_bound")
    assert lb.load_bound(str(path)).eta.tolist() == b.eta.tolist()
    assert lb.load_bound(str(tmp_path / "t.json"), steps=60).kind == "time"


def test_infinite_bound_is_refused_with_the_count_needed(traj, tmp_path):
    c = Calibration(traj, seed=0)  # 600 calibration trajectories; union needs 61/0.05 - 1 = 1219
    with pytest.raises(InputError, match="infinite.*needs at least 1219"):
        c.union()
    b = c.union(allow_infinite=True)
    # no bound is no coverage (issue 29): an infinite bound covers no test trajectory, never all of them
    cov = b.info["coverage"]
    assert np.isinf(b.eta).all() and cov["fraction"] == 0.0 and cov["no_bound"] == cov["n_test"]
    with pytest.raises(InputError, match="not written"):
        b.save(tmp_path / "u.json")
    assert not (tmp_path / "u.json").exists()


def test_union_bound_per_step_levels():
    tr = make_trajectories(2500, 20, seed=3)
    c = Calibration(tr, seed=0)
    b = c.union()
    cal = c.samples.subset(c.splits.time_calibration)
    t = 7
    assert b.eta[t] == conformal_quantile(cal.errors[:, t], Fraction(1, 20) / 21)
    with pytest.warns(InfiniteBoundWarning, match="needs at least"):
        union_bound(cal.subset(np.arange(100)), 0.05)


# ---------------------------------------------------------------- Cleaveland baseline
def test_greedy_within_one_percent_of_milp(cal):
    first = cal.samples.subset(cal.splits.time_calibration).errors
    for n in (30, 60, 100):
        for offset in (0, 150):
            r = first[offset:offset + n]
            g = weights_greedy(r, 0.05)
            m = weights_milp(r, 0.05, time_limit=30)
            assert m.info["optimal"], m.info
            assert g.quantile <= 1.01 * m.quantile
            assert m.quantile <= g.quantile * (1 + 1e-9)
            assert g.weights.sum() == pytest.approx(1) and (g.weights > 0).all()


def test_milp_equals_enumeration_on_tiny_data():
    rng = np.random.default_rng(2)
    r = rng.exponential(size=(12, 6)) * rng.uniform(0.5, 3, 6)
    r[:, 5] = 0.0  # a step no trajectory reaches
    r[:, :5][rng.random((12, 5)) < 0.3] = 0.0  # and steps some trajectories do not have
    alpha = 0.25  # k = ceil(13 * 0.75) = 10 kept, 2 dropped
    best = math.inf
    for drop in itertools.combinations(range(12), 2):
        kept = np.setdiff1d(np.arange(12), drop)
        a = 1 / np.maximum(r[kept].max(axis=0), weight_floor(r))
        best = min(best, weights_objective(r, a / a.sum(), alpha))
    milp = weights_milp(r, alpha)
    assert milp.info["optimal"] and milp.quantile == pytest.approx(best, rel=1e-7)
    assert np.isfinite(milp.weights).all() and (milp.weights > 0).all()
    assert weights_greedy(r, alpha).quantile >= best * (1 - 1e-12)


def test_time_bound_is_c_over_weights(cal):
    b = cal.time()
    a = np.asarray(b.info["weights"])
    assert b.eta == pytest.approx(b.info["C"] / a)
    scores = (cal.part("time_bound").errors * a).max(axis=1)
    assert b.info["C"] == conformal_quantile(scores, 0.05)


# ---------------------------------------------------------------- coverage
def test_clopper_pearson_matches_scipy():
    from scipy.stats import binomtest

    for k, n in ((0, 10), (10, 10), (1900, 2000), (37, 41)):
        ci = binomtest(k, n).proportion_ci(0.95, method="exact")
        assert clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_coverage_counts_by_hand():
    pos = np.array([[-1.0, 0.0, 0.5], [-1.0, -1.0, -1.0], [0.2, 0.3, np.nan]])
    err = np.array([[0.1, 0.3, 0.1], [0.2, 0.0, 0.1], [0.01, 0.02, np.nan]])
    s = from_arrays(pos, err)
    b = Bounds("region", np.array([0.15, 0.25]), 0.05, np.array([-1.2, -0.5, 0.6]))
    rep = coverage(b, s)
    assert rep.per_trajectory.tolist() == [False, False, True]
    assert rep.violation_rate.tolist() == pytest.approx([1 / 3, 1 / 3])
    assert rep.visit_count.tolist() == [2, 2]
    tb = Bounds("time", np.array([0.15, 0.3, 0.1]), 0.05)
    assert coverage(tb, s).per_trajectory.tolist() == [True, False, True]
    with pytest.raises(InputError, match="steps 0..1"):
        coverage(Bounds("time", np.array([1.0, 1.0]), 0.05), s)


# ---------------------------------------------------------------- CLI
def test_cli_calibrate_coverage_plot(traj, tmp_path, capsys):
    f = tmp_path / "traj.npz"
    traj.save(f)
    out = tmp_path / "b.json"
    assert cli_main(["calibrate", "--trajectories", str(f), "--method", "state", "--search", "sa", "--loss", "el",
                     "--regions", "3", "--seed", "2", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["search_settings"]["acceptance"] == "metropolis"
    tout = tmp_path / "t.json"
    assert cli_main(["calibrate", "--trajectories", str(f), "--method", "time", "--milp-time-limit", "10", "--out", str(tout)]) == 0
    assert "MILP" in capsys.readouterr().out
    cli_main(["coverage", "--bounds", str(out), "--trajectories", str(f)])
    assert "coverage" in capsys.readouterr().out
    png = tmp_path / "fig.png"
    assert cli_main(["plot-bounds", "--trajectories", str(f), "--bounds", str(out), "--bounds", str(tout), "--index", "3", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bad_input_is_one_line_exit_2(traj, tmp_path, capsys):
    f = tmp_path / "traj.npz"
    traj.save(f)
    assert cli_main(["calibrate", "--trajectories", str(f), "--alpha", "1.5", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "alpha" in err[0]
    assert cli_main(["calibrate", "--trajectories", str(f), "--method", "union", "--out", str(tmp_path / "u.json")]) == 2
    assert "needs at least" in capsys.readouterr().err
    assert not (tmp_path / "u.json").exists()
