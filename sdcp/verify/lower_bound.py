"""Mountain Car's adversarial lower bound: real closed-loop trajectories that show how large the true reachable set is at least.

What: `lower_bound(controller, bounds, initial, subsets, steps, ...)` searches initial states in
[LO, HI] x {0} and perception-noise sequences inside the bounds for the lowest and highest position
at every step, and returns the per-step hull of what it found (`lo`, `hi`), the witness trajectories
that reach each end, and `max_set_size = max_k (hi_k - lo_k)`.
How: Mountain Car is a System (models/mountain_car.system.json, or mountain_car_paper.system.json
for the "paper" semantics, with the given controller) and the search is the one of any System,
`sdcp.verify.adversarial.system_lower_bound` (patterns, then projected sign-gradient ascent through
the System's closed loop in torch, replayed in float64 by `System.simulate`), targeting the position,
its relative patterns following the sign of the velocity. On top, every reported witness is also
replayed with the independent world code (`check_witness`: `Controller.__call__` and
`sdcp.mountain_car.dynamics.step`, the bound's rule written out), failing ones dropped.
Inputs: a controller (Verisig YAML or ONNX path, or `sdcp.mountain_car.Controller`), a bound in BOUNDS.json
form (region or time kind, or a partition over position and/or velocity; dict or path; `load_bound`),
the initial interval, the number of initial subsets K, the horizon T, a seed, the step semantics
("simulator" or "paper"), a budget of gradient iterations.
Closed loop: at step k the perceived position is p_hat_k = p_k + n_k with |n_k| <= e(p_k, v_k), the
bound at the TRUE state (region: edges[i-1] < p <= edges[i], the first region also p = edges[0];
partition: lo < x <= hi on every axis, closed at the domain's floor; time: eta[k]); then
u_k = h(p_hat_k, v_k) and the plant step (a car at the goal stays there). States outside the
bound's edges or domain (possible only with the "paper" semantics, which has no walls) get noise 0.
Sound: lo_k >= true minimum and hi_k <= true maximum of p_k; the true max set size is >= `max_set_size`.
Source: DESIGN.md section 5 ("Tight"); PGD as in adversarial machine learning (Madry et al. 2018).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..conformal.bounds import Bounds
from ..data import MOUNTAIN_CAR_DOMAINS
from ..errors import InputError
from ..io import write_npz
from ..mountain_car import MAX_POS, MIN_POS, Controller
from ..mountain_car import dynamics
from .adversarial import search
from .adversarial.noise import eta_numpy

VARIABLES = ("position", "velocity")
SYSTEM_FILES = {"simulator": "mountain_car", "paper": "mountain_car_paper"}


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
        noise[:, k] = scale[:, k] * eta_numpy(bound, np.stack([p, v], axis=-1), k, VARIABLES)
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


def _as_controller(controller: Any) -> Controller:
    """A Controller, or one read from a path: Verisig YAML, or ONNX by the .onnx suffix."""
    if isinstance(controller, Controller):
        return controller
    if isinstance(controller, (str, os.PathLike)):
        from .onnx import load_any_controller

        return load_any_controller(controller)
    raise InputError(f"controller: expected a Verisig YAML / ONNX path or a Controller, got {type(controller).__name__}")


def mountain_car_system(ctrl: Controller, semantics: str) -> Any:
    """Mountain Car as a System with this controller, for a step semantics."""
    from ..world.shipped import system_path
    from ..system import System

    return System.load(system_path(SYSTEM_FILES[dynamics.check_semantics(semantics)]), controller=ctrl)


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

    controller: Verisig YAML / ONNX path or Controller. bounds: BOUNDS.json dict or path (region, time or partition).
    initial: (LO, HI), the initial set [LO, HI] x {0}; subsets: K, the searched starts are the K+1
    subset edges and the K centres. steps: T. seed: for the random patterns. semantics: step order.
    budget: projected-gradient iterations (0 = sampled patterns only). random_patterns: random
    extreme sequences per start. progress: a progress bar over the units of work.
    threads: torch intra-op threads during the search (restored afterwards), in each unit.
    executor: where the units run (`sdcp.cluster`; None: one after the other here); the result is the same anywhere.
    Returns a LowerBound whose numbers all come from replayed trajectories.
    """
    from ..cluster import Local

    ctrl = _as_controller(controller)
    steps = search.check_int(steps, "steps", 1)
    subsets = search.check_int(subsets, "subsets", 1)
    seed = search.check_int(seed, "seed", 0)
    dynamics.check_semantics(semantics)
    bound = load_bound(bounds, steps)
    try:
        lo0, hi0 = (float(x) for x in initial)
    except (TypeError, ValueError):
        raise InputError(f"lower bound: 'initial' must be two numbers (LO, HI), got {initial!r}") from None
    if not (math.isfinite(lo0) and math.isfinite(hi0) and MIN_POS <= lo0 <= hi0 <= MAX_POS):
        raise InputError(f"lower bound: 'initial' [{lo0}, {hi0}] must be finite with {MIN_POS} <= LO <= HI <= {MAX_POS}")

    def world(w: search.Witness) -> str | None:
        return check_witness(ctrl, bound, Witness(w.initial, w.noise[:, 0], w.states), semantics)

    r = search.system_lower_bound(
        mountain_car_system(ctrl, semantics), bound, {"position": (lo0, hi0), "velocity": (0.0, 0.0)}, steps,
        subsets={"position": subsets}, targets=("position",), relative=("velocity",), seed=seed, budget=budget,
        random_patterns=random_patterns, threads=threads, executor=executor or Local(progress=bool(progress)), check=world)
    # The position's witnesses only (the search also reports the velocity's extremes).
    keep, remap = np.unique(np.concatenate([r.low_index[:, 0], r.high_index[:, 0]]), return_inverse=True)
    lo, hi = r.lo[:, 0], r.hi[:, 0]
    width = hi - lo
    settings = {"initial": [lo0, hi0], "subsets": subsets, "horizon": steps, "seed": seed, "budget": r.settings["budget"],
                "random_patterns": r.settings["random_patterns"], "controller": r.settings["controller"],
                "threads": r.settings["threads"], "witnesses_failing_replay": r.settings["witnesses_failing_replay"]}
    return LowerBound(
        lo=lo, hi=hi, max_set_size=float(width.max()), argmax_step=int(width.argmax()), initial=r.initial[keep],
        noise=r.noise[keep, :, 0], states=r.states[keep], low_index=remap[: steps + 1], high_index=remap[steps + 1:],
        replayed_ok=r.replayed_ok, max_replay_deviation=r.max_replay_deviation, semantics=semantics, bound=bound,
        settings=settings, stages=r.stages, time_s=r.time_s)
