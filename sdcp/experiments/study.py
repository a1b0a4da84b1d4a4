"""One study pipeline (`sdcp reproduce`, every world): the stages over a world and a configuration.

Stages (each result a file in the output folder, written atomically; a rerun skips what exists):
  1. data      trajectories.npz (and the world's test runs): `Study.data`
  2. bounds    bounds/NAME.json, every method's conformal bound with its test coverage: `Study.bounds`
  3. reach     reach/NAME.json, the reach set of each bound from the verification set: `Study.rows`
  4. merges    merge/NAME-POLICY.json, the merge policies for the best bound: `Study.merges`
  5. gap       lower/NAME.json (the adversarial lower bound, sdcp.verify.adversarial) and
               verisig/NAME.json (the Verisig-faithful model): `Study.gap`
  6. figures, table.md, table.csv, summary.json; with --draws, the re-drawn calibrations (sdcp.experiments.draws)
A world's study is a configuration (a `StudyConfig`) and a `Study` subclass that says what each
stage computes there (sdcp.experiments.reproduce: Mountain Car; sdcp.experiments.pendulum_study: the
pendulum); `Study.run` is the one driver. The shared parts (Method, the tables' pieces, tube coverage,
caching and fan-out of units of work) live here once. The ARCH-COMP perception study
(sdcp.arch.perception) makes its bounds, their coverage, labels, numbers and table head with these
pieces (Method, made, coverage_fields, row_label, finite_or_none, _fmt, header) but keeps its own
driver: it is a section of `sdcp arch` (no run folder, stages or tables of its own), per setting and
bound an analysis with bisection and a sampled soundness check.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np

from ..data import TrajectorySet, load
from ..errors import InputError
from ..io import read_json, write_json, write_text

LABELS = {"uniform": "Uniform", "time": "Time-based baseline", "union": "Union bound"}


@dataclass(frozen=True)
class Method:
    """One bound of a study's table: its kind (time | union | uniform | state | select, or a world's
    own), the search and loss of a searched partition, M regions; `text` names a world's own kinds."""

    kind: str
    search: str = ""
    loss: str = ""
    regions: int = 0
    text: str = ""  # the label ("" = the kind's usual one)
    stem: str = ""  # the name before -M<regions> ("" = search-loss for "state", else the kind)

    @property
    def name(self) -> str:
        stem = self.stem or (f"{self.search}-{self.loss}" if self.kind == "state" else self.kind)
        return f"{stem}-M{self.regions}" if self.regions else stem

    @property
    def label(self) -> str:
        if self.text:
            return self.text
        if self.kind == "state":
            return f"{self.search.upper()} + {self.loss.upper()}"
        return LABELS[self.kind]


@dataclass(frozen=True)
class StudyConfig:
    """What every study's configuration has besides its fields: the quick run and what it leaves out."""

    QUICK: ClassVar[dict[str, Any]] = {}
    LEFT_OUT: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def quick_config(cls, **overrides: Any) -> Any:
        return cls(**{**cls.QUICK, "quick": True, **overrides})

    def left_out(self) -> str:
        full = type(self)()
        return "; ".join(f"{f} = {getattr(self, f)} (full run: {getattr(full, f)})" for f in self.LEFT_OUT
                         if getattr(self, f) != getattr(full, f))

    def to_json(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


# -- numbers and tables ---------------------------------------------------------------------------


def _fmt(x: Any, spec: str = ".4f") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else "nan"
    return format(x, spec)


def table_csv(rows: list[dict[str, Any]], keys: list[str]) -> str:
    """table.csv: one line per row, the coverage interval in two columns."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**{k: r.get(k) for k in keys}, "coverage_ci_lo": r["coverage_ci"][0], "coverage_ci_hi": r["coverage_ci"][1]})
    return buf.getvalue()


def header(*columns: str) -> list[str]:
    """A markdown table's head and rule."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def status_note(status: str) -> str:
    """After a figure: nothing where the engine finished, else its status in brackets."""
    return "" if status == "ok" else f" ({status})"


def gap_text(size: str, runs: str, true_size: str) -> str:
    """The sentence over a study's gap table: the engine models' `size` against the adversarial lower
    bound (sdcp.verify.adversarial.system_lower_bound: patterns, samples and gradient ascent over `runs`)."""
    return (f"How far from the truth: {size} of both engine models against an adversarial lower bound ({runs}; the true "
            f"{true_size} lies between the lower bound and each model's figure).")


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
                      *header("bounds", "M", "marginal coverage", "lowest region", "per region: coverage (visitors)")]
                     + lines) + "\n"


def _where(w: list[Any]) -> str:
    """A region [lo, hi] or a box [[lo, hi], ...] in few characters."""
    if w and isinstance(w[0], list):
        return " x ".join(f"[{a:.3g}, {b:.3g}]" for a, b in w) + ":"
    return f"[{w[0]:.3g}, {w[1]:.3g}]:"


def row_label(r: dict[str, Any]) -> str:
    """A row's label with its M, for a line of prose (the draws, a table's notes)."""
    return f"{r['label']}{', M=' + str(r['M']) if r['M'] else ''}"


def draw_rows(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """The table's rows as (name, label) for the draws section."""
    return [(r["name"], row_label(r)) for r in rows]


# -- reach sets -----------------------------------------------------------------------------------


def hull_array(stored: list[Any], n: int = 2) -> np.ndarray:
    """A stored hull (per step [[lo, hi], ...] or None) -> (T+1, n, 2), NaN where the engine stopped."""
    return np.array([np.full((n, 2), np.nan) if h is None else h for h in stored], dtype=np.float64)


def stored_hull(hull: np.ndarray) -> list[Any]:
    """A reach result's hull (T+1, n, 2) as stored: per step [[lo, hi], ...], None where the engine stopped."""
    return [None if np.isnan(h).any() else h.tolist() for h in hull]


def lost_as_inf(size: float | None) -> float:
    """A stored max set size: null (JSON) where the engine lost the set, which is an infinite size."""
    return float("inf") if size is None else float(size)


def finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def tube_coverage(hull: list[Any], trajs: TrajectorySet, initial: tuple[float, float] | None = None) -> tuple[float, int]:
    """Fraction of the trajectories (those whose first variable starts in `initial`, or all) whose
    states lie in the stored per-step hull at every valid step, and how many trajectories there are."""
    from ..verify.sampled import tube_coverage as inside

    if initial is not None:
        start = trajs.states[:, 0, 0]
        trajs = trajs.subset(np.flatnonzero((start >= initial[0]) & (start <= initial[1])))
    if trajs.n == 0:
        return float("nan"), 0
    return inside(hull_array(hull, trajs.states.shape[2]), trajs.states, trajs.lengths), trajs.n


def coverage_fields(rep: Any) -> dict[str, Any]:
    """A coverage report's fraction and 95 % interval, as the tables store them."""
    return {"coverage": float(rep.fraction), "coverage_ci": [float(x) for x in rep.interval]}


def calibrated(b: Any, cal: Any) -> dict[str, Any]:
    """A finite bound's BOUNDS.json object with its coverage on the calibration's test split."""
    return {**b.to_json(), **coverage_fields(cal.coverage(b))}


def no_bound(reason: str, **extra: Any) -> dict[str, Any]:
    """A bound stage's object for no bound (infinite, or too few trajectories): no coverage, never a success."""
    return {**extra, "infinite": True, "reason": reason, "coverage": None, "coverage_ci": [None, None]}


def made(make: Callable[[], tuple[Any, Any]], kind: str = "") -> tuple[Any, Any, dict[str, Any] | None]:
    """make() -> (Bounds, its calibration), its warnings silenced: (bound, calibration, None), or
    (None, None, no bound's object) where it makes none (too few trajectories, or infinite somewhere).
    kind: what an error's object says it is (and an infinite bound's object then keeps its kind and
    eta); "" for neither."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            b, cal = make()
        except InputError as e:  # too few trajectories for this M: no bound
            return None, None, no_bound(str(e), **({"kind": kind} if kind else {}))
    if not b.finite:  # no bound is no coverage: no figure, never a success
        extra = {"kind": b.kind, "eta": [float(e) if math.isfinite(e) else None for e in np.ravel(b.eta)]} if kind else {}
        return None, None, no_bound(b.unbounded(), **extra)
    return b, cal, None


def bound_object(make: Callable[[], tuple[Any, Any]], kind: str = "") -> dict[str, Any]:
    """One bound of a table (stage 2, and each re-drawn calibration): make() -> (Bounds, its
    calibration); its BOUNDS.json object with the test coverage, or no bound (`made`; kind: its)."""
    b, cal, none = made(make, kind)
    return none if b is None else calibrated(b, cal)


def selected(calibrate: Callable[[], Any], **extra: Any) -> dict[str, Any]:
    """The partition selected by its reach set (sdcp.conformal.select): `calibrate()` returns it,
    calibrated; its BOUNDS.json object with the test coverage the selection measured."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            b = calibrate()
        except InputError as e:  # too few trajectories for this M
            return no_bound(str(e), **extra)
    if not b.finite:
        return no_bound(b.unbounded(), **({"kind": b.kind} if extra else {}))
    cov = b.info["coverage"]
    return {**b.to_json(), "coverage": float(cov["fraction"]), "coverage_ci": [float(x) for x in cov["interval"]]}


# -- the stages' files ----------------------------------------------------------------------------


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


def timed(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """fn(*args) with its compute time (`compute_s`): a stage's unit of work, wherever it runs."""
    t0 = time.perf_counter()
    obj = fn(*args)
    obj["compute_s"] = time.perf_counter() - t0
    return obj


@dataclass
class Data:
    """Stage 1's result: the calibration trajectories, the runs the tubes' coverage is measured on,
    and the calibrations' test split (the seed's)."""

    trajs: TrajectorySet
    tests: TrajectorySet
    split_test: TrajectorySet


@dataclass
class Study:
    """One study run in one folder; a world's subclass fills in the stages (module docstring)."""

    config: Any
    out: Path
    jobs: int = 0
    progress: bool = True
    executor: Any = None  # None: this machine
    log: Callable[[str], None] = print
    timings: dict[str, float] = field(default_factory=dict)
    ran_on: dict[str, Any] = field(default_factory=dict)  # stage -> where it ran in this invocation

    title: ClassVar[str] = ""
    draws_what: ClassVar[str] = ""

    def __post_init__(self) -> None:
        from ..cluster import Local

        if self.executor is None:
            self.executor = Local(self.progress, self.jobs)
        self.prepare()  # the model files first: a mistyped one fails before the run folder exists
        self.out.mkdir(parents=True, exist_ok=True)
        cfg_path, cfg = self.out / "config.json", self.config_json()
        if cfg_path.exists():
            if read_json(cfg_path) != cfg:
                raise InputError(f"{self.out} holds a run with another configuration (see {cfg_path}); use a new --out folder")
        else:
            write_json(cfg_path, cfg)

    # -- what a world says ------------------------------------------------------------------------
    def prepare(self) -> None:
        """Load (and so check) the world's models."""

    def config_json(self) -> dict[str, Any]:
        return self.config.to_json()

    def data(self) -> Data:
        raise NotImplementedError

    def bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        raise NotImplementedError

    def rows(self, data: Data, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        raise NotImplementedError

    def best(self, rows: list[dict[str, Any]]) -> Any:
        raise NotImplementedError

    def merge_target(self, best: Any) -> str | None:
        """The bound whose merge policies are compared (None: none)."""
        raise NotImplementedError

    def merge_row(self, policy: str, name: str, r: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def gap(self, rows: list[dict[str, Any]], best: Any, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        raise NotImplementedError

    def figures(self, res: "Results") -> dict[str, str]:
        raise NotImplementedError

    def sections(self, res: "Results") -> None:
        """Optional sections after the figures (into res.extra)."""

    def draw_unit(self) -> Callable[..., dict[str, Any]]:
        """One re-drawn calibration, fn(shared, seed) (a module-level function: a unit of work anywhere)."""
        raise NotImplementedError

    def draw_shared(self, data: Data, threads: int) -> Any:
        raise NotImplementedError

    def summary(self, res: "Results") -> dict[str, Any]:
        raise NotImplementedError

    def markdown(self, res: "Results") -> str:
        raise NotImplementedError

    def after_regions(self, res: "Results") -> str:
        return ""

    def reach_summary(self, bound: dict[str, Any], **options: Any) -> dict[str, Any]:
        raise NotImplementedError

    # -- shared machinery -------------------------------------------------------------------------
    def cached(self, path: Path, compute: Callable[[], Any], stage: str) -> Any:
        return _cached(path, compute, self.timings, stage)

    def collected(self, name: str, make: Callable[[], TrajectorySet]) -> TrajectorySet:
        """NAME.npz, collected by make() when absent; its collection time in NAME.time.json."""
        path, timing = self.out / f"{name}.npz", self.out / f"{name}.time.json"
        if not path.exists():
            t0 = time.perf_counter()
            make().save(path)
            write_json(timing, {"compute_s": time.perf_counter() - t0})
        self.timings["collect_s"] = self.timings.get("collect_s", 0.0) + (float(read_json(timing)["compute_s"]) if timing.exists() else 0.0)
        return load(path)

    def fan_out(self, stage: str, paths: list[Path], fn: Callable[..., dict[str, Any]], items: list[tuple[Any, ...]],
                shared: Any = None) -> list[dict[str, Any]]:
        """The stage files at `paths`: the missing ones computed by fn(shared, *item) on the executor,
        each written (atomically) as its task finishes, so an interrupted run keeps what it finished."""
        todo = [i for i, path in enumerate(paths) if not path.exists()]
        if todo:
            ex = self.executor
            ref = ex.put(shared)
            ex.map(timed, [(fn, ref, *items[i]) for i in todo], desc=stage, done=lambda j, obj: write_json(paths[todo[j]], obj))
            self.ran_on[stage] = ex.describe()
        objs = [read_json(path) for path in paths]
        self.timings[f"{stage}_s"] = self.timings.get(f"{stage}_s", 0.0) + sum(float(o.get("compute_s", 0.0)) for o in objs)
        return objs

    def reach(self, name: str, bound: dict[str, Any], *, folder: str = "reach", **options: Any) -> dict[str, Any] | None:
        """Reach summary (FOLDER/NAME.json) for one bound (None for an infinite bound); options: the world's reach_summary."""
        if bound.get("infinite"):
            return None

        def compute() -> dict[str, Any]:
            obj = self.reach_summary(bound, **options)
            self.ran_on[folder] = self.executor.describe()
            return {"name": name, **obj}
        return self.cached(self.out / folder / f"{name}.json", compute, f"{folder}_s")

    def bar(self, items: list[Any], desc: str) -> Any:
        if not self.progress:
            return items
        from tqdm import tqdm

        return tqdm(items, desc=desc, unit="cfg", leave=False)

    def merges(self, best: Any, bounds: dict[str, dict[str, Any]], **options: Any) -> list[dict[str, Any]]:
        """Stage 4: the merge policies for the merge target."""
        name = self.merge_target(best)
        if name is None:
            return []
        return [self.merge_row(policy, name, self.reach(f"{name}-{policy}", bounds[name], folder="merge", merge=policy, **options))
                for policy in self.config.merge_policies]

    def draws(self, data: Data, rows: list[dict[str, Any]], k: int) -> tuple[list[dict[str, Any]], list[int]]:
        """The table over k re-drawn calibrations (one unit of work per draw); ([], []) for k = 0."""
        if not k:
            return [], []
        from ..cluster import Local
        from . import draws as redraw

        ex = self.executor
        seeds = redraw.seeds(self.config.seed, k)
        kept = [r for r in rows if r["kind"] != "select"]
        self.log(f"[draws] {k} re-drawn calibrations (split seeds {seeds[0]}..{seeds[-1]}): {len(kept)} bounds and reach sets each")
        # several draws at once in a pool: one engine thread each; one at a time here: all of them
        threads = 1 if not isinstance(ex, Local) or ex.workers > 1 else self.jobs
        objs = redraw.run_draws(self.out, ex, self.draw_unit(), self.draw_shared(data, threads), seeds, self.timings)
        self.ran_on["draws"] = ex.describe()
        return redraw.summarise(objs, draw_rows(kept)), seeds

    # -- the driver -------------------------------------------------------------------------------
    def run(self, draws: int = 0, t_start: float | None = None) -> dict[str, Any]:
        """Run (or resume) every stage; returns summary.json's content (and writes the tables)."""
        from . import draws as redraw

        t_start = time.perf_counter() if t_start is None else t_start
        c = self.config
        if c.quick:
            self.log(f"quick run; left out of the full configuration: {c.left_out()}")
        data = self.data()
        bounds = self.bounds(data.trajs)
        rows = self.rows(data, bounds)
        best = self.best(rows)
        res = Results(data, bounds, rows, best)
        res.merge_rows = self.merges(best, bounds)
        res.gap_rows = self.gap(rows, best, bounds)
        t0 = time.perf_counter()
        res.figures = self.figures(res)
        self.timings["figures_s"] = time.perf_counter() - t0
        self.sections(res)
        res.regions = {r["name"]: region_coverage(bounds[r["name"]], data.split_test) for r in rows}
        res.draw_stats, res.draw_seeds = self.draws(data, rows, draws)
        summary = {
            **self.summary(res),
            **({"draws": {"seeds": res.draw_seeds, "methods": res.draw_stats}} if draws else {}),
            "config": c.to_json(), "left_out": c.left_out(), **self.summary_tail(),
            "timings": {**self.timings, "this_invocation_s": time.perf_counter() - t_start, "total_compute_s": sum(self.timings.values())},
        }
        text = (opening_text(c.alpha, self.title) + self.markdown(res) + region_markdown(rows, bounds, res.regions)
                + self.after_regions(res) + (redraw.markdown(res.draw_stats, res.draw_seeds, self.draws_what) if draws else ""))
        write_text(self.out / "table.md", text)
        write_text(self.out / "table.csv", table_csv(rows, self.csv_keys))
        write_json(self.out / "summary.json", summary)
        return summary

    csv_keys: ClassVar[list[str]] = []

    def summary_tail(self) -> dict[str, Any]:
        return {}


@dataclass
class Results:
    """What the stages found, as the figures, the sections and the tables read it."""

    data: Data
    bounds: dict[str, dict[str, Any]]
    rows: list[dict[str, Any]]
    best: Any
    merge_rows: list[dict[str, Any]] = field(default_factory=list)
    gap_rows: list[dict[str, Any]] = field(default_factory=list)
    figures: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    regions: dict[str, Any] = field(default_factory=dict)
    draw_stats: list[dict[str, Any]] = field(default_factory=list)
    draw_seeds: list[int] = field(default_factory=list)
