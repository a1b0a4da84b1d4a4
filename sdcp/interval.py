"""Rigorous interval arithmetic from the C++ core.

`Interval(lo, hi)` (or `Interval(x)` for a point) supports + - * / (also with floats) and `**` for
integer powers, each rounded outward to the tightest double bounds. `exp, log, sin, cos, tanh,
sigmoid` are proven enclosures (no libm value is trusted): log by argument reduction with exact
constants and a Taylor series with a rigorous remainder, all in interval arithmetic (1-2 ulps);
exp, tanh, sigmoid, sin, cos by a plain-double polynomial whose rounding error is bounded a priori,
then widened by a fixed amount (a few ulps, 10-20x faster; the engine's hot path). The
interval-series versions of those five stay as the reference: `interval_apply("reference_exp" |
"reference_tanh" | "reference_sigmoid" | "reference_sin" | "reference_cos", lo, hi)`; the fast sin
and cos use them for |x| > 2^19. `sqrt, sqr, pow` are outward rounded. `apply(name, lo, hi)` evaluates
one of the unary functions over NumPy arrays of interval endpoints.

Rules (the C++ header sdcp/interval.hpp states the same):

- An interval must contain a real number: a NaN endpoint, lo > hi, `Interval(inf)`, [inf, inf] and
  [-inf, -inf] raise `DomainError` (a ValueError). An infinite endpoint means "unbounded on that
  side"; 0 * inf is taken as 0 in products of interval endpoints.
- Domains: sqrt of an interval partly below 0 uses its part >= 0 (sqrt([-1, 4]) = [0, 2]); log of an
  interval with lo <= 0 < hi gives lo = -inf; sqrt of an interval wholly below 0, and log of one
  with hi <= 0, raise `DomainError`.
- Division by an interval containing 0 (including [0, 0]) gives [-inf, inf].
- Overflow: a result beyond the doubles has the bound max double on its finite side and inf on the
  other (exp(1000) = [max, inf]); underflow keeps the sign (exp(-1000) = [0, 5e-324]).
- sin and cos of an interval wider than 6.3 or reaching beyond 2^19 pi/2 in magnitude give [-1, 1].
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._core import DomainError, Interval, cos, exp, hull, interval_apply, log, pow, sigmoid, sin, sqr, sqrt, tanh

__all__ = [
    "Interval", "DomainError", "exp", "log", "sin", "cos", "tanh", "sigmoid", "sqrt", "sqr", "pow", "hull", "apply", "FUNCTIONS",
]

FUNCTIONS = ("exp", "log", "sin", "cos", "tanh", "sigmoid", "sqrt", "sqr")


def apply(function: str, lo: npt.ArrayLike, hi: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of `function` (one of FUNCTIONS) over each interval [lo[i], hi[i]].

    `lo` and `hi` are broadcast to a common shape; returns (lo, hi) arrays of that shape. Raises
    ValueError for an unknown function and DomainError for an invalid interval or one outside the
    function's domain (see the module docstring).
    """
    lo_b, hi_b = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    out_lo, out_hi = interval_apply(function, np.ascontiguousarray(lo_b).ravel(), np.ascontiguousarray(hi_b).ravel())
    return out_lo.reshape(lo_b.shape), out_hi.reshape(lo_b.shape)
