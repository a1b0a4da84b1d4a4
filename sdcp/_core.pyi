"""Type stubs for the compiled module sdcp._core (the docstrings of the C++ core)."""

from typing import Iterator

import numpy as np

class DomainError(ValueError):
    """An invalid interval (NaN endpoint, lo > hi, [inf, inf], [-inf, -inf], a non-finite point) or
    an argument wholly outside a function's domain (sqrt of hi < 0, log of hi <= 0)."""

class Interval:
    """Closed interval [lo, hi] of doubles; + - * / and ** (integer n) round outward to the
    tightest double bounds. An infinite endpoint means unbounded on that side; 0 * inf = 0 for
    endpoints; division by an interval containing 0 gives [-inf, inf]."""
    def __init__(self, lo: float, hi: float = ...) -> None: ...
    @property
    def lo(self) -> float: ...
    @property
    def hi(self) -> float: ...
    @property
    def width(self) -> float:
        """hi - lo rounded up."""
    @property
    def mid(self) -> float:
        """A point inside (rounded midpoint; for a half-infinite interval its finite end)."""
    def contains(self, x: float) -> bool: ...
    def __add__(self, other: Interval | float) -> Interval: ...
    def __radd__(self, other: float) -> Interval: ...
    def __sub__(self, other: Interval | float) -> Interval: ...
    def __rsub__(self, other: float) -> Interval: ...
    def __mul__(self, other: Interval | float) -> Interval: ...
    def __rmul__(self, other: float) -> Interval: ...
    def __truediv__(self, other: Interval | float) -> Interval: ...
    def __rtruediv__(self, other: float) -> Interval: ...
    def __neg__(self) -> Interval: ...
    def __pow__(self, n: int) -> Interval: ...
    def __iter__(self) -> Iterator[float]: ...

# Proven enclosures (no libm value trusted), about 1-3 ulps wide at point arguments.
def exp(x: Interval) -> Interval:
    """Overflow gives [max double, inf]; exp(x < -745.2) is [0, 5e-324]."""
def log(x: Interval) -> Interval:
    """lo <= 0 < hi gives lo = -inf; hi <= 0 raises DomainError."""
def sin(x: Interval) -> Interval:
    """[-1, 1] for intervals wider than 6.3 or beyond 2^19 pi/2 in magnitude."""
def cos(x: Interval) -> Interval:
    """[-1, 1] for intervals wider than 6.3 or beyond 2^19 pi/2 in magnitude."""
def tanh(x: Interval) -> Interval: ...
def sigmoid(x: Interval) -> Interval: ...
def sqrt(x: Interval) -> Interval:
    """The part of x below 0 is dropped; hi < 0 raises DomainError."""
def sqr(x: Interval) -> Interval: ...
def pow(x: Interval, n: int) -> Interval:
    """x**n for an integer n; n < 0 is 1 / x**|n| (the whole line when x contains 0)."""
def hull(a: Interval, b: Interval) -> Interval: ...
def interval_apply(function: str, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures of a named unary function (exp log sin cos tanh sigmoid sqrt sqr) over each
    [lo[i], hi[i]] of two 1-d arrays of the same length; returns (lo, hi) arrays."""

# ---- reachability engine (cpp/include/sdcp/reach.hpp; format: docs/problem-format.md) ----

class ProblemError(ValueError):
    """A malformed or inconsistent problem; the message starts with the field, e.g.
    'problem.modes.run.update[2].expr: unknown variable 'vel' ...'."""

def verify(problem_json: str, base_dir: str = ".", threads: int = 0) -> str:
    """Reachability of a problem (JSON text, format sdcp-problem/1); returns the result JSON text
    (format sdcp-result/1: per step the hull over all subsets and branches, per subset per step
    per branch the boxes, branch counts, timings, verdict, model and options). `base_dir` resolves
    relative network paths; `threads` 0 = the problem's option or all cores. Releases the GIL.
    Raises ProblemError for a bad problem."""

def verify_arrays(problem_json: str, base_dir: str = ".", threads: int = 0,
                  subsets: tuple[int, int] | None = None) -> dict[str, object]:
    """Like verify, plus NumPy arrays: 'hull' (T+1, n, 2) over all subsets, 'subset_hull'
    (K, T+1, n, 2) and 'branches' (K, T+1) int; NaN / 0 where a subset failed; 'result' is the
    JSON text. `subsets=(first, count)` runs only subsets first .. first + count - 1 (indexed as in
    the whole problem; K = the block's size): a block, for sharing a problem out."""
