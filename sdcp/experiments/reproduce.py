"""`sdcp reproduce`: the paper's Table 1 for this project, end to end, resumable: Mountain Car's
configuration of the one study pipeline (sdcp.experiments.study).

Stages (each result is a file in the output folder, written atomically; a rerun skips what exists):
  1. trajectories.npz     collect N trajectories (blur, initial set, horizon) with the shipped models
  2. bounds/NAME.json     conformal bounds for every method (uniform M; search x loss x M; the
                          time-series baseline; the union bound), with test coverage; per M also
                          select-reach-MM.json, the partition selected by its reach set (DP x losses
                          over position, velocity and both; sdcp.conformal.select)
  3. reach/NAME.json      reach tubes from the verification initial set in K subsets (engine)
  4. merge/POLICY.json    the merge comparison for the best state-based method
  5. lower/NAME.json      adversarial lower bounds and the Verisig-faithful model for baseline and best
  6. table.md, table.csv, summary.json, figures (PNG)
The stages'
units of work (collection blocks, bound configurations, blocks of subsets, lower-bound searches)
run through sdcp.cluster: here, or as Ray tasks with the same outputs (`--cluster`, docs/cluster.md).
With motion blur K > 0 (`--motion-blur K`: the trajectories are collected with d_t = blur + K |v_t|)
a section follows: for each M, the best 1-D partition on position (stage 2) against the best 2-D
partition over (position, velocity) (exact guillotine DP, each loss): partition/NAME.json, its reach
tube, tube coverage and lower bound, and the figure partition_pv.png; K = 0 leaves the run as it was.
A folder holding a run of another configuration is refused (config.json records it).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np

from .. import __version__
from ..cluster import Local, RayCluster
from ..data import TrajectorySet
from ..io import read_json
from .study import (Data, Method, Results, Study, StudyConfig, _cached, _fmt, assumption_text, bound_object, finite_or_none, gap_text,
                    header, opening_text, region_coverage, region_markdown, selected, status_note, stored_hull, timed,
                    tube_coverage)

__all__ = ["Config", "Method", "Run", "reproduce", "_cached", "_fmt", "opening_text", "assumption_text", "region_coverage",
           "region_markdown", "timed", "tube_coverage"]


@dataclass(frozen=True)
class Config(StudyConfig):
    n_trajectories: int = 4000
    blur: float = 0.005
    motion_blur: float = 0.0  # K: blur d_t = blur + K |v_t|; > 0 adds the (position, velocity) partition section
    data_initial: tuple[float, float] = (-0.55, -0.45)
    steps: int = 90
    seed: int = 0
    alpha: float = 0.05
    controller: str = ""  # "" = the shipped controller
    perception: str = ""  # "" = the shipped perception CNN (for `resolution`)
    resolution: tuple[int, int] | None = None  # None = the perception CNN's resolution
    uniform_regions: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)
    searches: tuple[str, ...] = ("ga", "sa", "de", "dp")
    losses: tuple[str, ...] = ("el", "etdl")
    search_regions: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    verify_initial: tuple[float, float] = (-0.51, -0.49)
    subsets: int = 200
    merge: str = "max"  # tight model: opp never fires (nothing is shrink-wrapped) and max gives the same sets
    merge_policies: tuple[str, ...] = ("none", "opp", "greedy", "max")
    tube_initial: tuple[float, float] = (-0.55, -0.45)
    tube_subsets: int = 1000
    quick: bool = False

    QUICK: ClassVar[dict[str, Any]] = dict(n_trajectories=1000, uniform_regions=(1, 3, 7), searches=("ga", "dp"), losses=("etdl",),
                                           search_regions=(3, 5), subsets=20, tube_subsets=100)
    LEFT_OUT: ClassVar[tuple[str, ...]] = ("n_trajectories", "uniform_regions", "searches", "losses", "search_regions", "subsets",
                                           "tube_subsets")

    def methods(self) -> list[Method]:
        out = [Method("uniform", regions=m) for m in self.uniform_regions]
        out += [Method("state", s, l, m) for s in self.searches for l in self.losses for m in self.search_regions]
        return out + [Method("time"), Method("union")]

    def selected(self) -> list[Method]:
        """The partitions chosen by their reach set, one per M (beside the loss-based rows)."""
        return [Method("select", "dp", "", m, text="Selected by reach", stem="select-reach") for m in self.search_regions]

    def to_json(self) -> dict[str, Any]:
        obj = super().to_json()
        if not self.motion_blur:  # config.json of a run without motion blur stays as it was
            del obj["motion_blur"]
        return obj


@dataclass
class Run(Study):
    """One reproduce run in one folder: Mountain Car's stages."""

    title: ClassVar[str] = "Mountain Car"
    draws_what: ClassVar[str] = "per method the max set size (tight model, the verification set in its subsets) and the bound's test coverage"
    csv_keys: ClassVar[list[str]] = ["name", "label", "method", "search", "loss", "M", "max_set_size", "avg_time_s", "max_branches",
                                     "coverage", "coverage_ci_lo", "coverage_ci_hi", "tube_coverage", "tube_trajectories", "infinite_bound"]

    def prepare(self) -> None:
        # The model files first: a mistyped --controller / --perception must fail before the run
        # folder (and its config.json, which a corrected rerun would not match) exists.
        from ..mountain_car import load_controller, load_perception

        load_controller(self.controller_path())
        if self.config.perception:
            load_perception(self.config.perception)

    # -- stage 1 ----------------------------------------------------------------------------------
    def controller_path(self) -> str:
        from ..mountain_car import default_controller_path

        return self.config.controller or str(default_controller_path())

    def trajectories(self) -> TrajectorySet:
        def make() -> TrajectorySet:
            from ..mountain_car.collect import collect

            c = self.config
            kwargs: dict[str, Any] = {}
            if c.resolution is not None:
                kwargs["resolution"] = tuple(c.resolution)
            trajs = collect(n=c.n_trajectories, blur=c.blur, motion_blur=c.motion_blur, initial=c.data_initial, steps=c.steps, seed=c.seed,
                            controller=self.controller_path(), perception=c.perception or None, progress=self.progress,
                            executor=self.executor, **kwargs)
            self.ran_on["trajectories"] = self.executor.describe()
            return trajs
        return self.collected("trajectories", make)

    def data(self) -> Data:
        from ..conformal import make_splits

        c = self.config
        self.log(f"[1/5] trajectories: {c.n_trajectories} (blur {c.blur}{f' + {c.motion_blur} |v|' if c.motion_blur else ''}, initial {list(c.data_initial)}, {c.steps} steps)")
        trajs = self.trajectories()
        test = trajs.subset(make_splits(trajs.n, c.seed).test)  # the split Calibration uses (same seed)
        return Data(trajs, test, test)

    # -- stage 2 ----------------------------------------------------------------------------------
    def bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        from ..conformal import Calibration

        cal = Calibration(trajs, alpha=self.config.alpha, seed=self.config.seed)
        methods = self.config.methods()
        self.log(f"[2/5] bounds: {len(methods)} configurations")
        objs = self.fan_out("bounds", [self.out / "bounds" / f"{m.name}.json" for m in methods],
                            bound_configuration, [(m,) for m in methods], shared=cal)
        return {m.name: obj for m, obj in zip(methods, objs)}

    def partition_bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        """2-D bounds over (position, velocity): the exact guillotine DP for every loss and M, on the
        splits of stage 2 (same seed), with test coverage; name -> BOUNDS.json-like dict."""
        from ..conformal import PartitionCalibration

        c = self.config
        cal = PartitionCalibration(trajs, ["position", "velocity"], regions=c.search_regions, alpha=c.alpha, seed=c.seed)
        out: dict[str, dict[str, Any]] = {}
        for loss, m in self.bar([(l, m) for l in c.losses for m in c.search_regions], "partition bounds"):
            def compute(loss: str = loss, m: int = m) -> dict[str, Any]:
                return bound_object(lambda: (cal.state("dp", loss, m), cal), kind="partition")
            out[f"2d-dp-{loss}-M{m}"] = self.cached(self.out / "partition" / f"2d-dp-{loss}-M{m}.json", compute, "partition_s")
        return out

    # -- stage 3 ----------------------------------------------------------------------------------
    def reach_summary(self, bound: dict[str, Any], **options: Any) -> dict[str, Any]:
        return reach_summary(self.config, self.controller_path(), bound, threads=self.jobs, executor=self.executor, **options)

    def rows(self, data: Data, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        c, test = self.config, data.tests
        self.log(f"[3/5] reach sets: {c.subsets} subsets x {c.steps} steps each ({c.merge} merging, tight model)")
        rows = []
        for m in self.bar(c.methods(), "reach"):
            rows.append(_row(m, bounds[m.name], self.reach(m.name, bounds[m.name]), test, c.verify_initial))
        chosen = c.selected()
        for m, b in zip(chosen, self.fan_out("bounds", [self.out / "bounds" / f"{m.name}.json" for m in chosen], selected_configuration,
                                             [(m.regions,) for m in chosen], shared=(c, self.controller_path(), data.trajs))):
            bounds[m.name] = b
            rows.append(_row(m, b, self.reach(m.name, b), test, c.verify_initial))
        return rows

    def best(self, rows: list[dict[str, Any]]) -> dict[str, Any] | None:
        state_rows = [r for r in rows if r["method"] == "state" and r["max_set_size"] is not None]
        best = min(state_rows or [r for r in rows if r["method"] == "uniform" and r["max_set_size"] is not None],
                   key=lambda r: r["max_set_size"], default=None)
        self.log(f"[4/5] merge policies {list(self.config.merge_policies)} for the best state-based bounds ({best['name'] if best else 'none'})")
        return best

    # -- stage 4 ----------------------------------------------------------------------------------
    def merge_target(self, best: dict[str, Any] | None) -> str | None:
        return best["name"] if best else None

    def merge_row(self, policy: str, name: str, r: dict[str, Any]) -> dict[str, Any]:
        return {"policy": policy, "bounds": name, "max_set_size": r["max_set_size"], "avg_time_s": r["avg_time_s"],
                "max_branches": r["max_branches"]}

    # -- stage 5 ----------------------------------------------------------------------------------
    def gap(self, rows: list[dict[str, Any]], best: Any, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        self.log("[5/5] gap: the Verisig-faithful model and adversarial lower bounds for the baseline and the best bounds per M")
        return _gap_rows(self, rows, bounds)

    def lower(self, name: str, bounds: dict[str, Any]) -> dict[str, Any]:
        """The adversarial lower bound (lower/NAME.json) of one bound from the verification initial set."""
        return self.fan_out("lower", [self.out / "lower" / f"{name}.json"], lower_bound_search,
                            [(self.controller_path(), bounds)], shared=self.config)[0]

    # -- figures, sections, tables ----------------------------------------------------------------
    def figures(self, res: Results) -> dict[str, str]:
        baseline = next(r for r in res.rows if r["method"] == "time")
        return _figures(self, res.data.trajs, res.data.tests, res.bounds, res.best, baseline, res.rows)

    def sections(self, res: Results) -> None:
        c = self.config
        res.extra["blur_rows"] = []
        if c.motion_blur:
            self.log(f"[motion blur] K = {c.motion_blur}: the best 1-D partitions on position against 2-D (position, velocity) partitions, same M")
            res.extra["blur_rows"] = _motion_blur_rows(self, res.data.trajs, res.data.tests, res.rows, res.gap_rows)
            res.figures.update(_partition_figure(self, res.data.tests, res.extra["blur_rows"]))

    def draw_unit(self) -> Callable[..., dict[str, Any]]:
        return mountain_car_draw

    def draw_shared(self, data: Data, threads: int) -> Any:
        return (self.config, self.controller_path(), data.trajs, threads)

    def summary(self, res: Results) -> dict[str, Any]:
        c, rows = self.config, res.rows
        baseline = next(r for r in rows if r["method"] == "time")
        return {
            "sdcp_version": __version__,
            "models": {k: res.data.trajs.meta.get(k) for k in ("controller", "perception")},  # paths and sha256 (`sdcp models`)
            "baseline": {k: baseline[k] for k in ("max_set_size", "avg_time_s", "coverage", "tube_coverage", "max_branches")},
            "union": next({k: r[k] for k in ("max_set_size", "avg_time_s", "coverage", "tube_coverage")} for r in rows if r["method"] == "union"),
            "methods": [{k: r[k] for k in ("search", "loss", "M", "max_set_size", "avg_time_s", "coverage", "tube_coverage", "max_branches", "label", "name")}
                        for r in rows if r["method"] in ("state", "uniform", "select")],
            "best": res.best["name"] if res.best else None,
            "merge": res.merge_rows,
            "gap": res.gap_rows,
            "figures": res.figures,
            **({"motion_blur": {"K": c.motion_blur, "rows": res.extra["blur_rows"]}} if c.motion_blur else {}),
            "region_coverage": res.regions,
        }

    def summary_tail(self) -> dict[str, Any]:
        return {"ran_on": {stage: self.ran_on.get(stage, "an earlier invocation (resumed)")
                           for stage in ("trajectories", "bounds", "reach", "merge", "lower", "verisig", "tubes")}}

    def markdown(self, res: Results) -> str:
        return (table_markdown(res.rows, self.config) + _merge_markdown(res.merge_rows) + _gap_markdown(res.gap_rows)
                + _motion_blur_markdown(res.extra["blur_rows"], self.config))

    def after_regions(self, res: Results) -> str:
        from . import paper

        c = self.config
        return paper.markdown(res.rows, res.gap_rows) if paper.comparable(c.steps, c.verify_initial) else ""


def reproduce(config: Config, out: str | Path, jobs: int = 0, progress: bool = True, log: Callable[[str], None] = print,
              executor: Local | RayCluster | None = None, draws: int = 0) -> dict[str, Any]:
    """Run (or resume) every stage, on `executor` (None: this machine); returns summary.json's content.
    draws > 0: then the table's bounds and reach sets over that many re-drawn calibrations (sdcp.experiments.draws)."""
    t_start = time.perf_counter()
    return Run(config, Path(out), jobs, progress, executor, log=log).run(draws, t_start)


def reach_summary(config: Config, controller: str, bounds: dict[str, Any], *, initial: tuple[float, float] | None = None,
                  subsets: int | None = None, merge: str | None = None, model: str = "tight", threads: int = 0,
                  executor: Local | RayCluster | None = None) -> dict[str, Any]:
    """One bound's reach set (stage 3, and each re-drawn calibration): status, max set size, times, hull per step."""
    from ..verify.problem import mountain_car_problem
    from ..verify.reach import reach

    c = config
    problem = mountain_car_problem(controller, bounds, initial or c.verify_initial, subsets or c.subsets,
                                   c.steps, model=model, merge=merge or c.merge, options={"record_branches": False})
    r = reach(problem, threads=threads, executor=executor)
    return {"model": r.raw.get("model", model), "merge": merge or c.merge, "status": r.status,
            "max_set_size": r.max_set_size(), "avg_time_s": r.avg_time_per_subset(), "time_s": r.time_s,
            "max_branches": r.max_branches, "subsets": subsets or c.subsets,
            "hull": stored_hull(r.hull)}


def mountain_car_draw(shared: tuple[Config, str, TrajectorySet, int], seed: int) -> dict[str, Any]:
    """One re-drawn calibration (a unit of `--draws`): the splits of `seed`, every bound of the table
    on them and its reach set from the verification set; per method the max set size, the test
    coverage and the tube coverage of that draw's test trajectories."""
    from ..conformal import Calibration

    config, controller, trajs, threads = shared
    cal = Calibration(trajs, alpha=config.alpha, seed=seed)
    test = trajs.subset(cal.splits.test)
    methods = {}
    for m in config.methods():
        b = bound_configuration(cal, m)
        r = None if b.get("infinite") else reach_summary(config, controller, b, threads=threads)
        size = None if r is None or not math.isfinite(r["max_set_size"]) else r["max_set_size"]
        methods[m.name] = {"max_set_size": size, "coverage": b["coverage"], "status": "no bound" if r is None else r["status"],
                           "tube_coverage": finite_or_none(tube_coverage(r["hull"], test, config.verify_initial)[0]) if r else None}
    return {"seed": int(seed), "methods": methods}


def bound_configuration(cal: Any, m: Method) -> dict[str, Any]:
    """One bound configuration (stage 2): its BOUNDS.json object with the test coverage."""
    def make() -> tuple[Any, Any]:
        if m.kind == "state":
            return cal.state(m.search, m.loss, m.regions, allow_infinite=True), cal
        if m.kind == "uniform":
            return cal.uniform(m.regions, allow_infinite=True), cal
        return cal.run(m.kind, allow_infinite=True), cal
    return bound_object(make, kind="time" if m.kind in ("time", "union") else "region")


def selected_configuration(shared: tuple[Config, str, TrajectorySet], m: int) -> dict[str, Any]:
    """The "selected by reach" bound of M (stage 2): among DP x the losses over position, velocity and
    both, the partition whose reach set (eta of the region split, 4 subsets) is smallest, calibrated on
    the bound split (sdcp.conformal.select); its BOUNDS.json object with the test coverage."""
    from ..conformal.select import Selection, Setting

    c, controller, trajs = shared

    def calibrate() -> Any:
        setting = Setting.mountain_car(controller, c.verify_initial, c.steps, subsets=4)
        sel = Selection(trajs, setting, ["position", "velocity"], regions=(m,), searches=["dp"], losses=c.losses,
                        alpha=c.alpha, seed=c.seed)
        return sel.calibrate(sel.select())
    return selected(calibrate, kind="region")


def lower_bound_search(config: Config, controller: str, bounds: dict[str, Any]) -> dict[str, Any]:
    """One adversarial lower-bound search (stage 5) from the verification initial set."""
    from ..verify.lower_bound import lower_bound

    c = config
    lb = lower_bound(controller, bounds, initial=c.verify_initial, subsets=c.subsets, steps=c.steps, seed=c.seed)
    return {"max_set_size": lb.max_set_size, "lower": [[float(a), float(b)] for a, b in zip(lb.lo, lb.hi)]}


# -- the table ------------------------------------------------------------------------------------


def _row(m: Method, b: dict[str, Any], r: dict[str, Any] | None, tube: tuple[float, int] | TrajectorySet,
         initial: tuple[float, float] | None = None) -> dict[str, Any]:
    """One row of the table; tube: (tube coverage, trajectories), or the test trajectories it is measured on (from `initial`)."""
    if isinstance(tube, TrajectorySet):
        tube = tube_coverage(r["hull"], tube, initial) if r else (float("nan"), 0)
    return {
        "name": m.name, "label": m.label, "method": m.kind, "kind": m.kind, "search": m.search, "loss": m.loss, "M": m.regions,
        "coverage": b["coverage"], "coverage_ci": b["coverage_ci"], "infinite_bound": bool(b.get("infinite")),
        "max_set_size": None if r is None else r["max_set_size"], "avg_time_s": None if r is None else r["avg_time_s"],
        "max_branches": None if r is None else r["max_branches"], "tube_coverage": tube[0], "tube_trajectories": tube[1],
    }


def table_markdown(rows: list[dict[str, Any]], config: Config) -> str:
    """Two paper-style blocks (time per subset, max set size) by method x M, then the full list."""
    ms = sorted({r["M"] for r in rows if r["method"] in ("state", "uniform", "select")})
    labels = list(dict.fromkeys(r["label"] for r in rows if r["method"] in ("state", "uniform", "select")))
    by = {(r["label"], r["M"]): r for r in rows}
    lines = [assumption_text(config.alpha), "", f"Max reachable set size over {config.steps} steps (position; hull over {config.subsets} subsets of "
             f"[{config.verify_initial[0]}, {config.verify_initial[1]}]) and average engine time per subset [ms]", ""]
    head = "| method | " + " | ".join(f"M={m} size" for m in ms) + " | " + " | ".join(f"M={m} ms" for m in ms) + " |"
    lines += [head, "|" + "---|" * (1 + 2 * len(ms))]
    for lab in labels:
        sizes = [_fmt(by[(lab, m)]["max_set_size"]) if (lab, m) in by else "" for m in ms]
        times = [_fmt(None if by[(lab, m)]["avg_time_s"] is None else 1e3 * by[(lab, m)]["avg_time_s"], ".1f") if (lab, m) in by else "" for m in ms]
        lines.append(f"| {lab} | " + " | ".join(sizes) + " | " + " | ".join(times) + " |")
    for r in rows:
        if r["method"] in ("time", "union"):
            t = None if r["avg_time_s"] is None else 1e3 * r["avg_time_s"]
            # A time-indexed bound has no M: the same figure stands in every column, as in the paper.
            lines.append(f"| {r['label']} | " + " | ".join([_fmt(r["max_set_size"])] * len(ms)) + " | "
                         + " | ".join([_fmt(t, ".1f")] * len(ms)) + " |")
    lines += ["", "All rows: bound coverage on the test split (95 % Clopper-Pearson interval) and the fraction of test "
              "trajectories from the verification initial set that stay in the reach tube.", "",
              *header("bounds", "M", "max set size", "avg ms / subset", "max branches", "coverage", "coverage 95% CI", "tube coverage (n)")]
    for r in rows:
        lines.append(f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['max_set_size'])}{' (infinite bound)' if r['infinite_bound'] else ''} | "
                     f"{_fmt(None if r['avg_time_s'] is None else 1e3 * r['avg_time_s'], '.1f')} | {_fmt(r['max_branches'], 'd')} | "
                     f"{_fmt(r['coverage'], '.4f')} | [{_fmt(r['coverage_ci'][0], '.4f')}, {_fmt(r['coverage_ci'][1], '.4f')}] | "
                     f"{_fmt(r['tube_coverage'], '.4f')} ({r['tube_trajectories']}) |")
    return "\n".join(lines) + "\n"


def _merge_markdown(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    out = ["", f"Merge policies for {rows[0]['bounds']}:", "", *header("policy", "max set size", "avg ms / subset", "max branches")]
    out += [f"| {r['policy']} | {_fmt(r['max_set_size'])} | {_fmt(1e3 * r['avg_time_s'], '.1f')} | {r['max_branches']} |" for r in rows]
    return "\n".join(out) + "\n"


def _gap_rows(run: Run, rows: list[dict[str, Any]], bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Both engine models and the adversarial lower bound for the baseline, the union bound and
    the best state-based bounds of each M: gap = computed max set size / lower bound's."""
    c = run.config
    picks = [r for r in rows if r["method"] in ("time", "union") and r["max_set_size"] is not None]
    for m in sorted({r["M"] for r in rows if r["method"] == "state"}):
        cands = [r for r in rows if r["method"] == "state" and r["M"] == m and r["max_set_size"] is not None]
        if cands:
            picks.append(min(cands, key=lambda r: r["max_set_size"]))
    picks += [r for r in rows if r["method"] == "select" and r["max_set_size"] is not None]
    lowers = run.fan_out("lower", [run.out / "lower" / f"{r['name']}.json" for r in picks], lower_bound_search,
                          [(run.controller_path(), bounds[r["name"]]) for r in picks], shared=c)
    out = []
    for r, lower in zip(run.bar(picks, "gap"), lowers):
        name = r["name"]
        # greedy merging keeps the Verisig-faithful model affordable here (opp costs ~10x more
        # branches on region bounds; the merge comparison above shows the policies' effect).
        verisig = run.reach(name, bounds[name], folder="verisig", model="verisig", merge="greedy")
        lb_size = lower["max_set_size"]
        # a set the Verisig-faithful model lost is stored as null: an infinite size, not a missing one
        loose = None if not verisig else float("inf") if verisig["max_set_size"] is None else verisig["max_set_size"]
        out.append({"name": name, "label": r["label"], "M": r["M"], "tight": r["max_set_size"],
                    "verisig": loose,
                    "verisig_avg_time_s": verisig["avg_time_s"] if verisig else None, "lower_bound": lb_size,
                    "gap_tight": r["max_set_size"] / lb_size if lb_size > 0 else None,
                    "gap_verisig": loose / lb_size if loose is not None and lb_size > 0 else None})
    return out


def _gap_markdown(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    out = ["", gap_text("max set size", "real trajectories", "max set size"), "",
           *header("bounds", "M", "tight model", "verisig model (greedy merge)", "lower bound", "gap (tight)", "gap (verisig)",
                   "verisig ms / subset")]
    out += [f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['tight'])} | {_fmt(r['verisig'])} | {_fmt(r['lower_bound'])} | "
            f"{_fmt(r['gap_tight'], '.3f')} | {_fmt(r['gap_verisig'], '.3f')} | {_fmt(None if r['verisig_avg_time_s'] is None else 1e3 * r['verisig_avg_time_s'], '.1f')} |"
            for r in rows]
    return "\n".join(out) + "\n"


def _motion_blur_rows(run: Run, trajs: TrajectorySet, test: TrajectorySet, rows: list[dict[str, Any]],
                      gap_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per M: the best 1-D state-based row (smallest max set size, with its gap from `gap_rows`)
    and the best 2-D partition (over the losses) with its reach set, tube coverage and gap."""
    c = run.config
    bounds = run.partition_bounds(trajs)
    gaps = {g["name"]: g["gap_tight"] for g in gap_rows}
    out = []
    for m in c.search_regions:
        one = min((r for r in rows if r["method"] == "state" and r["M"] == m and r["max_set_size"] is not None),
                  key=lambda r: r["max_set_size"], default=None)
        two = []
        for loss in c.losses:
            name = f"2d-dp-{loss}-M{m}"
            r = run.reach(name, bounds[name])
            if r is not None:
                tube = tube_coverage(r["hull"], test, c.verify_initial)
                two.append({"name": name, "loss": loss, "boxes": len(bounds[name]["boxes"]), "max_set_size": r["max_set_size"],
                            "status": r["status"], "coverage": bounds[name]["coverage"], "coverage_ci": bounds[name]["coverage_ci"],
                            "tube_coverage": tube[0], "tube_trajectories": tube[1], "bounds": bounds[name]})
        best2 = min(two, key=lambda r: r["max_set_size"], default=None)
        if best2 is not None:
            lb = run.lower(best2["name"], best2["bounds"])["max_set_size"]
            best2 = {**best2, "lower_bound": lb, "gap": best2["max_set_size"] / lb if lb > 0 else None}
        out.append({"M": m,
                    "one_d": None if one is None else {**{k: one[k] for k in ("name", "label", "max_set_size", "coverage", "coverage_ci",
                                                                               "tube_coverage", "tube_trajectories")}, "gap": gaps.get(one["name"])},
                    "two_d": best2})
    return out


def _motion_blur_markdown(rows: list[dict[str, Any]], c: Config) -> str:
    if not rows:
        return ""
    out = ["", f"Motion blur K = {c.motion_blur} (blur d_t = {c.blur} + K |v_t|): for each M the best 1-D partition on position "
           f"(smallest max set size over the searches and losses above) against the best 2-D partition over (position, velocity) "
           f"(exact guillotine DP on a 24 x 24 grid, best of {', '.join(l.upper() for l in c.losses)}); same data and splits, "
           f"tight model; gap = max set size / adversarial lower bound.", "",
           "| M | 1-D bounds | 1-D max set size | 1-D coverage | 1-D tube coverage (n) | 1-D gap "
           "| 2-D bounds (boxes) | 2-D max set size | 2-D coverage | 2-D tube coverage (n) | 2-D gap |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b = r["one_d"], r["two_d"]
        left = (f"{a['label']} | {_fmt(a['max_set_size'])} | {_fmt(a['coverage'])} | {_fmt(a['tube_coverage'])} ({a['tube_trajectories']}) | "
                f"{_fmt(a['gap'], '.3f')}") if a else "- | - | - | - | -"
        right = (f"DP + {b['loss'].upper()} ({b['boxes']}) | {_fmt(b['max_set_size'])}{status_note(b['status'])} | "
                 f"{_fmt(b['coverage'])} | {_fmt(b['tube_coverage'])} ({b['tube_trajectories']}) | {_fmt(b['gap'], '.3f')}") if b else "infinite bound | - | - | - | -"
        out.append(f"| {r['M']} | {left} | {right} |")
    return "\n".join(out) + "\n"


def _partition_figure(run: Run, test: TrajectorySet, rows: list[dict[str, Any]]) -> dict[str, str]:
    """partition_pv.png: the best 2-D partition of the section over (p, v), coloured by eta, test trajectories on top."""
    from ..conformal import Bounds
    from .figures import plot_partition

    best = min((r["two_d"] for r in rows if r["two_d"]), key=lambda r: r["max_set_size"], default=None)
    if best is None:
        return {}
    plot_partition(Bounds.from_json(best["bounds"]), test, run.out / "partition_pv.png", seed=run.config.seed,
                   title=f"{best['name']}: eta per box (motion blur K = {run.config.motion_blur}; max set size {best['max_set_size']:.4f})")
    return {"partition_pv": "partition_pv.png"}


def _figures(run: Run, trajs: TrajectorySet, test: TrajectorySet, bounds: dict[str, dict[str, Any]],
             best: dict[str, Any] | None, baseline: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, str]:
    """The report's PNGs; returns name -> file name (relative to the output folder)."""
    from ..conformal import Bounds
    from ..conformal.figure import plot_bounds_along_trajectory
    from ..mountain_car.figures import plot_perception_errors
    from .figures import plot_widths, tube_array, width

    c, out = run.config, run.out
    union = next((r for r in rows if r["method"] == "union"), None)
    figs: dict[str, str] = {}
    plot_perception_errors(trajs, out / "perception_errors.png")
    figs["perception_errors"] = "perception_errors.png"
    m3 = [r for r in bounds if r.startswith(f"{best['search']}-{best['loss']}-M3")] if best and best["method"] == "state" else []
    if m3 and not bounds[m3[0]].get("infinite") and not bounds["time"].get("infinite"):
        # The longest test trajectory shows the most regions.
        index = int(np.argmax(test.lengths))
        plot_bounds_along_trajectory(test, index, [Bounds.from_json(bounds[m3[0]]), Bounds.from_json(bounds["time"])],
                                     [f"{best['label']} M=3", "time-based baseline"], out / "bounds_m3.png")
        figs["bounds_m3"] = "bounds_m3.png"
    full: dict[str, np.ndarray] = {}
    for label, r in (("best: " + best["label"] + f" M={best['M']}" if best else "", best), ("time-based baseline", baseline)):
        if r is None or bounds[r["name"]].get("infinite"):
            continue
        res = run.reach(r["name"], bounds[r["name"]], folder="tubes", initial=c.tube_initial, subsets=c.tube_subsets)
        full[label] = width(tube_array(res["hull"]))
    if full:
        start = test.states[:, 0, 0]
        inside = test.subset(np.flatnonzero((start >= c.tube_initial[0]) & (start <= c.tube_initial[1])))
        observed = {f"spread of {inside.n} test trajectories": observed_width(inside)} if inside.n else {}
        # the table's sets (the verification set) with their adversarial lower bounds, where stage 5 computed them
        picks = [(r, lab) for r, lab in ((baseline, "time-based baseline"), (union, "union bound"),
                                         (best, f"best: {best['label']} M={best['M']}" if best else "")) if r and r["max_set_size"] is not None]
        table = {lab: width(tube_array(run.reach(r["name"], bounds[r["name"]])["hull"])) for r, lab in picks}
        lower = {}
        for r, lab in picks:
            path = out / "lower" / f"{r['name']}.json"
            if path.exists():
                lower[f"lower bound of {lab}"] = width(np.array(read_json(path)["lower"], dtype=np.float64))
        plot_widths([(f"from [{c.tube_initial[0]}, {c.tube_initial[1]}] ({c.tube_subsets} subsets)", full, observed),
                     (f"from [{c.verify_initial[0]}, {c.verify_initial[1]}] ({c.subsets} subsets: the table's)", table, lower)],
                    out / "reach_tubes.png",
                    title="Width of the position reach set against the step (tight model; dashed: adversarial lower bound / observed spread)")
        figs["reach_tubes"] = "reach_tubes.png"
    return figs


def observed_width(trajs: TrajectorySet) -> np.ndarray:
    """Per step, the spread (max - min) of the trajectories' positions there (NaN where none is valid)."""
    p = np.where(trajs.valid, trajs.states[:, :, 0], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a step no trajectory reaches
        return np.nanmax(p, axis=0) - np.nanmin(p, axis=0)
