"""State-dependent conformal perception bounds (paper sections 2 and 3.2) and time-indexed baselines.

    from sdcp.conformal import Calibration, calibrate, coverage, Bounds
    cal = Calibration(trajectories, alpha=0.05, seed=0)     # seeded paper splits
    b = cal.state("dp", "etdl", 3)                          # regions by DP over a grid, bounds, test coverage
    b.save("bounds.json"); Bounds.load("bounds.json")
    cal.uniform(4); cal.time(); cal.union(); cal.coverage(b)
    boxes = PartitionCalibration(trajectories, ["position", "velocity"], regions=(6,)).state("dp", "etdl", 6)
"""

from .bounds import Bounds
from .boxes import StateSamples, box_index, validate_partition
from .calibrate import METHODS, Calibration, Splits, calibrate, make_splits
from .coverage import CoverageReport, clopper_pearson, coverage
from .partition import PartitionCalibration
from .problem import LOSSES, RegionProblem, direct_loss, make_objective
from .quantile import InfiniteBoundWarning, conformal_quantile, conformal_rank, required_samples
from .regions import POSITION_DOMAIN, region_index, region_scores, regional_bound, uniform_edges, validate_edges
from .samples import ErrorSamples, as_samples, from_arrays
from .search import SEARCHES, run_search
from .timeseries import time_bound, union_bound, weights_greedy, weights_milp

__all__ = [
    "Bounds", "Calibration", "CoverageReport", "ErrorSamples", "InfiniteBoundWarning", "LOSSES", "METHODS",
    "POSITION_DOMAIN", "PartitionCalibration", "RegionProblem", "SEARCHES", "Splits", "StateSamples", "as_samples", "box_index", "calibrate", "clopper_pearson",
    "conformal_quantile", "conformal_rank", "coverage", "direct_loss", "from_arrays", "make_objective", "make_splits",
    "region_index", "region_scores", "regional_bound", "required_samples", "run_search", "time_bound",
    "uniform_edges", "union_bound", "validate_edges", "validate_partition", "weights_greedy", "weights_milp",
]
