"""Guillotine partitions of a k-dimensional candidate grid and their searches: exact DP, GA and SA
over cut trees, uniform product grids, and brute force over every tiling (for tests).

Grid: per axis a, G_a equal cells over the domain (edges `grids[a]`, the 1-D edge rule per axis). A grid
box is, per axis, a run of cells l_a .. l_a + w_a - 1. A guillotine partition cuts the domain box
in two along a grid line, then each part again, until M boxes remain (every 1-D partition is one).
The losses EL / ETDL are sums over boxes of a cost that depends only on that box's data (the 1-D
argument of `problem.py` holds per box), so all box costs are precomputed in dense tables indexed
(l_1, w_1 - 1, ..., l_k, w_k - 1) and

    F(box, 1) = cost(box);  F(box, m) = min over cuts (axis, line) and m_1 + m_2 = m of
                                        F(part_1, m_1) + F(part_2, m_2)

is the exact optimum over guillotine partitions with exactly M boxes (each at level alpha/M; the
DP's `leaves="at_most"` takes the best of 1..M boxes at that level).
With k = 1 this is the interval DP of `search.py` on the same costs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Sequence

import numpy as np

from ..errors import InputError
from .boxes import StateSamples
from .problem import LOSSES
from .quantile import rank_table, required_samples
from .regions import UNVISITED_MODES, region_index
from .search import check_settings

PARTITION_SEARCHES = ("dp", "ga", "sa", "uniform")
TABLE_LIMIT = 4_000_000  # boxes in a dense table (x (M+1) x 8 bytes per DP array)

GridBox = tuple[tuple[int, ...], tuple[int, ...]]  # (l, w) per axis


def interval_reduce(x: np.ndarray, axis: int, ufunc: np.ufunc, fill: float) -> np.ndarray:
    """(..., G, ...) -> (..., G, G, ...): entry [l, w - 1] reduces cells l .. l + w - 1 of `axis`."""
    g = x.shape[axis]
    out = np.full(x.shape[:axis] + (g, g) + x.shape[axis + 1:], fill, dtype=x.dtype)
    xm, om = np.moveaxis(x, axis, 0), np.moveaxis(out, (axis, axis + 1), (0, 1))
    for l in range(g):
        om[l, : g - l] = ufunc.accumulate(xm[l:], axis=0)
    return out


def box_sums(per_cell: np.ndarray, cells: tuple[int, ...]) -> np.ndarray:
    """Dense table of the sum over each box of a per-cell quantity (flattened cells)."""
    x = per_cell.reshape(cells)
    for a in range(len(cells)):
        x = interval_reduce(x, 2 * a, np.add, 0.0)
    return x


def box_key(box: GridBox) -> tuple[int, ...]:
    """Index of a grid box in the dense tables."""
    return tuple(v for l, w in zip(*box) for v in (l, w - 1))


@dataclass
class PartitionProblem:
    """Per-box bounds and step counts of the region-search data on a k-D grid, for given levels."""

    grids: list[np.ndarray]
    unvisited: str
    n_traj: int
    eta: dict[Fraction, np.ndarray]  # level -> dense table of box bounds on the search data
    steps: np.ndarray  # dense table: n_b, steps in the box
    valid: np.ndarray  # dense bool: the box lies inside the grid
    total_steps: int
    _cell_t: np.ndarray = field(repr=False)
    _cell_flat: np.ndarray = field(repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def cells(self) -> tuple[int, ...]:
        return tuple(g.size - 1 for g in self.grids)

    @staticmethod
    def build(samples: StateSamples, scales: np.ndarray, grids: Sequence[np.ndarray], levels: Sequence[Fraction],
              unvisited: str = "zero") -> "PartitionProblem":
        """Tables for `samples` scored by max_q e_q / scales_q, at each of `levels`."""
        if unvisited not in UNVISITED_MODES:
            raise InputError(f"unvisited must be one of {UNVISITED_MODES}, got {unvisited!r}")
        grids = [np.asarray(g, dtype=np.float64) for g in grids]
        g = tuple(x.size - 1 for x in grids)
        k, n = len(g), samples.n
        boxes = int(np.prod([c * c for c in g]))
        if boxes > TABLE_LIMIT or n * boxes // max(g[0] ** 2, 1) > 50_000_000:
            raise InputError(f"a grid of {' x '.join(map(str, g))} cells over {n} trajectories needs too large box tables "
                             f"({boxes} boxes): use fewer grid cells per axis")
        samples.check_inside(np.array([[x[0], x[-1]] for x in grids]))
        ok = samples.valid
        cell = np.stack([region_index(samples.coords[:, :, a], grids[a]) for a in range(k)], axis=2)[ok]
        flat = np.ravel_multi_index(tuple(cell.T), g)
        rows = np.broadcast_to(np.arange(n)[:, None], ok.shape)[ok]
        cellmax = np.full(n * int(np.prod(g)), -1.0)  # per trajectory and cell; -1 = no step there
        np.maximum.at(cellmax, rows * int(np.prod(g)) + flat, samples.scaled(scales)[ok])
        cellmax = cellmax.reshape((n,) + g)
        shape = tuple(v for c in g for v in (c, c))
        ranks = {lv: rank_table(n, lv) for lv in levels}
        eta = {lv: np.full(shape, np.inf) for lv in levels}
        for l1 in range(g[0]):
            acc = np.full((n,) + g[1:], -1.0)
            for w1 in range(1, g[0] - l1 + 1):
                acc = np.maximum(acc, cellmax[:, l1 + w1 - 1])
                r = acc
                for a in range(1, k):
                    r = interval_reduce(r, 2 * a - 1, np.maximum, -1.0)
                srt = np.sort(r.reshape(n, -1), axis=0)
                nv = (srt >= 0).sum(axis=0)
                for lv, rank in ranks.items():
                    if unvisited == "zero":
                        kk = rank[n]
                        e = np.full(nv.shape, np.inf) if kk > n else np.maximum(srt[kk - 1], 0.0)
                    else:
                        kk = rank[nv]
                        e = np.where(kk <= nv, srt[np.clip(n - nv + kk - 1, 0, n - 1), np.arange(nv.size)], np.inf)
                    eta[lv][l1, w1 - 1] = e.reshape(shape[2:])
        valid = np.ones(shape, dtype=bool)
        for a, c in enumerate(g):
            lw = (np.arange(c)[:, None] + np.arange(1, c + 1)[None, :]) <= c
            valid &= lw.reshape((1,) * (2 * a) + (c, c) + (1,) * (2 * (k - a - 1)))
        t = np.broadcast_to(np.arange(ok.shape[1]), ok.shape)[ok]
        steps = box_sums(np.bincount(flat, minlength=int(np.prod(g))).astype(np.float64), g)
        return PartitionProblem(grids, unvisited, n, eta, steps, valid, int(ok.sum()), t, flat)

    def box_cost(self, loss: str, level: Fraction, decay: float = 0.9) -> np.ndarray:
        """Dense table of each box's share of the loss (+inf where the bound is infinite or the box invalid)."""
        key = (loss, level, decay)
        if key not in self._cache:
            if level not in self.eta:
                raise InputError(f"the partition tables were built for levels {sorted(map(float, self.eta))}, not {float(level)}")
            n = self.total_steps
            if loss == "el":
                w = self.steps**2 / n
            elif loss == "el-code":
                w = self.steps / n
            elif loss == "etdl":
                per_cell = np.bincount(self._cell_flat, weights=decay ** self._cell_t.astype(np.float64), minlength=int(np.prod(self.cells)))
                w = self.steps * box_sums(per_cell, self.cells) / n
            else:
                raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")
            eta = self.eta[level]
            bad = ~self.valid | np.isinf(eta)
            self._cache[key] = np.where(bad, np.inf, w * np.where(bad, 0.0, eta))
        return self._cache[key]


@dataclass
class PartitionResult:
    grid_boxes: list[GridBox]
    boxes: np.ndarray  # (M, k, 2) coordinates
    loss: float
    evaluations: int
    settings: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PartitionObjective:
    problem: PartitionProblem
    loss_name: str
    m: int
    level: Fraction  # each box's level (alpha / M)
    decay: float

    @property
    def cost(self) -> np.ndarray:
        return self.problem.box_cost(self.loss_name, self.level, self.decay)

    def loss(self, boxes: list[GridBox]) -> float:
        c = self.cost
        return float(sum(c[box_key(b)] for b in boxes))

    def result(self, boxes: list[GridBox], evaluations: int, settings: dict[str, Any]) -> PartitionResult:
        boxes = sorted(boxes)
        coords = np.array([[[self.problem.grids[a][l], self.problem.grids[a][l + w]] for a, (l, w) in enumerate(zip(*b))] for b in boxes])
        return PartitionResult(boxes, coords, self.loss(boxes), evaluations, settings)


def make_partition_objective(problem: PartitionProblem, loss: str, m: int, alpha: Fraction, decay: float = 0.9) -> PartitionObjective:
    if loss not in LOSSES:
        raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")
    if not isinstance(m, (int, np.integer)) or m < 1:
        raise InputError(f"regions M must be a positive integer, got {m!r}")
    if m > int(np.prod(problem.cells)):
        raise InputError(f"M = {m} boxes exceed the {int(np.prod(problem.cells))} cells of the candidate grid")
    level = alpha / m
    if problem.unvisited == "zero" and problem.n_traj < required_samples(level):
        raise InputError(f"M = {m} boxes at alpha = {float(alpha)} need at least {required_samples(level)} trajectories "
                         f"in the region-search split, got {problem.n_traj}: use fewer boxes or more data")
    return PartitionObjective(problem, loss, int(m), level, float(decay))


# ---------------------------------------------------------------- exact: dynamic programming
def search_dp(obj: PartitionObjective, seed: int | None = None, *, leaves: str = "exactly") -> PartitionResult:
    """Exact optimum over guillotine partitions with M boxes (recursion in the module doc), every
    box shape in lexicographic order (a part is smaller on its cut axis, equal on the others), all
    boxes of one shape at once. leaves "at_most": the best of 1..M boxes, each still at level
    alpha/M (valid: the levels sum to at most alpha). `seed` is unused (deterministic)."""
    if leaves not in ("exactly", "at_most"):
        raise InputError(f"DP leaves must be 'exactly' or 'at_most', got {leaves!r}")
    g, m_max = obj.problem.cells, obj.m
    k = len(g)
    cost = obj.cost
    f = np.full((m_max + 1,) + cost.shape, np.inf)
    f[1] = cost
    back = np.zeros((3, m_max + 1) + cost.shape, dtype=np.int16)  # axis, cut line, m_1
    evaluations = 0
    # all m = 2..M at once: row m - 2 pairs m_1 = 1..M-1 with m - m_1, padded with +inf where m_1 >= m
    # (argmin keeps the first minimum, and a padded +inf never ties a finite sum: the same choice as m by m)
    m1 = np.arange(1, max(m_max, 2))
    rest = np.arange(2, m_max + 1)[:, None] - m1[None, :]
    pad = rest < 1
    rest = np.where(pad, 1, rest)
    for w in itertools.product(*(range(1, c + 1) for c in g)):
        here = tuple(v for a in range(k) for v in (slice(0, g[a] - w[a] + 1), w[a] - 1))
        at = (slice(2, None),) + here
        for a in range(k):
            for c in range(1, w[a]):
                if m_max < 2:
                    break
                left = list(here)
                right = list(here)
                left[2 * a + 1] = c - 1
                right[2 * a] = slice(c, c + g[a] - w[a] + 1)
                right[2 * a + 1] = w[a] - c - 1
                fl, fr = f[(slice(None),) + tuple(left)], f[(slice(None),) + tuple(right)]
                s = fl[m1] + fr[rest]  # (M - 1, M - 1, boxes of this shape)
                s[pad] = np.inf
                j = np.argmin(s, axis=1)
                val = np.take_along_axis(s, j[:, None], axis=1)[:, 0]
                cur = f[at]
                better = val < cur
                f[at] = np.where(better, val, cur)
                for i, v in enumerate((a, c, j + 1)):
                    back[(i,) + at] = np.where(better, v, back[(i,) + at])
                evaluations += s[0].size // (m_max - 1) * (m_max * (m_max - 1) // 2)
    boxes: list[GridBox] = []

    def unfold(l: tuple[int, ...], w: tuple[int, ...], m: int) -> None:
        if m == 1:
            boxes.append((l, w))
            return
        key = box_key((l, w))
        a, c, m1 = (int(back[(i, m) + key]) for i in range(3))
        unfold(l, w[:a] + (c,) + w[a + 1:], m1)
        unfold(l[:a] + (l[a] + c,) + l[a + 1:], w[:a] + (w[a] - c,) + w[a + 1:], m - m1)

    root = f[(slice(None),) + box_key(((0,) * k, g))]
    m_best = int(np.argmin(root)) if leaves == "at_most" else m_max
    if not np.isfinite(root[m_best]):
        raise InputError(f"no guillotine partition into M = {m_max} boxes has finite bounds on the region split; use fewer boxes")
    unfold((0,) * k, g, m_best)
    return obj.result(boxes, evaluations, {"grid_cells": list(g), "leaves": leaves, "boxes": m_best,
                                           "loss_by_boxes": [float(v) for v in root[1:]]})


def search_brute_force(obj: PartitionObjective, seed: int | None = None) -> PartitionResult:
    """Every tiling of the grid by M grid boxes, guillotine or not (tests on tiny grids)."""
    g = obj.problem.cells
    every = [(l, w) for w in itertools.product(*(range(1, c + 1) for c in g))
             for l in itertools.product(*(range(c - wc + 1) for c, wc in zip(g, w)))]
    masks = np.zeros((len(every), int(np.prod(g))), dtype=np.int64)
    for i, (l, w) in enumerate(every):
        m = np.zeros(g, dtype=np.int64)
        m[tuple(slice(a, a + b) for a, b in zip(l, w))] = 1
        masks[i] = m.ravel()
    costs = np.array([obj.cost[box_key(b)] for b in every])
    combos = np.array(list(itertools.combinations(range(len(every)), obj.m)), dtype=np.int64)
    tiles = (masks[combos].sum(axis=1) == 1).all(axis=1)
    losses = np.where(tiles, costs[combos].sum(axis=1), np.inf)
    best = int(np.argmin(losses))
    return obj.result([every[i] for i in combos[best]], len(combos), {"tilings": int(tiles.sum())})


# ---------------------------------------------------------------- uniform product grids
def search_uniform(obj: PartitionObjective, seed: int | None = None) -> PartitionResult:
    """The baseline: M_1 x ... x M_k = M equally wide slabs per axis (snapped to the grid); the
    factorisation with the lowest loss on the region split."""
    g, best = obj.problem.cells, None
    shapes = [s for s in itertools.product(*(range(1, min(c, obj.m) + 1) for c in g)) if int(np.prod(s)) == obj.m]
    if not shapes:
        raise InputError(f"no uniform product grid of M = {obj.m} boxes fits the {' x '.join(map(str, g))} cells")
    for shape in shapes:
        cuts = [np.unique(np.rint(np.arange(s + 1) * c / s).astype(int)) for s, c in zip(shape, g)]
        boxes = [tuple(zip(*((int(e[i]), int(e[i + 1] - e[i])) for e, i in zip(cuts, idx))))
                 for idx in itertools.product(*(range(e.size - 1) for e in cuts))]
        loss = obj.loss(boxes)
        if best is None or loss < best[0]:
            best = (loss, boxes, shape)
    return obj.result(best[1], len(shapes), {"grid_cells": list(g), "shape": list(best[2])})


# ---------------------------------------------------------------- cut trees (GA and SA)
def decode(genes: np.ndarray, g: tuple[int, ...]) -> list[GridBox]:
    """A cut tree from M - 1 genes, each k + 2 numbers in [0, 1): a point (k), an axis, a line.
    Each gene splits the current box that holds its point (the next cuttable one if that box is a
    single cell) along the axis (the next one where the box is wider than a cell) at the grid line
    the line gene names in the whole domain, clamped into the box. Points and lines are absolute,
    so a small change of one gene moves one cut and leaves the others in place; every guillotine
    partition with M boxes is the decoding of some genes."""
    k = len(g)
    leaves: list[GridBox] = [((0,) * k, g)]
    for gene in genes:
        cell = [min(int(gene[a] * g[a]), g[a] - 1) for a in range(k)]
        i0 = next(i for i, (l, w) in enumerate(leaves) if all(l[a] <= cell[a] < l[a] + w[a] for a in range(k)))
        i = next(j for j in ((i0 + d) % len(leaves) for d in range(len(leaves))) if max(leaves[j][1]) > 1)
        l, w = leaves[i]
        a = next(ax for ax in ((int(gene[k] * k) + d) % k for d in range(k)) if w[ax] > 1)
        c = min(max(1 + int(gene[k + 1] * (g[a] - 1)), l[a] + 1), l[a] + w[a] - 1) - l[a]
        leaves[i] = (l, w[:a] + (c,) + w[a + 1:])
        leaves.append((l[:a] + (l[a] + c,) + l[a + 1:], w[:a] + (w[a] - c,) + w[a + 1:]))
    return leaves


def _genes(obj: PartitionObjective) -> int:
    return (len(obj.problem.cells) + 2) * (obj.m - 1)


def _tree(obj: PartitionObjective, x: np.ndarray) -> list[GridBox]:
    return decode(x.reshape(obj.m - 1, len(obj.problem.cells) + 2), obj.problem.cells)


def _gene_loss(obj: PartitionObjective, x: np.ndarray) -> float:
    return obj.loss(_tree(obj, x))


def search_ga(obj: PartitionObjective, seed: int | None = 0, *, population: int = 60, generations: int = 200,
              elite: int = 2, tournament: int = 3, crossover_rate: float = 0.9, mutation_sigma: float = 0.3,
              patience: int = 50) -> PartitionResult:
    """Genetic algorithm on cut trees: real genes (k + 2 per cut, `decode`), tournament selection, one-point
    crossover between cuts (children inherit the first cuts of one parent and the rest of the
    other), Gaussian mutation (wrapped into [0, 1)) at rate 1/len, elitism; stops after
    `generations` or `patience` generations without improvement."""
    rng = np.random.default_rng(seed)
    settings = dict(population=population, generations=generations, elite=elite, tournament=tournament,
                    crossover_rate=crossover_rate, mutation_sigma=mutation_sigma, patience=patience, seed=seed,
                    grid_cells=list(obj.problem.cells))
    if not (population > elite >= 0 and generations >= 1 and tournament >= 1 and patience >= 1
            and 0 <= crossover_rate <= 1 and mutation_sigma > 0):
        raise InputError(f"GA needs population > elite >= 0, generations, tournament, patience >= 1, rates in [0, 1]; got {settings}")
    n_genes = _genes(obj)
    if n_genes == 0:
        return obj.result(_tree(obj, np.zeros(0)), 1, settings)
    pop = rng.random((population, n_genes))
    fit = np.array([_gene_loss(obj, x) for x in pop])
    evals, best, stale, gen = population, float(fit.min()), 0, 0
    for gen in range(1, generations + 1):
        order = np.argsort(fit, kind="stable")
        n_child = population - elite
        contestants = rng.integers(0, population, size=(2, n_child, tournament))
        winners = np.take_along_axis(contestants, np.argmin(fit[contestants], axis=2)[..., None], axis=2)[..., 0]
        cut = (n_genes // max(obj.m - 1, 1)) * rng.integers(0, obj.m, size=n_child)
        take_a = (np.arange(n_genes)[None, :] < cut[:, None]) | (rng.random(n_child) > crossover_rate)[:, None]
        child = np.where(take_a, pop[winners[0]], pop[winners[1]])
        mutate = rng.random(child.shape) < 1.0 / n_genes
        child = np.where(mutate, (child + rng.normal(0.0, mutation_sigma, child.shape)) % 1.0, child)
        pop = np.concatenate([pop[order[:elite]], child])
        fit = np.concatenate([fit[order[:elite]], [_gene_loss(obj, x) for x in child]])
        evals += n_child
        if fit.min() < best - 1e-15 * abs(best):
            best, stale = float(fit.min()), 0
        else:
            stale += 1
            if stale >= patience:
                break
    settings["generations_run"] = gen
    return obj.result(_tree(obj, pop[int(np.argmin(fit))]), evals, settings)


def search_sa(obj: PartitionObjective, seed: int | None = 0, *, t_start: float = 1.0, t_end: float = 1e-4,
              cooling: float = 0.95, proposals_per_level: int = 30, move_scale: float = 0.5,
              redraw: float = 0.3) -> PartitionResult:
    """Simulated annealing (Metropolis) on cut trees from random genes: change one gene, with
    probability `redraw` to a uniform new value (a far move: the cut jumps to another box or line),
    else by a Gaussian step of deviation move_scale * T (wrapped into [0, 1)); accept if better, else with
    probability exp(-dL / (T L_0)), L_0 the first finite loss; geometric cooling from t_start to
    t_end; returns the best partition seen."""
    rng = np.random.default_rng(seed)
    settings = dict(t_start=t_start, t_end=t_end, cooling=cooling, proposals_per_level=proposals_per_level,
                    move_scale=move_scale, redraw=redraw, seed=seed, grid_cells=list(obj.problem.cells), acceptance="metropolis")
    if not (0 < cooling < 1 and 0 < t_end < t_start and proposals_per_level >= 1 and move_scale > 0 and 0 <= redraw <= 1):
        raise InputError(f"SA needs 0 < cooling < 1, 0 < t_end < t_start, proposals_per_level >= 1, move_scale > 0, redraw in [0, 1]; got {settings}")
    n_genes = _genes(obj)
    x = rng.random(n_genes)
    cur = _gene_loss(obj, x)
    best_x, best = x.copy(), cur
    scale = cur if np.isfinite(cur) and cur > 0 else None
    evals, accepted, temp = 1, 0, t_start
    while n_genes and temp >= t_end:
        for _ in range(proposals_per_level):
            y = x.copy()
            i = rng.integers(n_genes)
            y[i] = rng.random() if rng.random() < redraw else (y[i] + rng.normal(0.0, move_scale * temp)) % 1.0
            new = _gene_loss(obj, y)
            evals += 1
            if not np.isfinite(new):
                continue
            if scale is None:
                scale = new if new > 0 else 1.0
            d = new - cur if np.isfinite(cur) else -np.inf
            if d <= 0 or rng.random() < np.exp(-d / (temp * scale)):
                x, cur = y, new
                accepted += 1
                if cur < best:
                    best_x, best = x.copy(), cur
        temp *= cooling
    settings["accepted"] = accepted
    return obj.result(_tree(obj, best_x), evals, settings)


PARTITION_SEARCH_FUNCTIONS = {"dp": search_dp, "ga": search_ga, "sa": search_sa, "uniform": search_uniform}


def run_partition_search(name: str, obj: PartitionObjective, seed: int | None = 0, settings: dict[str, Any] | None = None,
                         **options: Any) -> PartitionResult:
    """Run a partition search by name (settings and options as for `search.run_search`); unknown
    settings or values of the wrong type are InputErrors."""
    if name not in PARTITION_SEARCH_FUNCTIONS:
        raise InputError(f"partition search must be one of {PARTITION_SEARCHES}, got {name!r}")
    options = {**(settings or {}), **options}
    check_settings(name, PARTITION_SEARCH_FUNCTIONS[name], options)
    return PARTITION_SEARCH_FUNCTIONS[name](obj, seed, **options)
