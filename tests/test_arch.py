"""`sdcp arch` and the ARCH-COMP suite (examples/arch): the SYSTEM.json files read with their
networks, the published verdicts, soundness (simulated runs inside the flowpipe boxes at every
integration sub-step: a short sample by default, 10^4 runs per instance under -m slow),
falsification with a saved witness, and one clear error per bad input. The networks come from
../shared/reference/arch-comp (not the project's): the tests that need them skip without it."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from sdcp.arch import check, falsify, reach
from sdcp.arch.published import best, published
from sdcp.arch.suite import default_suite, load_suite, select
from sdcp.cli import main
from sdcp.errors import InputError

ARCH = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp"
need_nets = pytest.mark.skipif(not ARCH.exists(), reason="../shared/reference/arch-comp absent (the ARCH-COMP networks)")
SUITE = default_suite()
INSTANCES = load_suite(SUITE)
KEYS = [i.key for i in INSTANCES]


@pytest.fixture(scope="module")
def networks(tmp_path_factory) -> Path:
    """One folder with every benchmark's networks (links), as --networks takes them."""
    d = tmp_path_factory.mktemp("networks")
    for f in ARCH.glob("*/*.polar"):
        (d / f.name).symlink_to(f)
    return d


def _load(inst, networks):
    try:
        return inst.load(networks)
    except InputError as e:
        if "must have one output" in str(e):  # the engine's multi-output networks are not in this build yet
            pytest.skip(f"{inst.key}: this engine build refuses multi-output networks ({e})")
        raise


def _analysis(inst, networks):
    system = _load(inst, networks)
    return system, reach.analyse(system, inst.initial, inst.horizon, inst.split, threads=2, budget_s=60)


def test_suite_lists_every_instance_and_published_times():
    assert set(KEYS) == {"TORA/sigmoid", "TORA/relutanh", "ACC/relu", "ACC/tanh", "InvertedPendulum/single",
                         "Unicycle/unicycle", "AttitudeControl/attitude"}
    # the figures, with their source
    assert {k: best(*k.split("/"))["time_s"] for k in KEYS} == {
        "TORA/sigmoid": 0.146, "TORA/relutanh": 0.115, "ACC/relu": 0.49, "ACC/tanh": 0.49,
        "InvertedPendulum/single": 4.1, "Unicycle/unicycle": 7.1, "AttitudeControl/attitude": 5.2}
    assert "ARCH-COMP 2026" in published()["source"]
    assert [i.key for i in select(INSTANCES, ["tora"])] == ["TORA/sigmoid", "TORA/relutanh"]
    with pytest.raises(InputError, match="unknown benchmark 'Quadrotor'"):
        select(INSTANCES, ["Quadrotor"])


@need_nets
@pytest.mark.parametrize("key", KEYS)
def test_published_verdict_and_flowpipes_hold_sampled_runs(key, networks):
    """Each instance's verdict, and 100 runs (corners first) inside its flowpipes at every sub-step."""
    inst = INSTANCES[KEYS.index(key)]
    system, a = _analysis(inst, networks)
    runs = falsify.simulate(system, inst.initial, inst.horizon, 100, seed=3)
    assert not runs.violated.any()
    c = check.check(a.leaves, runs.x0, runs.sim.states, runs.sim.substates, system.variables)
    if a.verdict == "verified":  # the parts cover the initial set: every run is checked
        assert c.runs == 100
    assert c.runs > 0 and c.escapes == 0, c
    # every instance verifies (the single pendulum's window [0.5, 1] starts at sample 10: the
    # flowpipe of [0.45, 0.5], where true runs have theta up to 1.019, meets it only there)
    assert a.verdict == "verified", a.reason


@need_nets
def test_check_finds_a_run_outside_a_shrunk_flowpipe(networks):
    """The check can fail: a flowpipe box cut below the runs' values is an escape, named."""
    inst = INSTANCES[KEYS.index("TORA/sigmoid")]
    system, a = _analysis(inst, networks)
    runs = falsify.simulate(system, inst.initial, inst.horizon, 20, seed=1)
    leaves = copy.deepcopy(a.leaves)
    box = leaves[0]["steps"][4]["flowpipe"][1]
    box[1] = box[0] + 0.1 * (box[1] - box[0])
    c = check.check(leaves, runs.x0, runs.sim.states, runs.sim.substates, system.variables)
    assert c.escapes > 0 and "step 4, x2" in c.where


@need_nets
def test_cli_writes_table_summary_figure(networks, tmp_path):
    out = tmp_path / "out"
    assert main(["arch", "--networks", str(networks), "--benchmark", "TORA/sigmoid", "--out", str(out),
                 "--samples", "40", "--check-samples", "40"]) == 0
    s = json.loads((out / "summary.json").read_text())
    row = s["instances"][0]
    assert row["verdict"] == "verified" and row["check"]["escapes"] == 0 and row["check"]["runs"] == 40
    assert row["published"]["tool"] == "JuliaReach" and row["time_s"]["warm"] > 0
    assert row["settings"]["flow_step"] == 0.125 and row["settings"]["parts"] == 1
    table = (out / "table.md").read_text()
    assert "| TORA | sigmoid | verified |" in table and "JuliaReach 0.146 s" in table
    assert (out / row["figure"]).stat().st_size > 10_000


@need_nets
def test_falsification_gives_violated_with_a_witness(networks, tmp_path):
    """A goal no run reaches (TORA's, moved): 'violated', and the saved initial state breaks it again."""
    obj = json.loads((SUITE.parent / "tora_sigmoid.system.json").read_text())
    obj["property"]["box"] = {"x1": [0.5, 0.6]}
    (tmp_path / "moved.system.json").write_text(json.dumps(obj))
    entry = {**json.loads(SUITE.read_text())["instances"][0], "system": "moved.system.json", "instance": "moved"}
    (tmp_path / "suite.json").write_text(json.dumps({"format": "sdcp-arch-suite/1", "instances": [entry]}))
    out = tmp_path / "out"
    assert main(["arch", "--networks", str(networks), "--suite", str(tmp_path / "suite.json"), "--out", str(out),
                 "--samples", "20", "--no-figures"]) == 0
    row = json.loads((out / "summary.json").read_text())["instances"][0]
    assert row["verdict"] == "violated" and "time_s" not in row
    w = json.loads((out / "witnesses" / row["witness"]["json"]).read_text())
    system = load_suite(tmp_path / "suite.json")[0].load(networks)
    x0 = np.array([[w["initial_state"][v] for v in system.variables]])
    again = system.simulate(x0, system.steps_for(5), substeps=True)
    assert again.violations(falsify.MARGIN).all()
    assert np.load(out / "witnesses" / row["witness"]["npz"])["substates"].shape[0] == 10


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["arch", "--networks", str(tmp_path), "--benchmark", "Quadrotor", "--out", str(out)]) == 2
    assert "unknown benchmark 'Quadrotor'" in capsys.readouterr().err
    assert main(["arch", "--networks", str(tmp_path), "--benchmark", "TORA", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "network file 'TORA_sigmoid_controller.polar' not found in --networks" in err and err.count("\n") == 1
    assert main(["arch", "--networks", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "suite.json").write_text(json.dumps({"format": "sdcp-arch-suite/1", "instances": [{"benchmark": "X"}]}))
    assert main(["arch", "--networks", str(tmp_path), "--suite", str(tmp_path / "suite.json"), "--out", str(out)]) == 2
    assert "instances[0] must have benchmark" in capsys.readouterr().err
    assert not out.exists()


@need_nets
@pytest.mark.slow
@pytest.mark.parametrize("key", KEYS)
def test_flowpipes_hold_ten_thousand_runs(key, networks):
    inst = INSTANCES[KEYS.index(key)]
    system, a = _analysis(inst, networks)
    runs = falsify.simulate(system, inst.initial, inst.horizon, 10_000, seed=7)
    c = check.check(a.leaves, runs.x0, runs.sim.states, runs.sim.substates, system.variables)
    assert c.escapes == 0 and c.runs >= (10_000 if a.verdict == "verified" else 1), c


def test_a_bisected_part_stays_inside_the_initial_set(monkeypatch):
    """The engine reports a part's box rounded outward (-0.7700000000000001 for -0.77): the next
    problem's box is clipped to the initial set, so that perception bounds made for that set still
    apply to it (they refused it before); the parts still cover the set."""
    seen = []

    class Fake:
        variables, period, property = ("x", "y"), 0.1, None

        def steps_for(self, horizon):
            return 1

        def initial_box(self, initial):
            return np.array([initial["x"], initial["y"]], dtype=float)

        def problem(self, bounds, box, subsets, steps, options):
            seen.append({k: list(v) for k, v in box.items()})
            return {"box": box}

    def verify(text, base, threads):
        box = json.loads(text)["box"]
        wide = [[np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)] for lo, hi in (box["x"], box["y"])]
        verdict = "proved" if len(seen) > 1 else "unknown"
        return json.dumps({"options": {}, "subsets": [{"verdict": verdict, "status": "ok", "initial": wide, "steps": []}]})

    monkeypatch.setattr(reach._core, "verify", verify)
    a = reach.analyse(Fake(), {"x": (-0.77, -0.75), "y": (0.5, 0.6)}, 0.1, budget_s=60)
    assert a.verdict == "verified" and len(seen) == 2
    assert seen[1] == {"x": [-0.77, -0.75], "y": [0.5, 0.6]}
