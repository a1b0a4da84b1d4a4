"""The one study pipeline (sdcp.experiments.study) against golden outputs: Mountain Car's and the
pendulum's tables (table.md, table.csv, summary.json) on small configurations are those the two
separate pipelines wrote before they became configurations of it (recorded at d212300 into
tests/data/study/), identical but for timings, paths and where the work ran. The pendulum's (and
Mountain Car's) adversarial lower bounds are at least those recorded. The fresh runs here are -m slow;
the default set compares the goldens with the runs tests/test_reproduce.py and
tests/test_pendulum_study.py make anyway (the same configurations)."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path
from typing import Any

import pytest

GOLDEN = Path(__file__).parent / "data" / "study"
MASK = "<masked>"
TIMING_COLUMN = re.compile(r"\bms\b|\(s\)")


def mask_markdown(text: str) -> str:
    """table.md with the cells of its timing columns (a header naming ms or (s)) masked."""
    out: list[str] = []
    timing: set[int] = set()
    for line in text.splitlines():
        cells = line.strip().strip("|").split("|")
        if not line.startswith("|") or set(line) <= set("|-"):
            out.append(line)
        elif not out or not out[-1].startswith("|"):  # a table's header
            timing = {i for i, c in enumerate(cells) if TIMING_COLUMN.search(c)}
            out.append(line)
        else:
            out.append("|" + "|".join(f" {MASK} " if i in timing else c for i, c in enumerate(cells)) + "|")
    return "\n".join(out) + "\n"


def mask_csv(text: str) -> str:
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    cols = {i for i, k in enumerate(rows[0]) if k.endswith("time_s")}
    return "\n".join(",".join(MASK if i in cols and n else v for i, v in enumerate(r)) for n, r in enumerate(rows)) + "\n"


def mask_json(obj: Any) -> Any:
    """summary.json with timings, where the work ran and the models' folders masked."""
    if isinstance(obj, dict):
        return {k: MASK if k in ("timings", "ran_on", "seconds") or k.endswith(("_s", "_seconds")) else mask_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [mask_json(v) for v in obj]
    if isinstance(obj, str) and "/models/" in obj:
        return "<models>/" + obj.rsplit("/models/", 1)[1]
    return obj


def masked(run: Path) -> dict[str, Any]:
    return {"table.md": mask_markdown((run / "table.md").read_text()), "table.csv": mask_csv((run / "table.csv").read_text()),
            "summary.json": mask_json(json.loads((run / "summary.json").read_text()))}


def record(run: Path, name: str) -> None:
    """Write the golden (masked) outputs of one run: python tests/test_study.py RUN NAME."""
    (GOLDEN / name).mkdir(parents=True, exist_ok=True)
    for k, v in masked(run).items():
        (GOLDEN / name / k).write_text(json.dumps(v, indent=1, sort_keys=True) + "\n" if k.endswith(".json") else v)


def assert_golden(run: Path, name: str) -> None:
    now = masked(run)
    for k in ("table.md", "table.csv"):
        assert now[k] == (GOLDEN / name / k).read_text(), f"{name}/{k} differs from the golden one"
    assert now["summary.json"] == json.loads((GOLDEN / name / "summary.json").read_text()), f"{name}/summary.json differs"


def lower_bounds(summary: dict[str, Any]) -> dict[str, float]:
    return {r["name"]: r["lower_bound"] for r in summary["gap"]}


def assert_lower_bounds_not_smaller(run: Path, name: str) -> None:
    before = lower_bounds(json.loads((GOLDEN / name / "summary.json").read_text()))
    after = lower_bounds(json.loads((run / "summary.json").read_text()))
    assert set(after) == set(before) and before
    for k, v in before.items():
        assert after[k] >= v, f"{name}: the lower bound of {k} fell from {v} to {after[k]}"


# The quick configurations (tests/test_reproduce.py's TINY; the pendulum's --quick), as recorded.
def mountain_car_config(**overrides: Any) -> Any:
    from sdcp.experiments.reproduce import Config

    return Config(n_trajectories=400, steps=30, uniform_regions=(1, 2), searches=("dp",), losses=("etdl",),
                  search_regions=(2,), subsets=3, merge_policies=("none", "max"), tube_subsets=4, quick=True, **overrides)


@pytest.mark.slow  # the default set checks the same tables on tests/test_reproduce.py's run (resumed to 2 draws)
def test_mountain_car_tables_are_the_golden_ones(tmp_path: Path) -> None:
    from sdcp.experiments.reproduce import reproduce

    reproduce(mountain_car_config(), tmp_path / "run", jobs=1, progress=False, log=lambda _: None, draws=2)
    assert_golden(tmp_path / "run", "mountain_car")
    assert_lower_bounds_not_smaller(tmp_path / "run", "mountain_car")


@pytest.mark.slow
def test_mountain_car_motion_blur_tables_are_the_golden_ones(tmp_path: Path) -> None:
    from sdcp.experiments.reproduce import reproduce

    reproduce(mountain_car_config(motion_blur=1.0), tmp_path / "run", jobs=1, progress=False, log=lambda _: None)
    assert_golden(tmp_path / "run", "mountain_car_blur")


@pytest.mark.slow
def test_pendulum_tables_are_the_golden_ones(tmp_path: Path) -> None:
    from sdcp.experiments import pendulum_study

    pendulum_study.run_study(pendulum_study.Config.quick_config(), tmp_path / "run", jobs=1, progress=False, log=lambda _: None, draws=2)
    assert_golden(tmp_path / "run", "pendulum")
    assert_lower_bounds_not_smaller(tmp_path / "run", "pendulum")


# -- the shared parts, fast ------------------------------------------------------------------------


def test_the_masks_hide_timings_only() -> None:
    text = "x\n\n| a | avg ms / subset | b |\n|---|---|---|\n| 1 | 0.8 | 2 |\n\ny\n| p | M=1 ms |\n|---|---|\n| q | 3.0 |\n"
    assert mask_markdown(text) == ("x\n\n| a | avg ms / subset | b |\n|---|---|---|\n| 1 | <masked> | 2 |\n\ny\n"
                                   "| p | M=1 ms |\n|---|---|\n| q | <masked> |\n")
    assert mask_csv("name,avg_time_s,M\nx,0.1,2\n") == "name,avg_time_s,M\nx,<masked>,2\n"
    assert mask_json({"a": {"time_s": 1, "max_set_size": 2, "greedy": {"seconds": 3}}, "timings": {}, "p": "/x/models/c.yml"}) == \
        {"a": {"time_s": MASK, "max_set_size": 2, "greedy": {"seconds": MASK}}, "timings": MASK, "p": "<models>/c.yml"}


def test_one_method_names_every_study_s_bounds() -> None:
    from sdcp.experiments.study import Method

    assert Method("state", "dp", "etdl", 3).name == "dp-etdl-M3" and Method("state", "dp", "etdl", 3).label == "DP + ETDL"
    assert Method("uniform", regions=2).name == "uniform-M2" and Method("union").label == "Union bound"
    assert Method("boxes", regions=4, text="2-D").name == "boxes-M4" and Method("select", regions=2, stem="select-reach").name == "select-reach-M2"


def test_tube_coverage_counts_the_runs_from_the_set() -> None:
    import numpy as np

    from sdcp.data import TrajectorySet
    from sdcp.experiments.study import tube_coverage

    states = np.array([[[0.0, 0.0], [0.5, 0.0]], [[0.2, 0.0], [2.0, 0.0]], [[5.0, 0.0], [9.0, 0.0]]])
    t = TrajectorySet(states, states[:, :, :1].copy(), np.zeros((3, 1, 1)), np.array([1, 1, 1]), {})
    hull = [[[-1.0, 1.0], [-1.0, 1.0]], [[-1.0, 1.0], [-1.0, 1.0]]]
    assert tube_coverage(hull, t, (-0.5, 0.5)) == (0.5, 2)
    assert tube_coverage(hull, t) == (pytest.approx(1 / 3), 3)
    assert tube_coverage([hull[0], None], t, (-0.5, 0.5)) == (0.0, 2)


if __name__ == "__main__":
    record(Path(sys.argv[1]), sys.argv[2])
