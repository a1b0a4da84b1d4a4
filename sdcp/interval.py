"""Rigorous interval arithmetic from the C++ core.

`Interval(lo, hi)` supports + - * / (also with floats) and `**` for integer powers, each rounded
outward to the tightest double bounds. `exp, log, sin, cos, tanh, sigmoid, sqrt, sqr` are proven
enclosures (no libm value is trusted). `apply(name, lo, hi)` evaluates one of them over NumPy arrays
of interval endpoints. Domain rules: sqrt/log of an interval partly below 0 use the part inside the
domain; wholly outside raises ValueError (`DomainError`); division by an interval containing 0 gives
[-inf, inf].
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._core import DomainError, Interval, cos, exp, hull, interval_apply, log, pow, sigmoid, sin, sqr, sqrt, tanh

__all__ = ["Interval", "DomainError", "exp", "log", "sin", "cos", "tanh", "sigmoid", "sqrt", "sqr", "pow", "hull", "apply"]


def apply(function: str, lo: npt.ArrayLike, hi: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of `function` over each interval [lo[i], hi[i]] (1-d arrays); returns (lo, hi)."""
    out_lo, out_hi = interval_apply(function, np.asarray(lo, dtype=float).ravel(), np.asarray(hi, dtype=float).ravel())
    return out_lo, out_hi
