"""Partitions chosen for the proof: the state partition selected by the reach set it gives.

The losses EL / ETDL are proxies: a smaller loss need not mean a smaller reach set (a box that
lumps the states the proof passes through with others can carry a large eta). Here the reach set
itself is the objective. For every candidate (axes, search, loss, M):
  1. its boxes from the loss search on the region-search split (as `sdcp calibrate` finds them),
  2. eta estimated on the region-search split alone (alpha/M per box, the same score rule),
  3. the engine under that eta from the verification setting, on a few subsets -> the metric.
Optionally (`budget_s` > 0) a GA or SA over cut trees (`guillotine.decode`, 1-D and k-D alike)
searches with the metric as fitness, seeded with the loss-based optima, evaluations batched
through `sdcp.cluster` and cached per partition.
The chosen partition is then calibrated on the bound split exactly as `sdcp calibrate` does.

Why Proposition 2 still holds: every choice above reads the region-search split only (and the
verification setting, which is not data). Given that split, the partition is fixed; the bound
split, from which eta comes, is exchangeable with a new trajectory as before, and the test split is
not touched until the coverage is measured. So P(a new trajectory stays within eta) >= 1 - alpha
as for any partition chosen without the bound split (tests/test_select.py re-draws it 200 times).

    sel = Selection(trajs, Setting.mountain_car(controller, (-0.51, -0.49), 90), ["position", "velocity"])
    chosen = sel.select()               # Choice: the candidates and their metric values
    bounds = sel.calibrate(chosen)      # BOUNDS.json, with info["selection"]
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any, Sequence

import numpy as np

from ..cluster import Local, RayCluster
from ..data import TrajectorySet
from ..errors import InputError
from .bounds import Bounds
from .boxes import partition_bound
from .calibrate import Calibration, UNVISITED_TEXT, data_record, make_splits
from .guillotine import PARTITION_SEARCHES, GridBox, decode, make_partition_objective, run_partition_search
from .partition import SCORE_RULE, PartitionCalibration
from .problem import LOSSES, make_objective
from .quantile import required_samples
from .regions import region_visits, regional_bound
from .search import SEARCHES, run_search

METRICS = ("max-set-size", "final-width", "margin")
METRIC_TEXT = {
    "max-set-size": "max over steps of the width of the hull of {v} over all subsets (smaller is better)",
    "final-width": "width of the hull of {v} at the last step (smaller is better)",
    "margin": "least distance of the hull to the edge of the safe box over all steps (larger is better; negative: it leaves)",
}
ENGINE_SEARCHES = ("ga", "sa")


# ---------------------------------------------------------------- the verification setting
@dataclass
class Setting:
    """The verification a bound is selected for: a closed loop (`sdcp.System`), the initial box,
    its equal parts along one variable (the few subsets the selection runs), the horizon, the
    engine's model, merge and options, and the metric over `variable`'s hull."""

    system: Any
    initial: dict[str, tuple[float, float]]
    subsets: dict[str, int]
    steps: int
    metric: str = "max-set-size"
    variable: str = ""
    model: str = "tight"
    merge: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    mountain_car: bool = False  # bounds pass `lower_bound.load_bound`'s closed-loop checks too, as `sdcp verify` does
    system_file: str = ""

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise InputError(f"metric must be one of {METRICS}, got {self.metric!r}")
        self.variable = self.variable or self.system.variables[0]
        self.system.index(self.variable)
        if self.metric == "margin" and not self.system.safe:
            raise InputError(f"--metric margin needs a safe box in the system ({self.system.name or 'this system'} has none): "
                             "use max-set-size or final-width")
        if not isinstance(self.steps, int) or self.steps < 1:
            raise InputError(f"the selection's horizon must be at least one step, got {self.steps!r}")
        self.system.problem(_probe(self.system), self.initial, self.subsets, self.steps, model=self.model, merge=self.merge,
                            options=self.options, check=False)  # a bad box, split or option: one line before any work

    @staticmethod
    def mountain_car(controller: Any, initial: tuple[float, float] = (-0.51, -0.49), steps: int = 90, subsets: int = 4,
                     **kw: Any) -> "Setting":
        """Mountain Car as `sdcp verify` runs it: position in [LO, HI], velocity 0, equal position parts."""
        from ..world.shipped import system_path
        from ..system import System

        path = str(system_path("mountain_car"))
        lo, hi = (float(x) for x in initial)
        return Setting(System.load(path, controller=controller), {"position": (lo, hi), "velocity": (0.0, 0.0)},
                       {"position": int(subsets)}, steps, mountain_car=True, system_file=path, **kw)

    def problem(self, bounds: Bounds) -> dict[str, Any]:
        if self.mountain_car and bounds.kind != "partition":
            from ..verify.lower_bound import load_bound

            bounds = load_bound(bounds, steps=self.steps, unbounded_regions=True)
        return self.system.problem(bounds, self.initial, self.subsets, self.steps, model=self.model, merge=self.merge,
                                   options={"record_branches": False, **self.options})

    def describe(self) -> dict[str, Any]:
        return {"system": self.system_file or self.system.name, "initial": {v: list(b) for v, b in self.initial.items()},
                "subsets": dict(self.subsets), "steps": self.steps, "model": self.model, "merge": self.merge,
                "options": dict(self.options), "metric": self.metric, "variable": self.variable,
                "metric_rule": METRIC_TEXT[self.metric].format(v=self.variable)}


def _probe(system: Any) -> list[Bounds]:
    return [Bounds("time", np.zeros(1), 0.05)] * len(system.measured)


def score_hull(hull: np.ndarray, variables: Sequence[str], metric: str, variable: str, safe: dict[str, tuple[float, float]]) -> dict[str, Any]:
    """The metric of a reach result's hull (T+1, n, 2). A step without a set (a subset ended: no
    bound, left the domain) is NaN: `steps_reached` counts the steps before the first one, the
    metric is taken over those, and a result that reached more steps is better whatever its metric.
    `key` orders results: smaller is better."""
    bad = np.isnan(hull).any(axis=(1, 2))
    reached = int(np.argmax(bad)) if bad.any() else hull.shape[0]
    h = hull[:reached]
    i = list(variables).index(variable)
    width = h[:, i, 1] - h[:, i, 0]
    if reached == 0:
        value = math.inf
    elif metric == "max-set-size":
        value = float(width.max())
    elif metric == "final-width":
        value = float(width[-1])
    else:
        value = min(float(min((h[:, list(variables).index(v), 0] - lo).min(), (hi - h[:, list(variables).index(v), 1]).min()))
                    for v, (lo, hi) in safe.items())
    complete = reached == hull.shape[0]
    order = -value if metric == "margin" else value
    return {"value": value, "steps_reached": reached, "complete": complete, "key": [hull.shape[0] - reached, order]}


def reach_metric(problem_text: str, variables: Sequence[str], metric: str, variable: str, safe: dict[str, tuple[float, float]],
                 threads: int) -> dict[str, Any]:
    """One unit of work (here or a cluster task): the engine on a problem, scored."""
    from ..verify.reach import reach_block

    out = reach_block(problem_text, ".", threads, None)
    return score_hull(np.asarray(out["hull"]), variables, metric, variable, safe)


# ---------------------------------------------------------------- candidates
@dataclass(frozen=True)
class Candidate:
    """A partition configuration: the state variables it partitions, the region search, the loss, M.
    search "engine-ga" / "engine-sa": found by the engine-in-the-loop search (`partition` then holds it)."""

    over: tuple[str, ...]
    search: str
    loss: str
    regions: int

    @property
    def name(self) -> str:
        if self.search == "time":
            return "time-series baseline"
        return f"{self.search}-{self.loss}-M{self.regions}@{'+'.join(self.over)}"


# The time-series baseline as a candidate (Selection(baseline=True)): no partition, eta per step.
# Its weights play the part of a partition's boxes (fitted on the region split), its C that of eta.
BASELINE = Candidate((), "time", "-", 0)


@dataclass
class Evaluated:
    candidate: Candidate
    partition: Any  # 1-D: edges (M+1,); k-D: boxes (B, k, 2); None when the search found none
    grid_boxes: list[GridBox] | None
    loss: float
    score: dict[str, Any] | None
    reason: str = ""

    @property
    def key(self) -> tuple:
        return (1, math.inf) if self.score is None else tuple(self.score["key"])

    def to_json(self) -> dict[str, Any]:
        c = self.candidate
        out: dict[str, Any] = {"name": c.name, "over": list(c.over), "search": c.search, "loss_name": c.loss, "regions": c.regions,
                               "loss": self.loss if math.isfinite(self.loss) else None}
        if self.score is None:
            out.update(value=None, steps_reached=None, reason=self.reason)
        else:
            out.update(value=self.score["value"] if math.isfinite(self.score["value"]) else None,
                       steps_reached=self.score["steps_reached"], complete=self.score["complete"])
        return out


@dataclass
class Choice:
    chosen: Evaluated
    candidates: list[Evaluated]
    engine_search: dict[str, Any] | None
    seconds: float


def axes_sets(over: Sequence[str]) -> list[tuple[str, ...]]:
    """The axes of `over` together and each of them alone (every non-empty subset, largest first)."""
    over = tuple(dict.fromkeys(over))
    return [c for k in range(len(over), 0, -1) for c in combinations(over, k)]


class Selection:
    """One data set, seed and splits; per axes set one calibration (its tables built once for all M)."""

    def __init__(self, trajectories: TrajectorySet, setting: Setting, over: Sequence[str], *,
                 regions: Sequence[int] = tuple(range(2, 9)), searches: Sequence[str] | None = None,
                 losses: Sequence[str] = ("el", "etdl"), alpha: float = 0.05, seed: int = 0,
                 grid_cells: int | None = None, domains: dict[str, tuple[float, float]] | None = None,
                 unvisited: str = "zero", decay: float = 0.9, search_options: dict[str, Any] | None = None,
                 executor: Local | RayCluster | None = None, progress: bool = False, baseline: bool = False,
                 **split_sizes: int | None) -> None:
        if not isinstance(trajectories, TrajectorySet):
            raise InputError("selection by reach needs a trajectory file (states and estimates)")
        self.trajectories, self.setting = trajectories, setting
        self.alpha, self.seed = float(alpha), int(seed)
        self.regions = sorted({int(m) for m in regions})
        if not self.regions or self.regions[0] < 1:
            raise InputError(f"regions M must be positive integers, got {list(regions)}")
        for loss in losses:
            if loss not in LOSSES:
                raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")
        self.losses = tuple(dict.fromkeys(losses))
        self.searches = None if searches is None else tuple(dict.fromkeys(searches))
        self.search_options = dict(search_options or {})
        self.executor = executor or Local(progress=False)
        self.progress = progress
        self.baseline = bool(baseline) and len(trajectories.measured) == 1  # a time bound is one quantity's
        self._check_setting()
        self.splits = make_splits(trajectories.n, seed, **split_sizes)
        domains = dict(domains or {})
        self.calibrations: dict[tuple[str, ...], Calibration | PartitionCalibration] = {}
        for axes in axes_sets(over):
            self.calibrations[axes] = self._calibration(axes, grid_cells, domains, unvisited, decay)
        self.record = data_record(trajectories.meta, trajectories.horizon)
        self._cache: dict[tuple, dict[str, Any]] = {}
        self._weights: np.ndarray | None = None  # the baseline's, from the region split
        self.evaluations = 0

    # ------------------------------------------------------------------ setup
    def _check_setting(self) -> None:
        """The selection setting must be one the data can support (the final bound will be checked
        the same way when it is used): a horizon within the data, an initial box inside the data's
        initial set, the data's controller."""
        s, t = self.setting, self.trajectories
        if s.steps > t.horizon:
            raise InputError(f"--steps {s.steps}: the trajectories have {t.horizon} steps, they say nothing about step {s.steps}")
        record = Bounds("time", np.zeros(1), self.alpha, info=data_record(t.meta, t.horizon))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a missing record is warned about where the bound is used
            record.check_use(s.steps, s.initial, s.system.controller.sha256)

    def _single_region(self, axes: tuple[str, ...]) -> bool:
        """1-D over one quantity: the region bound of `sdcp calibrate` (interval DP on the fine grid)."""
        return len(axes) == 1 and len(self.trajectories.measured) == 1

    def _calibration(self, axes: tuple[str, ...], grid_cells: int | None, domains: dict, unvisited: str,
                     decay: float) -> Calibration | PartitionCalibration:
        if self._single_region(axes):
            v = axes[0]
            domain = domains.get(v) or self.trajectories.domain(v)
            if domain is None:
                raise InputError(f"no domain for state variable {v!r}: give --domain {v}=LO,HI")
            return Calibration(self.trajectories, alpha=self.alpha, seed=self.seed, splits=self.splits, grid_cells=grid_cells or 180,
                               domain=domain, unvisited=unvisited, decay=decay, variable=v)
        return PartitionCalibration(self.trajectories, axes, regions=self.regions, alpha=self.alpha, seed=self.seed,
                                    grid_cells=grid_cells or 24, domains={v: d for v, d in domains.items() if v in axes},
                                    unvisited=unvisited, decay=decay, splits=self.splits)

    def searches_for(self, axes: tuple[str, ...]) -> tuple[str, ...]:
        """The searches given (default all) that apply to these axes (de: regions only)."""
        known = SEARCHES if self._single_region(axes) else PARTITION_SEARCHES
        return known if self.searches is None else tuple(s for s in self.searches if s in known)

    def candidates(self) -> list[Candidate]:
        for s in self.searches or ():
            if not any(s in self.searches_for(axes) for axes in self.calibrations):
                raise InputError(f"search {s!r} applies to none of the candidates' axes (regions: {', '.join(SEARCHES)}; "
                                 f"boxes: {', '.join(PARTITION_SEARCHES)})")
        out = []
        for axes in self.calibrations:
            for search in self.searches_for(axes):
                losses = ("etdl",) if search == "uniform" else self.losses  # the uniform partition does not depend on the loss
                out += [Candidate(axes, search, loss, m) for loss in losses for m in self.regions]
        return out + [BASELINE] * self.baseline  # last: a tie keeps the partition

    # ------------------------------------------------------------------ one candidate on the region split
    def search(self, c: Candidate) -> Evaluated:
        """The candidate's partition from the loss search on the region split (None: no finite one);
        the baseline's eta per step, likewise from the region split alone."""
        if c.search == "time":
            eta, _ = self._time_bound(self._any_calibration.part("region").errors)  # C on the region split too, as a partition's eta
            if not np.isfinite(eta).any():
                return Evaluated(c, None, None, math.inf, None, "the time-series baseline has no finite bound on the region split")
            return Evaluated(c, eta, None, math.nan, None)
        cal = self.calibrations[c.over]
        try:
            if isinstance(cal, Calibration):
                obj = make_objective(cal.problem, c.loss, c.regions, cal.level, decay=cal.decay)
                res = run_search(c.search, obj, self.seed, settings=self._options(c.search, SEARCHES))
                part, boxes, loss = res.edges, [((int(a),), (int(b - a),)) for a, b in zip(res.idx[:-1], res.idx[1:])], res.loss
            else:
                obj = make_partition_objective(cal.problem, c.loss, c.regions, cal.level, cal.decay)
                pres = run_partition_search(c.search, obj, self.seed, settings=self._options(c.search, PARTITION_SEARCHES))
                part, boxes, loss = pres.boxes, pres.grid_boxes, pres.loss
        except InputError as e:  # too many regions for the data or the grid: this candidate has no bound
            return Evaluated(c, None, None, math.inf, None, str(e))
        need = required_samples(cal.level / c.regions)
        if cal.unvisited != "omit" and self.splits.bound.size < need:  # the final calibration would refuse it
            return Evaluated(c, None, None, math.inf, None, f"M = {c.regions} needs {need} bound-split trajectories, "
                             f"there are {self.splits.bound.size}")
        if not math.isfinite(loss):
            return Evaluated(c, None, None, loss, None, f"no partition into M = {c.regions} has finite bounds on the region split")
        return Evaluated(c, part, boxes, float(loss), None)

    def _options(self, search: str, known: Sequence[str]) -> dict[str, Any]:
        return self.search_options if search in known and self.searches is not None and len(self.searches) == 1 else {}

    @property
    def _any_calibration(self) -> Calibration:
        """A 1-D calibration (one exists whenever the baseline is on: one quantity, each axis alone):
        its splits and samples are every candidate's."""
        return next(c for c in self.calibrations.values() if isinstance(c, Calibration))

    def _time_bound(self, c_errors: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The time-series baseline (Cleaveland et al.): weights a_t fitted on the region split
        (the structure, as a partition's boxes), C the conformal bound of max_t a_t r_t on `c_errors`."""
        from .timeseries import time_bound, weights_greedy

        cal = self._any_calibration
        if self._weights is None:
            self._weights = weights_greedy(cal.part("region").errors, cal.level).weights
        eta, c = time_bound(c_errors, self._weights, cal.level, warn=False)
        return eta, {"weights": self._weights, "C": c, "weights_data": "region split", "C_trajectories": len(c_errors)}

    def region_bound(self, axes: tuple[str, ...], partition: Any) -> Bounds:
        """eta of a partition estimated on the region-search split alone (alpha/M per region or box):
        what the selection runs the engine under. Never written: the bound split makes the real one.
        No axes: the baseline's eta per step (`partition` holds it)."""
        if not axes:
            return Bounds("time", np.asarray(partition, dtype=np.float64), self.alpha, info={"method": "time", **self.record})
        cal = self.calibrations[axes]
        info = {"method": "state", **self.record}
        if isinstance(cal, Calibration):
            edges = np.asarray(partition, dtype=np.float64)
            eta = regional_bound(cal.part("region"), edges, cal.level, unvisited=cal.unvisited, warn=False)
            return self._as_used(Bounds("region", eta, self.alpha, edges, variable=axes[0], info=info))
        boxes = np.asarray(partition, dtype=np.float64)
        eta, _ = partition_bound(cal._region, boxes, cal.domain, [cal.level / len(boxes)] * len(boxes), cal.scales, cal.unvisited)
        return Bounds("partition", eta, self.alpha, info=info, variables=cal.samples.variables, domain=cal.domain, boxes=boxes,
                      measured=cal.samples.quantities)

    def _as_used(self, b: Bounds) -> Bounds:
        """A region bound over another variable than the position, for Mountain Car (whose loop takes
        region bounds over position only): the same partition as a one-variable partition bound
        (the membership rules agree: lo < x <= hi, the first box also takes x = lo)."""
        if b.kind != "region" or not self.setting.mountain_car or b.variable == "position":
            return b
        e = b.edges
        return Bounds("partition", b.eta, b.alpha, info=b.info, variables=(b.variable,), domain=np.array([[e[0], e[-1]]]),
                      boxes=np.stack([e[:-1], e[1:]], axis=1)[:, None, :], measured=tuple(q["name"] for q in self.trajectories.measured))

    def evaluate(self, items: list[tuple[tuple[str, ...], Any, tuple]]) -> list[dict[str, Any] | None]:
        """Scores of partitions [(axes, partition, cache key)], the uncached ones in one batch through
        the executor; None where the region split gives no bound anywhere (nothing to verify)."""
        todo, problems = [], []
        for axes, part, key in items:
            if key in self._cache or key in todo:
                continue
            b = self.region_bound(axes, part)
            if not np.isfinite(b.eta).any():
                self._cache[key] = None
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # records were checked once, up front
                problems.append(json.dumps(self.setting.problem(b), allow_nan=False))
            todo.append(key)
        if todo:
            s = self.setting
            threads = 0 if isinstance(self.executor, Local) and self.executor.workers == 1 else 1
            shared = [self.executor.put(p) for p in problems]
            scores = self.executor.map(reach_metric, [(p, list(s.system.variables), s.metric, s.variable, dict(s.system.safe), threads)
                                                      for p in shared], desc="")
            self.evaluations += len(todo)
            self._cache.update(zip(todo, scores))
        return [self._cache[key] for _, _, key in items]

    # ------------------------------------------------------------------ the selection
    def select(self, budget_s: float = 0.0, engine_search: str = "ga") -> Choice:
        """Every candidate scored on the region split; then (budget_s > 0) the engine-in-the-loop
        search from the best (axes, M); the best by `Setting.metric` (ties: the earlier candidate)."""
        from tqdm import tqdm

        if engine_search not in ENGINE_SEARCHES:
            raise InputError(f"engine search must be one of {ENGINE_SEARCHES}, got {engine_search!r}")
        if not (budget_s >= 0 and math.isfinite(budget_s)):
            raise InputError(f"the selection budget must be a non-negative number of seconds, got {budget_s}")
        t0 = time.perf_counter()
        found = [self.search(c) for c in tqdm(self.candidates(), desc="candidates", unit="cand", leave=False, disable=not self.progress)]
        ok = [e for e in found if e.partition is not None]
        scores = self.evaluate([(e.candidate.over, e.partition, ("time",) if e.candidate.search == "time" else _key(e.candidate.over, e.grid_boxes))
                                for e in ok])
        for e, s in zip(ok, scores):
            e.score = s
            if s is None:
                e.reason = "no bound in any region on the region split"
        scored = [e for e in found if e.score is not None]
        if not scored:
            why = "; ".join(dict.fromkeys(e.reason for e in found))[:400]
            raise InputError(f"no candidate partition has a finite bound on the region split ({why}): use fewer regions or more data")
        report = None
        if budget_s > 0:
            extra, report = self._engine_search(scored, budget_s, engine_search)
            found += extra
            scored += extra
        best = min(scored, key=lambda e: e.key)  # min keeps the first of equal keys
        return Choice(best, found, report, time.perf_counter() - t0)

    def _engine_search(self, scored: list[Evaluated], budget_s: float, kind: str) -> tuple[list[Evaluated], dict[str, Any]]:
        """GA or SA over cut trees with the reach metric as fitness, for the (axes, M) of the best
        candidates (up to 3 distinct), seeded with every loss-based optimum of that (axes, M); the
        budget is split evenly between them."""
        from tqdm import tqdm

        pairs = list(dict.fromkeys((e.candidate.over, e.candidate.regions) for e in sorted(scored, key=lambda e: e.key)
                                   if e.candidate.search != "time"))[:3]
        out, runs = [], []
        for i, (axes, m) in enumerate(tqdm(pairs, desc="engine search", unit="run", leave=False, disable=not self.progress)):
            seeds = [e for e in scored if e.candidate.over == axes and e.candidate.regions == m]
            deadline = time.perf_counter() + budget_s / len(pairs)
            search = CutTreeSearch(self, axes, m, seeds, np.random.default_rng([0x5E1C, self.seed, i]))
            best, info = search.run(kind, deadline)
            out.append(best)
            runs.append({"over": list(axes), "regions": m, **info})
        return out, {"search": kind, "budget_s": float(budget_s), "runs": runs}

    # ------------------------------------------------------------------ the chosen partition, calibrated
    def calibrate(self, choice: Choice) -> Bounds:
        """The chosen partition calibrated on the bound split as `sdcp calibrate` does (a loss-based
        candidate: the same call, so the same bound), with the selection recorded in info."""
        e = choice.chosen
        c = e.candidate
        cal = self.calibrations.get(c.over)  # none for the baseline
        if c.search == "time":
            b = self._calibrate_baseline()
        elif not c.search.startswith("engine-"):
            if isinstance(cal, Calibration):
                b = cal.state(c.search, c.loss, c.regions, search_options=self._options(c.search, SEARCHES))
            else:
                b = cal.state(c.search, c.loss, c.regions, search_options=self._options(c.search, PARTITION_SEARCHES))
        else:
            b = self._calibrate_fixed(c, e.partition)
        if isinstance(cal, Calibration):
            b.variable = c.over[0]
            b = self._as_used(b)  # the same membership rule: the coverage measured stays that of this bound
        b.info["selection"] = {
            "by": "reach", "data": "region split only (boxes, eta and reach runs); the bound split makes eta",
            "setting": self.setting.describe(), "chosen": c.name, "chosen_value": e.score["value"] if math.isfinite(e.score["value"]) else None,
            "chosen_steps_reached": e.score["steps_reached"], "over": list(self.calibrations)[0], "regions": self.regions,
            "losses": list(self.losses), "baseline": self.baseline, "candidates": [x.to_json() for x in choice.candidates],
            "engine_search": choice.engine_search, "evaluations": self.evaluations, "seconds": choice.seconds,
        }
        return b

    def _calibrate_baseline(self) -> Bounds:
        """The baseline chosen: its weights from the region split, C on the bound split alone (not on
        the time splits of `sdcp calibrate --method time`, which overlap the region split the choice
        read), so the choice and the weights are independent of the data C comes from."""
        cal = self._any_calibration
        eta, parts = self._time_bound(cal.part("bound").errors)
        info: dict[str, Any] = {"method": "time", "seed": self.seed, "splits": self.splits.sizes(), "n_trajectories": self.trajectories.n,
                                "weights_solver": "greedy", "bound_data": "bound split (C); the weights and the choice read the "
                                "region split", "trajectories_needed": required_samples(cal.level), **parts,
                                **self.record}
        b = Bounds("time", eta, self.alpha, info=info)
        if not np.isfinite(b.eta).any():
            raise InputError(f"{b.unbounded()}; the engine cannot verify with it, so it is not written")
        if self.splits.test.size:
            b.info["coverage"] = cal.coverage(b).to_dict()
        return b

    def _calibrate_fixed(self, c: Candidate, partition: Any) -> Bounds:
        """A partition found by the engine search, calibrated on the bound split (alpha/M each)."""
        cal = self.calibrations[c.over]
        info: dict[str, Any] = {"method": "state", "seed": self.seed, "splits": self.splits.sizes(), "n_trajectories": self.trajectories.n,
                                "search": c.search, "loss_name": None, "regions": c.regions, "unvisited": cal.unvisited,
                                "unvisited_rule": UNVISITED_TEXT[cal.unvisited], "alpha_split": "bonferroni",
                                "region_alpha": [self.alpha / c.regions] * c.regions,
                                "trajectories_needed": required_samples(cal.level / c.regions), **self.record}
        if isinstance(cal, Calibration):
            bound = cal.part("bound")
            edges = np.asarray(partition, dtype=np.float64)
            cal._check_bound_split(bound.n, c.regions)
            eta = regional_bound(bound, edges, cal.level, unvisited=cal.unvisited, warn=False)
            info["visits"] = region_visits(bound, edges).tolist()
            b = Bounds("region", eta, self.alpha, edges, variable=c.over[0], info=info)
        else:
            bound = cal.samples.subset(cal.splits.bound)
            boxes = np.asarray(partition, dtype=np.float64)
            if cal.unvisited == "zero" and bound.n < required_samples(cal.level / c.regions):
                raise InputError(f"M = {c.regions} boxes need at least {required_samples(cal.level / c.regions)} trajectories for the bounds")
            eta, visits = partition_bound(bound, boxes, cal.domain, [cal.level / c.regions] * len(boxes), cal.scales, cal.unvisited)
            info.update(visits=visits, unbounded_boxes=int((visits == 0).sum()), score=SCORE_RULE, scales=cal.scales,
                        grid_cells=[g.size - 1 for g in cal.grids], boxes=len(boxes))
            b = Bounds("partition", eta, self.alpha, info=info, variables=cal.samples.variables, domain=cal.domain, boxes=boxes,
                       measured=cal.samples.quantities)
        if not np.isfinite(b.eta).any():
            raise InputError(f"{b.unbounded()}; the engine cannot verify with it, so it is not written")
        if self.splits.test.size:
            b.info["coverage"] = cal.coverage(b).to_dict()
        return b


def _key(axes: tuple[str, ...], grid_boxes: list[GridBox]) -> tuple:
    """A partition's cache key: its axes and its grid boxes in order (the same partition from two searches is one entry)."""
    return (axes, tuple(sorted(grid_boxes)))


# ---------------------------------------------------------------- the engine in the loop
def encode(grid_boxes: list[GridBox], g: tuple[int, ...]) -> np.ndarray:
    """Genes whose `decode` is this guillotine partition: its cut tree in pre-order, each cut as
    (a point in the box being cut, its axis, its line), each number in the middle of its cell."""
    k = len(g)
    genes: list[list[float]] = []

    def split(l: tuple[int, ...], w: tuple[int, ...], inside: list[GridBox]) -> None:
        if len(inside) == 1:
            return
        for a in range(k):
            for c in range(l[a] + 1, l[a] + w[a]):
                left = [b for b in inside if b[0][a] + b[1][a] <= c]
                if left and len(left) + sum(b[0][a] >= c for b in inside) == len(inside):
                    genes.append([(l[i] + 0.5) / g[i] for i in range(k)] + [(a + 0.5) / k, (c - 1 + 0.5) / max(g[a] - 1, 1)])
                    split(l, w[:a] + (c - l[a],) + w[a + 1:], left)
                    split(l[:a] + (c,) + l[a + 1:], w[:a] + (l[a] + w[a] - c,) + w[a + 1:], [b for b in inside if b[0][a] >= c])
                    return
        raise InputError("the partition is not a guillotine partition of the grid")

    split((0,) * k, g, list(grid_boxes))
    return np.array(genes, dtype=np.float64).reshape(-1, k + 2)


class CutTreeSearch:
    """GA or SA over the cut trees of one (axes, M): fitness = the reach metric under eta from the
    region split (`Selection.evaluate`: batched, cached), until the deadline."""

    def __init__(self, sel: Selection, axes: tuple[str, ...], m: int, seeds: list[Evaluated], rng: np.random.Generator) -> None:
        cal = sel.calibrations[axes]
        self.sel, self.axes, self.m, self.rng = sel, axes, m, rng
        self.grids = [cal.grid] if isinstance(cal, Calibration) else cal.grids
        self.g = tuple(x.size - 1 for x in self.grids)
        self.seeds = [encode(e.grid_boxes, self.g).ravel() for e in seeds]
        self.name = ""
        self.scored: dict[tuple, tuple[list[GridBox], dict[str, Any] | None]] = {}

    def partition(self, boxes: list[GridBox]) -> Any:
        if len(self.g) == 1 and isinstance(self.sel.calibrations[self.axes], Calibration):
            cuts = sorted({l[0] for l, _ in boxes} | {self.g[0]})
            return self.grids[0][cuts]
        return np.array([[[self.grids[a][l[a]], self.grids[a][l[a] + w[a]]] for a in range(len(self.g))] for l, w in sorted(boxes)])

    def fitness(self, pop: np.ndarray) -> list[tuple]:
        k = len(self.g)
        trees = [decode(x.reshape(self.m - 1, k + 2), self.g) for x in pop]
        keys = [_key(self.axes, t) for t in trees]
        scores = self.sel.evaluate([(self.axes, self.partition(t), key) for t, key in zip(trees, keys)])
        for t, key, s in zip(trees, keys, scores):
            self.scored[key] = (t, s)
        return [(1, math.inf) if s is None else tuple(s["key"]) for s in scores]

    def run(self, kind: str, deadline: float) -> tuple[Evaluated, dict[str, Any]]:
        n = (len(self.g) + 2) * (self.m - 1)
        t0, before = time.perf_counter(), self.sel.evaluations
        rounds = self._ga(n, deadline) if kind == "ga" else self._sa(n, deadline)
        key, (boxes, score) = min(self.scored.items(), key=lambda kv: (1, math.inf) if kv[1][1] is None else tuple(kv[1][1]["key"]))
        best = Evaluated(Candidate(self.axes, f"engine-{kind}", "reach", self.m), self.partition(boxes), boxes, math.inf, score)
        return best, {"rounds": rounds, "evaluations": self.sel.evaluations - before, "partitions_seen": len(self.scored),
                      "seconds": time.perf_counter() - t0, "best": None if score is None else score["value"],
                      "seeded_with": len(self.seeds)}

    def _ga(self, n: int, deadline: float, population: int = 24, elite: int = 2, tournament: int = 3) -> int:
        """Tournament selection, one-point crossover between cuts, Gaussian mutation (wrapped into
        [0, 1)), elitism; the first population is the seeds and random cut trees."""
        rng = self.rng
        pop = rng.random((population, n))
        for i, s in enumerate(self.seeds[:population]):
            pop[i] = s
        fit = self.fitness(pop)
        rounds = 0
        while n and time.perf_counter() < deadline:
            order = sorted(range(population), key=lambda i: fit[i])
            n_child = population - elite
            idx = rng.integers(0, population, size=(2, n_child, tournament))
            win = [[min(row, key=lambda i: fit[i]) for row in side] for side in idx]
            cut = (n // (self.m - 1)) * rng.integers(0, self.m, size=n_child)
            take_a = np.arange(n)[None, :] < cut[:, None]
            child = np.where(take_a, pop[win[0]], pop[win[1]])
            mutate = rng.random(child.shape) < 2.0 / n
            child = np.where(mutate, (child + rng.normal(0.0, 0.1, child.shape)) % 1.0, child)
            pop = np.concatenate([pop[order[:elite]], child])
            fit = [fit[i] for i in order[:elite]] + self.fitness(child)
            rounds += 1
        return rounds

    def _sa(self, n: int, deadline: float, batch: int = 8, t_start: float = 0.05, cooling: float = 0.9) -> int:
        """Metropolis from the best seed: each round `batch` one-gene moves (a batch through the
        engine), the best of them accepted if better, else with probability exp(-d / T) of the
        relative change d; geometric cooling per round."""
        rng = self.rng
        x = min(self.seeds, key=lambda s: self.fitness(s[None])[0]) if self.seeds else rng.random(n)
        cur = self.fitness(x[None])[0]
        temp, rounds = t_start, 0
        while n and time.perf_counter() < deadline:
            ys = np.repeat(x[None], batch, axis=0)
            i = rng.integers(n, size=batch)
            far = rng.random(batch) < 0.3
            ys[np.arange(batch), i] = np.where(far, rng.random(batch), (ys[np.arange(batch), i] + rng.normal(0, 0.05, batch)) % 1.0)
            fits = self.fitness(ys)
            j = min(range(batch), key=lambda b: fits[b])
            new = fits[j]
            if new <= cur or (new[0] == cur[0] and math.isfinite(new[1]) and rng.random() < math.exp(-(new[1] - cur[1]) / (abs(cur[1]) * temp + 1e-300))):
                x, cur = ys[j], new
            temp *= cooling
            rounds += 1
        return rounds
