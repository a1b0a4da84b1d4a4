"""Partitions over several state variables: any-dimension trajectory files, CSV import, box
tilings, guillotine searches (DP exact against brute force and against 1-D partitions), partition
BOUNDS.json, the CLI, and validity by simulation (quick here; 200 re-draws marked slow)."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.conformal import Bounds, Calibration, coverage
from sdcp.conformal.boxes import StateSamples, box_index, partition_bound, quantity_scales, validate_partition
from sdcp.conformal.guillotine import (PartitionProblem, decode, make_partition_objective, search_brute_force, search_dp,
                                       search_ga, search_sa, search_uniform)
from sdcp.conformal.partition import PartitionCalibration
from sdcp.conformal.problem import RegionProblem, make_objective
from sdcp.conformal.quantile import conformal_quantile
from sdcp.conformal.samples import as_samples
from sdcp.conformal.search import search_dp as interval_dp
from sdcp.conformal.synthetic import make_trajectories
from sdcp.conformal.validity import simulate_partition_validity
from sdcp.data import TrajectorySet, load
from sdcp.errors import InputError
from sdcp.measured import parse
from sdcp.verify.lower_bound import load_bound

ALPHA = Fraction(1, 20)
PV = ["position", "velocity"]


@pytest.fixture(scope="module")
def blurred():
    """Synthetic data whose error depends on position and on velocity."""
    return make_trajectories(1200, 60, 11, motion_blur=0.02)


def two_quantities(n: int, seed: int) -> TrajectorySet:
    """Mountain-car-like states with two estimates: of the position and of position + 10 velocity."""
    base = make_trajectories(n, 45, seed, motion_blur=0.02)
    rng = np.random.default_rng(seed + 1)
    valid = base.valid
    second = base.states[:, :, 0] + 10 * base.states[:, :, 1] + rng.normal(0, 0.01, valid.shape) * (1 + 3 * (base.states[:, :, 1] < 0))
    est = np.stack([base.estimates, np.where(valid, second, np.nan)], axis=2)
    meta = {"variables": PV, "measured": [{"name": "y", "expr": "position"}, {"name": "z", "expr": "position + 10*velocity"}],
            "domains": {"position": [-1.2, 0.6], "velocity": [-0.07, 0.07]}}
    return TrajectorySet(base.states, est, base.controls, base.lengths, meta)


def cli(*argv: str, capsys) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


# ---------------------------------------------------------------- trajectory files of any dimension
def test_mountain_car_files_read_unchanged(tmp_path):
    t = make_trajectories(20, 30, 0)
    t.save(tmp_path / "t.npz")
    back = load(tmp_path / "t.npz")
    assert back.variables == ("position", "velocity") and back.measured == ({"name": "y", "expr": "position"},)
    np.testing.assert_array_equal(back.errors, np.abs(t.estimates - t.states[:, :, 0]))
    assert back.quantity_errors.shape == (20, 31, 1)
    assert back.domain("velocity") == (-0.07, 0.07)


def test_any_dimension_file_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(5, 4, 3))
    est = np.stack([states[:, :, 0] + 0.1, 2 * states[:, :, 1] - states[:, :, 2] - 0.2], axis=2)
    meta = {"variables": ["a", "b", "c"], "measured": [{"name": "ya", "expr": "a"}, {"name": "yd", "expr": "2*b - c"}]}
    TrajectorySet(states, est, np.zeros((5, 3, 0)), np.full(5, 3), meta).save(tmp_path / "t.npz")
    t = load(tmp_path / "t.npz")
    np.testing.assert_allclose(t.quantity_errors[:, :, 0], 0.1, rtol=1e-12)
    np.testing.assert_allclose(t.quantity_errors[:, :, 1], 0.2, rtol=1e-9)
    with pytest.raises(InputError, match="no state variable 'speed'"):
        t.state("speed")
    with pytest.raises(InputError, match="2 quantities"):
        t.errors


@pytest.mark.parametrize("text, coef, const", [
    ("a", (1, 0), 0), ("a - b", (1, -1), 0), ("0.5*a + b*2 + 1", (0.5, 2, ), 1), ("-a + -3", (-1, 0), -3), ("1e-1 * b", (0, 0.1), 0),
])
def test_linear_expressions(text, coef, const):
    f = parse(text, ["a", "b"])
    assert f.coef == tuple(float(c) for c in (coef + (0,) * (2 - len(coef)))) and f.const == const


@pytest.mark.parametrize("text, message", [
    ("a*b", "number"), ("sin(a)", "unexpected"), ("a +", "ends without"), ("c", "unknown state variable 'c'"), ("a b", "expected \\+ or -"), ("", "non-empty"),
])
def test_expressions_outside_the_language_are_refused(text, message):
    with pytest.raises(InputError, match=message):
        parse(text, ["a", "b"])


def test_import_trajectories_from_csv(tmp_path, capsys):
    rows = ["run,t,x,v,y,u"] + [f"A,{t},{0.1 * t},{0.01},{0.1 * t + 0.001},{0.5}" for t in range(4)] + \
           [f"B,{t},{-0.1 * t},{-0.02},{-0.1 * t},{''if t == 2 else -0.5}" for t in (2, 0, 1)]
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    rc, out, err = cli("import-trajectories", "--csv", str(tmp_path / "log.csv"), "--states", "x", "v", "--estimates", "y=x",
                       "--controls", "u", "--id-column", "run", "--step-column", "t", "--domain", "x=-1,1", "--out", str(tmp_path / "t.npz"), capsys=capsys)
    assert rc == 0 and err == "", err
    t = load(tmp_path / "t.npz")
    assert t.variables == ("x", "v") and t.lengths.tolist() == [3, 2] and t.horizon == 3
    np.testing.assert_allclose(t.errors[0], 0.001, rtol=1e-9)
    assert t.controls.shape == (2, 3, 1) and np.isnan(t.controls[1, 2, 0]) and t.controls[1, 1, 0] == -0.5
    assert t.domain("x") == (-1.0, 1.0) and t.domain("v") is None


@pytest.mark.parametrize("rows, message", [
    (["trajectory,step,x,y", "a,0,1,1", "a,2,1,1"], "misses step 1"),
    (["trajectory,step,x,y", "a,0,1,1", "a,0,1,1"], "repeats step 0"),
    (["trajectory,step,x,y", "a,0,1,nan"], "not a finite number"),
    (["trajectory,step,x,yy", "a,0,1,1"], "unknown column 'y'"),
    (["trajectory,step,x,y", "a,-1,1,1"], "non-negative integer"),
])
def test_bad_csv_is_one_line_and_writes_nothing(tmp_path, capsys, rows, message):
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    rc, out, err = cli("import-trajectories", "--csv", str(tmp_path / "log.csv"), "--states", "x", "--estimates", "y=x",
                       "--out", str(tmp_path / "t.npz"), capsys=capsys)
    assert rc == 2 and err.startswith("sdcp: error: ") and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "t.npz").exists()


# ---------------------------------------------------------------- boxes
def test_tiling_is_checked_exactly():
    dom = [[0, 1], [0, 1]]
    ok = [[[0, 0.5], [0, 1]], [[0.5, 1], [0, 0.3]], [[0.5, 1], [0.3, 1]]]
    validate_partition(dom, ok, 2)
    with pytest.raises(InputError, match="overlap"):
        validate_partition(dom, ok[:2] + [[[0.5, 1], [0.29999999999999993, 1]]], 2)
    with pytest.raises(InputError, match="gap"):
        validate_partition(dom, ok[:2] + [[[0.5, 1], [0.30000000000000004, 1]]], 2)
    with pytest.raises(InputError, match="leaves the domain"):
        validate_partition(dom, ok[:2] + [[[0.5, 1.5], [0.3, 1]]], 2)


def test_membership_is_open_below_closed_above_and_closed_at_the_domain_edge():
    dom = np.array([[0.0, 1.0], [0.0, 1.0]])
    boxes = np.array([[[0, 0.5], [0, 1]], [[0.5, 1], [0, 1]]], dtype=float)
    pts = np.array([[0.0, 0.0], [0.5, 0.2], [np.nextafter(0.5, 1), 0.2], [1.0, 1.0], [1.0, 1.1], [-1e-300, 0.5]])
    assert box_index(pts, boxes, dom).tolist() == [0, 0, 1, 1, -1, -1]


# ---------------------------------------------------------------- searches
def small_problem(seed: int, cells: tuple[int, int], levels, n: int = 300) -> tuple[PartitionProblem, StateSamples]:
    s = StateSamples.of(make_trajectories(n, 40, seed, motion_blur=0.02), PV)
    grids = [np.linspace(-1.2, 0.6, cells[0] + 1), np.linspace(-0.07, 0.07, cells[1] + 1)]
    return PartitionProblem.build(s, quantity_scales(s), grids, levels), s


@pytest.mark.parametrize("seed, cells, loss", [(0, (3, 3), "etdl"), (1, (2, 4), "el"), (2, (4, 2), "el-code")])
def test_dp_equals_brute_force_over_every_tiling(seed, cells, loss):
    """With at most 4 boxes every rectangle tiling is guillotine, so brute force over all tilings is the truth."""
    prob, _ = small_problem(seed, cells, [ALPHA / m for m in (1, 2, 3, 4)])
    for m in (1, 2, 3, 4):
        obj = make_partition_objective(prob, loss, m, ALPHA)
        assert search_dp(obj).loss == pytest.approx(search_brute_force(obj).loss, rel=1e-12)


def test_table_costs_equal_the_definition(blurred):
    cal = PartitionCalibration(blurred, PV, regions=(5,), grid_cells=10)
    res = search_dp(make_partition_objective(cal.problem, "etdl", 5, ALPHA))
    reg = cal._region
    where = np.where(reg.valid, box_index(reg.coords, res.boxes, cal.domain), -1)
    t = np.broadcast_to(np.arange(reg.valid.shape[1]), reg.valid.shape)
    total, n = 0.0, reg.valid.sum()
    for b in range(5):
        here = where == b
        eta = conformal_quantile(np.where(here, reg.errors[:, :, 0], 0).max(axis=1), ALPHA / 5)
        total += here.sum() * (0.9 ** t[here]).sum() / n * eta
    assert res.loss == pytest.approx(total, rel=1e-12)


def test_one_variable_is_the_interval_dp(blurred):
    grid = np.linspace(-1.2, 0.6, 41)
    s = StateSamples.of(blurred, ["position"])
    prob = PartitionProblem.build(s, np.ones(1), [grid], [ALPHA / 5])
    boxes = search_dp(make_partition_objective(prob, "etdl", 5, ALPHA))
    edges = interval_dp(make_objective(RegionProblem.build(as_samples(blurred), grid), "etdl", 5, ALPHA))
    assert boxes.loss == pytest.approx(edges.loss, rel=1e-12)
    np.testing.assert_array_equal(np.unique(boxes.boxes), edges.edges)


def test_two_dimensional_optimum_is_never_worse_than_either_axis_alone(blurred):
    cells = 12
    cal = PartitionCalibration(blurred, PV, regions=range(2, 8), grid_cells=cells)
    axis = {v: PartitionCalibration(blurred, [v], regions=range(2, 8), grid_cells=cells) for v in PV}
    strictly = 0
    for m in range(2, 8):
        both = search_dp(make_partition_objective(cal.problem, "etdl", m, ALPHA)).loss
        alone = min(search_dp(make_partition_objective(a.problem, "etdl", m, ALPHA)).loss for a in axis.values())
        assert both <= alone * (1 + 1e-12)
        strictly += both < alone * (1 - 1e-6)
    assert strictly >= 2  # the error depends on velocity too, so boxes pay off


def test_ga_sa_uniform_are_seeded_and_never_beat_the_dp(blurred):
    cal = PartitionCalibration(blurred, PV, regions=(6,), grid_cells=10)
    obj = make_partition_objective(cal.problem, "etdl", 6, ALPHA)
    best = search_dp(obj).loss
    for search in (search_ga, search_sa):
        a, b = search(obj, 3), search(obj, 3)
        assert a.loss == b.loss and a.grid_boxes == b.grid_boxes
        assert best <= a.loss * (1 + 1e-12) and a.loss < 1.5 * best
    uni = search_uniform(obj)
    assert best <= uni.loss and sorted(uni.settings["shape"]) in ([1, 6], [2, 3])


def test_dp_with_at_most_m_boxes(blurred):
    cal = PartitionCalibration(blurred, PV, regions=(6,), grid_cells=6)
    obj = make_partition_objective(cal.problem, "el", 6, ALPHA)
    exact, at_most = search_dp(obj), search_dp(obj, leaves="at_most")
    assert at_most.loss == min(exact.settings["loss_by_boxes"]) <= exact.loss
    assert len(at_most.grid_boxes) == at_most.settings["boxes"] == 1 + int(np.argmin(exact.settings["loss_by_boxes"]))
    b = cal.state("dp", "el", 6, search_options={"leaves": "at_most"})
    assert b.regions == len(at_most.grid_boxes) and b.info["region_alpha"] == [0.05 / 6] * b.regions


def test_cut_tree_genes_decode_to_tilings():
    rng = np.random.default_rng(0)
    for _ in range(200):
        boxes = decode(rng.random((6, 4)), (4, 3))
        coords = np.array([[[l, l + w] for l, w in zip(*b)] for b in boxes], dtype=float)
        validate_partition([[0, 4], [0, 3]], coords, 2)
        assert len(boxes) == 7


# ---------------------------------------------------------------- bounds
def test_partition_bounds_round_trip_and_unvisited_boxes_have_no_bound(blurred, tmp_path):
    cal = PartitionCalibration(blurred, PV, regions=(4,), grid_cells=12)
    s = StateSamples.of(blurred, PV).subset(cal.splits.bound)
    # these runs start at p >= -0.55 and never move left of it
    boxes = np.array([[[-1.2, -0.6], [-0.07, 0.07]], [[-0.6, 0.6], [-0.07, 0.0]], [[-0.6, 0.6], [0.0, 0.07]]])
    eta, visits = partition_bound(s, boxes, cal.domain, [ALPHA / 3] * 3, np.ones(1))
    assert visits[0] == 0 and np.isinf(eta[0, 0]) and np.isfinite(eta[1:]).all()
    bound = Bounds("partition", eta, 0.05, variables=tuple(PV), domain=cal.domain, boxes=boxes, info={"visits": visits})
    bound.save(tmp_path / "b.json")
    raw = json.loads((tmp_path / "b.json").read_text())
    assert raw["kind"] == "partition" and raw["eta"][0] is None and raw["visits"][0] == 0
    back = Bounds.load(tmp_path / "b.json")
    np.testing.assert_array_equal(back.eta, eta)
    np.testing.assert_array_equal(back.boxes, boxes)
    assert coverage(back, blurred).n == blurred.n
    # The closed loop takes (position, velocity) partitions; the adversarial search needs a bound in every box.
    with pytest.raises(InputError, match="needs a bound in every region"):
        load_bound(raw)
    assert load_bound(raw, unbounded_regions=True).kind == "partition"


def test_two_quantities_get_one_bound_each_per_box(tmp_path):
    t = two_quantities(1600, 5)
    cal = PartitionCalibration(t, PV, regions=(3,), grid_cells=8)
    b = cal.state("dp", "etdl", 3)
    assert b.eta.shape == (3, 2) and b.measured == ("y", "z")
    np.testing.assert_allclose(b.eta[:, 1] / b.eta[:, 0], cal.scales[1] / cal.scales[0], rtol=1e-12)
    b.save(tmp_path / "b.json")
    raw = json.loads((tmp_path / "b.json").read_text())
    assert len(raw["eta"]) == 3 and len(raw["eta"][0]) == 2 and raw["measured"] == ["y", "z"]
    assert coverage(Bounds.load(tmp_path / "b.json"), t).n == t.n


# ---------------------------------------------------------------- command line
def test_calibrate_over_two_variables_and_coverage(blurred, tmp_path, capsys):
    blurred.save(tmp_path / "t.npz")
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--over", "position", "velocity", "--regions", "4",
                       "--search", "dp", "--loss", "el", "--grid-cells", "10", "--out", str(tmp_path / "b.json"), capsys=capsys)
    assert rc == 0, err
    raw = json.loads((tmp_path / "b.json").read_text())
    assert raw["kind"] == "partition" and raw["variables"] == PV and len(raw["boxes"]) == 4 and raw["loss_name"] == "el"
    assert len(raw["visits"]) == 4 and raw["splits"]["region"] == 150
    rc, out, err = cli("coverage", "--bounds", str(tmp_path / "b.json"), "--trajectories", str(tmp_path / "t.npz"), capsys=capsys)
    assert "coverage" in out and rc in (0, 1)
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--over", "velocity", "--regions", "3",
                       "--grid-cells", "20", "--out", str(tmp_path / "v.json"), capsys=capsys)
    raw = json.loads((tmp_path / "v.json").read_text())
    assert rc == 0 and raw["kind"] == "region" and raw["variable"] == "velocity" and raw["edges"][0] == -0.07


def test_calibrate_unknown_variable_is_one_line(blurred, tmp_path, capsys):
    blurred.save(tmp_path / "t.npz")
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--over", "position", "speed",
                       "--out", str(tmp_path / "b.json"), capsys=capsys)
    assert rc == 2 and err == "sdcp: error: the trajectories have no state variable 'speed' (variables: position, velocity)\n"
    assert not (tmp_path / "b.json").exists()


def test_calibrate_without_position_needs_over(tmp_path, capsys):
    states = np.random.default_rng(0).normal(size=(200, 5, 2))
    TrajectorySet(states, states[:, :, 0] + 0.01, np.zeros((200, 4)), np.full(200, 4),
                  {"variables": ["a", "b"], "measured": [{"name": "y", "expr": "a"}]}).save(tmp_path / "t.npz")
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--out", str(tmp_path / "b.json"), capsys=capsys)
    assert rc == 2 and "name the state variables to partition with --over (variables: a, b)" in err and err.count("\n") == 1
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--over", "a", "b", "--out", str(tmp_path / "b.json"), capsys=capsys)
    assert rc == 2 and "no domain for state variable 'a'" in err and not (tmp_path / "b.json").exists()
    rc, out, err = cli("calibrate", "--trajectories", str(tmp_path / "t.npz"), "--over", "a", "b", "--regions", "2", "--grid-cells", "3",
                       "--domain", "a=-9,9", "--domain", "b=-9,9", "--n-test", "0", "--out", str(tmp_path / "b.json"), capsys=capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "b.json").read_text())["domain"] == [[-9, 9], [-9, 9]]


@pytest.mark.parametrize("third, message", [([[-1.0, 0.6], [-0.07, 0.08]], "leaves the domain"),
                                            ([[-1.1, 0.6], [-0.07, 0.07]], "overlap"),
                                            ([[-0.9, 0.6], [-0.07, 0.07]], "gap")])
def test_coverage_refuses_boxes_that_do_not_tile(blurred, tmp_path, capsys, third, message):
    blurred.save(tmp_path / "t.npz")
    raw = {"kind": "partition", "variables": PV, "domain": [[-1.2, 0.6], [-0.07, 0.07]], "alpha": 0.05, "eta": [0.1, 0.1, 0.1],
           "boxes": [[[-1.2, -1.0], [-0.07, 0.0]], [[-1.2, -1.0], [0.0, 0.07]], third]}
    (tmp_path / "b.json").write_text(json.dumps(raw))
    rc, out, err = cli("coverage", "--bounds", str(tmp_path / "b.json"), "--trajectories", str(tmp_path / "t.npz"), capsys=capsys)
    assert rc == 2 and err.startswith("sdcp: error: bounds file") and message in err and err.count("\n") == 1 and out == ""


# ---------------------------------------------------------------- validity by simulation
def check(result, alpha: float = 0.05) -> None:
    bad = {k: s for k, s in result.summary().items() if s["mean"] < 1 - alpha - 3 * s["se"]}
    assert all(s["se"] > 0 for s in result.summary().values())
    assert not bad, bad


def test_partition_validity_quick():
    check(simulate_partition_validity(12, regions=(2, 5, 8), searches=("dp", "uniform"), progress=False))


def test_partition_validity_quick_unvisited_omitted():
    check(simulate_partition_validity(8, regions=(2, 3), searches=("dp",), unvisited="omit", first_seed=50000, progress=False))


def test_partition_validity_quick_ga_sa():
    check(simulate_partition_validity(6, regions=(3, 7), searches=("ga", "sa"), first_seed=30000, progress=False))


def test_two_quantities_validity_quick():
    cov = []
    for r in range(10):
        t = two_quantities(2000, 40000 + r)
        cal = PartitionCalibration(t, PV, regions=(4,), grid_cells=8, seed=r)
        cov.append(cal.coverage(cal.state("dp", "etdl", 4, test_coverage=False)).fraction)
    cov = np.array(cov)
    assert cov.mean() >= 0.95 - 3 * cov.std(ddof=1) / np.sqrt(cov.size)


@pytest.mark.slow
@pytest.mark.validity
def test_partition_validity_200_redraws():
    result = simulate_partition_validity(200, regions=range(2, 9), searches=("dp", "uniform", "ga", "sa"), progress=False)
    for label, s in result.summary().items():  # shown with pytest -s (BENCHMARKS.md records them)
        print(f"{label}: mean {s['mean']:.4f} se {s['se']:.4f} min {s['min']:.3f}")
    check(result)
