"""Validity by simulation: mean test coverage over independent re-draws of synthetic data.

Each re-draw makes a fresh heteroskedastic trajectory set (sdcp.conformal.synthetic) and fresh
splits from its own seed, calibrates every method, and records its test coverage. Split conformal
guarantees E[coverage] >= 1 - alpha over the draws, so the mean over R draws must be >= 1 - alpha up
to Monte Carlo error (its standard error is reported). An infinite bound (too few scores for a
region) is kept, and where it has no value it covers nothing (no bound is no coverage, see
`coverage`): a method with no bound on a re-draw scores 0 there and is reported as such.
`simulate_partition_validity` does the same for
boxes over position and velocity, on data whose error depends on both (`motion_blur`).
`redraw_validity` (`sdcp validity`) re-draws only the splits of one trajectory file, in blocks of
re-draws that run as tasks (sdcp.cluster).
"""

from __future__ import annotations

import itertools
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
from tqdm import tqdm

from ..errors import InputError
from .calibrate import Calibration
from .partition import PartitionCalibration
from .synthetic import make_trajectories

# Cheap settings: validity does not depend on how well a search optimises.
QUICK_SEARCH = {
    "ga": {"population": 30, "generations": 30, "patience": 10},
    "sa": {"cooling": 0.7, "proposals_per_level": 10},
    "de": {"maxiter": 30, "popsize": 8, "updating": "deferred"},
    "dp": {},
    "uniform": {},
}


@dataclass
class ValidityResult:
    alpha: float
    redraws: int
    coverage: dict[str, np.ndarray]  # method label -> (redraws,) test coverage
    no_bound: dict[str, np.ndarray] = field(default_factory=dict)  # label -> (redraws,) bool: some entry had no bound

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per method: mean coverage, its standard error, the Monte Carlo 95 % interval (mean +- 1.96 se),
        whether that interval reaches 1 - alpha (`holds`), and on how many re-draws the bound had an
        entry without a bound (`no_bound_redraws`; those steps count as not covered)."""
        out = {}
        for label, c in self.coverage.items():
            mean = float(c.mean())
            se = float(c.std(ddof=1) / np.sqrt(c.size)) if c.size > 1 else float("nan")
            interval = [mean - 1.96 * se, mean + 1.96 * se] if c.size > 1 else [None, None]
            out[label] = {"mean": mean, "se": se, "interval": interval, "min": float(c.min()),
                          "holds": bool(c.size > 1 and interval[1] >= 1 - self.alpha),
                          "no_bound_redraws": int(self.no_bound[label].sum()) if label in self.no_bound else 0}
        return out


def simulate_validity(
    redraws: int,
    *,
    alpha: float = 0.05,
    n: int = 2000,
    horizon: int = 45,
    regions: Iterable[int] = range(1, 8),
    searches: Iterable[str] = ("dp", "ga", "sa", "de"),
    losses: Iterable[str] = ("el", "etdl"),
    first_seed: int = 1000,
    split_sizes: dict[str, int] | None = None,
    grid_cells: int = 90,
    unvisited: str = "zero",
    alpha_splits: Iterable[str] = ("bonferroni",),
    progress: bool = True,
) -> ValidityResult:
    """Coverage of state (each search x loss x alpha split x M), uniform (each M), time and union per re-draw."""
    regions, searches, losses, alpha_splits = list(regions), list(searches), list(losses), list(alpha_splits)
    cov: dict[str, list[float]] = {}

    def add(label: str, value: float) -> None:
        cov.setdefault(label, []).append(value)

    for r in tqdm(range(redraws), desc="validity re-draws", disable=not progress):
        seed = first_seed + r
        cal = Calibration(make_trajectories(n, horizon, seed), alpha=alpha, seed=seed, grid_cells=grid_cells,
                          unvisited=unvisited, **(split_sizes or {}))
        for m in regions:
            for search, loss, split in itertools.product(searches, losses, alpha_splits):
                b = cal.state(search, loss, m, alpha_split=split, search_options=QUICK_SEARCH.get(search, {}),
                              test_coverage=False, allow_infinite=True)
                tag = "" if split == "bonferroni" else " (optimized alpha split)"
                add(f"state {search}+{loss}{tag} M={m}", cal.coverage(b).fraction)
            add(f"uniform M={m}", cal.coverage(cal.uniform(m, test_coverage=False, allow_infinite=True)).fraction)
        add("time (Cleaveland, greedy)", cal.coverage(cal.time(test_coverage=False, allow_infinite=True)).fraction)
        add("union", cal.coverage(cal.union(test_coverage=False, allow_infinite=True)).fraction)
    return ValidityResult(alpha, redraws, {k: np.array(v) for k, v in cov.items()})


def simulate_partition_validity(
    redraws: int,
    *,
    alpha: float = 0.05,
    n: int = 2000,
    horizon: int = 45,
    regions: Iterable[int] = range(2, 9),
    searches: Iterable[str] = ("dp", "uniform"),
    losses: Iterable[str] = ("etdl",),
    over: tuple[str, ...] = ("position", "velocity"),
    grid_cells: int = 8,
    motion_blur: float = 0.02,
    unvisited: str = "zero",
    first_seed: int = 20000,
    progress: bool = True,
) -> ValidityResult:
    """Test coverage of partition bounds (each search x loss x M) per re-draw of synthetic data."""
    regions, searches, losses = list(regions), list(searches), list(losses)
    cov: dict[str, list[float]] = {}
    for r in tqdm(range(redraws), desc="partition validity re-draws", disable=not progress):
        seed = first_seed + r
        cal = PartitionCalibration(make_trajectories(n, horizon, seed, motion_blur=motion_blur), over, regions=regions,
                                   alpha=alpha, seed=seed, grid_cells=grid_cells, unvisited=unvisited)
        for m, search, loss in itertools.product(regions, searches, losses):
            b = cal.state(search, loss, m, search_options=QUICK_SEARCH.get(search, {}), test_coverage=False)
            cov.setdefault(f"boxes {search}+{loss} M={m}", []).append(cal.coverage(b).fraction)
    return ValidityResult(alpha, redraws, {k: np.array(v) for k, v in cov.items()})


def settings_text(**kw: Any) -> str:
    return ", ".join(f"{k}={v}" for k, v in kw.items())


# -- `sdcp validity`: the same study on a trajectory file, by re-drawing its splits -------------------

# Re-draws per unit of work: fixed, so the tasks (and the progress bar) do not depend on the workers.
REDRAW_BLOCK = 10
_METHOD_NAME = re.compile(r"^(?:(?P<uniform>uniform)|(?P<search>[a-z]+)-(?P<loss>[a-z-]+))-M(?P<m>[1-9][0-9]*)$")


def method_bound(cal: Calibration, name: str) -> Any:
    """The bound `name` names, as `sdcp reproduce` names its configurations: SEARCH-LOSS-MM (state,
    e.g. dp-etdl-M3), uniform-MM, time, union. An infinite bound (too few scores) is kept."""
    if name in ("time", "union"):
        return cal.run(name, test_coverage=False, allow_infinite=True)
    m = _METHOD_NAME.match(name)
    if m is None:
        raise InputError(f"--method {name!r}: expected SEARCH-LOSS-MM (e.g. dp-etdl-M3), uniform-MM, time or union")
    if m["uniform"]:
        return cal.uniform(int(m["m"]), test_coverage=False, allow_infinite=True)
    return cal.state(m["search"], m["loss"], int(m["m"]), test_coverage=False, allow_infinite=True)


def redraw_coverages(trajectories: Any, methods: list[str], alpha: float, seeds: list[int],
                     calibration: dict[str, Any] | None = None) -> list[list[tuple[float, bool]]]:
    """One unit of work: per seed, fresh splits of the trajectories, every method's bound, and its
    test coverage with whether the bound had an entry without a bound; [seed][method].
    `calibration`: Calibration's options (the regions' variable and domain)."""
    out = []
    for seed in seeds:
        cal = Calibration(trajectories, alpha=alpha, seed=seed, **(calibration or {}))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a re-draw with too few scores somewhere: the bound is infinite there
            row = []
            for name in methods:
                b = method_bound(cal, name)
                row.append((float(cal.coverage(b).fraction), not b.finite))
            out.append(row)
    return out


def redraw_validity(trajectories: Any, methods: list[str], redraws: int, *, alpha: float = 0.05, first_seed: int = 1,
                    executor: Any = None, calibration: dict[str, Any] | None = None) -> ValidityResult:
    """Test coverage of each method over `redraws` re-drawn splits (seeds first_seed, first_seed + 1, ...):
    split conformal promises mean coverage >= 1 - alpha over the draws. `calibration`: options of
    Calibration (variable, domain: the state variable of the regions and its domain)."""
    from ..cluster import Local

    if not isinstance(redraws, (int, np.integer)) or isinstance(redraws, bool) or redraws < 2:
        raise InputError(f"redraws must be an integer >= 2 (a mean needs a spread to be compared with 1 - alpha), got {redraws!r}")
    ex = executor or Local()
    Calibration(trajectories, alpha=alpha, seed=first_seed, **(calibration or {}))  # bad data or sizes fail here, once, before any task
    shared = ex.put(trajectories)
    seeds = list(range(first_seed, first_seed + redraws))
    blocks = [seeds[i:i + REDRAW_BLOCK] for i in range(0, redraws, REDRAW_BLOCK)]
    parts = ex.map(redraw_coverages, [(shared, methods, alpha, b, calibration) for b in blocks], desc="validity re-draws")
    rows = np.array([row for part in parts for row in part], dtype=np.float64)  # (redraws, methods, 2)
    return ValidityResult(alpha, redraws, {name: rows[:, j, 0] for j, name in enumerate(methods)},
                          {name: rows[:, j, 1] > 0 for j, name in enumerate(methods)})
