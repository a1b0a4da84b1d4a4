"""Regions on the position axis and the regional bound of Proposition 2.

Edge rule (the reachability engine uses exactly this): with edges b_0 < b_1 < ... < b_M, region i
(1-based) holds the positions b_{i-1} < p <= b_i; region 1 also takes p = b_0. Positions outside
[b_0, b_M] belong to no region (an error for calibration data).

Region score of trajectory j in region i: the max perception error over its steps in region i
(the paper's sub-trajectory non-conformity score). A trajectory that never visits region i cannot
violate that region's bound; how it enters region i's scores is `unvisited`:
  "zero" (default): it is kept with score 0, so every region has N scores (valid: the test
          trajectory's score is then exchangeable with all N);
  "omit": it is left out, region i uses only its visitors (valid conditionally on visiting);
  "assume-zero": as "zero", and also a region NO trajectory visited gets eta 0 (the old rule:
          it assumes no perception error where nothing was observed; with a warning).
Under "zero" and "omit" a region no trajectory visited has no bound (+inf): zero is not a bound
where nothing was observed (the reach set must not enter such a region).
"""

from __future__ import annotations

import math
import warnings
from fractions import Fraction
from typing import Sequence

import numpy as np

from ..errors import InputError
from .quantile import as_level, conformal_quantile
from .samples import ErrorSamples

POSITION_DOMAIN = (-1.2, 0.6)
UNVISITED_MODES = ("zero", "omit", "assume-zero")


def validate_edges(edges: Sequence[float] | np.ndarray, what: str = "edges") -> np.ndarray:
    """Edges as a float array; at least 2, finite, strictly increasing, else InputError."""
    b = np.asarray(edges, dtype=np.float64)
    if b.ndim != 1 or b.size < 2:
        raise InputError(f"{what} must be a list of at least 2 numbers, got shape {b.shape}")
    if not np.isfinite(b).all():
        raise InputError(f"{what} must be finite, got {b.tolist()}")
    if not (np.diff(b) > 0).all():
        i = int(np.argmax(np.diff(b) <= 0))
        raise InputError(f"{what} must be strictly increasing: {what}[{i}] = {b[i]} >= {what}[{i + 1}] = {b[i + 1]}")
    return b


def check_domain(domain: Sequence[float], what: str = "domain") -> tuple[float, float]:
    """(lo, hi) of a variable's domain: finite, lo < hi, and a finite width (grids divide hi - lo:
    [-1e308, 1e308] would overflow into NaN cells), else InputError naming `what`."""
    try:
        lo, hi = (float(x) for x in domain)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be two numbers [lo, hi], got {str(domain)[:40]}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and math.isfinite(hi - lo)):
        raise InputError(f"{what} must be two increasing finite numbers whose width hi - lo is finite, got [{lo:g}, {hi:g}]")
    return lo, hi


def uniform_edges(m: int, domain: tuple[float, float] = POSITION_DOMAIN) -> np.ndarray:
    """M equally wide regions over the domain."""
    return np.linspace(domain[0], domain[1], m + 1)


def region_index(positions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """0-based region of each position under the edge rule; -1 outside [edges[0], edges[-1]]."""
    p = np.asarray(positions, dtype=np.float64)
    idx = np.searchsorted(edges, p, side="left") - 1  # edges[i] < p <= edges[i+1]  ->  i
    idx = np.where(p == edges[0], 0, idx)
    return np.where((p < edges[0]) | (p > edges[-1]), -1, idx)


def check_inside(samples: ErrorSamples, edges: np.ndarray) -> None:
    outside = samples.valid & ((samples.positions < edges[0]) | (samples.positions > edges[-1]))
    if outside.any():
        j, t = (int(v) for v in np.argwhere(outside)[0])
        raise InputError(
            f"positions: trajectory {j} step {t} is at {samples.positions[j, t]:.6g}, outside the regions "
            f"[{edges[0]}, {edges[-1]}] ({int(outside.sum())} steps outside); widen the domain"
        )


def region_scores(samples: ErrorSamples, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-trajectory scores (N, M): max error of trajectory j over its steps in region i (0 if none),
    and visited (N, M) bool."""
    m = edges.size - 1
    check_inside(samples, edges)
    reg = np.where(samples.valid, region_index(samples.positions, edges), -1)
    scores = np.zeros((samples.n, m))
    visited = np.zeros((samples.n, m), dtype=bool)
    for i in range(m):
        here = reg == i
        scores[:, i] = np.where(here, samples.errors, 0.0).max(axis=1)
        visited[:, i] = here.any(axis=1)
    return scores, visited


def region_levels(alpha: float | Fraction, m: int, region_alpha: Sequence[float] | None = None) -> list[Fraction]:
    """Per-region miscoverage levels: Bonferroni alpha/M, or a given split that sums to alpha."""
    level = as_level(alpha)
    if region_alpha is None:
        return [level / m] * m
    if len(region_alpha) != m:
        raise InputError(f"region_alpha must have {m} entries (one per region), got {len(region_alpha)}")
    levels = [a if isinstance(a, Fraction) else as_level(a, "region_alpha entry") for a in region_alpha]
    if abs(float(sum(levels)) - float(level)) > 1e-9 * float(level):
        raise InputError(f"region_alpha must sum to alpha = {float(level)}, sums to {float(sum(levels))}")
    return levels


def regional_bound(
    samples: ErrorSamples,
    edges: np.ndarray,
    alpha: float | Fraction,
    *,
    region_alpha: Sequence[float] | None = None,
    unvisited: str = "zero",
    warn: bool = True,
) -> np.ndarray:
    """eta_i = conformal bound of region i's scores at level alpha_i (alpha/M by default).

    By Proposition 2 (union bound over regions) a new trajectory stays within eta at every step
    with probability >= 1 - alpha, for regions chosen without these samples.
    Entries are +inf where a region has too few scores (with a warning).
    """
    if unvisited not in UNVISITED_MODES:
        raise InputError(f"unvisited must be one of {UNVISITED_MODES}, got {unvisited!r}")
    edges = validate_edges(edges)
    levels = region_levels(alpha, edges.size - 1, region_alpha)
    scores, visited = region_scores(samples, edges)
    eta = np.empty(edges.size - 1)
    for i, level in enumerate(levels):
        s = scores[visited[:, i], i] if unvisited == "omit" else scores[:, i]
        eta[i] = conformal_quantile(s, level, what=f"region {i + 1} scores", warn=warn)
    nobody = ~visited.any(axis=0)
    if unvisited == "assume-zero":
        if nobody.any():
            warnings.warn(f"regions {(np.flatnonzero(nobody) + 1).tolist()}: no trajectory visited them; "
                          "--unvisited assume-zero gives them eta 0 (no perception error assumed there)", stacklevel=2)
    else:
        eta[nobody] = np.inf
    return eta


def region_visits(samples: ErrorSamples, edges: np.ndarray) -> np.ndarray:
    """(M,) the number of trajectories with at least one step in each region."""
    return region_scores(samples, validate_edges(edges))[1].sum(axis=0)
