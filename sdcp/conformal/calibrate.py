"""Calibration end to end: seeded splits, then state-dependent (searched or uniform) regions, the
Cleaveland time-series baseline or the union bound, and coverage on the test split.

Splits (paper section 4): the data are permuted with the seed; the test split is the first n_test
trajectories (default half), the calibration split the rest. State method: regions are searched on
the first n_region calibration trajectories (default 1/4 of it, 500 of 2,000) and the bounds are
computed on the next n_bound (the rest, 1,500). Uniform regions need no search, so their bounds use
the whole calibration split (2,000). Time baseline: weights on the first n_weights (1/20, 100 of
2,000), the bound on the next n_time_bound (the rest, 1,900); the union bound uses the whole
calibration split. With one seed every method sees the same test split.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError
from .bounds import Bounds, initial_set
from .coverage import CoverageReport, coverage
from .problem import LOSS_TITLES, RegionProblem, direct_loss, make_objective
from .quantile import as_level, required_samples
from .regions import POSITION_DOMAIN, UNVISITED_MODES, check_domain, region_visits, regional_bound, uniform_edges
from .samples import ErrorSamples, as_samples
from .search import SEARCHES, run_search
from .timeseries import time_bound, union_bound, weights_greedy, weights_milp

METHODS = ("state", "uniform", "time", "union")
UNVISITED_TEXT = {
    "zero": "a trajectory that never visits a region scores 0 there (kept among the N scores)",
    "omit": "a trajectory that never visits a region is left out of that region's scores",
    "assume-zero": "a trajectory that never visits a region scores 0 there, and a region no trajectory "
                   "visited gets eta 0 (no perception error assumed where nothing was observed)",
}


def data_record(meta: dict[str, Any], horizon: int) -> dict[str, Any]:
    """What a bound made from these trajectories is valid for (Bounds.check_use reads it, for every
    kind): the horizon T, the initial set and the controller and perception sha256 the meta records."""
    info: dict[str, Any] = {"horizon": int(horizon)}
    if meta.get("initial") is not None:
        initial_set(meta["initial"], "trajectory meta: initial")  # refused here, not when the bound is used
        info["initial"] = meta["initial"]
    for part in ("controller", "perception"):
        identity = meta.get(part)
        if isinstance(identity, dict) and isinstance(identity.get("sha256"), str):
            info[f"{part}_sha256"] = identity["sha256"]
    return info


@dataclass(frozen=True)
class Splits:
    """Indices into the trajectory set for each split."""

    test: np.ndarray
    region: np.ndarray
    bound: np.ndarray
    weights: np.ndarray
    time_bound: np.ndarray
    seed: int

    @property
    def calibration(self) -> np.ndarray:
        return np.concatenate([self.region, self.bound])

    @property
    def time_calibration(self) -> np.ndarray:
        return np.concatenate([self.weights, self.time_bound])

    def sizes(self) -> dict[str, int]:
        return {k: int(getattr(self, k).size) for k in ("region", "bound", "test", "weights", "time_bound")}


def make_splits(
    n: int,
    seed: int = 0,
    *,
    n_test: int | None = None,
    n_region: int | None = None,
    n_bound: int | None = None,
    n_weights: int | None = None,
    n_time_bound: int | None = None,
) -> Splits:
    """Seeded splits; unset sizes follow the paper's proportions (see the module doc)."""
    for name, v in (("n_test", n_test), ("n_region", n_region), ("n_bound", n_bound), ("n_weights", n_weights), ("n_time_bound", n_time_bound)):
        if v is not None and (not isinstance(v, (int, np.integer)) or v < 0):
            raise InputError(f"{name} must be a non-negative integer, got {v!r}")
    n_test = n // 2 if n_test is None else n_test
    n_cal = n - n_test
    if n_cal < 1:
        raise InputError(f"n_test = {n_test} leaves no calibration trajectories out of {n}")
    n_region = round(n_cal / 4) if n_region is None else n_region
    n_bound = n_cal - n_region if n_bound is None else n_bound
    n_weights = round(n_cal / 20) if n_weights is None else n_weights
    n_time_bound = n_cal - n_weights if n_time_bound is None else n_time_bound
    if n_region + n_bound > n_cal:
        raise InputError(f"n_region + n_bound = {n_region + n_bound} exceeds the {n_cal} calibration trajectories ({n} - n_test {n_test})")
    if n_weights + n_time_bound > n_cal:
        raise InputError(f"n_weights + n_time_bound = {n_weights + n_time_bound} exceeds the {n_cal} calibration trajectories")
    perm = np.random.default_rng([0x5DC9, int(seed)]).permutation(n)
    test, cal = perm[:n_test], perm[n_test:]
    return Splits(
        test=test,
        region=cal[:n_region],
        bound=cal[n_region:n_region + n_bound],
        weights=cal[:n_weights],
        time_bound=cal[n_weights:n_weights + n_time_bound],
        seed=int(seed),
    )


class Calibration:
    """One data set, one seed, one set of splits; methods return Bounds.

    Precomputed tables are reused between calls, so all searches x losses x M are cheap:
        cal = Calibration(trajectories, alpha=0.05, seed=0)
        b = cal.state("dp", "etdl", 3);  cal.coverage(b).fraction
        cal.uniform(4); cal.time(); cal.union()
    """

    def __init__(
        self,
        trajectories: TrajectorySet | ErrorSamples,
        *,
        alpha: float = 0.05,
        seed: int = 0,
        splits: Splits | None = None,
        grid_cells: int = 180,
        domain: tuple[float, float] = POSITION_DOMAIN,
        unvisited: str = "zero",
        decay: float = 0.9,
        variable: str | None = "position",
        **split_sizes: int | None,
    ) -> None:
        # `variable` plays the position; None: no state variable (time-indexed bounds only)
        self.variable = variable if isinstance(trajectories, TrajectorySet) else "position"
        self.samples = as_samples(trajectories, variable)
        self.meta = trajectories.meta if isinstance(trajectories, TrajectorySet) else {}
        self.level = as_level(alpha)
        self.alpha = float(alpha)
        self.seed = int(seed)
        self.splits = splits if splits is not None else make_splits(self.samples.n, seed, **split_sizes)
        if not isinstance(grid_cells, (int, np.integer)) or grid_cells < 1:
            raise InputError(f"grid_cells must be a positive integer, got {grid_cells!r}")
        lo, hi = check_domain(domain)
        if unvisited not in UNVISITED_MODES:
            raise InputError(f"unvisited must be one of {UNVISITED_MODES}, got {unvisited!r}")
        if not 0 < decay <= 1:
            raise InputError(f"decay (lambda) must lie in (0, 1], got {decay}")
        self.grid = np.linspace(lo, hi, int(grid_cells) + 1)
        self.domain = (lo, hi)
        self.unvisited = unvisited
        self.decay = float(decay)
        self._problem: RegionProblem | None = None

    # ------------------------------------------------------------------ helpers
    def part(self, name: str) -> ErrorSamples:
        idx = getattr(self.splits, name)
        if idx.size == 0:
            raise InputError(f"the {name} split is empty (sizes {self.splits.sizes()})")
        return self.samples.subset(idx)

    def _regions_need_a_variable(self) -> None:
        if self.variable is None:
            raise InputError("regions partition a state variable: name it (variable=..., --over NAME); "
                             "time and union bounds need none")

    @property
    def problem(self) -> RegionProblem:
        self._regions_need_a_variable()
        if self._problem is None:
            self._problem = RegionProblem.build(self.part("region"), self.grid, self.unvisited)
        return self._problem

    def _base_info(self, method: str) -> dict[str, Any]:
        """Who made the bound and what it is valid for (see sdcp.conformal.bounds: check_use)."""
        return {"method": method, "seed": self.seed, "splits": self.splits.sizes(), "n_trajectories": self.samples.n,
                **data_record(self.meta, self.samples.horizon)}

    def _finish(self, bounds: Bounds, allow_infinite: bool, test_coverage: bool) -> Bounds:
        """Refuse an infinite bound unless allowed; a region bound may lack bounds in some regions
        (null: the engine ends a subset that enters one), never in all."""
        partial = bounds.kind == "region" and np.isfinite(bounds.eta).any()
        if not bounds.finite and not allow_infinite and not partial:
            raise InputError(f"{bounds.unbounded()}; the engine cannot verify with it, so it is not written")
        if test_coverage and self.splits.test.size:
            bounds.info["coverage"] = self.coverage(bounds).to_dict()
        return bounds

    # ------------------------------------------------------------------ state-dependent
    def state(
        self,
        search: str = "dp",
        loss: str = "etdl",
        regions: int = 3,
        *,
        alpha_split: str = "bonferroni",
        split_units: int = 4,
        search_options: dict[str, Any] | None = None,
        allow_infinite: bool = False,
        test_coverage: bool = True,
    ) -> Bounds:
        """Regions searched on the region split (minimising `loss`), bounds on the bound split.

        alpha_split "bonferroni": every region at alpha/M (Proposition 2); "optimized": levels
        alpha q_i / (split_units M), sum q_i = split_units M, chosen with the regions."""
        if search not in SEARCHES:
            raise InputError(f"search must be one of {SEARCHES}, got {search!r}")
        if alpha_split not in ("bonferroni", "optimized"):
            raise InputError(f"alpha_split must be 'bonferroni' or 'optimized', got {alpha_split!r}")
        units = split_units if alpha_split == "optimized" else 0
        if alpha_split == "optimized" and (not isinstance(split_units, (int, np.integer)) or split_units < 1):
            raise InputError(f"split_units must be a positive integer, got {split_units!r}")
        bound_data = self.part("bound")
        obj = make_objective(self.problem, loss, regions, self.level, decay=self.decay, split_units=units)
        self._check_bound_split(bound_data.n, regions)
        t0 = time.perf_counter()
        res = run_search(search, obj, self.seed, settings=search_options)
        seconds = time.perf_counter() - t0
        if not math.isfinite(res.loss):
            raise InputError(f"no partition into M = {regions} regions has finite bounds on the region split; use fewer regions")
        eta = regional_bound(bound_data, res.edges, self.level, region_alpha=res.levels, unvisited=self.unvisited, warn=False)
        info = self._base_info("state")
        info.update(
            visits=region_visits(bound_data, res.edges).tolist(),
            search=search, loss=res.loss, loss_name=loss, loss_title=LOSS_TITLES[loss], loss_data="region split",
            decay=self.decay, regions=int(regions), unvisited=self.unvisited, unvisited_rule=UNVISITED_TEXT[self.unvisited],
            alpha_split=alpha_split, region_alpha=[float(a) for a in res.levels],
            search_settings=res.settings, evaluations=res.evaluations, search_seconds=seconds,
            trajectories_needed=required_samples(min(res.levels)),
        )
        if alpha_split == "optimized":
            info["split_units"] = int(split_units)
        return self._finish(Bounds("region", eta, self.alpha, res.edges, info=info), allow_infinite, test_coverage)

    def uniform(self, regions: int = 3, *, loss: str = "etdl", allow_infinite: bool = False, test_coverage: bool = True) -> Bounds:
        """M equal regions over the domain, bounds on the whole calibration split (alpha/M each).
        The reported loss is that of these edges on the region split (comparable with searches)."""
        if not isinstance(regions, (int, np.integer)) or regions < 1:
            raise InputError(f"regions M must be a positive integer, got {regions!r}")
        self._regions_need_a_variable()
        cal = self.samples.subset(self.splits.calibration)
        self._check_bound_split(cal.n, regions)
        edges = uniform_edges(int(regions), self.domain)
        levels = [self.level / regions] * regions
        eta = regional_bound(cal, edges, self.level, unvisited=self.unvisited, warn=False)
        info = self._base_info("uniform")
        info.update(
            visits=region_visits(cal, edges).tolist(),
            regions=int(regions), unvisited=self.unvisited, unvisited_rule=UNVISITED_TEXT[self.unvisited],
            alpha_split="bonferroni", region_alpha=[float(a) for a in levels], bound_data="region + bound splits",
            trajectories_needed=required_samples(self.level / regions), loss_name=loss, loss_title=LOSS_TITLES[loss],
            loss_data="region split", decay=self.decay,
        )
        if self.splits.region.size:
            info["loss"] = direct_loss(self.part("region"), edges, loss, levels, unvisited=self.unvisited, decay=self.decay)
        return self._finish(Bounds("region", eta, self.alpha, edges, info=info), allow_infinite, test_coverage)

    def _check_bound_split(self, n: int, regions: int) -> None:
        need = required_samples(self.level / regions)
        if self.unvisited != "omit" and n < need:
            raise InputError(
                f"M = {regions} regions at alpha = {self.alpha} need at least {need} trajectories for the bounds, "
                f"got {n}: use fewer regions or more data")

    # ------------------------------------------------------------------ time-indexed baselines
    def time(
        self,
        *,
        weights: str = "greedy",
        milp_time_limit: float = 0.0,
        allow_infinite: bool = False,
        test_coverage: bool = True,
    ) -> Bounds:
        """Cleaveland et al.: weights on the weights split, eta(t) = C / a_t with C on the time_bound
        split. weights "greedy" or "milp" choose which weights make the bound; milp_time_limit > 0
        also runs the exact MILP (always for "milp") and reports both objectives."""
        if weights not in ("greedy", "milp"):
            raise InputError(f"weights must be 'greedy' or 'milp', got {weights!r}")
        first, second = self.part("weights").errors, self.part("time_bound").errors
        greedy = weights_greedy(first, self.level)
        info = self._base_info("time")
        info.update(weights_solver=weights, greedy={"quantile": greedy.quantile, "seconds": greedy.seconds})
        chosen = greedy
        if weights == "milp" or milp_time_limit > 0:
            exact = weights_milp(first, self.level, time_limit=milp_time_limit if milp_time_limit > 0 else 60.0)
            info["milp"] = {"quantile": exact.quantile, "seconds": exact.seconds, **exact.info}
            if math.isfinite(exact.quantile):
                info["greedy_over_milp"] = greedy.quantile / exact.quantile if exact.quantile > 0 else 1.0
            if weights == "milp":
                if not np.isfinite(exact.weights).all():
                    raise InputError(f"the MILP found no weights within {milp_time_limit} s ({exact.info['status']}); use weights='greedy'")
                chosen = exact
        eta, c = time_bound(second, chosen.weights, self.level, warn=False)
        info.update(weights=chosen.weights, C=c, trajectories_needed=required_samples(self.level), bound_data="time_bound split")
        return self._finish(Bounds("time", eta, self.alpha, info=info), allow_infinite, test_coverage)

    def union(self, *, allow_infinite: bool = False, test_coverage: bool = True) -> Bounds:
        """Union bound over the T+1 steps 0..T (level alpha/(T+1) each), on the whole calibration split."""
        cal = self.samples.subset(self.splits.time_calibration)
        eta = union_bound(cal, self.level, warn=False)
        info = self._base_info("union")
        steps = self.samples.horizon + 1
        info.update(steps=steps, step_alpha=self.alpha / steps, trajectories_needed=required_samples(self.level / steps),
                    bound_data="weights + time_bound splits")
        return self._finish(Bounds("time", eta, self.alpha, info=info), allow_infinite, test_coverage)

    # ------------------------------------------------------------------ evaluation
    def coverage(self, bounds: Bounds, confidence: float = 0.95) -> CoverageReport:
        return coverage(bounds, self.part("test"), confidence=confidence)

    def run(self, method: str, **options: Any) -> Bounds:
        if method == "state":
            return self.state(**options)
        if method == "uniform":
            return self.uniform(**options)
        if method == "time":
            return self.time(**options)
        if method == "union":
            return self.union(**options)
        raise InputError(f"method must be one of {METHODS}, got {method!r}")


def calibrate(
    trajectories: TrajectorySet | ErrorSamples,
    method: str = "state",
    *,
    alpha: float = 0.05,
    seed: int = 0,
    search: str = "dp",
    loss: str = "etdl",
    regions: int = 3,
    **options: Any,
) -> Bounds:
    """One call: split, calibrate by `method`, and (when a test split exists) measure test coverage.

    Options: split sizes (n_test, n_region, n_bound, n_weights, n_time_bound), grid_cells, domain,
    unvisited, decay, variable (the state variable of the regions) go to Calibration; the rest to the method (see Calibration.state/uniform/time/union).
    """
    keys = ("n_test", "n_region", "n_bound", "n_weights", "n_time_bound", "grid_cells", "domain", "unvisited", "decay", "splits",
            "variable")
    cal_opts = {k: options.pop(k) for k in keys if k in options}
    cal = Calibration(trajectories, alpha=alpha, seed=seed, **cal_opts)
    if method == "state":
        return cal.state(search, loss, regions, **options)
    if method == "uniform":
        return cal.uniform(regions, loss=loss, **options)
    return cal.run(method, **options)
