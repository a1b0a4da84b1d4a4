"""Validity by simulation: mean test coverage over independent re-draws of synthetic data.

Each re-draw makes a fresh heteroskedastic trajectory set (sdcp.conformal.synthetic) and fresh
splits from its own seed, calibrates every method, and records its test coverage. Split conformal
guarantees E[coverage] >= 1 - alpha over the draws, so the mean over R draws must be >= 1 - alpha up
to Monte Carlo error (its standard error is reported). An infinite bound (too few scores for a
region) is kept: it is valid and covers everything. `simulate_partition_validity` does the same for
boxes over position and velocity, on data whose error depends on both (`motion_blur`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np
from tqdm import tqdm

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

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for label, c in self.coverage.items():
            out[label] = {"mean": float(c.mean()), "se": float(c.std(ddof=1) / np.sqrt(c.size)) if c.size > 1 else float("nan"),
                          "min": float(c.min())}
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
