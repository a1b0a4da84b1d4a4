"""Scalar split conformal quantile with the finite-sample index (paper section 2, DESIGN.md 4).

For N exchangeable scores and level a the bound is the k-th smallest score with
k = ceil((N+1)(1-a)); when k > N the bound is +inf (the (N+1)-th score of the paper is infinite).
The index is computed in exact rational arithmetic on the decimal value of `a` (0.05 means 1/20),
so that e.g. N = 19, a = 0.05 gives k = 19, not 20 through a rounding error.
"""

from __future__ import annotations

import math
import warnings
from fractions import Fraction
from functools import lru_cache

import numpy as np

from ..errors import InputError


class InfiniteBoundWarning(UserWarning):
    """A conformal bound is +inf because the data are too few for the level."""


def as_level(alpha: float | Fraction, what: str = "alpha") -> Fraction:
    """The miscoverage level as an exact fraction (floats are read as their shortest decimal)."""
    if isinstance(alpha, Fraction):
        level = alpha
    else:
        try:
            value = float(alpha)
        except (TypeError, ValueError):
            raise InputError(f"{what} must be a number in (0, 1), got {alpha!r}") from None
        if not math.isfinite(value):
            raise InputError(f"{what} must be a number in (0, 1), got {alpha!r}")
        level = Fraction(repr(value))
    if not 0 < level < 1:
        raise InputError(f"{what} must lie in (0, 1), got {float(level)}")
    return level


@lru_cache(maxsize=4096)
def conformal_rank(n: int, alpha: Fraction) -> int:
    """k = ceil((n+1)(1-alpha)): the rank (1-based) of the bound among n sorted scores; may exceed n."""
    return math.ceil((n + 1) * (1 - alpha))


def rank_table(n_max: int, alpha: Fraction) -> np.ndarray:
    """conformal_rank(n, alpha) for n = 0..n_max as an int array (for vectorised lookups)."""
    return np.array([conformal_rank(n, alpha) for n in range(n_max + 1)], dtype=np.int64)


def required_samples(alpha: float | Fraction) -> int:
    """The least n with ceil((n+1)(1-alpha)) <= n, i.e. the fewest scores giving a finite bound."""
    level = as_level(alpha)
    n = max(0, math.floor(1 / level) - 2)
    while conformal_rank(n, level) > n:
        n += 1
    return n


def conformal_quantile(scores: np.ndarray, alpha: float | Fraction, *, what: str = "scores", warn: bool = True) -> float:
    """The split conformal bound of `scores` at level `alpha`: k-th smallest, k = ceil((N+1)(1-alpha)).

    Inputs: 1-D finite scores (N >= 0), alpha in (0, 1). Output: a float, +inf when k > N (with an
    InfiniteBoundWarning naming how many scores are needed). Guarantee: for a new score exchangeable
    with these, P[score <= bound] >= 1 - alpha.
    """
    level = as_level(alpha)
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise InputError(f"{what} must be one-dimensional, got shape {s.shape}")
    if not np.isfinite(s).all():
        raise InputError(f"{what}: {int((~np.isfinite(s)).sum())} non-finite score(s)")
    n = s.size
    k = conformal_rank(n, level)
    if k > n:
        if warn:
            warnings.warn(
                f"conformal bound of {what} is +inf: level {float(level):.6g} needs at least "
                f"{required_samples(level)} scores, got {n}",
                InfiniteBoundWarning,
                stacklevel=2,
            )
        return math.inf
    return float(np.partition(s, k - 1)[k - 1])
