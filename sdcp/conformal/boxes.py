"""Partitions of the state space into boxes, and the regional bound of Proposition 2 over them.

A partition over k state variables is a domain (k intervals [lo, hi]) and boxes (each k intervals)
that tile it. Membership rule (the 1-D edge rule on every axis, and what the engine uses): a state x
is in box b when lo_a < x_a <= hi_a on every axis a, where lo_a equal to the domain's lower edge
also takes x_a = lo_a. Tiling is checked exactly on the given doubles (no overlap, no gap: the signed
corner counts of the boxes match the domain's at every point, `_check_tiling`). Edges read from a
file are exact (io.number): equal doubles are then equal written reals, as the engine reads them.

Scores with m measured quantities: the per-step error is max_q e_q / s_q, with one scale s_q per
quantity (fitted on the region split, `quantity_scales`); a box's score for trajectory j is the max of
that over j's steps in the box, eta_b the conformal bound of the box's scores at alpha/M, and the
bound of quantity q in box b is eta_b s_q (rounded up). One score per trajectory and box keeps
Proposition 2's union bound over boxes only: all m quantities are covered together.
A box that no calibration trajectory visited gets no bound (+inf, null in JSON), never 0.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from fractions import Fraction
from typing import Sequence

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError
from .quantile import conformal_quantile
from .regions import UNVISITED_MODES


def validate_partition(domain: object, boxes: object, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Domain (k, 2) and boxes (B, k, 2) as arrays; InputError unless the boxes tile the domain exactly."""
    dom = _numbers(domain, "partition domain")
    bx = _numbers(boxes, "partition boxes")
    if dom.shape != (k, 2) or not np.isfinite(dom).all() or not (dom[:, 0] < dom[:, 1]).all():
        raise InputError(f"partition domain must be {k} increasing finite intervals [lo, hi], got {dom.tolist()}")
    if bx.ndim != 3 or bx.shape[1:] != (k, 2) or bx.shape[0] == 0:
        raise InputError(f"partition boxes must be a non-empty list of boxes of {k} intervals [lo, hi], got shape {bx.shape}")
    if not np.isfinite(bx).all() or not (bx[:, :, 0] < bx[:, :, 1]).all():
        b = int(np.argmax(~(np.isfinite(bx).all(axis=(1, 2)) & (bx[:, :, 0] < bx[:, :, 1]).all(axis=1))))
        raise InputError(f"partition box {b} must have finite intervals with lo < hi, got {bx[b].tolist()}")
    if (bx[:, :, 0] < dom[:, 0]).any() or (bx[:, :, 1] > dom[:, 1]).any():
        b = int(np.argmax(((bx[:, :, 0] < dom[:, 0]) | (bx[:, :, 1] > dom[:, 1])).any(axis=1)))
        raise InputError(f"partition box {b} {bx[b].tolist()} leaves the domain {dom.tolist()}")
    _check_tiling(dom, bx)
    return dom, bx


def _numbers(value: object, what: str) -> np.ndarray:
    """An array of numbers as float64; strings and booleans are refused (numpy would turn "-2" into -2.0, true into 1.0)."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise InputError(f"{what} must be numbers ({e})") from None
    if a.dtype.kind not in "iuf":
        raise InputError(f"{what} must be numbers, got values of type {a.dtype}")
    return a.astype(np.float64) + 0.0  # + 0.0: -0.0 and 0.0 are one edge


def _check_tiling(dom: np.ndarray, bx: np.ndarray) -> None:
    """No overlap and no gap, i.e. sum_b 1[b] = 1[domain] almost everywhere, tested exactly on the
    doubles in O(B 2^k log B): a sum of box indicators is that function iff at every point p the
    signed vertex counts agree, sum over the boxes with a vertex at p of (-1)^(upper edges at p) =
    the domain's (its mixed difference at p: each axis's jumps cancel, by induction on the axes).
    No grid of elementary cells (which takes (distinct edges)^k memory)."""
    B, k = bx.shape[:2]
    corner = np.array(list(itertools.product((0, 1), repeat=k)), dtype=np.int64)  # (2^k, k): 0 lower, 1 upper edge
    sign = np.where(corner.sum(axis=1) % 2 == 0, 1, -1)
    axes = np.arange(k)[None, :]
    points = np.concatenate([bx[:, axes, corner].reshape(-1, k), dom[axes, corner].reshape(-1, k)])
    signs = np.concatenate([np.tile(sign, B), -sign])
    order = np.lexsort(points.T[::-1])
    p, sg = points[order], signs[order]
    starts = np.flatnonzero(np.concatenate([[True], (p[1:] != p[:-1]).any(axis=1)]))
    bad = np.flatnonzero(np.add.reduceat(sg, starts) != 0)
    if bad.size:
        _explain(dom, bx, p[starts[bad[0]]], int(bad.size))


def _explain(dom: np.ndarray, bx: np.ndarray, p: np.ndarray, count: int) -> None:
    """The InputError for a vertex p where the counts disagree: some orthant next to p is covered
    by two boxes (overlap) or by none inside the domain (gap)."""
    lo, hi = bx[:, :, 0], bx[:, :, 1]
    where = [float(x) for x in p]
    for side in itertools.product((1, -1), repeat=p.size):
        up = np.array(side) > 0
        holds = np.where(up, (lo <= p) & (p < hi), (lo < p) & (p <= hi)).all(axis=1)
        inside = bool(np.where(up, (dom[:, 0] <= p) & (p < dom[:, 1]), (dom[:, 0] < p) & (p <= dom[:, 1])).all())
        towards = "(" + ", ".join("+" if u else "-" for u in up) + ")"
        who = np.flatnonzero(holds)
        if who.size > 1:
            raise InputError(f"partition boxes overlap: boxes {who[0]} and {who[1]} both hold the points next to {where} "
                             f"on the {towards} side")
        if inside and who.size == 0:
            raise InputError(f"partition boxes leave a gap: no box holds the points next to {where} on the {towards} side "
                             f"({count} corner{'s' if count > 1 else ''} do not match)")
    raise InputError(f"partition boxes do not tile the domain: their corners at {where} do not match")


def box_index(coords: np.ndarray, boxes: np.ndarray, domain: np.ndarray) -> np.ndarray:
    """Box of each point coords (..., k) under the membership rule; -1 outside the domain."""
    x = np.asarray(coords, dtype=np.float64)
    out = np.full(x.shape[:-1], -1, dtype=np.int64)
    for b in range(boxes.shape[0]):
        lo, hi = boxes[b, :, 0], boxes[b, :, 1]
        inside = ((x > lo) | ((x == lo) & (lo == domain[:, 0]))) & (x <= hi)
        out = np.where(inside.all(axis=-1), b, out)
    return out


@dataclass(frozen=True)
class StateSamples:
    """What partition statistics need from a trajectory set: the partition variables' values
    coords (N, T+1, k), the quantities' errors (N, T+1, m), both 0 past each end, and `valid`."""

    coords: np.ndarray
    errors: np.ndarray
    valid: np.ndarray
    variables: tuple[str, ...]
    quantities: tuple[str, ...]

    @property
    def n(self) -> int:
        return int(self.valid.shape[0])

    def subset(self, index: np.ndarray) -> "StateSamples":
        return StateSamples(self.coords[index], self.errors[index], self.valid[index], self.variables, self.quantities)

    def scaled(self, scales: np.ndarray) -> np.ndarray:
        """(N, T+1) per-step score max_q e_q / s_q (the errors themselves when m = 1 and s = 1)."""
        if self.errors.shape[2] == 1 and scales[0] == 1.0:
            return self.errors[:, :, 0]
        return (self.errors / scales).max(axis=2)

    def check_inside(self, domain: np.ndarray) -> None:
        out = self.valid[:, :, None] & ((self.coords < domain[:, 0]) | (self.coords > domain[:, 1]))
        if out.any():
            j, t, a = (int(v) for v in np.argwhere(out)[0])
            raise InputError(
                f"{self.variables[a]}: trajectory {j} step {t} is at {self.coords[j, t, a]:.6g}, outside the domain "
                f"[{domain[a, 0]}, {domain[a, 1]}] ({int(out.any(axis=2).sum())} steps outside); widen the domain")

    @staticmethod
    def of(trajectories: TrajectorySet, over: Sequence[str]) -> "StateSamples":
        """The state variables `over` and every measured quantity of a trajectory set."""
        if not isinstance(trajectories, TrajectorySet):
            raise InputError(f"partition statistics need a TrajectorySet, got {type(trajectories).__name__}")
        if len(over) == 0 or len(set(over)) != len(over):
            raise InputError(f"partition variables must be distinct and at least one, got {list(over)}")
        valid = trajectories.valid
        coords = np.stack([trajectories.state(v) for v in over], axis=2)
        errors = trajectories.quantity_errors
        if (trajectories.lengths < 1).any():
            raise InputError(f"trajectory {int(np.argmax(trajectories.lengths < 1))} has length 0 (no steps): remove it")
        return StateSamples(np.where(valid[:, :, None], coords, 0.0), np.where(valid[:, :, None], errors, 0.0), valid,
                            tuple(over), tuple(q["name"] for q in trajectories.measured))


def quantity_scales(samples: StateSamples) -> np.ndarray:
    """s_q: 1 for a single quantity; else each quantity's mean error over the samples' steps (1 if 0).
    Fit on the region split, so the scores of the bound split stay exchangeable."""
    m = samples.errors.shape[2]
    if m == 1:
        return np.ones(1)
    mean = samples.errors[samples.valid].mean(axis=0)
    return np.where(mean > 0, mean, 1.0)


def partition_scores(samples: StateSamples, boxes: np.ndarray, domain: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scores (N, B): max scaled error of trajectory j over its steps in box b (0 if none), visited (N, B)."""
    samples.check_inside(domain)
    where = np.where(samples.valid, box_index(samples.coords, boxes, domain), -1)
    s = samples.scaled(scales)
    scores = np.zeros((samples.n, boxes.shape[0]))
    visited = np.zeros((samples.n, boxes.shape[0]), dtype=bool)
    for b in range(boxes.shape[0]):
        here = where == b
        scores[:, b] = np.where(here, s, 0.0).max(axis=1)
        visited[:, b] = here.any(axis=1)
    return scores, visited


def partition_bound(samples: StateSamples, boxes: np.ndarray, domain: np.ndarray, levels: Sequence[Fraction],
                    scales: np.ndarray, unvisited: str = "zero") -> tuple[np.ndarray, np.ndarray]:
    """eta (B, m): the bound of each quantity in each box (+inf in a box no trajectory visited), and
    the number of trajectories that visited each box (B,)."""
    if unvisited not in UNVISITED_MODES:
        raise InputError(f"unvisited must be one of {UNVISITED_MODES}, got {unvisited!r}")
    scores, visited = partition_scores(samples, boxes, domain, scales)
    visits = visited.sum(axis=0)
    eta = np.full((boxes.shape[0], scales.size), np.inf)
    for b, level in enumerate(levels):
        if visits[b] == 0:
            continue
        s = scores[:, b] if unvisited == "zero" else scores[visited[:, b], b]
        e = conformal_quantile(s, level, what=f"box {b} scores", warn=False)
        # e * s_q two ulps up: e_q / s_q <= e (as computed in floating point) then implies e_q <= eta.
        eta[b] = e if scales.size == 1 and scales[0] == 1.0 else np.nextafter(np.nextafter(e * scales, np.inf), np.inf)
    return eta, visits
