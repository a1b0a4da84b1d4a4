"""Perception on an ARCH plant (`sdcp arch --perception`, sdcp/arch/perception.py): the suite's
perception setting (TORA, x1 perceived under noise growing with |x2|) on a small calibration set -
the section written with each method's verdict and set size, coverage on held-out runs >= 1 - alpha
within sampling error, and the flowpipes holding closed-loop runs under the calibrated bound at its
extremes (and not holding runs under a bound 20 times larger: the check can fail). The section
(table.md's and summary.json's, timings masked as tests/test_study.py masks them) is the golden one
recorded before it went through the study pipeline's shared pieces (tests/data/study/arch_perception/:
the small run, and one whose partitions are too fine for their data: no bound). The networks come
from ../shared/reference/arch-comp (not the project's): the tests that need them skip without it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sdcp.arch import check, perception
from sdcp.arch.suite import default_suite, load_suite
from sdcp.cli import main
from sdcp.conformal import Bounds
from sdcp.errors import InputError
from test_study import GOLDEN, mask_json, mask_markdown

ARCH = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp"
need_nets = pytest.mark.skipif(not ARCH.exists(), reason="../shared/reference/arch-comp absent (the ARCH-COMP networks)")
SUITE = default_suite()


@pytest.fixture(scope="module")
def networks(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("networks")
    for f in ARCH.glob("*/*.polar"):
        (d / f.name).symlink_to(f)
    return d


def small_suite(folder: Path, **overrides) -> Path:
    """The shipped suite with its perception setting made small (systems by absolute path)."""
    obj = json.loads(SUITE.read_text())
    for inst in obj["instances"]:
        inst["system"] = str(SUITE.parent / inst["system"])
    obj["perception"][0].update({"trajectories": 400, "regions": [2], "check_samples": 100, **overrides})
    path = folder / "suite.json"
    path.write_text(json.dumps(obj))
    return path


def run_arch(networks: Path, folder: Path, **overrides) -> tuple:
    suite = small_suite(folder, **overrides)
    out = folder / "out"
    setting = perception.load_settings(suite)[0]
    assert main(["arch", "--networks", str(networks), "--suite", str(suite), "--benchmark", setting.instance, "--perception",
                 "--out", str(out), "--samples", "20", "--no-warm", "--no-figures", "--threads", "1"]) == 0
    return setting, suite, out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def run(networks, tmp_path_factory):
    return run_arch(networks, tmp_path_factory.mktemp("perception"))


NO_BOUND = {"regions": [40]}  # too fine for 400 runs: every state-dependent row is no bound


def section(out: Path) -> dict:
    """The perception section of a run's table.md and summary.json, timings masked."""
    text = (out / "table.md").read_text()
    return {"table.md": mask_markdown(text[text.index("## Perception on an ARCH plant"):]),
            "summary.json": mask_json(json.loads((out / "summary.json").read_text())["perception"])}


def record(out: Path, name: str) -> None:
    """Write a golden section: python tests/test_arch_perception.py RUN_OUT NAME."""
    folder = GOLDEN / "arch_perception" / name
    folder.mkdir(parents=True, exist_ok=True)
    now = section(out)
    (folder / "table.md").write_text(now["table.md"])
    (folder / "summary.json").write_text(json.dumps(now["summary.json"], indent=1, sort_keys=True) + "\n")


def same(a, b, rel: float = 1e-9) -> bool:
    """Equal JSON, floats to rel: the engine's set sizes move in their last digits with its
    rounding bounds (the section's own numbers - coverage, bounds - are exact)."""
    if isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        return math.isclose(a, b, rel_tol=rel, abs_tol=0.0)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y, rel) for x, y in zip(a, b))
    return a == b


def test_same_tells_a_last_digit_from_a_change():
    assert same({"a": [1.0, "x", 3]}, {"a": [1.0 + 1e-12, "x", 3]})
    assert not same({"a": [1.0]}, {"a": [1.001]}) and not same({"a": 1}, {"b": 1}) and not same([1.0], [1.0, 2.0])


def assert_golden(out: Path, name: str) -> None:
    now, folder = section(out), GOLDEN / "arch_perception" / name
    assert now["table.md"] == (folder / "table.md").read_text(), f"arch_perception/{name}/table.md differs from the golden one"
    assert same(now["summary.json"], json.loads((folder / "summary.json").read_text())), f"arch_perception/{name}/summary.json differs"


@need_nets
def test_section_is_the_golden_one(run, networks, tmp_path):
    assert_golden(run[2], "small")
    _, _, out, summary = run_arch(networks, tmp_path, **NO_BOUND)
    assert [r["status"] for r in summary["perception"][0]["rows"]] == ["ok", "no bound", "no bound"]
    assert_golden(out, "no_bound")


@need_nets
def test_section_written_with_each_methods_verdict_and_set_size(run):
    setting, _, out, summary = run
    sec = summary["perception"][0]
    assert sec["instance"] == setting.instance and sec["perceive"] == {"x1": "x1_hat"} and sec["trajectories"] == 400
    names = [r["name"] for r in sec["rows"]]
    assert names == ["time", "line-M2", "plane-M2"]
    table = (out / "table.md").read_text()
    assert f"## Perception on an ARCH plant: {setting.instance}" in table
    for r in sec["rows"]:
        assert r["verdict"] in ("verified", "unknown")
        assert r["max_set_size"] is not None and 0 < r["max_set_size"] < math.inf
        assert f"| {r['label']} | {r['M'] or '-'} |" in table and f"**{r['verdict']}**" in table
    # the noise is small enough for the engine on every bound here (the measured run: BENCHMARKS.md)
    assert {r["verdict"] for r in sec["rows"]} == {"verified"}
    assert sec["comparison"]["baseline"] == "time" and sec["comparison"]["size_ratio"] > 0


@need_nets
def test_coverage_on_held_out_runs_within_sampling_error(run):
    """Each bound's test coverage >= 1 - alpha less 3 standard errors of one draw: the test split's
    and the calibration's (the guarantee is marginal over calibration draws)."""
    setting, _, _, summary = run
    a = setting.alpha
    for r in summary["perception"][0]["rows"]:
        bound = r["bound"]
        n_cal = bound["splits"]["time_bound" if r["kind"] == "time" else "bound"]
        n_test = r["test_trajectories"]
        se = math.sqrt(a * (1 - a) * (1 / n_test + 1 / n_cal))
        assert r["coverage"] >= 1 - a - 3 * se, (r["name"], r["coverage"], se)


@need_nets
def test_flowpipes_hold_runs_under_the_bound_at_its_extremes(run, networks):
    setting, suite, _, summary = run
    inst = {i.key: i for i in load_suite(suite)}[setting.instance]
    system = perception.perceived_system(inst, networks, setting)
    for r in summary["perception"][0]["rows"]:
        c = r["check"]
        assert c["runs"] == setting.check_samples and c["escapes"] == 0 and c["stopped"] == 0 and c["violating"] == 0, (r["name"], c)
    # the same check fails where the runs' noise is 20 times the bound the flowpipes were made for
    from sdcp.arch import reach

    b = Bounds.from_json(summary["perception"][0]["rows"][0]["bound"])
    a = reach.analyse(system, inst.initial, inst.horizon, inst.split, bounds=b, threads=1, budget_s=30, max_depth=0)
    assert a.verdict == "verified"
    big = Bounds.from_json(summary["perception"][0]["rows"][0]["bound"])
    big.eta = big.eta * 20
    steps = system.steps_for(inst.horizon)
    x0 = system.sample_initial(inst.initial, 40, 5)
    sim = system.simulate(x0, steps, bounds=big, scale=np.ones((40, steps + 1, 1)), substeps=True)
    assert check.check(a.leaves, x0, sim.states, sim.substates, system.variables).escapes > 0


@need_nets
def test_noise_is_state_dependent_and_seeded(networks, tmp_path):
    suite = small_suite(tmp_path, trajectories=60)
    setting = perception.load_settings(suite)[0]
    inst = {i.key: i for i in load_suite(suite)}[setting.instance]
    system = perception.perceived_system(inst, networks, setting)
    steps = system.steps_for(inst.horizon)
    one, two = (perception.calibration_data(system, setting, inst.initial, steps) for _ in range(2))
    assert np.array_equal(one.estimates, two.estimates)
    e = one.errors  # |w|
    x2 = np.abs(one.states[:, :, system.index("x2")])
    # |w| / sigma(x) is |N(0, 1)| (mean sqrt(2 / pi)) wherever the state is, while |w| follows |x2|
    sigma = setting.noise.base + dict(setting.noise.abs)["x2"] * x2
    assert np.mean((e / sigma)[x2 > 0.6]) == pytest.approx(math.sqrt(2 / math.pi), abs=0.1)
    assert np.mean((e / sigma)[x2 < 0.1]) == pytest.approx(math.sqrt(2 / math.pi), abs=0.15)
    assert np.mean(e[x2 > 0.6]) > 4 * np.mean(e[x2 < 0.1])


@need_nets
def test_bad_perception_settings_are_one_line(networks, tmp_path, capsys):
    out = tmp_path / "out"
    cases = [({"perceive": {"x9": "x9_hat"}}, "'x9' is not a state variable"),
             ({"noise": {"distribution": "laplace", "base": 0.1}}, "noise must be"),
             ({"noise": {"distribution": "gaussian", "base": -0.1}}, "must be finite, >= 0"),
             ({"instance": "TORA/nope"}, "perception names instance 'TORA/nope'"),
             ({"domains": {"x1": [-1, 1]}}, "domains needs 'x2'"),
             ({"initial": {**{v: list(b) for v, b in load_suite(SUITE)[0].initial.items()}, "x1": [-0.76, -0.75]}},
              "must contain the instance's initial set")]
    for change, message in cases:
        suite = small_suite(tmp_path, **change)
        assert main(["arch", "--networks", str(networks), "--suite", str(suite), "--benchmark", "TORA/sigmoid", "--perception",
                     "--out", str(out), "--no-figures"]) == 2, change
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (change, err)
    assert main(["arch", "--networks", str(networks), "--benchmark", "ACC", "--perception", "--out", str(out)]) == 2
    assert "no perception setting for the chosen instances" in capsys.readouterr().err
    assert not out.exists()


def test_settings_read_without_networks():
    s = perception.load_settings(SUITE)
    assert s and all(x.instance in {i.key for i in load_suite(SUITE)} for x in s)
    with pytest.raises(InputError, match="trajectories must be an integer >= 20"):
        perception._setting({**json.loads(SUITE.read_text())["perception"][0], "trajectories": 3}, "p")


if __name__ == "__main__":
    import sys

    record(Path(sys.argv[1]), sys.argv[2])
