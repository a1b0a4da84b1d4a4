"""The adversarial lower bound of any closed loop (`sdcp.System`): real runs that reach far.

What:   `system_lower_bound(system, bounds, initial, steps, ...)` searches initial states in the box
        `initial` and noise sequences inside the bound at the visited state for the lowest and highest
        value of each target variable at every step, and returns the per-step hull of what it found
        (`lo`, `hi` (T+1, n)), the witness runs that reach each end, and `max_set_size(variable)`.
Search: (1) patterns from a grid of starts (the edges and centres of `subsets` equal parts per
        variable): the same sign every step, one sign switch at any step, both again relative to
        the sign of each variable in `relative` (e.g. with / against the velocity), and random
        extremes; (2) projected sign-gradient ascent (Madry et al. 2018) on the noise scales
        s_kq in [-1, 1] (noise s_kq e_q(x_k, k), the bound re-evaluated at each step's state) and
        the initial state, one run per target "lowest / highest x_k", from the best pattern for it.
        Through `closed_loop.TorchLoop` (autograd); where torch cannot follow the loop (a flow),
        the same patterns run through the float64 simulator and the gradient by central finite
        differences. Both stages run as units of work (`pattern_unit`, `gradient_unit`) through
        `sdcp.cluster`, merged in the units' order: the same result anywhere.
Sound:  every reported number is a state of a run replayed in float64 by `System.simulate` (the
        independent simulator), whose noise is checked against the bound at the REPLAYED state at
        every step and whose states match a one-run replay (`check_witness`); failing candidates are
        dropped. Where the bound says nothing the noise is 0 (admissible under any bound). So
        lo_k >= the true minimum and hi_k <= the true maximum, per variable.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ...errors import InputError
from .closed_loop import NotDifferentiable, TorchLoop
from .noise import eta_numpy

# Rows per batched roll-out: large enough to amortise torch's per-op cost, small enough for memory.
CHUNK_ROWS = 40_000


@dataclass(frozen=True)
class Witness:
    """One run: initial state (n,), noise (T, m) added to the perceived quantities, states (T+1, n)."""

    initial: np.ndarray
    noise: np.ndarray
    states: np.ndarray


@dataclass(frozen=True)
class SystemLowerBound:
    """Per-step hull [lo, hi] (T+1, n) of replayed runs: an under-approximation of the reach set.

    Witnesses compactly: `initial` (W, n), `noise` (W, T, m), `states` (W, T+1, n); `low_index[k, i]` /
    `high_index[k, i]` name the witness that reaches lo / hi of variable i at step k."""

    variables: tuple[str, ...]
    targets: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    initial: np.ndarray
    noise: np.ndarray
    states: np.ndarray
    low_index: np.ndarray
    high_index: np.ndarray
    replayed_ok: bool  # every reported witness passed `check_witness` and lo <= hi
    max_replay_deviation: float  # max |x_search - x_replay| over the candidates (torch search vs float64 replay)
    stages: dict[str, float] = field(default_factory=dict)  # max set size of the first target after each stage
    settings: dict[str, Any] = field(default_factory=dict)
    time_s: float = 0.0

    @property
    def steps(self) -> int:
        return int(self.lo.shape[0] - 1)

    def max_set_size(self, variable: str | None = None) -> float:
        i = self.variables.index(variable or self.targets[0])
        return float(np.max(self.hi[:, i] - self.lo[:, i]))

    @property
    def runs(self) -> int:
        """Runs searched (patterns, samples, gradient iterations)."""
        return int(self.settings.get("runs", 0))

    def witness(self, i: int) -> Witness:
        return Witness(self.initial[i], self.noise[i], self.states[i])

    def to_json(self, witnesses: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "method": "adversarial lower bound (patterns + projected sign-gradient search), replayed in float64",
            "variables": list(self.variables), "targets": list(self.targets), **self.settings,
            "max_set_size": {v: self.max_set_size(v) for v in self.targets},
            "replayed_ok": bool(self.replayed_ok), "max_replay_deviation": float(self.max_replay_deviation),
            "stages": {k: float(v) for k, v in self.stages.items()}, "time_s": float(self.time_s),
            "steps": [{"k": k, "lower": {v: [float(self.lo[k, i]), float(self.hi[k, i])] for i, v in enumerate(self.variables)}}
                      for k in range(self.steps + 1)],
        }
        if witnesses:
            out["witnesses"] = [{"initial": self.initial[i].tolist(), "noise": self.noise[i].tolist(), "states": self.states[i].tolist()}
                                for i in range(self.initial.shape[0])]
        return out


# ---------------------------------------------------------------------------------------------
# The model a unit of work needs
# ---------------------------------------------------------------------------------------------


class Model:
    """System, per-quantity bounds, target variable indices; the compiled torch loop is built where
    the unit runs (it holds closures: only the System's fields travel to a worker)."""

    def __init__(self, system: Any, bounds: Sequence[Any], targets: Sequence[int]):
        self.system, self.bounds, self.targets = system, list(bounds), list(targets)
        self._loop: TorchLoop | None | str = None

    def __getstate__(self) -> dict[str, Any]:
        fields = {f.name: getattr(self.system, f.name) for f in dataclasses.fields(self.system)}
        return {"system_type": type(self.system), "fields": fields, "bounds": self.bounds, "targets": self.targets}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["system_type"](**state["fields"]), state["bounds"], state["targets"])

    @property
    def loop(self) -> TorchLoop | None:
        """The torch loop, or None where torch cannot follow the system (`why_numpy` says why)."""
        if self._loop is None:
            try:
                self._loop = TorchLoop(self.system, self.bounds)
            except NotDifferentiable as e:
                self._loop = str(e)
        return self._loop if isinstance(self._loop, TorchLoop) else None

    @property
    def why_numpy(self) -> str:
        return "" if self.loop is not None else str(self._loop)

    def noise(self, x: np.ndarray, k: int, scale: np.ndarray) -> np.ndarray:
        """Noise (N, m) at states x (N, n) and step k for scales (N, m): s times the bound there (0 where none)."""
        v = self.system.variables
        cols = [q if b.kind == "partition" and b.eta.shape[1] > 1 else 0 for q, b in enumerate(self.bounds)]
        e = np.stack([eta_numpy(b, x, k, v, c) for b, c in zip(self.bounds, cols)], axis=1) if self.bounds else np.zeros((x.shape[0], 0))
        return scale * e

    def roll(self, x0: np.ndarray, scale: np.ndarray, relative: np.ndarray | None, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Batched roll-out (no gradient): states (B, T+1, n), applied scales (B, T, m); torch or float64."""
        loop = self.loop
        if loop is not None:
            import torch

            with torch.no_grad():
                rel = None if relative is None else torch.from_numpy(relative)
                states, applied = loop.run(torch.from_numpy(x0), torch.from_numpy(scale), rel, steps)
            return states.numpy(), applied.numpy()
        return self.simulate(x0, scale, relative, steps)

    def simulate(self, x0: np.ndarray, scale: np.ndarray, relative: np.ndarray | None, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The same roll-out by the float64 simulator (`System.simulate`)."""
        applied = np.array(scale, dtype=np.float64, copy=True)
        rows = np.arange(x0.shape[0])

        def noise(x: np.ndarray, k: int) -> np.ndarray:
            if k >= steps:
                return np.zeros((x.shape[0], scale.shape[2]))
            if relative is not None:
                sign = np.where(x[rows, np.clip(relative, 0, None)] < 0, -1.0, 1.0)[:, None]
                applied[:, k] = np.where((relative >= 0)[:, None], scale[:, k] * sign, scale[:, k])
            return self.noise(x, k, applied[:, k])

        sim = self.system.simulate(np.asarray(x0, dtype=np.float64), steps, noise=noise)
        return sim.states, applied


# ---------------------------------------------------------------------------------------------
# Search
# ---------------------------------------------------------------------------------------------


class Best:
    """Running per-step extremes of each target variable over searched runs, with (x0, scale) of each."""

    def __init__(self, targets: Sequence[int], steps: int, n: int, m: int):
        j = len(targets)
        self.targets = list(targets)
        self.hi = np.full((j, steps + 1), -np.inf)
        self.lo = np.full((j, steps + 1), np.inf)
        self.hi_x0 = np.zeros((j, steps + 1, n))
        self.lo_x0 = np.zeros((j, steps + 1, n))
        self.hi_scale = np.zeros((j, steps + 1, steps, m))
        self.lo_scale = np.zeros((j, steps + 1, steps, m))
        self.runs = 0  # runs searched

    def update(self, x0: np.ndarray, states: np.ndarray, applied: np.ndarray) -> None:
        self.runs += states.shape[0]
        for j, var in enumerate(self.targets):
            values = states[:, :, var]
            for name, pick, better in (("hi", np.argmax, np.greater), ("lo", np.argmin, np.less)):
                rows = pick(values, axis=0)  # a NaN (a failed integration) is picked and never better: no update
                vals = values[rows, np.arange(values.shape[1])]
                improved = np.flatnonzero(better(vals, getattr(self, name)[j]))
                getattr(self, name)[j, improved] = vals[improved]
                getattr(self, name + "_x0")[j, improved] = x0[rows[improved]]
                getattr(self, name + "_scale")[j, improved] = applied[rows[improved]]

    def merge(self, other: "Best") -> None:
        """Take `other`'s extremes where strictly better: merging units in their order is one search over all."""
        self.runs += other.runs
        for name, better in (("hi", np.greater), ("lo", np.less)):
            improved = better(getattr(other, name), getattr(self, name))
            for part in ("", "_x0", "_scale"):
                getattr(self, name + part)[improved] = getattr(other, name + part)[improved]

    @property
    def max_set_size(self) -> float:
        return float(np.max(self.hi[0] - self.lo[0]))


def switch_patterns(steps: int, m: int, relative: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Scale patterns (P, T, m) and the variable each is relative to (P,), -1 for none.

    One sign switch at step j (j = 0..T; j = 0 and j = T are the constant signs), both signs, in every
    quantity alike; once absolute and once relative to the sign of each variable in `relative`."""
    j = np.arange(steps + 1)[:, None]
    switch = np.where(np.arange(steps)[None, :] < j, 1.0, -1.0)
    switch = np.concatenate([switch, -switch])
    refs = [-1, *relative]
    scales = np.concatenate([switch] * len(refs))[:, :, None] * np.ones(m)
    return scales, np.repeat(np.array(refs, dtype=np.int64), switch.shape[0])


def starts_per_chunk(steps: int, patterns: int, random_patterns: int) -> int:
    """Starts per batched roll-out of the pattern search (every pattern of a start in one batch)."""
    return max(1, CHUNK_ROWS // (patterns + random_patterns))


def pattern_unit(model: Model, starts: np.ndarray, steps: int, relative: Sequence[int], random_patterns: int,
                 seed: int, index: int, threads: int) -> Best:
    """One unit: every pattern from `starts` (S, n), block `index` (its random patterns seeded from (seed, index))."""
    n, m = starts.shape[1], len(model.bounds)
    rng = np.random.default_rng([seed, index])
    best = Best(model.targets, steps, n, m)
    scales, rel = switch_patterns(steps, m, relative)
    size = starts_per_chunk(steps, scales.shape[0], random_patterns)
    with torch_threads(threads):
        for c in range(0, starts.shape[0], size):
            s0 = starts[c:c + size]
            rand = rng.choice([-1.0, 1.0], size=(s0.shape[0] * random_patterns, steps, m))
            sc = np.concatenate([np.tile(scales, (s0.shape[0], 1, 1)), rand])
            r = np.concatenate([np.tile(rel, s0.shape[0]), np.full(rand.shape[0], -1, dtype=np.int64)])
            x0 = np.concatenate([np.repeat(s0, scales.shape[0], axis=0), np.repeat(s0, random_patterns, axis=0)])
            states, applied = model.roll(x0, sc, r, steps)
            best.update(x0, states, applied)
    return best


def sample_unit(model: Model, box: np.ndarray, steps: int, samples: int, seed: int) -> Best:
    """One unit: random runs by the float64 simulator - the box's corners under each constant-sign
    noise, then `samples` uniform starts under `sdcp.system.noise_patterns` (extremes, uniform, one
    sign, one switch), drawn from `seed` (the draws of a sampled lower bound, which this one contains)."""
    from ...system import noise_patterns

    rng = np.random.default_rng(seed)
    n, m = box.shape[0], len(model.bounds)
    corners = np.array(np.meshgrid(*box, indexing="ij")).reshape(n, -1).T  # (2^n, n)
    signs = np.array(np.meshgrid(*([[-1.0, 1.0]] * m), indexing="ij")).reshape(m, -1).T  # (2^m, m)
    x_corner = np.repeat(corners, len(signs), axis=0)
    s_corner = np.broadcast_to(np.tile(signs, (len(corners), 1))[:, None, :], (len(x_corner), steps + 1, m))
    x0 = np.concatenate([x_corner, box[:, 0] + (box[:, 1] - box[:, 0]) * rng.uniform(size=(samples, n))])
    scale = np.concatenate([s_corner, noise_patterns(samples, steps + 1, m, rng)])[:, :steps]
    best = Best(model.targets, steps, n, m)
    states, applied = model.simulate(x0, scale, None, steps)
    best.update(x0, states, applied)
    return best


def _rows(best: Best) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The gradient search's rows, from the best pattern of each target: every target variable's
    highest x_k (k = 1..T), then its lowest: (variable, step, direction, x0, scale)."""
    j, ks = len(best.targets), np.arange(1, best.hi.shape[1])
    var = np.concatenate([np.repeat(best.targets, ks.size)] * 2)
    step = np.tile(ks, 2 * j)
    direction = np.concatenate([np.ones(j * ks.size), -np.ones(j * ks.size)])
    x0 = np.concatenate([best.hi_x0[:, ks].reshape(-1, best.hi_x0.shape[2]), best.lo_x0[:, ks].reshape(-1, best.lo_x0.shape[2])])
    scale = np.concatenate([best.hi_scale[:, ks].reshape(-1, *best.hi_scale.shape[2:]), best.lo_scale[:, ks].reshape(-1, *best.lo_scale.shape[2:])])
    return var, step, direction, x0, scale


def gradient_unit(model: Model, box: np.ndarray, steps: int, iterations: int, start: Best, threads: int) -> Best:
    """One unit: projected sign-gradient ascent for every target from the pattern search's extremes `start`.
    Sign steps shrink linearly: large ones leave a local vertex, small ones refine."""
    best = copy.deepcopy(start)
    best.runs = 0  # this unit's own runs (merged into `start`'s count)
    if iterations <= 0 or steps < 1:
        return best
    var, step, direction, x0, scale = _rows(best)
    lo0, width = box[:, 0], box[:, 1] - box[:, 0]
    with torch_threads(threads):
        if model.loop is not None:
            _torch_ascent(model, var, step, direction, x0, scale, lo0, width, steps, iterations, best)
        else:
            _fd_ascent(model, var, step, direction, x0, scale, lo0, width, steps, iterations, best)
    return best


def _torch_ascent(model: Model, var: np.ndarray, step: np.ndarray, direction: np.ndarray, x0: np.ndarray, scale: np.ndarray,
                  lo0: np.ndarray, width: np.ndarray, steps: int, iterations: int, best: Best) -> None:
    import torch

    loop, rows = model.loop, torch.arange(var.size)
    t_var, t_step, t_dir = torch.from_numpy(var), torch.from_numpy(step), torch.from_numpy(direction)
    x0, scale = torch.from_numpy(x0), torch.from_numpy(scale)
    t_lo, t_width = torch.from_numpy(lo0), torch.from_numpy(width)
    for it in range(iterations + 1):
        scale.requires_grad_(True)
        x0.requires_grad_(True)
        states, _ = loop.run(x0, scale, None, steps)
        best.update(x0.detach().numpy(), states.detach().numpy(), scale.detach().numpy())
        if it == iterations:
            break
        g_scale, g_x0 = torch.autograd.grad((t_dir * states[rows, t_step, t_var]).sum(), [scale, x0])
        lr = 0.5 * (1.0 - it / iterations) + 0.02
        with torch.no_grad():
            scale = torch.clamp(scale + lr * torch.sign(g_scale), -1.0, 1.0)
            x0 = torch.clamp(x0 + lr * t_width * torch.sign(g_x0), t_lo, t_lo + t_width)


def _fd_ascent(model: Model, var: np.ndarray, step: np.ndarray, direction: np.ndarray, x0: np.ndarray, scale: np.ndarray,
               lo0: np.ndarray, width: np.ndarray, steps: int, iterations: int, best: Best, h: float = 1e-4) -> None:
    """The same ascent with central finite differences through the float64 simulator: one batch of
    2 (T m + n) perturbed runs per row and iteration (a flow's runs are costly: keep the budget small)."""
    r, n = x0.shape
    tm = scale.shape[1] * scale.shape[2]
    for it in range(iterations + 1):
        states, _ = model.simulate(x0, scale, None, steps)
        best.update(x0, states, scale)
        if it == iterations:
            break
        # coordinates: every scale entry, then every initial variable with width > 0 (scaled by it)
        d = np.concatenate([np.eye(tm).reshape(tm, *scale.shape[1:]) * h, np.zeros((n,) + scale.shape[1:])])
        dx = np.concatenate([np.zeros((tm, n)), np.eye(n) * h * np.where(width > 0, width, 0.0)])
        sc = np.concatenate([np.clip(scale[:, None] + s * d[None], -1, 1).reshape(-1, *scale.shape[1:]) for s in (1, -1)])
        xs = np.concatenate([np.clip(x0[:, None] + s * dx[None], lo0, lo0 + width).reshape(-1, n) for s in (1, -1)])
        sim, _ = model.simulate(xs, sc, None, steps)
        value = sim[np.arange(sim.shape[0]), np.tile(np.repeat(step, tm + n), 2), np.tile(np.repeat(var, tm + n), 2)]
        plus, minus = value.reshape(2, r, tm + n)
        g = direction[:, None] * np.nan_to_num(plus - minus)
        lr = 0.5 * (1.0 - it / iterations) + 0.02
        scale = np.clip(scale + lr * np.sign(g[:, :tm]).reshape(scale.shape), -1.0, 1.0)
        x0 = np.clip(x0 + lr * width * np.sign(g[:, tm:]), lo0, lo0 + width)


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run with n torch intra-op threads, then restore: each step's ops are small, and on a shared
    machine torch's spinning worker threads made a 2-thread run 10x slower than 1 thread (measured)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---------------------------------------------------------------------------------------------
# Replay and the whole search
# ---------------------------------------------------------------------------------------------


def check_witness(model: Model, box: np.ndarray, w: Witness, atol: float = 1e-12) -> str | None:
    """None if the witness is a real run: its initial state in the box, its noise within the bound at
    the replayed state of every step (0 where the bound says nothing), and a one-run float64 replay
    equal to the stored states to `atol` (a batched replay may differ from it in the last bit)."""
    if not np.all((box[:, 0] <= w.initial) & (w.initial <= box[:, 1])):
        return f"initial state {w.initial.tolist()} is outside the initial box"
    steps, m = w.noise.shape
    sim = model.system.simulate(w.initial[None], steps, noise=np.concatenate([w.noise, np.zeros((1, m))])[None])
    for k in range(steps):
        x = sim.states[0, k]
        e = model.noise(x[None], k, np.ones((1, m)))[0]
        if not np.all(np.abs(w.noise[k]) <= e):
            return f"step {k}: |noise| {np.abs(w.noise[k]).tolist()} exceeds the bound {e.tolist()} at {x.tolist()}"
    if not np.all(np.abs(sim.states[0] - w.states) <= atol):
        k = int(np.argmax(np.any(np.abs(sim.states[0] - w.states) > atol, axis=1)))
        return f"step {k}: replayed state {sim.states[0, k].tolist()} differs from the stored {w.states[k].tolist()}"
    return None


def check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"lower bound: '{name}' must be an integer >= {minimum}, got {value!r}")
    return int(value)


def start_grid(box: np.ndarray, parts: Sequence[int]) -> np.ndarray:
    """The edges and centres of `parts[i]` equal parts of each variable's interval, every combination (S, n)."""
    axes = [np.unique(np.linspace(lo, hi, 2 * k + 1)) for (lo, hi), k in zip(box, parts)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, box.shape[0])


def system_lower_bound(
    system: Any,
    bounds: Any,
    initial: Mapping[str, Sequence[float]],
    steps: int,
    *,
    subsets: int | Mapping[str, int] = 1,
    targets: Sequence[str] | None = None,
    relative: Sequence[str] | None = None,
    seed: int = 0,
    budget: int = 100,
    random_patterns: int = 32,
    samples: int = 0,
    threads: int = 1,
    executor: Any = None,
    check: Callable[[Witness], str | None] | None = None,
) -> SystemLowerBound:
    """Search real runs for the lowest / highest value of each target at every step (module docstring).

    bounds: as for `System.problem` (one BOUNDS.json dict / Bounds, or one per perceived quantity).
    initial: {variable: [lo, hi]} for every state variable. subsets: the starts' grid, equal parts
    of the first variable (an int) or {variable: K} (others 1). targets: the variables searched
    (default all). relative: variables whose sign the relative patterns follow (default all).
    budget: gradient iterations (0: patterns only). random_patterns: random extremes per start.
    samples: random runs besides (`sample_unit`; 0: none), seeded by `seed`.
    threads: torch threads in each unit. executor: `sdcp.cluster` (None: here, one after the other).
    check: an extra test of each reported witness (None or the reason it fails; a world's own code).
    """
    from ...cluster import Local

    t_start = time.perf_counter()
    steps = check_int(steps, "steps", 1)
    budget = check_int(budget, "budget", 0)
    random_patterns = check_int(random_patterns, "random_patterns", 0)
    samples = check_int(samples, "samples", 0)
    threads = check_int(threads, "threads", 1)
    seed = check_int(seed, "seed", 0)
    per_quantity = system._bounds_per_quantity(bounds)  # the System's one reading of bounds
    box = system.initial_box(initial) if hasattr(system, "initial_box") else system._initial_box(initial)
    names = tuple(system.variables)
    split = {names[0]: subsets} if isinstance(subsets, int) else dict(subsets)
    parts = [1] * len(names)
    for v, k in split.items():
        parts[system.index(v)] = check_int(k, f"subsets of {v}", 1)
    target_names = tuple(targets) if targets is not None else names
    relative_names = tuple(relative) if relative is not None else names
    model = Model(system, per_quantity, [system.index(v) for v in target_names])
    rel = [system.index(v) for v in relative_names]
    n, m = len(names), len(per_quantity)

    starts = start_grid(box, parts)
    ex = executor or Local(progress=False)
    shared = ex.put(model)
    size = starts_per_chunk(steps, 2 * (steps + 1) * (1 + len(rel)), random_patterns)
    best = Best(model.targets, steps, n, m)
    for part in ex.map(pattern_unit, [(shared, starts[first:first + size], steps, rel, random_patterns, seed, i, threads)
                                      for i, first in enumerate(range(0, starts.shape[0], size))], desc="lower bound: patterns"):
        best.merge(part)
    if samples:
        best.merge(ex.map(sample_unit, [(shared, box, steps, samples, seed)], desc="lower bound: samples")[0])
    stages = {"patterns": best.max_set_size}
    if budget > 0:
        best.merge(ex.map(gradient_unit, [(shared, box, steps, budget, best, threads)], desc="lower bound: gradient")[0])
    stages["gradient"] = best.max_set_size

    # Replay every per-(target, step) best run (deduplicated) in float64; only replayed states are reported.
    cand_x0 = np.concatenate([best.lo_x0.reshape(-1, n), best.hi_x0.reshape(-1, n)])
    cand_scale = np.concatenate([best.lo_scale.reshape(-1, steps, m), best.hi_scale.reshape(-1, steps, m)])
    search = np.concatenate([best.lo.reshape(-1), best.hi.reshape(-1)])
    _, first, inverse = np.unique(np.column_stack([cand_x0, cand_scale.reshape(cand_x0.shape[0], -1)]), axis=0,
                                  return_index=True, return_inverse=True)
    x0w, scalew = cand_x0[first], cand_scale[first]
    sim = system.simulate(x0w, steps, noise=lambda x, k: model.noise(x, k, scalew[:, k]) if k < steps else np.zeros((x.shape[0], m)))
    states, noise = sim.states, sim.noise[:, :steps]
    j_all = np.repeat(model.targets, steps + 1)
    k_all = np.tile(np.arange(steps + 1), len(model.targets))
    replayed = states[inverse.reshape(-1), np.tile(k_all, 2), np.tile(j_all, 2)]
    finite = np.isfinite(search)
    deviation = float(np.max(np.abs(replayed[finite] - search[finite]))) if finite.any() else 0.0
    # Keep only witnesses that pass the replay check (a failure would mean a state within an ulp of a
    # region edge); lo/hi are recomputed from the passing ones.
    real = np.ones(x0w.shape[0], dtype=bool)
    checked = np.zeros(x0w.shape[0], dtype=bool)
    while True:
        if not real.any():
            raise RuntimeError("lower bound: no replayed witness passed the replay check (a bug: please report)")
        vals = np.where(real[:, None, None], states, np.nan)
        low, high = np.nanargmin(vals, axis=0), np.nanargmax(vals, axis=0)  # (T+1, n)
        todo = [i for i in np.unique(np.concatenate([low.ravel(), high.ravel()])) if not checked[i]]
        if not todo:
            break
        for i in todo:
            checked[i] = True
            w = Witness(x0w[i], noise[i], states[i])
            real[i] = check_witness(model, box, w) is None and (check is None or check(w) is None)
    keep, remap = np.unique(np.concatenate([low.ravel(), high.ravel()]), return_inverse=True)
    states, noise, x0w = states[keep], noise[keep], x0w[keep]
    low, high = remap[: low.size].reshape(low.shape), remap[low.size:].reshape(high.shape)
    cols = np.arange(n)[None, :]
    lo = states[low, np.arange(steps + 1)[:, None], cols]
    hi = states[high, np.arange(steps + 1)[:, None], cols]
    settings = {"initial": {v: [float(a), float(b)] for v, (a, b) in zip(names, box)}, "subsets": dict(zip(names, parts)),
                "horizon": steps, "seed": seed, "budget": budget, "random_patterns": random_patterns, "samples": samples,
                "runs": best.runs, "threads": threads,
                "relative": list(relative_names), "controller": {"source": system.controller.source, "sha256": system.controller.sha256},
                "closed_loop": "torch" if model.loop is not None else f"float64 simulator, finite differences ({model.why_numpy})",
                "witnesses_failing_replay": int((~real).sum())}
    return SystemLowerBound(
        variables=names, targets=target_names, lo=lo, hi=hi, initial=x0w, noise=noise, states=states, low_index=low,
        high_index=high, replayed_ok=bool(np.all(lo <= hi)), max_replay_deviation=deviation,
        stages=stages, settings=settings, time_s=time.perf_counter() - t_start)
