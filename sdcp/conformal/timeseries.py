"""Time-indexed baselines: Cleaveland et al. (AAAI 2024) weighted time-series conformal bounds and
the union bound over time steps.

Cleaveland: per-step errors r_jt (t = 0..T; 0 at steps a trajectory does not have, which cannot
violate), weights a_t >= 0, sum a_t = 1, score R_j = max_t a_t r_jt, C = conformal bound of R on
the second split at level alpha, eta(t) = C / a_t. Valid for any weights chosen without the second
split. The weights minimise the k-th smallest R on the first split, k = ceil((n+1)(1-alpha))
(capped at n): for a kept set S of k trajectories the optimum is a_t proportional to 1/m_t,
m_t = max_{j in S} r_jt, with value 1 / sum_t 1/m_t; so the problem is which n - k to drop.
  greedy: drop, n - k times, the trajectory whose removal raises sum_t 1/m_t the most;
  milp:   the exact problem (Cleaveland's form, open solver): min q s.t. a_t r_jt <= q + r_jt b_j,
          sum b_j <= n - k, sum a_t = 1, b binary (scipy.optimize.milp / HiGHS).
Steps where no kept trajectory has a positive error would get an infinite weight; such an m_t is
raised to the smallest positive error of the first split (any weights are valid; this keeps every
eta(t) finite).

Union bound: eta(t) = conformal bound of the step-t errors at level alpha/(T+1) (steps 0..T).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
from scipy.optimize import Bounds as LinearBounds
from scipy.optimize import LinearConstraint, milp
from scipy.sparse import coo_matrix

from .quantile import InfiniteBoundWarning, as_level, conformal_quantile, conformal_rank, required_samples
from .samples import ErrorSamples


@dataclass
class Weights:
    weights: np.ndarray  # (T+1,) a_t, sum 1
    quantile: float  # k-th smallest R_j on the first split with these weights (the objective)
    solver: str
    seconds: float
    info: dict[str, Any] = field(default_factory=dict)


def _kept(n: int, level: Fraction) -> int:
    return min(conformal_rank(n, level), n)


def _floor(r: np.ndarray) -> float:
    """The smallest positive error: a zero column maximum is raised to it (so 1/m_t is finite);
    every positive m_t is already >= it, so max(m_t, floor) changes only zero columns."""
    pos = r[r > 0]
    return float(pos.min()) if pos.size else 1.0


def weights_objective(errors: np.ndarray, weights: np.ndarray, alpha: float | Fraction) -> float:
    """The k-th smallest of R_j = max_t a_t r_jt (k = ceil((n+1)(1-alpha)), capped at n)."""
    r = np.asarray(errors)
    k = _kept(r.shape[0], as_level(alpha))
    return float(np.partition((r * weights).max(axis=1), k - 1)[k - 1])


def weights_greedy(errors: np.ndarray, alpha: float | Fraction, *, max_swaps: int = 200) -> Weights:
    """Greedy drop-one, then 1-swap refinement (exchange a dropped and a kept trajectory while
    that raises sum_t 1/m_t). O((n - k) n T) for the drops, cheap swaps (only column maxima move)."""
    t0 = time.perf_counter()
    r = np.asarray(errors, dtype=np.float64)
    n, t1 = r.shape
    k = _kept(n, as_level(alpha))
    floor = _floor(r)
    kept = np.ones(n, dtype=bool)
    cols = np.arange(t1)

    def column_top2(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sub = np.where(mask[:, None], r, -np.inf)
        order = np.argsort(-sub, axis=0, kind="stable")[:2]
        return order[0], np.maximum(sub[order[0], cols], floor), np.maximum(sub[order[1], cols], floor)

    for _ in range(n - k):
        first, m1, m2 = column_top2(kept)
        gain = np.bincount(first, weights=1.0 / m2 - 1.0 / m1, minlength=n)
        gain[~kept] = -np.inf
        kept[int(np.argmax(gain))] = False
    swaps = 0
    while n - k and swaps < max_swaps:
        first, m1, m2 = column_top2(kept)
        base = (1.0 / m1).sum()
        movers = np.unique(first)  # only a column maximum can lower some m_t when it leaves
        out = np.flatnonzero(~kept)
        without = np.where(first[None, :] == movers[:, None], m2[None, :], m1[None, :])  # (J, T)
        new = np.maximum(without[:, None, :], np.maximum(r[out], floor)[None, :, :])  # (J, D, T)
        val = (1.0 / new).sum(axis=2)
        j, d = np.unravel_index(int(np.argmax(val)), val.shape)
        if val[j, d] <= base * (1 + 1e-12):
            break
        kept[movers[j]], kept[out[d]] = False, True
        swaps += 1
    a = 1.0 / np.maximum(r[kept].max(axis=0), floor)
    a /= a.sum()
    return Weights(a, weights_objective(r, a, alpha), "greedy", time.perf_counter() - t0, {"dropped": int(n - k), "swaps": swaps})


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """HiGHS prints some diagnostics from C even with disp off; keep them off our stdout."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (e.g. captured): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def weights_milp(errors: np.ndarray, alpha: float | Fraction, *, time_limit: float = 60.0) -> Weights:
    """Exact weights by MILP (HiGHS). info['optimal'] says whether optimality was proven in time.

    Tightening (all exact): q <= the greedy objective; with L_t the (n-k+1)-th largest r_jt, any
    kept set has max_S r_jt >= L_t, so a_t <= q_ub / L_t, and a trajectory below L_t at every
    step is never a column maximum, so it is never worth dropping (b_j = 0)."""
    t0 = time.perf_counter()
    r = np.asarray(errors, dtype=np.float64)
    # Scaled to max 1: HiGHS's absolute gap tolerance (1e-6) would otherwise stop it early at
    # objectives of order 1e-4. The weights do not depend on the scale.
    r = r / (r.max() if r.max() > 0 else 1.0)
    n, t1 = r.shape
    k = _kept(n, as_level(alpha))
    q_ub = weights_greedy(r, alpha).quantile * (1 + 1e-9) + 1e-300
    drop = n - k
    lt = -np.partition(-r, drop, axis=0)[drop] if drop < n else np.zeros(t1)
    a_ub = np.where(lt > 0, np.minimum(1.0, q_ub / np.where(lt > 0, lt, 1.0)), 1.0)
    droppable = (r > lt[None, :]).any(axis=1) if drop else np.zeros(n, dtype=bool)
    # variables: a_0..a_T, q, b_1..b_n
    nv = t1 + 1 + n
    c = np.zeros(nv)
    c[t1] = 1.0
    jj, tt = np.nonzero(r > 0)
    rows = np.arange(jj.size)
    big = r[jj, tt] * a_ub[tt]  # a_t r_jt - q <= r_jt a_ub_t when trajectory j is dropped
    data = np.concatenate([r[jj, tt], -np.ones(jj.size), -big])
    ri = np.concatenate([rows, rows, rows])
    ci = np.concatenate([tt, np.full(jj.size, t1), t1 + 1 + jj])
    a_rows = coo_matrix((data, (ri, ci)), shape=(jj.size, nv)).tocsr()
    sum_a = np.zeros(nv)
    sum_a[:t1] = 1.0
    sum_b = np.zeros(nv)
    sum_b[t1 + 1:] = 1.0
    cons = [
        LinearConstraint(a_rows, -np.inf, 0.0),
        LinearConstraint(sum_a[None, :], 1.0, 1.0),
        LinearConstraint(sum_b[None, :], 0.0, drop),
    ]
    integrality = np.concatenate([np.zeros(t1 + 1), np.ones(n)])
    lb = np.zeros(nv)
    ub = np.concatenate([a_ub, [q_ub], droppable.astype(np.float64)])
    with _quiet_stdout():
        res = milp(c, constraints=cons, integrality=integrality, bounds=LinearBounds(lb, ub),
                   options={"time_limit": time_limit, "disp": False, "mip_rel_gap": 1e-7})
    seconds = time.perf_counter() - t0
    info = {"status": res.message, "optimal": bool(res.status == 0), "droppable": int(droppable.sum())}
    if res.x is None:
        return Weights(np.full(t1, np.nan), math.nan, "milp", seconds, info)
    # The kept set defines the optimal weights a_t proportional to 1/m_t; keep whichever is better.
    kept = res.x[t1 + 1:] < 0.5
    a = 1.0 / np.maximum(r[kept].max(axis=0), _floor(r))
    a /= a.sum()
    a_raw = np.clip(res.x[:t1], 0, None)
    a_raw = a_raw / a_raw.sum()
    best = min((a, a_raw), key=lambda w: weights_objective(r, w, alpha))
    info.update(mip_gap=getattr(res, "mip_gap", None))
    return Weights(best, weights_objective(np.asarray(errors, dtype=np.float64), best, alpha), "milp", seconds, info)


def time_bound(errors_bound: np.ndarray, weights: np.ndarray, alpha: float | Fraction, *, warn: bool = True) -> tuple[np.ndarray, float]:
    """eta(t) = C / a_t, C the conformal bound of R_j = max_t a_t r_jt on the second split."""
    scores = (np.asarray(errors_bound) * weights).max(axis=1)
    c = conformal_quantile(scores, alpha, what="time-series scores R", warn=warn)
    return c / weights, c


def union_bound(samples: ErrorSamples, alpha: float | Fraction, *, warn: bool = True) -> np.ndarray:
    """eta(t) = conformal bound of the errors at step t, level alpha/(T+1) (union over steps 0..T).
    A trajectory without step t scores 0 there (it cannot violate)."""
    steps = samples.horizon + 1
    level = as_level(alpha) / steps
    eta = np.array([conformal_quantile(samples.errors[:, t], level, what=f"step {t} errors", warn=False) for t in range(steps)])
    if warn and np.isinf(eta).any():
        warnings.warn(
            f"union bound is +inf: level alpha/(T+1) = {float(level):.4g} needs at least {required_samples(level)} "
            f"trajectories, got {samples.n}", InfiniteBoundWarning, stacklevel=2)
    return eta
