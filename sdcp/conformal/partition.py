"""State-dependent bounds over boxes of several state variables (Proposition 2 for any partition).

The splits are those of `calibrate.py` (same seed, same test split): the partition is searched on
the region split over a grid of `grid_cells` equal cells per variable, the scale of each measured
quantity is fitted there too, and the bounds (alpha/M per box) come from the bound split.
The uniform product grid is a search here (the baseline), so its bounds also use the bound split.

    cal = PartitionCalibration(trajectories, ["position", "velocity"], regions=(4, 8))
    b = cal.state("dp", "etdl", 8); cal.coverage(b).fraction
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError
from .bounds import Bounds
from .boxes import StateSamples, partition_bound, quantity_scales
from .calibrate import UNVISITED_TEXT, Splits, data_record, make_splits
from .coverage import CoverageReport, coverage
from .guillotine import PARTITION_SEARCHES, PartitionProblem, make_partition_objective, run_partition_search
from .problem import LOSS_TITLES
from .quantile import as_level, required_samples
from .regions import check_domain

SCORE_RULE = ("one score per trajectory and box: the max over its steps there of max_q e_q / s_q, "
              "s_q = mean error of quantity q on the region split (1 for a single quantity); "
              "bound of quantity q = eta_box * s_q rounded up")


class PartitionCalibration:
    """One data set, seed and splits over the state variables `over`; tables built once for all M in `regions`."""

    def __init__(
        self,
        trajectories: TrajectorySet,
        over: Sequence[str],
        *,
        regions: Sequence[int] = (3,),
        alpha: float = 0.05,
        seed: int = 0,
        grid_cells: int | Sequence[int] = 24,
        domains: dict[str, tuple[float, float]] | None = None,
        unvisited: str = "zero",
        decay: float = 0.9,
        splits: Splits | None = None,
        **split_sizes: int | None,
    ) -> None:
        self.samples = StateSamples.of(trajectories, list(over))
        self.record = data_record(trajectories.meta, trajectories.horizon)  # what the bounds are valid for, as a region bound's
        self.alpha, self.level, self.seed = float(alpha), as_level(alpha), int(seed)
        k = len(self.samples.variables)
        cells = [grid_cells] * k if isinstance(grid_cells, (int, np.integer)) else list(grid_cells)
        if len(cells) != k or not all(isinstance(c, (int, np.integer)) and c >= 1 for c in cells):
            raise InputError(f"grid_cells must be a positive integer or one per variable ({k}), got {grid_cells!r}")
        domains = dict(domains or {})
        unknown = set(domains) - set(self.samples.variables)
        if unknown:
            raise InputError(f"a domain is given for {sorted(unknown)[0]!r}, which is not among the partition variables {list(over)}")
        dom = []
        for v in self.samples.variables:
            d = domains.get(v) or trajectories.domain(v)
            if d is None:
                raise InputError(f"no domain for state variable {v!r}: give one (--domain {v}=LO,HI) or record meta \"domains\" in the file")
            dom.append(check_domain(d, f"domain of {v}"))
        self.domain = np.array(dom)
        self.grids = [np.linspace(lo, hi, c + 1) for (lo, hi), c in zip(dom, cells)]
        self.regions = sorted({int(m) for m in regions})
        if not self.regions or self.regions[0] < 1:
            raise InputError(f"regions M must be positive integers, got {list(regions)}")
        self.unvisited, self.decay = unvisited, float(decay)
        if not 0 < self.decay <= 1:
            raise InputError(f"decay (lambda) must lie in (0, 1], got {decay}")
        self.splits = splits if splits is not None else make_splits(self.samples.n, seed, **split_sizes)
        for name in ("region", "bound"):
            if getattr(self.splits, name).size == 0:
                raise InputError(f"the {name} split is empty (sizes {self.splits.sizes()})")
        region = self.samples.subset(self.splits.region)
        self.scales = quantity_scales(region)
        self._region = region
        self._problem: PartitionProblem | None = None

    @property
    def problem(self) -> PartitionProblem:
        if self._problem is None:
            self._problem = PartitionProblem.build(self._region, self.scales, self.grids, [self.level / m for m in self.regions], self.unvisited)
        return self._problem

    def state(self, search: str = "dp", loss: str = "etdl", regions: int = 3, *, search_options: dict[str, Any] | None = None,
              test_coverage: bool = True) -> Bounds:
        """Boxes searched on the region split (minimising `loss`), bounds on the bound split."""
        if search not in PARTITION_SEARCHES:
            raise InputError(f"search must be one of {PARTITION_SEARCHES} for a partition over {len(self.grids)} variables, got {search!r}")
        if regions not in self.regions:
            raise InputError(f"M = {regions} was not among the regions {self.regions} this calibration was built for")
        bound = self.samples.subset(self.splits.bound)
        need = required_samples(self.level / regions)
        if self.unvisited == "zero" and bound.n < need:
            raise InputError(f"M = {regions} boxes at alpha = {self.alpha} need at least {need} trajectories for the bounds, "
                             f"got {bound.n}: use fewer boxes or more data")
        obj = make_partition_objective(self.problem, loss, regions, self.level, self.decay)
        t0 = time.perf_counter()
        res = run_partition_search(search, obj, self.seed, settings=search_options)
        seconds = time.perf_counter() - t0
        if not math.isfinite(res.loss):
            raise InputError(f"no partition into M = {regions} boxes has finite bounds on the region split; use fewer boxes")
        levels = [self.level / regions] * len(res.grid_boxes)  # alpha/M each, also when the DP kept fewer boxes
        eta, visits = partition_bound(bound, res.boxes, self.domain, levels, self.scales, self.unvisited)
        info = {
            "method": "state", "seed": self.seed, "splits": self.splits.sizes(), "n_trajectories": self.samples.n,
            "search": search, "loss": res.loss, "loss_name": loss, "loss_title": LOSS_TITLES[loss], "loss_data": "region split",
            "decay": self.decay, "regions": int(regions), "boxes": len(res.grid_boxes), "unvisited": self.unvisited, "unvisited_rule": UNVISITED_TEXT[self.unvisited],
            "alpha_split": "bonferroni", "region_alpha": [float(a) for a in levels], "visits": visits,
            "unbounded_boxes": int((visits == 0).sum()), "score": SCORE_RULE, "scales": self.scales,
            "grid_cells": [g.size - 1 for g in self.grids], "search_settings": res.settings, "evaluations": res.evaluations,
            "search_seconds": seconds, "trajectories_needed": need, **self.record,
        }
        b = Bounds("partition", eta, self.alpha, info=info, variables=self.samples.variables, domain=self.domain,
                   boxes=res.boxes, measured=self.samples.quantities)
        if test_coverage and self.splits.test.size:
            b.info["coverage"] = self.coverage(b).to_dict()
        return b

    def coverage(self, bounds: Bounds, confidence: float = 0.95) -> CoverageReport:
        return coverage(bounds, self.samples.subset(self.splits.test), confidence=confidence)
