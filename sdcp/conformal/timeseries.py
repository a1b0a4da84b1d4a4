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
Trajectories of different lengths leave steps where no kept trajectory has an error (m_t = 0):
a weight 1/m_t there would be infinite (and the MILP would put all weight on such a step, q = 0).
So m_t is taken as max(max_{j in S} r_jt, floor), floor = 1 % of the smallest positive step maximum
of the first split: a phantom trajectory with that error at every step, always kept. It binds only
where the kept set has (almost) no error. Steps without any error in the first split do not enter
the objective (weights_objective renormalises over the others); they get m_t = floor. Greedy and
MILP optimise this same objective; any weights are valid, and every eta(t) stays finite.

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

from .quantile import InfiniteBoundWarning, as_level, conformal_quantile, conformal_rank, required_samples
from .samples import ErrorSamples


@dataclass
class Weights:
    weights: np.ndarray  # (T+1,) a_t, sum 1
    quantile: float  # J(a): the objective on the first split (weights_objective)
    solver: str
    seconds: float
    info: dict[str, Any] = field(default_factory=dict)


def _kept(n: int, level: Fraction) -> int:
    return min(conformal_rank(n, level), n)


def weight_floor(r: np.ndarray) -> float:
    """1 % of the smallest positive step maximum of the first split (1 if none): m_t >= floor."""
    m = r.max(axis=0)
    return 0.01 * float(m[m > 0].min()) if (m > 0).any() else 1.0


def weights_from_kept(r: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """The optimal weights for a kept set: a_t proportional to 1 / max(m_t, floor), sum 1."""
    a = 1.0 / np.maximum(r[kept].max(axis=0), weight_floor(r))
    return a / a.sum()


def weights_objective(errors: np.ndarray, weights: np.ndarray, alpha: float | Fraction) -> float:
    """J(a) = max(k-th smallest R_j, floor * max_t a_t), R_j = max_t a_t r_jt, k = ceil((n+1)(1-alpha))
    capped at n: the k-th smallest score with the phantom trajectory (module doc) kept; over the
    steps with some error, weights renormalised to sum 1 there."""
    r = np.asarray(errors)
    nz = r.max(axis=0) > 0
    if not nz.any():
        return 0.0
    w = np.asarray(weights)[nz] / np.asarray(weights)[nz].sum()
    k = _kept(r.shape[0], as_level(alpha))
    kth = float(np.partition((r[:, nz] * w).max(axis=1), k - 1)[k - 1])
    return max(kth, weight_floor(r) * float(w.max()))


def weights_greedy(errors: np.ndarray, alpha: float | Fraction, *, max_swaps: int = 200) -> Weights:
    """Greedy drop-one, then 1-swap refinement (exchange a dropped and a kept trajectory while
    that raises sum_t 1/m_t). O((n - k) n T) for the drops, cheap swaps (only column maxima move)."""
    t0 = time.perf_counter()
    r = np.asarray(errors, dtype=np.float64)
    n, t1 = r.shape
    k = _kept(n, as_level(alpha))
    floor = weight_floor(r)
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
    a = weights_from_kept(r, kept)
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

    Tightening (all exact): q <= J(greedy weights) (a feasible point); with L_t the (n-k+1)-th
    largest r_jt, any kept set has m_t >= max(L_t, floor), so a_t <= q_ub / max(L_t, floor); a
    trajectory at or below L_t at every step can always be swapped for a kept one without raising
    any m_t, so it need not be dropped (b_j = 0)."""
    # here: scipy.optimize and scipy.sparse are slow to import, and the CLI imports this module
    from scipy.optimize import Bounds as LinearBounds
    from scipy.optimize import LinearConstraint, milp
    from scipy.sparse import coo_matrix

    t0 = time.perf_counter()
    full = np.asarray(errors, dtype=np.float64)
    nz = full.max(axis=0) > 0
    floor = weight_floor(full)
    r = full[:, nz]  # steps without any error do not enter the objective
    n, t1 = r.shape
    k = _kept(n, as_level(alpha))
    if t1 == 0:
        return Weights(weights_from_kept(full, np.ones(n, dtype=bool)), 0.0, "milp", time.perf_counter() - t0,
                       {"status": "no errors", "optimal": True, "droppable": 0})
    q_ub = weights_greedy(r, alpha).quantile * (1 + 1e-9) + 1e-300
    drop = n - k
    lt = -np.partition(-r, drop, axis=0)[drop] if drop < n else np.zeros(t1)
    a_ub = np.minimum(1.0, q_ub / np.maximum(lt, floor))
    droppable = (r > lt[None, :]).any(axis=1) if drop else np.zeros(n, dtype=bool)
    # variables: a_0..a_T, q, b_1..b_n
    nv = t1 + 1 + n
    c = np.zeros(nv)
    c[t1] = 1.0 / q_ub  # objective near 1: HiGHS's absolute gap tolerance (1e-6) is then negligible
    jj, tt = np.nonzero(r > 0)
    rows = np.arange(jj.size)
    big = r[jj, tt] * a_ub[tt]  # a_t r_jt - q <= r_jt a_ub_t when trajectory j is dropped
    data = np.concatenate([r[jj, tt], -np.ones(jj.size), -big])
    ri = np.concatenate([rows, rows, rows])
    ci = np.concatenate([tt, np.full(jj.size, t1), t1 + 1 + jj])
    a_rows = coo_matrix((data, (ri, ci)), shape=(jj.size, nv)).tocsr()
    phantom = coo_matrix((np.concatenate([np.full(t1, floor), -np.ones(t1)]),
                          (np.concatenate([np.arange(t1), np.arange(t1)]), np.concatenate([np.arange(t1), np.full(t1, t1)]))),
                         shape=(t1, nv)).tocsr()  # a_t floor - q <= 0
    sum_a = np.zeros(nv)
    sum_a[:t1] = 1.0
    sum_b = np.zeros(nv)
    sum_b[t1 + 1:] = 1.0
    cons = [
        LinearConstraint(a_rows, -np.inf, 0.0),
        LinearConstraint(phantom, -np.inf, 0.0),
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
        return Weights(np.full(full.shape[1], np.nan), math.nan, "milp", seconds, info)
    # The kept set's optimal weights a_t proportional to 1/m_t (the solver's own a may leave slack
    # a_t = 0 at steps that do not bind, which would make eta(t) infinite).
    kept = res.x[t1 + 1:] < 0.5
    a = weights_from_kept(full, kept)
    info.update(mip_gap=getattr(res, "mip_gap", None), solver_objective=float(res.fun) * q_ub)
    return Weights(a, weights_objective(full, a, alpha), "milp", seconds, info)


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
