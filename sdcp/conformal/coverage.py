"""Coverage of bounds on held-out trajectories.

A trajectory is covered when its error is within the bound at every one of its steps
(error <= eta(state or step)). Reported: the covered fraction with its Clopper-Pearson (exact
binomial) interval, and per region (or per step) the violation rate: the fraction of all test
trajectories that exceed the bound somewhere in that region (Proposition 2 bounds this by the
region's level), plus the rate among the trajectories that visit the region. Partition bounds: per
box, a step is violated when any measured quantity exceeds its bound there.
No bound is no coverage: a step in a region, box or step whose bound is null (infinite: no data
seen there, or too few for the level) is not covered - the bound says nothing there, and the engine
ends a reach set that meets it - so an all-null bound covers no trajectory (fraction 0), never all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError
from .bounds import Bounds
from .boxes import StateSamples, box_index
from .regions import check_inside, region_index
from .samples import ErrorSamples, as_samples


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact two-sided binomial interval for k successes in n trials."""
    from scipy.stats import beta  # here: scipy.stats takes seconds to import, and the CLI imports this module

    if n <= 0:
        return (0.0, 1.0)
    a = 1 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


@dataclass
class CoverageReport:
    n: int
    covered: int
    confidence: float
    interval: tuple[float, float]
    target: float  # 1 - alpha
    violation_rate: np.ndarray  # per region (or per step): violators / n
    visit_count: np.ndarray  # per region (or per step): trajectories with a step there
    per_trajectory: np.ndarray = field(repr=False)  # (n,) bool covered
    no_bound: int = 0  # trajectories with a step where the bound has no value (null), counted as not covered

    @property
    def fraction(self) -> float:
        return self.covered / self.n

    def to_dict(self) -> dict[str, Any]:
        with np.errstate(invalid="ignore", divide="ignore"):
            conditional = np.where(self.visit_count > 0, self.violation_rate * self.n / np.maximum(self.visit_count, 1), 0.0)
        return {
            "n_test": self.n,
            "covered": self.covered,
            "fraction": self.fraction,
            "interval": list(self.interval),
            "confidence": self.confidence,
            "target": self.target,
            "violation_rate": self.violation_rate.tolist(),
            "violation_rate_among_visitors": conditional.tolist(),
            "visit_count": self.visit_count.tolist(),
            "no_bound": self.no_bound,
        }


def coverage(bounds: Bounds, trajectories: TrajectorySet | ErrorSamples | StateSamples, *, confidence: float = 0.95) -> CoverageReport:
    """Covered fraction of `trajectories` under `bounds`, with a Clopper-Pearson interval.
    A partition bound needs a TrajectorySet (or StateSamples) with its variables and quantities."""
    if not 0 < confidence < 1:
        raise InputError(f"confidence must lie in (0, 1), got {confidence}")
    if bounds.kind == "partition":
        where, exceed, unbounded = _partition_exceed(bounds, trajectories)
    else:  # a time bound reads no state: any trajectory file will do
        where, exceed, unbounded = _exceed(bounds, as_samples(trajectories, bounds.variable if bounds.kind == "region" else None))
    slots = bounds.regions if bounds.kind != "time" else bounds.eta.size
    n = exceed.shape[0]
    covered = ~exceed.any(axis=1)
    viol = np.zeros(slots)
    visits = np.zeros(slots, dtype=np.int64)
    for i in range(slots):
        here = where == i
        visits[i] = int(here.any(axis=1).sum())
        viol[i] = (exceed & here).any(axis=1).sum() / n
    k = int(covered.sum())
    return CoverageReport(n, k, confidence, clopper_pearson(k, n, confidence), 1 - float(bounds.alpha), viol, visits, covered,
                          int(unbounded.any(axis=1).sum()))


def _exceed(bounds: Bounds, s: ErrorSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(region or step of each step, -1 where none), (error above the bound, or no bound there) and
    (no bound there) for region and time kinds."""
    if bounds.kind == "region":
        check_inside(s, bounds.edges)
        where = np.where(s.valid, region_index(s.positions, bounds.edges), -1)
        eta_here = bounds.eta[np.clip(where, 0, None)]
    else:
        steps = s.valid.sum(axis=1) - 1
        if steps.max() >= bounds.eta.size:
            raise InputError(
                f"time bound covers steps 0..{bounds.eta.size - 1}, but a test trajectory has step {int(steps.max())}")
        t1 = min(s.horizon + 1, bounds.eta.size)
        where = np.where(s.valid[:, :t1], np.arange(t1)[None, :], -1)
        eta_here = np.broadcast_to(bounds.eta[:t1], where.shape)
        s = ErrorSamples(s.positions[:, :t1], s.errors[:, :t1], s.valid[:, :t1])  # only steps past every end dropped
    unbounded = s.valid & ~np.isfinite(eta_here)
    return where, (s.valid & (s.errors > eta_here)) | unbounded, unbounded


def _partition_exceed(bounds: Bounds, data: TrajectorySet | StateSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box of each step, whether any quantity's error is above its bound there or has none (null),
    and whether some quantity has none."""
    s = data if isinstance(data, StateSamples) else StateSamples.of(data, bounds.variables)
    if s.variables != bounds.variables or s.quantities != bounds.measured:
        raise InputError(f"partition bound over {list(bounds.variables)} measuring {list(bounds.measured)} does not fit "
                         f"trajectories over {list(s.variables)} measuring {list(s.quantities)}")
    s.check_inside(bounds.domain)
    where = np.where(s.valid, box_index(s.coords, bounds.boxes, bounds.domain), -1)
    eta_here = bounds.eta[np.clip(where, 0, None)]  # (N, T+1, m)
    unbounded = s.valid & ~np.isfinite(eta_here).all(axis=2)
    return where, (s.valid & (s.errors > eta_here).any(axis=2)) | unbounded, unbounded
