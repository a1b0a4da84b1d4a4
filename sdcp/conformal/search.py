"""Region searches over the candidate grid: DP (exact), GA, SA, DE (as the paper's authors ran it),
uniform, and brute force (small grids, for tests).

A partition into M regions is a strictly increasing vector of grid edge indices
idx = (0, i_1, ..., i_{M-1}, G); every search minimises the same `Objective` and is reproducible
from its seed.
"""

from __future__ import annotations

import inspect
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from .problem import Objective

SEARCHES = ("dp", "ga", "sa", "de", "uniform")


@dataclass
class SearchResult:
    idx: np.ndarray  # (M+1,) grid edge indices
    edges: np.ndarray  # (M+1,) positions of the edges
    loss: float  # objective value on the region-search data
    levels: list  # per-region levels (Fractions)
    evaluations: int
    settings: dict[str, Any] = field(default_factory=dict)


def _result(obj: Objective, interior: np.ndarray, evaluations: int, settings: dict[str, Any]) -> SearchResult:
    g = obj.problem.cells
    idx = np.concatenate([[0], np.asarray(interior, dtype=np.int64), [g]])
    return SearchResult(idx, obj.problem.grid[idx], float(obj.loss(idx)), obj.levels(idx), evaluations, settings)


def repair(x: np.ndarray, g: int) -> np.ndarray:
    """Make interior edge indices (..., M-1) sorted, distinct and inside 1..G-1 (minimal moves)."""
    x = np.sort(np.clip(np.asarray(x, dtype=np.int64), 1, g - 1), axis=-1)
    k = x.shape[-1]
    for i in range(1, k):
        x[..., i] = np.maximum(x[..., i], x[..., i - 1] + 1)
    for i in range(k - 1, -1, -1):
        x[..., i] = np.minimum(x[..., i], g - (k - i))
    return x


def _full(obj: Objective, interior: np.ndarray) -> np.ndarray:
    lead = interior.shape[:-1]
    g = obj.problem.cells
    return np.concatenate([np.zeros(lead + (1,), np.int64), interior, np.full(lead + (1,), g, np.int64)], axis=-1)


def uniform_interior(obj: Objective) -> np.ndarray:
    """The grid partition nearest to M equally wide regions."""
    g, m = obj.problem.cells, obj.m
    return repair(np.rint(np.arange(1, m) * g / m), g)


# ---------------------------------------------------------------- exact: dynamic programming
def search_dp(obj: Objective, seed: int | None = None) -> SearchResult:
    """Exact global optimum over the grid: F_m(r) = min_{l<r} F_{m-1}(l) + cost(l, r).

    With an alpha split the state also counts the alpha units used (F_m(r, u)), so edges and split
    are optimised jointly. O(M G^2) (O(M G^2 Q^2) with a split). `seed` is unused (deterministic).
    """
    g, m = obj.problem.cells, obj.m
    if not obj.split_units:
        c = obj.matrix()
        f = np.full(g + 1, np.inf)
        f[0] = 0.0
        back = np.zeros((m + 1, g + 1), dtype=np.int64)
        for k in range(1, m + 1):
            total = f[:, None] + c  # (l, r)
            back[k] = np.argmin(total, axis=0)
            f = total[back[k], np.arange(g + 1)]
        r, interior = g, []
        for k in range(m, 1, -1):
            r = int(back[k, r])
            interior.append(r)
        return _result(obj, np.array(interior[::-1], dtype=np.int64), (m * (g + 1) ** 2), {"grid_cells": g})
    c3 = obj.cost3()  # (qmax+1, G+1, G+1)
    qt = obj.total_units
    f = np.full((g + 1, qt + 1), np.inf)
    f[0, 0] = 0.0
    back_l = np.zeros((m + 1, g + 1, qt + 1), dtype=np.int64)
    back_q = np.zeros((m + 1, g + 1, qt + 1), dtype=np.int64)
    for k in range(1, m + 1):
        best = np.full((g + 1, qt + 1), np.inf)
        for q in range(1, c3.shape[0]):
            # cand[l, r, u] = f[l, u - q] + c3[q, l, r] for u >= q
            cand = f[:, None, : qt + 1 - q] + c3[q][:, :, None]
            arg = np.argmin(cand, axis=0)  # (r, u - q)
            val = np.take_along_axis(cand, arg[None], axis=0)[0]
            better = val < best[:, q:]
            best[:, q:] = np.where(better, val, best[:, q:])
            back_l[k][:, q:] = np.where(better, arg, back_l[k][:, q:])
            back_q[k][:, q:] = np.where(better, q, back_q[k][:, q:])
        f = best
    r, u, interior = g, qt, []
    for k in range(m, 0, -1):
        l, q = int(back_l[k, r, u]), int(back_q[k, r, u])
        if k > 1:
            interior.append(l)
        r, u = l, u - q
    return _result(obj, np.array(interior[::-1], dtype=np.int64), m * c3.shape[0] * (g + 1) ** 2 * (qt + 1), {"grid_cells": g})


def search_brute_force(obj: Objective, seed: int | None = None) -> SearchResult:
    """Every partition of the grid (for tests on small grids)."""
    g, m = obj.problem.cells, obj.m
    combos = np.array(list(itertools.combinations(range(1, g), m - 1)), dtype=np.int64).reshape(-1, m - 1) if m > 1 else np.zeros((1, 0), np.int64)
    losses = obj.loss(_full(obj, combos))
    best = int(np.argmin(losses))
    return _result(obj, combos[best], len(combos), {"grid_cells": g})


def search_uniform(obj: Objective, seed: int | None = None) -> SearchResult:
    return _result(obj, uniform_interior(obj), 1, {"grid_cells": obj.problem.cells})


# ---------------------------------------------------------------- genetic algorithm
def search_ga(
    obj: Objective,
    seed: int | None = 0,
    *,
    population: int = 60,
    generations: int = 200,
    elite: int = 2,
    tournament: int = 3,
    crossover_rate: float = 0.9,
    mutation_rate: float | None = None,
    patience: int = 50,
) -> SearchResult:
    """Genetic algorithm on sorted interior edges: tournament selection, one-point crossover,
    mutation (Gaussian shift of an edge, or a random reset), repair to sorted distinct edges,
    elitism. The initial population is random plus the uniform partition. Stops after
    `generations` or `patience` generations without improvement."""
    rng = np.random.default_rng(seed)
    g, k = obj.problem.cells, obj.m - 1
    settings = dict(population=population, generations=generations, elite=elite, tournament=tournament,
                    crossover_rate=crossover_rate, patience=patience, seed=seed, grid_cells=g)
    if not (population > elite >= 0 and generations >= 1 and tournament >= 1 and patience >= 1
            and 0 <= crossover_rate <= 1 and (mutation_rate is None or 0 <= mutation_rate <= 1)):
        raise InputError("GA needs population > elite >= 0, generations, tournament, patience >= 1 and rates in [0, 1]; "
                         f"got {settings}")
    if k == 0:
        return _result(obj, np.zeros(0, np.int64), 1, settings)
    pm = 1.0 / k if mutation_rate is None else mutation_rate
    settings["mutation_rate"] = pm
    sigma = max(1.0, 0.1 * g)
    pop = np.sort(np.array([rng.choice(np.arange(1, g), size=k, replace=False) for _ in range(population)]), axis=1)
    pop[0] = uniform_interior(obj)
    fit = obj.loss(_full(obj, pop))
    evals, best_fit, stale, gen = population, float(fit.min()), 0, 0
    for gen in range(1, generations + 1):
        order = np.argsort(fit, kind="stable")
        elites = pop[order[:elite]]
        n_child = population - elite
        contestants = rng.integers(0, population, size=(2, n_child, tournament))
        winners = np.take_along_axis(contestants, np.argmin(fit[contestants], axis=2)[..., None], axis=2)[..., 0]
        a, b = pop[winners[0]], pop[winners[1]]
        cut = rng.integers(1, k + 1, size=n_child) if k > 1 else np.ones(n_child, np.int64)
        take_a = (np.arange(k)[None, :] < cut[:, None]) | (rng.random(n_child) > crossover_rate)[:, None]
        child = np.where(take_a, a, b)
        mutate = rng.random(child.shape) < pm
        shift = np.rint(rng.normal(0.0, sigma, child.shape)).astype(np.int64)
        shift = np.where(shift == 0, rng.choice([-1, 1], child.shape), shift)
        reset = rng.random(child.shape) < 0.1
        child = np.where(mutate & reset, rng.integers(1, g, child.shape), np.where(mutate, child + shift, child))
        child = repair(child, g)
        pop = np.concatenate([elites, child])
        fit = np.concatenate([fit[order[:elite]], obj.loss(_full(obj, child))])
        evals += n_child
        if fit.min() < best_fit - 1e-15 * abs(best_fit):
            best_fit, stale = float(fit.min()), 0
        else:
            stale += 1
            if stale >= patience:
                break
    settings["generations_run"] = gen
    return _result(obj, pop[int(np.argmin(fit))], evals, settings)


# ---------------------------------------------------------------- simulated annealing
def search_sa(
    obj: Objective,
    seed: int | None = 0,
    *,
    t_start: float = 1.0,
    t_end: float = 1e-4,
    cooling: float = 0.95,
    proposals_per_level: int = 30,
    acceptance: str = "metropolis",
    move_scale: float | None = None,
) -> SearchResult:
    """Simulated annealing from the uniform partition: move one edge uniformly by up to
    +-move_scale * T in position (at least one cell; default move_scale = the domain width), accept
    by Metropolis (always if better, else with probability exp(-dL / (T L_0)), L_0 the starting
    loss), geometric cooling T <- cooling * T from t_start to t_end; returns the best partition seen.
    The paper authors' variant: acceptance="improvements", cooling=0.9, proposals_per_level=10,
    move_scale=0.5 (on the benchmark data smaller moves left Metropolis up to 10 % above the DP
    optimum at M = 7; the domain width keeps it within 1 %)."""
    rng = np.random.default_rng(seed)
    g, k = obj.problem.cells, obj.m - 1
    settings = dict(t_start=t_start, t_end=t_end, cooling=cooling, proposals_per_level=proposals_per_level,
                    seed=seed, grid_cells=g, acceptance=acceptance)
    width = obj.problem.grid[-1] - obj.problem.grid[0]
    move_scale = float(width if move_scale is None else move_scale)
    settings["move_scale"] = move_scale
    if not move_scale > 0:
        raise InputError(f"SA move_scale must be > 0, got {move_scale}")
    if acceptance not in ("metropolis", "improvements"):
        raise InputError(f"SA acceptance must be 'metropolis' or 'improvements', got {acceptance!r}")
    if k == 0:
        return _result(obj, np.zeros(0, np.int64), 1, settings)
    if not (0 < cooling < 1 and 0 < t_end < t_start and proposals_per_level >= 1):
        raise InputError(f"SA needs 0 < cooling < 1, 0 < t_end < t_start and proposals_per_level >= 1, "
                         f"got {cooling}, {t_end}, {t_start}, {proposals_per_level}")
    x = uniform_interior(obj)
    cur = float(obj.loss(_full(obj, x)))
    best_x, best = x.copy(), cur
    scale = cur if np.isfinite(cur) and cur > 0 else None
    evals, accepted, temp = 1, 0, t_start
    cell = width / g
    metropolis = acceptance == "metropolis"
    while temp >= t_end:
        step_max = max(1, int(round(min(move_scale * temp / cell, g))))  # a move beyond the grid is repaired anyway; no overflow
        for _ in range(proposals_per_level):
            y = x.copy()
            i = rng.integers(k)
            step = rng.integers(1, step_max + 1) * rng.choice((-1, 1))
            y[i] += step
            y = repair(y, g)
            new = float(obj.loss(_full(obj, y)))
            evals += 1
            if not np.isfinite(new):
                continue
            if scale is None:
                scale = new if new > 0 else 1.0
            d = new - cur if np.isfinite(cur) else -np.inf
            if d <= 0 or (metropolis and rng.random() < np.exp(-d / (temp * scale))):
                x, cur = y, new
                accepted += 1
                if cur < best:
                    best_x, best = x.copy(), cur
        temp *= cooling
    settings["accepted"] = accepted
    return _result(obj, best_x, evals, settings)


# ---------------------------------------------------------------- differential evolution
def search_de(
    obj: Objective,
    seed: int | None = 0,
    *,
    maxiter: int = 1000,
    tol: float = 1e-7,
    popsize: int = 15,
    updating: str = "immediate",
) -> SearchResult:
    """scipy's differential evolution, strategy best1bin, maxiter 1000, tol 1e-7, as the paper's
    authors ran it (their "GA"): candidates are edge positions in the domain, sorted, then snapped
    to the nearest grid edges (and repaired to distinct ones) so that the objective is the grid's.
    polish is off: the objective is piecewise constant, so L-BFGS-B polishing cannot move.
    updating "immediate" is scipy's default (one candidate at a time); "deferred" evaluates each
    generation in one vectorised call (faster, a slightly different algorithm)."""
    from scipy.optimize import differential_evolution  # here: slow to import, and the CLI imports this module

    g, k = obj.problem.cells, obj.m - 1
    grid = obj.problem.grid
    if not (maxiter >= 1 and popsize >= 1 and tol >= 0):
        raise InputError(f"DE needs maxiter >= 1, popsize >= 1, tol >= 0; got {maxiter}, {popsize}, {tol}")
    if updating not in ("immediate", "deferred"):
        raise InputError(f"DE updating must be 'immediate' or 'deferred', got {updating!r}")
    settings = dict(strategy="best1bin", maxiter=maxiter, tol=tol, popsize=popsize, polish=False, seed=seed,
                    grid_cells=g, snapping="nearest grid edge", updating=updating)
    if k == 0:
        return _result(obj, np.zeros(0, np.int64), 1, settings)
    width = np.diff(grid)

    def snap(x: np.ndarray) -> np.ndarray:
        x = np.sort(x, axis=0)
        i = np.clip(np.searchsorted(grid, x), 1, g)
        nearer_left = (x - grid[i - 1]) < (grid[i] - x)
        return repair(np.where(nearer_left, i - 1, i).T, g)

    def f(x: np.ndarray) -> np.ndarray | float:
        losses = obj.loss(_full(obj, snap(x.reshape(k, -1))))
        losses = np.where(np.isfinite(losses), losses, 1e300)
        return losses if x.ndim == 2 else float(losses[0])

    res = differential_evolution(
        f, [(grid[0] + width[0] / 2, grid[-1] - width[-1] / 2)] * k, strategy="best1bin", maxiter=maxiter,
        tol=tol, popsize=popsize, seed=seed, polish=False, vectorized=updating == "deferred", updating=updating,
    )
    settings["generations_run"] = int(res.nit)
    return _result(obj, snap(res.x.reshape(k, 1))[0], int(res.nfev), settings)


SEARCH_FUNCTIONS = {"dp": search_dp, "ga": search_ga, "sa": search_sa, "de": search_de, "uniform": search_uniform}


def search_options(name: str) -> dict[str, Any]:
    """The settings a search accepts, with their defaults."""
    params = inspect.signature(SEARCH_FUNCTIONS[name]).parameters.values()
    return {p.name: p.default for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY}


def check_settings(name: str, function: Any, options: dict[str, Any]) -> None:
    """The --search-option settings of a search (region or box): known names (the search's keyword
    arguments), values of the default's type, finite numbers; anything else is an InputError."""
    known = {p.name: p.default for p in inspect.signature(function).parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY}
    for key, value in options.items():
        if key == "seed":
            raise InputError(f"search {name}: the seed is not a search setting: give it as --seed (the splits' and the search's)")
        if key not in known:
            raise InputError(f"search {name} has no setting {key!r} (settings: {', '.join(known) or 'none'})")
        default = known[key]
        kind = float if isinstance(default, float) or default is None else type(default)
        ok = isinstance(value, kind) or (kind is float and isinstance(value, int))
        if not ok or isinstance(value, bool) != isinstance(default, bool):
            raise InputError(f"search {name} setting {key} must be a {kind.__name__}, got {value!r}")
        if kind is float and not math.isfinite(value):  # Infinity, NaN: the searches' arithmetic overflows
            raise InputError(f"search {name} setting {key} must be finite, got {value!r}")


def run_search(name: str, obj: Objective, seed: int | None = 0, settings: dict[str, Any] | None = None, **options: Any) -> SearchResult:
    """Run a search by name with `settings` (a user's --search-option, which may name anything:
    "seed" too) and/or keyword options; unknown settings or values of the wrong type are InputErrors."""
    if name not in SEARCH_FUNCTIONS:
        raise InputError(f"search must be one of {SEARCHES}, got {name!r}")
    options = {**(settings or {}), **options}
    check_settings(name, SEARCH_FUNCTIONS[name], options)
    return SEARCH_FUNCTIONS[name](obj, seed, **options)
