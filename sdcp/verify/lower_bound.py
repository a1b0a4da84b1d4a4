"""Adversarial lower bounds: real closed-loop trajectories that show how large the true reachable set is at least.

What: `lower_bound(controller, bounds, initial, subsets, steps, ...)` searches initial states in
[LO, HI] x {0} and perception-noise sequences inside the bounds for the lowest and highest position
at every step, and returns the per-step hull of what it found (`lo`, `hi`), the witness trajectories
that reach each end, and `max_set_size = max_k (hi_k - lo_k)`.
Inputs: a controller (Verisig YAML or ONNX path, or `sdcp.mountain_car.Controller`), a bound in BOUNDS.json
form (region or time kind, or a partition over position and/or velocity; dict or path), the initial interval, the number of initial subsets K, the
horizon T, a seed, the step semantics ("simulator" or "paper"), a budget of gradient iterations.
Closed loop (the abstract system the engine over-approximates): at step k the perceived position is
p_hat_k = p_k + n_k with |n_k| <= e(p_k) - for a region bound e(p) = eta_i where region i is
edges[i-1] < p <= edges[i] (the first region also takes p = edges[0]), the region of the TRUE
position; for a partition bound e(p, v) = eta_b of the box b of the TRUE state (lo < x <= hi on
every axis, closed at the domain's floor; `sdcp.conformal.boxes.box_index`); for a time bound
e = eta[k] - then u_k = h(p_hat_k, v_k) with the true velocity, then
the plant step of `sdcp.mountain_car.dynamics.step` (a car at the goal stays there).
Search: (1) sampled patterns from every subset's edges and centre: the same sign every step, one
sign switch at any step, the same two families relative to the sign of the velocity (with / against
it), and random extremes; (2) projected sign-gradient ascent (torch autograd through the batched
closed loop) on the noise scale s_k in [-1, 1] (n_k = s_k e(p_k), the bound re-evaluated at each
step's state) and the initial position, one run per target "lowest / highest p_k", started
from the best pattern for that target. Both stages run as units of work (`pattern_unit`: a block
of starts, its random patterns seeded from (seed, block index); `gradient_unit`: all targets)
through `sdcp.cluster`, here or on Ray, merged in the units' order: the same result anywhere.
Soundness of the under-approximation: every reported number is a position of a trajectory replayed
in float64 with the independent world code (`Controller.__call__` numpy forward pass and
`dynamics.step`), whose noise is checked against the bound with the region (or box) of the
REPLAYED state at every step; `lo`/`hi` are taken from the replayed states only. So lo_k >= true minimum and
hi_k <= true maximum of p_k, and the true max set size is >= `max_set_size`.
States outside the bound's edges or domain (possible only with the "paper" semantics, which has no
walls) get noise 0: the bound says nothing there and 0 is always admissible.
Source: DESIGN.md section 5 ("Tight"); adversarial patterns as in the issue; PGD as in adversarial
machine learning (Madry et al. 2018) with the sign step.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..conformal.bounds import Bounds
from ..conformal.boxes import box_index
from ..conformal.regions import region_index
from ..data import MOUNTAIN_CAR_DOMAINS
from ..errors import InputError
from ..io import write_npz
from ..mountain_car import MAX_POS, MIN_POS, Controller
from ..mountain_car import dynamics

# Rows per batched roll-out: large enough to amortise torch's per-op cost, small enough for memory.
_CHUNK_ROWS = 40_000


# ---------------------------------------------------------------------------------------------
# Bounds
# ---------------------------------------------------------------------------------------------


def load_bound(bounds: Any, steps: int | None = None, unbounded_regions: bool = False) -> Bounds:
    """A perception bound checked for the closed loop; bad input -> InputError.

    `bounds`: a BOUNDS.json dict, a path to one, or a `sdcp.conformal.Bounds` (the one bounds type of
    the project, which validates kind, eta, edges and alpha). On top: the bound must be finite (with
    `unbounded_regions`, for the engine, a region bound may lack a bound in some regions, not all), a
    region bound's edges must cover the position range [MIN_POS, MAX_POS], a partition must be over
    position and/or velocity, bound the one measured position and its domain cover the state range
    (position [-1.2, 0.6], velocity [-0.07, 0.07]), and a time bound needs a finite value for each
    of the `steps` steps (BOUNDS.json holds e_0..e_T; step k uses eta[k], k < T).
    The lower-bound search refuses a bound with a region without bound: it cannot sample noise there.
    """
    if isinstance(bounds, (str, os.PathLike)):
        bound = Bounds.load(bounds)
    elif isinstance(bounds, Bounds):
        bound = bounds
    else:
        bound = Bounds.from_json(bounds)
    over = bound.variables if bound.kind == "partition" else (bound.variable,) if bound.kind == "region" else ()
    if not set(over) <= set(MOUNTAIN_CAR_DOMAINS) or (bound.kind == "region" and bound.variable != "position"):
        raise InputError(f"bounds: the Mountain Car closed loop takes time bounds, region bounds over the variable 'position' "
                         f"or partitions over position and velocity, got a {bound.kind} bound over {', '.join(over)}")
    if bound.kind == "time":
        if steps is not None and bound.eta.size < steps:
            raise InputError(f"bounds: a time bound needs a value for each of the {steps} steps, 'eta' has {bound.eta.size}")
        if not np.isfinite(bound.eta[:steps]).all():
            raise InputError(f"bounds: {bound.unbounded()}; a time bound needs a finite value at every step")
        return bound
    if bound.kind == "partition" and bound.eta.shape[1] != 1:
        raise InputError(f"bounds: the Mountain Car closed loop measures one quantity (the position), the partition bounds {bound.eta.shape[1]}")
    if not np.isfinite(bound.eta).any() or not (bound.finite or unbounded_regions):
        raise InputError(f"bounds: {bound.unbounded()}; the adversarial search needs a bound in every region"
                         if np.isfinite(bound.eta).any() else f"bounds: {bound.unbounded()}; no region has a bound")
    if bound.kind == "region" and (bound.edges[0] > MIN_POS or bound.edges[-1] < MAX_POS):
        raise InputError(
            f"bounds: 'edges' [{bound.edges[0]}, {bound.edges[-1]}] must cover the position range [{MIN_POS}, {MAX_POS}]"
        )
    if bound.kind == "partition":
        for (lo, hi), v in zip(bound.domain, bound.variables):
            if lo > MOUNTAIN_CAR_DOMAINS[v][0] or hi < MOUNTAIN_CAR_DOMAINS[v][1]:
                raise InputError(f"bounds: the partition domain of {v} [{lo}, {hi}] must cover its range {list(MOUNTAIN_CAR_DOMAINS[v])}")
    return bound


def _coords(bound: Bounds, p: Any, v: Any, stack: Any) -> Any:
    """The partition variables of the states (p, v), in the bound's order, stacked on the last axis."""
    return stack([{"position": p, "velocity": v}[name] for name in bound.variables], -1)


def eta_numpy(bound: Bounds, p: np.ndarray, v: np.ndarray, k: int) -> np.ndarray:
    """e(p, v) at step k for states (p, v) (numpy float64); 0 outside the edges or domain (the bound says nothing there)."""
    p = np.asarray(p, dtype=np.float64)
    if bound.kind == "time":
        return np.full(p.shape, float(bound.eta[k]))
    if bound.kind == "partition":
        idx = box_index(_coords(bound, p, np.broadcast_to(np.asarray(v, dtype=np.float64), p.shape), np.stack), bound.boxes, bound.domain)
        return np.where(idx >= 0, bound.eta[np.clip(idx, 0, None), 0], 0.0)
    idx = region_index(p, bound.edges)
    return np.where(idx >= 0, bound.eta[np.clip(idx, 0, None)], 0.0)


def eta_torch(bound: Bounds, p: Any, v: Any, k: int) -> Any:
    """Same as `eta_numpy` on torch tensors (no gradient flows through the piecewise constant e)."""
    import torch

    if bound.kind == "time":
        return torch.full_like(p, float(bound.eta[k]))
    pd = p.detach()
    if bound.kind == "partition":  # box_index's rule, box by box
        x = _coords(bound, pd, v.detach(), torch.stack)
        lo, hi = (torch.as_tensor(bound.boxes[:, :, i], dtype=p.dtype) for i in (0, 1))
        floor = torch.as_tensor(bound.domain[:, 0], dtype=p.dtype)
        e = torch.zeros_like(pd)
        for b in range(lo.shape[0]):
            inside = ((x > lo[b]) | ((x == lo[b]) & (lo[b] == floor))) & (x <= hi[b])
            e = torch.where(inside.all(dim=-1), float(bound.eta[b, 0]), e)
        return e
    edges = torch.as_tensor(bound.edges, dtype=p.dtype)
    eta = torch.as_tensor(bound.eta, dtype=p.dtype)
    idx = torch.clamp(torch.searchsorted(edges, pd, right=False), 1, len(bound.eta)) - 1  # edges[i-1] < p <= edges[i]
    inside = (pd >= edges[0]) & (pd <= edges[-1])
    return torch.where(inside, eta[idx], torch.zeros_like(pd))


# ---------------------------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Witness:
    """One real trajectory: initial state (2,), noise (T,) applied to the measured position, states (T+1, 2)."""

    initial: np.ndarray
    noise: np.ndarray
    states: np.ndarray


@dataclass(frozen=True)
class LowerBound:
    """Per-step hull [lo_k, hi_k] of found real trajectories (an under-approximation of the reach set).

    Witnesses are stored compactly: `initial` (W, 2), `noise` (W, T), `states` (W, T+1, 2), and
    `low_index[k]` / `high_index[k]` name the witness that reaches lo_k / hi_k.
    """

    lo: np.ndarray
    hi: np.ndarray
    max_set_size: float
    argmax_step: int
    initial: np.ndarray
    noise: np.ndarray
    states: np.ndarray
    low_index: np.ndarray
    high_index: np.ndarray
    replayed_ok: bool  # every reported witness passed `check_witness` (failing candidates are dropped) and lo <= hi
    max_replay_deviation: float  # max |p_search - p_replay| over witnesses (float64 search vs numpy replay)
    semantics: str
    bound: Bounds
    settings: dict[str, Any] = field(default_factory=dict)
    stages: dict[str, float] = field(default_factory=dict)  # max set size after each search stage
    time_s: float = 0.0

    @property
    def steps(self) -> int:
        return int(self.lo.shape[0] - 1)

    def witness(self, i: int) -> Witness:
        return Witness(self.initial[i], self.noise[i], self.states[i])

    @property
    def witness_low(self) -> list[Witness]:
        return [self.witness(int(i)) for i in self.low_index]

    @property
    def witness_high(self) -> list[Witness]:
        return [self.witness(int(i)) for i in self.high_index]

    def save_witnesses(self, path: str | os.PathLike[str]) -> None:
        """The witnesses as .npz (initial, noise, states, low_index, high_index, lo, hi), written atomically."""
        write_npz(path, initial=self.initial, noise=self.noise, states=self.states, low_index=self.low_index,
                  high_index=self.high_index, lo=self.lo, hi=self.hi)

    def to_json(self, witnesses: bool = False) -> dict[str, Any]:
        """JSON-ready dict: per step {"k", "lower": [p_lo, p_hi]}, the max set size and how it was found."""
        out: dict[str, Any] = {
            "method": "adversarial lower bound (sampled patterns + projected sign-gradient search), replayed",
            "semantics": self.semantics,
            "bounds": {k: v for k, v in self.bound.to_json().items() if k in ("kind", "variable", "edges", "variables", "domain", "boxes", "eta", "alpha")},
            **self.settings,
            "max_set_size": float(self.max_set_size),
            "argmax_step": int(self.argmax_step),
            "replayed_ok": bool(self.replayed_ok),
            "max_replay_deviation": float(self.max_replay_deviation),
            "stages": {k: float(v) for k, v in self.stages.items()},
            "time_s": float(self.time_s),
            "steps": [{"k": k, "lower": [float(self.lo[k]), float(self.hi[k])]} for k in range(self.steps + 1)],
        }
        if witnesses:
            out["witnesses"] = [
                {"initial": self.initial[i].tolist(), "noise": self.noise[i].tolist(), "states": self.states[i].tolist()}
                for i in range(self.initial.shape[0])
            ]
            out["low_index"] = self.low_index.tolist()
            out["high_index"] = self.high_index.tolist()
        return out


# ---------------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------------


def _torch_closed_loop(ctrl: Controller, bound: Bounds, p0: Any, scale: Any, velocity_relative: Any, steps: int,
                       semantics: str) -> tuple[Any, Any]:
    """Batched closed loop in torch: n_k = s_k e(p_k), with s_k multiplied by sign(v_k) where velocity_relative.

    Returns positions (B, T+1) and the scale actually applied (B, T) (after the velocity sign), so that
    a plain (non-velocity-relative) rerun with that scale reproduces the trajectory.
    """
    import torch

    p, v = p0, torch.zeros_like(p0)
    positions, applied = [p], []
    for k in range(steps):
        s = scale[:, k]
        if velocity_relative is not None:
            s = torch.where(velocity_relative, s * torch.where(v < 0, -1.0, 1.0).to(p.dtype), s)
        n = eta_torch(bound, p, v, k) * s
        u = ctrl.torch_forward(torch.stack([p + n, v], dim=-1))
        p, v = dynamics.step(p, v, u, semantics)
        positions.append(p)
        applied.append(s)
    return torch.stack(positions, dim=1), torch.stack(applied, dim=1)


def replay(ctrl: Controller, bound: Bounds, p0: np.ndarray, scale: np.ndarray, semantics: str) -> tuple[np.ndarray, np.ndarray]:
    """Independent numpy float64 replay with the world code: n_k = s_k e(p_k, v_k) on the REPLAYED state.

    p0 (W,), scale (W, T) in [-1, 1] -> states (W, T+1, 2), noise (W, T).
    """
    w, steps = scale.shape
    states = np.zeros((w, steps + 1, 2))
    noise = np.zeros((w, steps))
    p, v = np.asarray(p0, dtype=np.float64).copy(), np.zeros(w)
    states[:, 0, 0] = p
    for k in range(steps):
        noise[:, k] = scale[:, k] * eta_numpy(bound, p, v, k)
        u = ctrl(p + noise[:, k], v)
        p, v = dynamics.step(p, v, u, semantics)
        states[:, k + 1, 0], states[:, k + 1, 1] = p, v
    return states, noise


def check_witness(ctrl: Controller, bound: Bounds, witness: Witness, semantics: str, atol: float = 1e-12) -> str | None:
    """Replay a witness's initial state and noise with the world code; None when it is real, else why not.

    Real means: initial velocity 0, |n_k| <= e for the region (or box) of the replayed state at every
    step (region i is edges[i-1] < p <= edges[i], the first also p = edges[0]; a box holds lo < x <= hi
    on every axis, also x = lo at the domain's floor), and the replayed states equal
    the stored ones to `atol` (a one-row replay may differ from a batched one in the last bit: BLAS
    sums in a different order).
    """
    p, v = float(witness.initial[0]), float(witness.initial[1])
    if v != 0.0:
        return f"initial velocity {v} is not 0"
    for k, n in enumerate(witness.noise):
        if bound.kind == "time":
            e = float(bound.eta[k])
        elif bound.kind == "partition":
            e = 0.0
            x = {"position": p, "velocity": v}
            for b, box in enumerate(bound.boxes):
                if all(lo < x[name] <= hi or x[name] == lo == floor
                       for name, (lo, hi), floor in zip(bound.variables, box, bound.domain[:, 0])):
                    e = float(bound.eta[b, 0])
        else:
            e = 0.0
            for i in range(len(bound.eta)):
                if bound.edges[i] < p <= bound.edges[i + 1] or (i == 0 and p == bound.edges[0]):
                    e = float(bound.eta[i])
        if not abs(n) <= e:
            return f"step {k}: |noise| {abs(n)} exceeds the bound {e} at (p, v) = ({p}, {v})"
        u = ctrl(np.array([p + n]), np.array([v]))
        pn, vn = dynamics.step(np.array([p]), np.array([v]), u, semantics)
        p, v = float(pn[0]), float(vn[0])
        if not (abs(p - witness.states[k + 1, 0]) <= atol and abs(v - witness.states[k + 1, 1]) <= atol):
            return f"step {k + 1}: replayed state ({p}, {v}) differs from the stored {tuple(witness.states[k + 1])}"
    return None


# ---------------------------------------------------------------------------------------------
# Search
# ---------------------------------------------------------------------------------------------


class _Best:
    """Running per-step extremes of p_k over searched trajectories, with (p0, scale) of each."""

    def __init__(self, steps: int):
        self.hi = np.full(steps + 1, -np.inf)
        self.lo = np.full(steps + 1, np.inf)
        self.hi_p0 = np.zeros(steps + 1)
        self.lo_p0 = np.zeros(steps + 1)
        self.hi_scale = np.zeros((steps + 1, steps))
        self.lo_scale = np.zeros((steps + 1, steps))

    def update(self, p0: np.ndarray, positions: np.ndarray, applied: np.ndarray) -> None:
        for name, pick, better in (("hi", np.argmax, np.greater), ("lo", np.argmin, np.less)):
            rows = pick(positions, axis=0)
            vals = positions[rows, np.arange(positions.shape[1])]
            improved = np.flatnonzero(better(vals, getattr(self, name)))
            getattr(self, name)[improved] = vals[improved]
            getattr(self, name + "_p0")[improved] = p0[rows[improved]]
            getattr(self, name + "_scale")[improved] = applied[rows[improved]]

    def merge(self, other: "_Best") -> None:
        """Take `other`'s extremes where they are strictly better: merging units' results in their
        order is the same as one search over all their trajectories in that order."""
        for name, better in (("hi", np.greater), ("lo", np.less)):
            improved = np.flatnonzero(better(getattr(other, name), getattr(self, name)))
            for part in ("", "_p0", "_scale"):
                getattr(self, name + part)[improved] = getattr(other, name + part)[improved]

    @property
    def max_set_size(self) -> float:
        return float(np.max(self.hi - self.lo))


def _switch_patterns(steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Scale patterns (P, T) and whether each is relative to the velocity sign (P,).

    One sign switch at step j (j = 0..T; j = 0 and j = T are the constant signs), both signs, once
    absolute and once relative to the sign of the velocity (with it / against it).
    """
    j = np.arange(steps + 1)[:, None]
    switch = np.where(np.arange(steps)[None, :] < j, 1.0, -1.0)
    switch = np.concatenate([switch, -switch])
    relative = np.repeat([False, True], switch.shape[0])
    return np.concatenate([switch, switch]), relative


def _starts_per_chunk(steps: int, random_patterns: int) -> int:
    """Starts per batched roll-out of the pattern search (every pattern of a start in one batch)."""
    return max(1, _CHUNK_ROWS // (4 * (steps + 1) + random_patterns))


def _search_patterns(ctrl: Controller, bound: Bounds, starts: np.ndarray, steps: int, semantics: str,
                     random_patterns: int, rng: np.random.Generator, best: _Best, progress: bool | None) -> None:
    import torch
    from tqdm import tqdm

    scales, relative = _switch_patterns(steps)
    starts_per_chunk = _starts_per_chunk(steps, random_patterns)
    chunks = range(0, starts.size, starts_per_chunk)
    with torch.no_grad():
        for c in tqdm(chunks, desc="lower bound: patterns", disable=None if progress is None else not progress, leave=False):
            s0 = starts[c : c + starts_per_chunk]
            rand = rng.choice([-1.0, 1.0], size=(s0.size * random_patterns, steps))
            sc = np.concatenate([np.tile(scales, (s0.size, 1)), rand])
            rel = np.concatenate([np.tile(relative, s0.size), np.zeros(rand.shape[0], dtype=bool)])
            p0 = np.concatenate([np.repeat(s0, scales.shape[0]), np.repeat(s0, random_patterns)])
            pos, applied = _torch_closed_loop(
                ctrl, bound, torch.from_numpy(p0), torch.from_numpy(sc), torch.from_numpy(rel), steps, semantics
            )
            best.update(p0, pos.numpy(), applied.numpy())


def _search_gradient(ctrl: Controller, bound: Bounds, initial: tuple[float, float], steps: int, semantics: str,
                     iterations: int, best: _Best, progress: bool | None) -> None:
    """Projected sign-gradient ascent on dir * p_k for each target (k, dir), from the best pattern for it."""
    import torch
    from tqdm import tqdm

    if iterations <= 0 or steps < 1:
        return
    ks = np.arange(1, steps + 1)
    target = torch.from_numpy(np.concatenate([ks, ks]))
    direction = torch.from_numpy(np.concatenate([np.ones(steps), -np.ones(steps)]))
    p0 = torch.from_numpy(np.concatenate([best.hi_p0[ks], best.lo_p0[ks]]))
    scale = torch.from_numpy(np.concatenate([best.hi_scale[ks], best.lo_scale[ks]]))
    lo0, hi0 = initial
    rows = torch.arange(target.numel())
    for it in tqdm(range(iterations + 1), desc="lower bound: gradient", disable=None if progress is None else not progress, leave=False):
        scale.requires_grad_(True)
        p0.requires_grad_(True)
        pos, _ = _torch_closed_loop(ctrl, bound, p0, scale, None, steps, semantics)
        best.update(p0.detach().numpy(), pos.detach().numpy(), scale.detach().numpy())
        if it == iterations:
            break
        g_scale, g_p0 = torch.autograd.grad((direction * pos[rows, target]).sum(), [scale, p0])
        # Sign steps shrink linearly: large ones leave a local vertex, small ones refine.
        lr = 0.5 * (1.0 - it / iterations) + 0.02
        with torch.no_grad():
            scale = torch.clamp(scale + lr * torch.sign(g_scale), -1.0, 1.0)
            p0 = torch.clamp(p0 + lr * (hi0 - lo0) * torch.sign(g_p0), lo0, hi0)


# The search's units of work (sdcp.cluster), fixed so that the result does not depend on where or on
# how many workers they run: the pattern search in blocks of starts (one batched roll-out each, its
# random patterns seeded from the run's seed and the block's index), then the gradient search as
# one unit: its 2T rows are cheap against torch's per-operation cost, so half of them in a unit
# costs as much as all (measured: 2.4-3.4 s for 10 iterations either way), and splitting would
# double the work for no speed-up. Results merge in the units' order (`_Best.merge`).


def pattern_unit(model: tuple[Controller, Bounds], starts: np.ndarray, steps: int, semantics: str, random_patterns: int,
                 seed: int, index: int, threads: int) -> _Best:
    """One unit: every pattern from `starts` (block `index`); its per-step extremes."""
    ctrl, bound = model
    best = _Best(steps)
    with _torch_threads(threads):
        _search_patterns(ctrl, bound, starts, steps, semantics, random_patterns, np.random.default_rng([seed, index]), best, False)
    return best


def gradient_unit(model: tuple[Controller, Bounds], initial: tuple[float, float], steps: int, semantics: str, iterations: int,
                  start: _Best, threads: int) -> _Best:
    """One unit: the gradient search from the pattern search's extremes `start` (not changed)."""
    ctrl, bound = model
    best = copy.deepcopy(start)
    with _torch_threads(threads):
        _search_gradient(ctrl, bound, initial, steps, semantics, iterations, best, False)
    return best


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    """Run with n torch intra-op threads, then restore: each step's ops are small, and on a shared
    machine torch's spinning worker threads made a 2-thread run 10x slower than 1 thread (measured)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _as_controller(controller: Any) -> Controller:
    """A Controller, or one read from a path: Verisig YAML, or ONNX by the .onnx suffix."""
    if isinstance(controller, Controller):
        return controller
    if isinstance(controller, (str, os.PathLike)):
        from .onnx import load_any_controller

        return load_any_controller(controller)
    raise InputError(f"controller: expected a Verisig YAML / ONNX path or a Controller, got {type(controller).__name__}")


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"lower bound: '{name}' must be an integer >= {minimum}, got {value!r}")
    return int(value)


def lower_bound(
    controller: Any,
    bounds: Any,
    initial: tuple[float, float] = (-0.51, -0.49),
    subsets: int = 200,
    steps: int = 90,
    seed: int = 0,
    semantics: str = "simulator",
    budget: int = 100,
    random_patterns: int = 32,
    progress: bool | None = False,
    threads: int = 1,
    executor: Any = None,
) -> LowerBound:
    """Search real trajectories for the lowest/highest position at every step (see the module docstring).

    controller: Verisig YAML / ONNX path or Controller. bounds: BOUNDS.json dict or path (region or time kind).
    initial: (LO, HI), the initial set [LO, HI] x {0}; subsets: K, the searched starts are the K+1
    subset edges and the K centres. steps: T. seed: for the random patterns. semantics: step order.
    budget: projected-gradient iterations (0 = sampled patterns only). random_patterns: random
    extreme sequences per start. progress: a progress bar over the units of work.
    threads: torch intra-op threads during the search (restored afterwards), in each unit.
    executor: where the units run (`sdcp.cluster`; None: one after the other here); the result is the same anywhere.
    Returns a LowerBound whose numbers all come from replayed trajectories.
    """
    from ..cluster import Local

    t_start = time.perf_counter()
    ctrl = _as_controller(controller)
    steps = _check_int(steps, "steps", 1)
    subsets = _check_int(subsets, "subsets", 1)
    budget = _check_int(budget, "budget", 0)
    random_patterns = _check_int(random_patterns, "random_patterns", 0)
    threads = _check_int(threads, "threads", 1)
    seed = _check_int(seed, "seed", 0)
    dynamics.check_semantics(semantics)
    bound = load_bound(bounds, steps)
    try:
        lo0, hi0 = (float(x) for x in initial)
    except (TypeError, ValueError):
        raise InputError(f"lower bound: 'initial' must be two numbers (LO, HI), got {initial!r}") from None
    if not (math.isfinite(lo0) and math.isfinite(hi0) and MIN_POS <= lo0 <= hi0 <= MAX_POS):
        raise InputError(f"lower bound: 'initial' [{lo0}, {hi0}] must be finite with {MIN_POS} <= LO <= HI <= {MAX_POS}")

    starts = np.unique(np.linspace(lo0, hi0, 2 * subsets + 1))
    ex = executor or Local(progress=bool(progress))
    model = ex.put((ctrl, bound))
    size = _starts_per_chunk(steps, random_patterns)
    best = _Best(steps)
    for part in ex.map(pattern_unit, [(model, starts[first:first + size], steps, semantics, random_patterns, seed, i, threads)
                                      for i, first in enumerate(range(0, starts.size, size))], desc="lower bound: patterns"):
        best.merge(part)
    stages: dict[str, float] = {"patterns": best.max_set_size}
    if budget > 0:
        best.merge(ex.map(gradient_unit, [(model, (lo0, hi0), steps, semantics, budget, best, threads)], desc="lower bound: gradient")[0])
    stages["gradient"] = best.max_set_size

    # Replay the per-step best trajectories (deduplicated) with the independent world code; only
    # replayed positions are reported.
    cand_p0 = np.concatenate([best.lo_p0, best.hi_p0])
    cand_scale = np.concatenate([best.lo_scale, best.hi_scale])
    search_pos = np.concatenate([best.lo, best.hi])
    _, first, inverse = np.unique(np.column_stack([cand_p0, cand_scale]), axis=0, return_index=True, return_inverse=True)
    p0w, scalew = cand_p0[first], cand_scale[first]
    states, noise = replay(ctrl, bound, p0w, scalew, semantics)
    k_all = np.concatenate([np.arange(steps + 1), np.arange(steps + 1)])
    deviation = float(np.max(np.abs(states[inverse.reshape(-1), k_all, 0] - search_pos)))
    initial_states = np.column_stack([p0w, np.zeros_like(p0w)])
    # Keep only witnesses that pass the strict replay check (a failure would mean a position within
    # an ulp of a region edge); lo/hi are recomputed from the passing ones.
    real = np.ones(p0w.size, dtype=bool)
    checked = np.zeros(p0w.size, dtype=bool)
    while True:
        if not real.any():
            raise RuntimeError("lower bound: no replayed witness passed the replay check (a bug: please report)")
        pos = np.where(real[:, None], states[:, :, 0], np.nan)
        low_index, high_index = np.nanargmin(pos, axis=0), np.nanargmax(pos, axis=0)
        todo = [i for i in np.unique(np.concatenate([low_index, high_index])) if not checked[i]]
        if not todo:
            break
        for i in todo:
            checked[i] = True
            real[i] = check_witness(ctrl, bound, Witness(initial_states[i], noise[i], states[i]), semantics) is None
    keep, remap = np.unique(np.concatenate([low_index, high_index]), return_inverse=True)
    states, noise, initial_states = states[keep], noise[keep], initial_states[keep]
    low_index, high_index = remap[: steps + 1], remap[steps + 1 :]
    lo = states[low_index, np.arange(steps + 1), 0]
    hi = states[high_index, np.arange(steps + 1), 0]
    ok = bool(np.all(lo <= hi))
    width = hi - lo
    settings = {
        "initial": [lo0, hi0],
        "subsets": subsets,
        "horizon": steps,
        "seed": seed,
        "budget": budget,
        "random_patterns": random_patterns,
        "controller": {"source": ctrl.source, "sha256": ctrl.sha256},
        "threads": threads,
        "witnesses_failing_replay": int((~real).sum()),
    }
    return LowerBound(
        lo=lo,
        hi=hi,
        max_set_size=float(width.max()),
        argmax_step=int(width.argmax()),
        initial=initial_states,
        noise=noise,
        states=states,
        low_index=low_index,
        high_index=high_index,
        replayed_ok=ok,
        max_replay_deviation=deviation,
        semantics=semantics,
        bound=bound,
        settings=settings,
        stages=stages,
        time_s=time.perf_counter() - t_start,
    )
