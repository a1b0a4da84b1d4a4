"""The region-optimisation problem on a grid of candidate edges, precomputed once.

Losses (paper section 3.2; n_i = steps in region i over the region-search data, n = sum n_i,
w_i = n_i / n, eta_i the region's bound at its level on the same data):
  "el"      EL as the paper writes it:  sum_i w_i * sum_{steps in i} eta_i  = sum_i n_i^2 eta_i / n
  "el-code" EL as the authors' code computed it:  sum_i w_i eta_i  = sum_i n_i eta_i / n
  "etdl"    ETDL (paper):  sum_i w_i * sum_{steps t in i} lambda_t eta_i, lambda_t = decay^t (0.9)
Each is a sum over regions of a cost that depends only on that region's data, so a region is an
interval of grid cells [l, r) and its cost is a table entry: the score of trajectory j in cells
l..r-1 is the max of its per-cell max errors, the bound is a rank in the sorted scores. Every search
reads the same table, so all of them optimise exactly the same objective.

Region alpha split (option): levels alpha_i = alpha * q_i / Q with integers q_i >= 1 summing to Q
(Q = units_per_region * M, so the Bonferroni split q_i = units_per_region is among them); for
given edges the best split is an exact knapsack over regions (`best_split`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..errors import InputError
from ..resources import check_memory
from .quantile import as_level, rank_table, required_samples
from .regions import UNVISITED_MODES, check_inside, region_index
from .samples import ErrorSamples

LOSSES = ("el", "el-code", "etdl")
LOSS_TITLES = {
    "el": "EL (paper formula: sum_i w_i n_i eta_i)",
    "el-code": "EL (authors' code variant: sum_i w_i eta_i)",
    "etdl": "ETDL (sum_i w_i eta_i sum_{t in i} decay^t)",
}


@dataclass
class RegionProblem:
    """Precomputed per-interval sorted scores and loss weights for one data set and grid.

    Inputs: region-search samples, grid of G+1 candidate edges (G cells), how unvisited regions
    score. Build with `RegionProblem.build`. Costs are cached per (loss, level).
    """

    grid: np.ndarray  # (G+1,) candidate edges, grid[0] and grid[G] are the domain ends
    unvisited: str
    n_traj: int
    pair_l: np.ndarray  # (P,) interval start cell
    pair_r: np.ndarray  # (P,) interval end (exclusive)
    sorted_scores: np.ndarray  # (P, N) ascending; unvisited trajectories are -1
    visitors: np.ndarray  # (P,) trajectories with a step in [l, r)
    steps: np.ndarray  # (P,) n_i: steps in [l, r) over all trajectories
    decayed: dict[float, np.ndarray]  # decay -> (P,) sum of decay^t over the steps in [l, r)
    total_steps: int
    _cell_t: np.ndarray | None = field(default=None, repr=False)
    _cell_of: np.ndarray | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def cells(self) -> int:
        return self.grid.size - 1

    @staticmethod
    def build(samples: ErrorSamples, grid: np.ndarray, unvisited: str = "zero") -> "RegionProblem":
        if unvisited not in UNVISITED_MODES:
            raise InputError(f"unvisited must be one of {UNVISITED_MODES}, got {unvisited!r}")
        g = grid.size - 1
        pairs = g * (g + 1) // 2
        if pairs * samples.n > 50_000_000:  # the sorted table takes pairs x N x 8 bytes
            raise InputError(
                f"grid of {g} cells x {samples.n} region-search trajectories needs "
                f"{pairs * samples.n * 8 / 2**30:.1f} GiB of tables (limit 0.4 GiB): use fewer grid cells or trajectories")
        check_inside(samples, grid)
        cell = np.where(samples.valid, region_index(samples.positions, grid), -1)
        n = samples.n
        # Per-trajectory max error in each cell; -1 marks "no step there".
        cellmax = np.full((n, g), -1.0)
        rows = np.repeat(np.arange(n), cell.shape[1]).reshape(cell.shape)
        ok = cell >= 0
        np.maximum.at(cellmax, (rows[ok], cell[ok]), samples.errors[ok])
        cell_steps = np.bincount(cell[ok], minlength=g)
        pair_l, pair_r, blocks = [], [], []
        for l in range(g):
            run = np.maximum.accumulate(cellmax[:, l:], axis=1).T  # (G-l, N): cells l..r-1, r = l+1..G
            blocks.append(np.sort(run, axis=1))
            pair_l.append(np.full(g - l, l))
            pair_r.append(np.arange(l + 1, g + 1))
        pl, pr = np.concatenate(pair_l), np.concatenate(pair_r)
        srt = np.concatenate(blocks)
        csum = np.concatenate([[0], np.cumsum(cell_steps)])
        prob = RegionProblem(
            grid=grid,
            unvisited=unvisited,
            n_traj=n,
            pair_l=pl,
            pair_r=pr,
            sorted_scores=srt,
            visitors=(srt >= 0).sum(axis=1),
            steps=csum[pr] - csum[pl],
            decayed={},
            total_steps=int(ok.sum()),
        )
        prob._cell_t = np.broadcast_to(np.arange(cell.shape[1]), cell.shape)[ok]
        prob._cell_of = cell[ok]
        return prob

    def decayed_steps(self, decay: float) -> np.ndarray:
        """(P,) sum over the steps in each interval of decay^t."""
        if decay not in self.decayed:
            per_cell = np.bincount(self._cell_of, weights=decay ** self._cell_t.astype(np.float64), minlength=self.cells)
            csum = np.concatenate([[0.0], np.cumsum(per_cell)])
            self.decayed[decay] = csum[self.pair_r] - csum[self.pair_l]
        return self.decayed[decay]

    def interval_bound(self, level: Fraction) -> np.ndarray:
        """(P,) eta of every interval at `level` on the search data (+inf where too few scores)."""
        key = ("eta", level)
        if key not in self._cache:
            n = self.n_traj
            if self.unvisited != "omit":
                k = rank_table(n, level)[n]
                eta = np.full(self.pair_l.size, np.inf) if k > n else np.maximum(self.sorted_scores[:, k - 1], 0.0)
            else:
                nv = self.visitors
                k = rank_table(n, level)[nv]
                finite = k <= nv
                col = np.clip(n - nv + k - 1, 0, n - 1)
                eta = np.where(finite, self.sorted_scores[np.arange(nv.size), col], np.inf)
            self._cache[key] = eta
        return self._cache[key]

    def interval_weight(self, loss: str, decay: float = 0.9) -> np.ndarray:
        """(P,) the factor multiplying eta in each interval's share of the loss."""
        n = self.total_steps
        if loss == "el":
            return self.steps.astype(np.float64) ** 2 / n
        if loss == "el-code":
            return self.steps / n
        if loss == "etdl":
            return self.steps * self.decayed_steps(decay) / n
        raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")

    def interval_cost(self, loss: str, level: Fraction, decay: float = 0.9) -> np.ndarray:
        """(P,) each interval's cost; +inf where its bound is infinite."""
        key = ("cost", loss, level, decay)
        if key not in self._cache:
            eta = self.interval_bound(level)
            w = self.interval_weight(loss, decay)
            self._cache[key] = np.where(np.isinf(eta), np.inf, w * np.where(np.isinf(eta), 0.0, eta))
        return self._cache[key]

    def cost_matrix(self, loss: str, level: Fraction, decay: float = 0.9) -> np.ndarray:
        """(G+1, G+1) cost of the region [l, r) of cells; +inf where r <= l."""
        key = ("matrix", loss, level, decay)
        if key not in self._cache:
            c = np.full((self.cells + 1, self.cells + 1), np.inf)
            c[self.pair_l, self.pair_r] = self.interval_cost(loss, level, decay)
            self._cache[key] = c
        return self._cache[key]


@dataclass(frozen=True)
class Objective:
    """The loss of a partition into M regions, as a function of grid edge indices.

    `levels[q]` is the level of a region given q alpha units; without a split every region has
    the Bonferroni level alpha/M. Call `loss(idx)` with idx (..., M+1) integer edge indices
    (idx[..., 0] = 0, idx[..., M] = G, strictly increasing).
    """

    problem: RegionProblem
    loss_name: str
    m: int
    alpha: Fraction
    decay: float
    split_units: int  # units per region for the alpha split; 0 = Bonferroni alpha/M

    @property
    def total_units(self) -> int:
        return self.split_units * self.m

    def level_of_units(self, q: int) -> Fraction:
        return self.alpha * q / self.total_units

    def cost3(self) -> np.ndarray:
        """(Q_max+1, G+1, G+1) cost of a region given q units (q = 0 is infeasible)."""
        key = ("cost3", self.loss_name, self.alpha, self.m, self.split_units, self.decay)
        cache = self.problem._cache
        if key not in cache:
            qmax = self.total_units - (self.m - 1)
            g1 = self.problem.cells + 1
            c = np.full((qmax + 1, g1, g1), np.inf)
            for q in range(1, qmax + 1):
                c[q] = self.problem.cost_matrix(self.loss_name, self.level_of_units(q), self.decay)
            cache[key] = c
        return cache[key]

    def matrix(self) -> np.ndarray:
        return self.problem.cost_matrix(self.loss_name, self.alpha / self.m, self.decay)

    def loss(self, idx: np.ndarray) -> np.ndarray:
        """Loss of each partition (vectorised over leading axes); with a split, at its best split."""
        idx = np.asarray(idx)
        if not self.split_units:
            return self.matrix()[idx[..., :-1], idx[..., 1:]].sum(axis=-1)
        return self.best_split(idx)[0]

    def best_split(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact knapsack over regions: (loss, units (..., M)) of the best alpha split for these edges.

        f_i(u) = min_{1 <= q <= u} f_{i-1}(u - q) + cost_i(q): one gather and min per region."""
        idx = np.asarray(idx)
        c3 = self.cost3()
        costs = np.moveaxis(c3[:, idx[..., :-1], idx[..., 1:]], 0, -1)  # (..., M, Qmax+1)
        q_total = self.total_units
        qs = np.arange(1, costs.shape[-1])  # (Qm,)
        prev_u = np.arange(q_total + 1)[:, None] - qs[None, :]  # (Q+1, Qm): u - q
        feasible = prev_u >= 0
        prev_u = np.where(feasible, prev_u, 0)
        lead = costs.shape[:-2]
        f = np.full(lead + (q_total + 1,), np.inf)
        f[..., 0] = 0.0
        choice = np.zeros(lead + (self.m, q_total + 1), dtype=np.int64)
        for i in range(self.m):
            cand = np.where(feasible, f[..., prev_u] + costs[..., i, None, 1:], np.inf)  # (..., Q+1, Qm)
            best = np.argmin(cand, axis=-1)
            f = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]
            choice[..., i, :] = qs[best]
        units = np.zeros(lead + (self.m,), dtype=np.int64)
        u = np.full(lead, q_total)
        for i in reversed(range(self.m)):
            q = np.take_along_axis(choice[..., i, :], u[..., None], axis=-1)[..., 0]
            units[..., i] = q
            u = u - q
        return f[..., q_total], units

    def levels(self, idx: np.ndarray) -> list[Fraction]:
        """The per-region levels used for these edges (Bonferroni, or the best split)."""
        if not self.split_units:
            return [self.alpha / self.m] * self.m
        _, units = self.best_split(np.asarray(idx))
        return [self.level_of_units(int(q)) for q in units]


def make_objective(
    problem: RegionProblem,
    loss: str,
    m: int,
    alpha: float | Fraction,
    *,
    decay: float = 0.9,
    split_units: int = 0,
) -> Objective:
    """Check M against the grid and the data, and return the objective."""
    if loss not in LOSSES:
        raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")
    level = as_level(alpha)
    if not isinstance(m, (int, np.integer)) or m < 1:
        raise InputError(f"regions M must be a positive integer, got {m!r}")
    if m > problem.cells:
        raise InputError(f"regions M = {m} exceeds the {problem.cells} cells of the candidate grid (raise grid_cells)")
    if not 0 < decay <= 1:
        raise InputError(f"decay (lambda) must lie in (0, 1], got {decay}")
    if split_units < 0:
        raise InputError(f"split_units must be >= 0, got {split_units}")
    if split_units:
        g1, qt = problem.cells + 1, int(split_units) * int(m)
        qmax = qt - int(m) + 1
        # the cost table of every level (Objective.cost3), the exact search's table over (edge,
        # units) (search_dp) and the knapsack over one partition's regions (best_split)
        check_memory(8 * ((qmax + 1) * g1 * g1 + g1 * g1 * (qt + 1) + (qt + 1) * qmax),
                     f"the tables of an alpha split into {split_units} units per region (--split-units) over {m} regions and {problem.cells} grid cells")
    # Some region always gets a level <= alpha/M (split or not); with unvisited = "zero" every
    # region has N scores, so this decides whether any finite partition exists.
    smallest = level / m
    if problem.unvisited != "omit" and problem.n_traj < required_samples(smallest):
        raise InputError(
            f"M = {m} regions at alpha = {float(level)} need at least {required_samples(smallest)} trajectories "
            f"in the region-search split (level alpha/M = {float(smallest):.4g}), got {problem.n_traj}: use fewer regions or more data"
        )
    return Objective(problem, loss, int(m), level, float(decay), int(split_units))


def direct_loss(
    samples: ErrorSamples,
    edges: np.ndarray,
    loss: str,
    levels: list[Fraction],
    *,
    unvisited: str = "zero",
    decay: float = 0.9,
) -> float:
    """The loss of any edges (not only grid ones), straight from the definitions (no tables)."""
    from .regions import regional_bound

    eta = regional_bound(samples, edges, sum(levels), region_alpha=levels, unvisited=unvisited, warn=False)
    reg = np.where(samples.valid, region_index(samples.positions, edges), -1)
    t = np.broadcast_to(np.arange(reg.shape[1]), reg.shape)
    total = 0.0
    n = int(samples.valid.sum())
    for i in range(edges.size - 1):
        here = reg == i
        steps = int(here.sum())
        if loss == "el":
            w = steps * steps / n
        elif loss == "el-code":
            w = steps / n
        elif loss == "etdl":
            w = steps * float((decay ** t[here].astype(np.float64)).sum()) / n
        else:
            raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")
        if steps == 0 and unvisited != "omit":
            continue  # no step there, no cost (as in the tables); its bound is null, not 0 (regions.py)
        total += np.inf if np.isinf(eta[i]) else w * eta[i]
    return float(total)
