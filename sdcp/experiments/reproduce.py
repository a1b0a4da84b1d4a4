"""`sdcp reproduce`: the paper's Table 1 for this project, end to end, resumable.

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

import dataclasses
import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..cluster import Local, RayCluster
from ..data import TrajectorySet, load
from ..errors import InputError
from ..io import read_json, write_json, write_text


@dataclass(frozen=True)
class Method:
    """One bound configuration of the table: method in state|uniform|time|union."""

    method: str
    search: str = ""
    loss: str = ""
    regions: int = 0

    @property
    def name(self) -> str:
        if self.method == "select":  # the partition chosen by its reach set among DP x losses x axes, this M
            return f"select-reach-M{self.regions}"
        if self.method == "state":
            return f"{self.search}-{self.loss}-M{self.regions}"
        if self.method == "uniform":
            return f"uniform-M{self.regions}"
        return self.method

    @property
    def label(self) -> str:
        if self.method == "state":
            return f"{self.search.upper()} + {self.loss.upper()}"
        if self.method == "select":
            return "Selected by reach"
        return {"uniform": "Uniform", "time": "Time-based baseline", "union": "Union bound"}[self.method]


@dataclass(frozen=True)
class Config:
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

    @staticmethod
    def quick_config(**overrides: Any) -> "Config":
        base = dict(n_trajectories=1000, uniform_regions=(1, 3, 7), searches=("ga", "dp"), losses=("etdl",),
                    search_regions=(3, 5), subsets=20, tube_subsets=100, quick=True)
        base.update(overrides)
        return Config(**base)

    def methods(self) -> list[Method]:
        out = [Method("uniform", regions=m) for m in self.uniform_regions]
        out += [Method("state", s, l, m) for s in self.searches for l in self.losses for m in self.search_regions]
        return out + [Method("time"), Method("union")]

    def left_out(self) -> str:
        full = Config()
        parts = []
        for f in ("n_trajectories", "uniform_regions", "searches", "losses", "search_regions", "subsets", "tube_subsets"):
            if getattr(self, f) != getattr(full, f):
                parts.append(f"{f} = {getattr(self, f)} (full run: {getattr(full, f)})")
        return "; ".join(parts)

    def to_json(self) -> dict[str, Any]:
        obj = json.loads(json.dumps(dataclasses.asdict(self)))
        if not self.motion_blur:  # config.json of a run without motion blur stays as it was
            del obj["motion_blur"]
        return obj



def _cached(path: Path, compute: Callable[[], Any], ledger: dict[str, float] | None = None, stage: str = "") -> Any:
    """The JSON at `path`, computing and writing it first when absent (resumable stages). The
    compute time is stored in the file (`compute_s`) and added to `ledger[stage]`, so the total
    of a resumed run still counts the work done before the interruption."""
    if path.exists():
        obj = read_json(path)
    else:
        t0 = time.perf_counter()
        obj = compute()
        obj["compute_s"] = time.perf_counter() - t0
        write_json(path, obj)
    if ledger is not None:
        ledger[stage] = ledger.get(stage, 0.0) + float(obj.get("compute_s", 0.0))
    return obj


@dataclass
class Run:
    """One reproduce run in one folder."""

    config: Config
    out: Path
    jobs: int = 0
    progress: bool = True
    executor: Local | RayCluster | None = None  # None: this machine
    timings: dict[str, float] = field(default_factory=dict)
    ran_on: dict[str, Any] = field(default_factory=dict)  # stage -> where it ran in this invocation

    def __post_init__(self) -> None:
        if self.executor is None:
            self.executor = Local(self.progress, self.jobs)
        # The model files first: a mistyped --controller / --perception must fail before the run
        # folder (and its config.json, which a corrected rerun would not match) exists.
        from ..mountain_car import load_controller, load_perception

        load_controller(self.controller_path())
        if self.config.perception:
            load_perception(self.config.perception)
        self.out.mkdir(parents=True, exist_ok=True)
        cfg_path = self.out / "config.json"
        cfg = self.config.to_json()
        if cfg_path.exists():
            old = read_json(cfg_path)
            if old != cfg:
                raise InputError(f"{self.out} holds a run with another configuration (see {cfg_path}); use a new --out folder")
        else:
            write_json(cfg_path, cfg)

    # -- stage 1 ----------------------------------------------------------------------------------
    def controller_path(self) -> str:
        from ..mountain_car import default_controller_path

        return self.config.controller or str(default_controller_path())

    def trajectories(self) -> TrajectorySet:
        path = self.out / "trajectories.npz"
        timing = self.out / "trajectories.time.json"
        if not path.exists():
            from ..mountain_car.collect import collect

            c = self.config
            t0 = time.perf_counter()
            kwargs: dict[str, Any] = {}
            if c.resolution is not None:
                kwargs["resolution"] = tuple(c.resolution)
            trajs = collect(n=c.n_trajectories, blur=c.blur, motion_blur=c.motion_blur, initial=c.data_initial, steps=c.steps, seed=c.seed,
                            controller=self.controller_path(), perception=c.perception or None, progress=self.progress,
                            executor=self.executor, **kwargs)
            self.ran_on["trajectories"] = self.executor.describe()  # type: ignore[union-attr]
            trajs.save(path)
            write_json(timing, {"compute_s": time.perf_counter() - t0})
        self.timings["collect_s"] = float(read_json(timing)["compute_s"]) if timing.exists() else 0.0
        return load(path)

    # -- stage 2 ----------------------------------------------------------------------------------
    def bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        from ..conformal import Calibration

        cal = Calibration(trajs, alpha=self.config.alpha, seed=self.config.seed)
        methods = self.config.methods()
        objs = self._fan_out("bounds", [self.out / "bounds" / f"{m.name}.json" for m in methods],
                             bound_configuration, [(m,) for m in methods], shared=cal)
        return {m.name: obj for m, obj in zip(methods, objs)}

    def partition_bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        """2-D bounds over (position, velocity): the exact guillotine DP for every loss and M, on the
        splits of stage 2 (same seed), with test coverage; name -> BOUNDS.json-like dict."""
        from ..conformal import PartitionCalibration

        c = self.config
        cal = PartitionCalibration(trajs, ["position", "velocity"], regions=c.search_regions, alpha=c.alpha, seed=c.seed)
        out: dict[str, dict[str, Any]] = {}
        for loss, m in self._bar([(l, m) for l in c.losses for m in c.search_regions], "partition bounds"):
            def compute(loss: str = loss, m: int = m) -> dict[str, Any]:
                try:
                    b = cal.state("dp", loss, m)
                except InputError as e:  # too few trajectories for this M
                    return {"kind": "partition", "infinite": True, "reason": str(e), "coverage": None, "coverage_ci": [None, None]}
                if not b.finite:  # no bound is no coverage: no figure, never a success
                    return {"kind": "partition", "infinite": True, "reason": b.unbounded(), "coverage": None, "coverage_ci": [None, None],
                            "eta": [None if not math.isfinite(e) else float(e) for e in b.eta[:, 0]]}
                rep = cal.coverage(b)
                obj = b.to_json()
                obj["coverage"] = float(rep.fraction)
                obj["coverage_ci"] = [float(x) for x in rep.interval]
                return obj
            out[f"2d-dp-{loss}-M{m}"] = _cached(self.out / "partition" / f"2d-dp-{loss}-M{m}.json", compute, self.timings, "partition_s")
        return out

    def _fan_out(self, stage: str, paths: list[Path], fn: Callable[..., dict[str, Any]], items: list[tuple[Any, ...]],
                 shared: Any = None) -> list[dict[str, Any]]:
        """The stage files at `paths`: the missing ones computed by fn(shared, *item) on the executor,
        each written (atomically) as its task finishes, so an interrupted run keeps what it finished."""
        todo = [i for i, path in enumerate(paths) if not path.exists()]
        if todo:
            ex = self.executor
            assert ex is not None
            ref = ex.put(shared)
            ex.map(timed, [(fn, ref, *items[i]) for i in todo], desc=stage, done=lambda j, obj: write_json(paths[todo[j]], obj))
            self.ran_on[stage] = ex.describe()
        objs = [read_json(path) for path in paths]
        self.timings[f"{stage}_s"] = self.timings.get(f"{stage}_s", 0.0) + sum(float(o.get("compute_s", 0.0)) for o in objs)
        return objs

    # -- stage 3 ----------------------------------------------------------------------------------
    def reach(self, name: str, bounds: dict[str, Any], *, folder: str = "reach", initial: tuple[float, float] | None = None,
              subsets: int | None = None, merge: str | None = None, model: str = "tight") -> dict[str, Any] | None:
        """Reach summary for one bound (None for an infinite bound); the tube hull is kept per step."""
        if bounds.get("infinite"):
            return None

        def compute() -> dict[str, Any]:
            obj = reach_summary(self.config, self.controller_path(), bounds, initial=initial, subsets=subsets, merge=merge,
                                model=model, threads=self.jobs, executor=self.executor)
            self.ran_on[folder] = self.executor.describe()  # type: ignore[union-attr]
            return {"name": name, **obj}
        return _cached(self.out / folder / f"{name}.json", compute, self.timings, f"{folder}_s")

    def _bar(self, items: list[Any], desc: str) -> Any:
        if not self.progress:
            return items
        from tqdm import tqdm

        return tqdm(items, desc=desc, unit="cfg", leave=False)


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
            "hull": [None if np.isnan(h).any() else h.tolist() for h in r.hull]}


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
                           "tube_coverage": _finite_or_none(tube_coverage(r["hull"], test, config.verify_initial)[0]) if r else None}
    return {"seed": int(seed), "methods": methods}


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def timed(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """fn(*args) with its compute time (`compute_s`): a stage's unit of work, wherever it runs."""
    t0 = time.perf_counter()
    obj = fn(*args)
    obj["compute_s"] = time.perf_counter() - t0
    return obj


def bound_configuration(cal: Any, m: Method) -> dict[str, Any]:
    """One bound configuration (stage 2): its BOUNDS.json object with the test coverage."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            if m.method == "state":
                b = cal.state(m.search, m.loss, m.regions, allow_infinite=True)
            elif m.method == "uniform":
                b = cal.uniform(m.regions, allow_infinite=True)
            else:
                b = cal.run(m.method, allow_infinite=True)
        except InputError as e:  # too few trajectories for this M: the bound is infinite
            return {"kind": "time" if m.method in ("time", "union") else "region", "infinite": True,
                    "reason": str(e), "coverage": None, "coverage_ci": [None, None]}
    if not b.finite:  # no bound is no coverage: no figure, never a success
        return {"kind": b.kind, "infinite": True, "reason": b.unbounded(), "coverage": None, "coverage_ci": [None, None],
                "eta": [None if not math.isfinite(e) else float(e) for e in b.eta]}
    rep = cal.coverage(b)
    obj = b.to_json()
    obj["coverage"] = float(rep.fraction)
    obj["coverage_ci"] = [float(x) for x in rep.interval]
    return obj


def selected_configuration(shared: tuple[Config, str, TrajectorySet], m: int) -> dict[str, Any]:
    """The "selected by reach" bound of M (stage 2): among DP x the losses over position, velocity and
    both, the partition whose reach set (eta of the region split, 4 subsets) is smallest, calibrated on
    the bound split (sdcp.conformal.select); its BOUNDS.json object with the test coverage."""
    from ..conformal.select import Selection, Setting

    c, controller, trajs = shared
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            setting = Setting.mountain_car(controller, c.verify_initial, c.steps, subsets=4)
            sel = Selection(trajs, setting, ["position", "velocity"], regions=(m,), searches=["dp"], losses=c.losses,
                            alpha=c.alpha, seed=c.seed)
            b = sel.calibrate(sel.select())
        except InputError as e:  # too few trajectories for this M
            return {"kind": "region", "infinite": True, "reason": str(e), "coverage": None, "coverage_ci": [None, None]}
    if not b.finite:
        return {"kind": b.kind, "infinite": True, "reason": b.unbounded(), "coverage": None, "coverage_ci": [None, None]}
    obj = b.to_json()
    obj["coverage"] = float(b.info["coverage"]["fraction"])
    obj["coverage_ci"] = [float(x) for x in b.info["coverage"]["interval"]]
    return obj


def lower_bound_search(config: Config, controller: str, bounds: dict[str, Any]) -> dict[str, Any]:
    """One adversarial lower-bound search (stage 5) from the verification initial set."""
    from ..verify.lower_bound import lower_bound

    c = config
    lb = lower_bound(controller, bounds, initial=c.verify_initial, subsets=c.subsets, steps=c.steps, seed=c.seed)
    return {"max_set_size": lb.max_set_size, "lower": [[float(a), float(b)] for a, b in zip(lb.lo, lb.hi)]}


def tube_coverage(hull: list[Any], trajs: TrajectorySet, initial: tuple[float, float]) -> tuple[float, int]:
    """Fraction of the trajectories starting in `initial` whose states lie in the per-step hull at every
    valid step (position and velocity), and how many such trajectories there are."""
    start = trajs.states[:, 0, 0]
    sel = (start >= initial[0]) & (start <= initial[1])
    n = int(sel.sum())
    if n == 0:
        return float("nan"), 0
    h = np.array([np.full((2, 2), np.nan) if x is None else x for x in hull])  # (T+1, 2, 2)
    steps = min(h.shape[0], trajs.states.shape[1])
    s = trajs.states[sel, :steps]  # (n, steps, 2)
    valid = trajs.valid[sel, :steps]
    inside = (s >= h[None, :steps, :, 0]) & (s <= h[None, :steps, :, 1])
    ok = np.all(inside.all(axis=2) | ~valid, axis=1)
    return float(ok.mean()), n


# -- the table ------------------------------------------------------------------------------------


def _row(m: Method, b: dict[str, Any], r: dict[str, Any] | None, tube: tuple[float, int]) -> dict[str, Any]:
    return {
        "name": m.name, "label": m.label, "method": m.method, "search": m.search, "loss": m.loss, "M": m.regions,
        "coverage": b["coverage"], "coverage_ci": b["coverage_ci"], "infinite_bound": bool(b.get("infinite")),
        "max_set_size": None if r is None else r["max_set_size"], "avg_time_s": None if r is None else r["avg_time_s"],
        "max_branches": None if r is None else r["max_branches"], "tube_coverage": tube[0], "tube_trajectories": tube[1],
    }


def _fmt(x: Any, spec: str = ".4f") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else "nan"
    return format(x, spec)


def opening_text(alpha: float, study: str) -> str:
    """table.md's first paragraph: what the tables show and what every figure in them assumes."""
    return (f"{study}: what these tables show. Each bound (a method of calibrating the perception error, and M its number of "
            "regions) is calibrated on trajectories, its reach set is proved by the engine, and its size is compared with the "
            "time-based baseline's; each bound's test coverage is measured on held-out trajectories. The guarantee rests on "
            "exchangeability of calibration and deployment trajectories (the same distribution, in any order), and it is "
            f"marginal over the calibration draw: the coverage >= {1 - float(alpha):g} holds on average over calibration sets, "
            "not for each one, so one draw's coverage scatters around it and a small difference between two methods on one "
            "draw may not survive another (the re-drawn calibrations, where run with --draws, say which do).\n\n")


def assumption_text(alpha: float) -> str:
    """What every reach set and verdict of a table rests on (stated once, at its head)."""
    from ..verify.commands import guarantee_text

    return (f"Every reach set below contains the deployment trajectories from its initial set {guarantee_text(alpha)} "
            "(the paper's guarantee: the perception errors stay within the conformal bounds at every step). "
            "Coverage columns are measured on held-out test trajectories; '-' is no bound (infinite or null somewhere), never covered.")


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
              "| bounds | M | max set size | avg ms / subset | max branches | coverage | coverage 95% CI | tube coverage (n) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['max_set_size'])}{' (infinite bound)' if r['infinite_bound'] else ''} | "
                     f"{_fmt(None if r['avg_time_s'] is None else 1e3 * r['avg_time_s'], '.1f')} | {_fmt(r['max_branches'], 'd')} | "
                     f"{_fmt(r['coverage'], '.4f')} | [{_fmt(r['coverage_ci'][0], '.4f')}, {_fmt(r['coverage_ci'][1], '.4f')}] | "
                     f"{_fmt(r['tube_coverage'], '.4f')} ({r['tube_trajectories']}) |")
    return "\n".join(lines) + "\n"


def table_csv(rows: list[dict[str, Any]]) -> str:
    import csv
    import io

    keys = ["name", "label", "method", "search", "loss", "M", "max_set_size", "avg_time_s", "max_branches",
            "coverage", "coverage_ci_lo", "coverage_ci_hi", "tube_coverage", "tube_trajectories", "infinite_bound"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**{k: r.get(k) for k in keys}, "coverage_ci_lo": r["coverage_ci"][0], "coverage_ci_hi": r["coverage_ci"][1]})
    return buf.getvalue()


# -- the whole run --------------------------------------------------------------------------------


def reproduce(config: Config, out: str | Path, jobs: int = 0, progress: bool = True, log: Callable[[str], None] = print,
              executor: Local | RayCluster | None = None, draws: int = 0) -> dict[str, Any]:
    """Run (or resume) every stage, on `executor` (None: this machine); returns summary.json's content.
    draws > 0: then the table's bounds and reach sets over that many re-drawn calibrations (sdcp.experiments.draws)."""
    t_start = time.perf_counter()
    run = Run(config, Path(out), jobs, progress, executor)
    c = config
    if c.quick:
        log(f"quick run; left out of the full configuration: {c.left_out()}")
    log(f"[1/5] trajectories: {c.n_trajectories} (blur {c.blur}{f' + {c.motion_blur} |v|' if c.motion_blur else ''}, initial {list(c.data_initial)}, {c.steps} steps)")
    trajs = run.trajectories()
    from ..conformal import make_splits

    test = trajs.subset(make_splits(trajs.n, c.seed).test)  # the split Calibration uses (same seed)
    log(f"[2/5] bounds: {len(c.methods())} configurations")
    bounds = run.bounds(trajs)
    log(f"[3/5] reach sets: {c.subsets} subsets x {c.steps} steps each ({c.merge} merging, tight model)")
    rows = []
    reach: dict[str, dict[str, Any] | None] = {}
    for m in run._bar(c.methods(), "reach"):
        reach[m.name] = run.reach(m.name, bounds[m.name])
        hull = reach[m.name]["hull"] if reach[m.name] else None
        rows.append(_row(m, bounds[m.name], reach[m.name], tube_coverage(hull, test, c.verify_initial) if hull else (float("nan"), 0)))
    chosen = [Method("select", "dp", "", m) for m in c.search_regions]  # beside the loss-based rows, one per M
    for m, b in zip(chosen, run._fan_out("bounds", [run.out / "bounds" / f"{m.name}.json" for m in chosen], selected_configuration,
                                         [(m.regions,) for m in chosen], shared=(c, run.controller_path(), trajs))):
        bounds[m.name], reach[m.name] = b, run.reach(m.name, b)
        hull = reach[m.name]["hull"] if reach[m.name] else None
        rows.append(_row(m, b, reach[m.name], tube_coverage(hull, test, c.verify_initial) if hull else (float("nan"), 0)))

    state_rows = [r for r in rows if r["method"] == "state" and r["max_set_size"] is not None]
    best = min(state_rows or [r for r in rows if r["method"] == "uniform" and r["max_set_size"] is not None],
               key=lambda r: r["max_set_size"], default=None)
    baseline = next(r for r in rows if r["method"] == "time")

    log(f"[4/5] merge policies {list(c.merge_policies)} for the best state-based bounds ({best['name'] if best else 'none'})")
    merge_rows = []
    if best is not None:
        for policy in c.merge_policies:
            r = run.reach(f"{best['name']}-{policy}", bounds[best["name"]], folder="merge", merge=policy)
            merge_rows.append({"policy": policy, "bounds": best["name"], "max_set_size": r["max_set_size"],
                               "avg_time_s": r["avg_time_s"], "max_branches": r["max_branches"]})

    log("[5/5] gap: the Verisig-faithful model and adversarial lower bounds for the baseline and the best bounds per M")
    gap_rows = _gap_rows(run, rows, bounds)

    figures = _figures(run, trajs, test, bounds, best, baseline, rows)
    blur_rows: list[dict[str, Any]] = []
    if c.motion_blur:
        log(f"[motion blur] K = {c.motion_blur}: the best 1-D partitions on position against 2-D (position, velocity) partitions, same M")
        blur_rows = _motion_blur_rows(run, trajs, test, rows, gap_rows)
        figures.update(_partition_figure(run, test, blur_rows))
    regions = {r["name"]: region_coverage(bounds[r["name"]], test) for r in rows}
    draw_stats, draw_seeds = _draws(run, trajs, [r for r in rows if r["method"] != "select"], draws, log)
    summary = {
        "sdcp_version": __version__,
        "models": {k: trajs.meta.get(k) for k in ("controller", "perception")},  # paths and sha256 (`sdcp models`)
        "baseline": {k: baseline[k] for k in ("max_set_size", "avg_time_s", "coverage", "tube_coverage", "max_branches")},
        "union": next({k: r[k] for k in ("max_set_size", "avg_time_s", "coverage", "tube_coverage")} for r in rows if r["method"] == "union"),
        "methods": [{k: r[k] for k in ("search", "loss", "M", "max_set_size", "avg_time_s", "coverage", "tube_coverage", "max_branches", "label", "name")}
                    for r in rows if r["method"] in ("state", "uniform", "select")],
        "best": best["name"] if best else None,
        "merge": merge_rows,
        "gap": gap_rows,
        "figures": figures,
        **({"motion_blur": {"K": c.motion_blur, "rows": blur_rows}} if c.motion_blur else {}),
        "region_coverage": regions,
        **({"draws": {"seeds": draw_seeds, "methods": draw_stats}} if draws else {}),
        "config": c.to_json(),
        "left_out": c.left_out(),
        "ran_on": {stage: run.ran_on.get(stage, "an earlier invocation (resumed)")
                   for stage in ("trajectories", "bounds", "reach", "merge", "lower", "verisig", "tubes")},
        "timings": {**run.timings, "this_invocation_s": time.perf_counter() - t_start,
                    "total_compute_s": sum(run.timings.values())},
    }
    from . import draws as redraw, paper

    text = (opening_text(c.alpha, "Mountain Car") + table_markdown(rows, c) + _merge_markdown(merge_rows) + _gap_markdown(gap_rows)
            + _motion_blur_markdown(blur_rows, c) + region_markdown(rows, bounds, regions)
            + (paper.markdown(rows, gap_rows) if paper.comparable(c.steps, c.verify_initial) else "")
            + (redraw.markdown(draw_stats, draw_seeds, DRAWS_WHAT) if draws else ""))
    write_text(run.out / "table.md", text)
    write_text(run.out / "table.csv", table_csv(rows))
    write_json(run.out / "summary.json", summary)
    return summary


DRAWS_WHAT = "per method the max set size (tight model, the verification set in its subsets) and the bound's test coverage"


def draw_rows(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """The table's rows as (name, label) for the draws section; a caller may add its own."""
    return [(r["name"], f"{r['label']}{', M=' + str(r['M']) if r['M'] else ''}") for r in rows]


def _draws(run: Run, trajs: TrajectorySet, rows: list[dict[str, Any]], k: int,
           log: Callable[[str], None]) -> tuple[list[dict[str, Any]], list[int]]:
    """The table over k re-drawn calibrations (one unit of work per draw); ([], []) for k = 0."""
    if not k:
        return [], []
    from . import draws as redraw

    c = run.config
    ex = run.executor
    seeds = redraw.seeds(c.seed, k)
    log(f"[draws] {k} re-drawn calibrations (split seeds {seeds[0]}..{seeds[-1]}): {len(c.methods())} bounds and reach sets each")
    # several draws at once in a pool: one engine thread each; one at a time here: all of them
    threads = 1 if not isinstance(ex, Local) or ex.workers > 1 else run.jobs
    objs = redraw.run_draws(run.out, ex, mountain_car_draw, (c, run.controller_path(), trajs, threads), seeds, run.timings)
    run.ran_on["draws"] = ex.describe()  # type: ignore[union-attr]
    return redraw.summarise(objs, draw_rows(rows)), seeds


def region_coverage(bound: dict[str, Any], test: TrajectorySet) -> list[dict[str, Any]] | None:
    """Per region (or box) of a finite state-dependent bound: how many test trajectories visit it and
    the fraction of those whose error stays within its eta at every visit (None for time bounds)."""
    if bound.get("infinite") or bound.get("kind") not in ("region", "partition"):
        return None
    from ..conformal import Bounds
    from ..conformal.coverage import coverage

    b = Bounds.from_json(bound)
    rep = coverage(b, test).to_dict()
    where = ([[float(b.edges[i]), float(b.edges[i + 1])] for i in range(b.regions)] if b.kind == "region"
             else [np.asarray(box).tolist() for box in b.boxes])
    return [{"where": w, "visitors": int(v), "coverage": None if v == 0 else 1.0 - float(r)}
            for w, v, r in zip(where, rep["visit_count"], rep["violation_rate_among_visitors"])]


def region_markdown(rows: list[dict[str, Any]], bounds: dict[str, dict[str, Any]], regions: dict[str, Any]) -> str:
    """Per-region test coverage beside the marginal one, for every state-dependent row."""
    lines = []
    for r in rows:
        per = regions.get(r["name"])
        if not per:
            continue
        cells = "; ".join(f"{_where(p['where'])} {_fmt(p['coverage'], '.3f')} ({p['visitors']})" for p in per)
        low = min((p["coverage"] for p in per if p["coverage"] is not None), default=None)
        lines.append(f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['coverage'])} | {_fmt(low, '.3f')} | {cells} |")
    if not lines:
        return ""
    return "\n".join(["", "Per-region test coverage: the bounds are marginal (over all trajectories, all regions together); "
                      "per region, the fraction of the test trajectories that visit it (how many: in brackets) whose error "
                      "stays within that region's bound at every visit - where a bound is loose (near 1) or tight. The paper's "
                      "Proposition 2 bounds each region's violations over all trajectories by its level (the levels sum to "
                      "alpha), so each region covers more than the marginal does; among its visitors alone the rate may be "
                      "higher.", "",
                      "| bounds | M | marginal coverage | lowest region | per region: coverage (visitors) |", "|---|---|---|---|---|"]
                     + lines) + "\n"


def _where(w: list[Any]) -> str:
    """A region [lo, hi] or a box [[lo, hi], ...] in few characters."""
    if w and isinstance(w[0], list):
        return " x ".join(f"[{a:.3g}, {b:.3g}]" for a, b in w) + ":"
    return f"[{w[0]:.3g}, {w[1]:.3g}]:"


def _merge_markdown(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    out = ["", f"Merge policies for {rows[0]['bounds']}:", "", "| policy | max set size | avg ms / subset | max branches |", "|---|---|---|---|"]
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
    lowers = run._fan_out("lower", [run.out / "lower" / f"{r['name']}.json" for r in picks], lower_bound_search,
                          [(run.controller_path(), bounds[r["name"]]) for r in picks], shared=c)
    out = []
    for r, lower in zip(run._bar(picks, "gap"), lowers):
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


def _lower(run: Run, name: str, bounds: dict[str, Any]) -> dict[str, Any]:
    """The adversarial lower bound (lower/NAME.json) of one bound from the verification initial set."""
    return run._fan_out("lower", [run.out / "lower" / f"{name}.json"], lower_bound_search,
                        [(run.controller_path(), bounds)], shared=run.config)[0]


def _gap_markdown(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    out = ["", "How far from the truth: max set size of both engine models against an adversarial lower bound "
           "(real trajectories; the true max set size lies between the lower bound and each model's figure).", "",
           "| bounds | M | tight model | verisig model (greedy merge) | lower bound | gap (tight) | gap (verisig) | verisig ms / subset |",
           "|---|---|---|---|---|---|---|---|"]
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
            lb = _lower(run, best2["name"], best2["bounds"])["max_set_size"]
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
        right = (f"DP + {b['loss'].upper()} ({b['boxes']}) | {_fmt(b['max_set_size'])}{'' if b['status'] == 'ok' else ' (' + b['status'] + ')'} | "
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
