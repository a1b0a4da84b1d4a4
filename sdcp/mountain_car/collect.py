"""Trajectory collection: the closed loop with image perception, all cars in lockstep (the loop:
sdcp.world.collect.lockstep).

What: `collect(n, ...) -> TrajectorySet`. Each step, for every car still running:
  render s(p) (and s(p -+ d) for blur) -> perturb -> CNN -> p_hat; u = h(p_hat, v) with the TRUE
  velocity; (p, v) <- step(p, v, u). A car stops at the goal (p >= 0.45): its trajectory ends
  there (lengths = steps taken) and the estimate of that final state is recorded too.
Inputs: n cars with p0 ~ U(initial) (seeded), v0 = 0; blur d, optional motion blur K (each car's
  shift grows with its speed, d_t = d + K |v_t|: the car moves during the exposure), optional
  contrast alpha; controller
  and CNN files (defaults: the shipped models, see sdcp.world.shipped); step semantics ("simulator" or "paper").
Output: sdcp.data.TrajectorySet with meta: seed, blur, motion_blur, contrast, resolution, initial, steps,
  semantics, controller/perception paths and sha256 hashes, sdcp version, seconds.
Soundness of the data: the stored controls are exactly the controller applied to the stored
  (estimate, velocity) and the states follow `step` exactly (tests check both on collected files).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..cluster import Local, RayCluster
from ..data import TrajectorySet
from ..errors import InputError
from ..world import shipped
from ..world.collect import controller_arg, lockstep, torch_threads
from ..world.controller import Controller
from .dynamics import MAX_POS, MIN_POS, check_semantics, reached_goal, step
from .perception import DEFAULT_RESOLUTION, PerceptionCNN, blur_input, default_perception_path, load_perception


def default_controller_path() -> Path:
    """The project's own controller, shipped in models/ (2 -> 16 sigmoid -> 16 sigmoid -> 1 tanh)."""
    return shipped.controller_path("mountain_car")


def _resolve_perception(perception, resolution) -> tuple[PerceptionCNN, str]:
    if isinstance(perception, PerceptionCNN):
        cnn, path = perception, perception.source
    else:
        path = perception if perception is not None else default_perception_path(tuple(resolution) if resolution else None)
        if perception is None and not Path(path).exists():
            h, w = resolution or DEFAULT_RESOLUTION
            raise InputError(f"no shipped perception CNN for {h} x {w} ({path}); train one with `sdcp train-perception --resolution {h} {w}` and pass --perception PATH")
        cnn = load_perception(path)
    if resolution is not None and (cnn.arch.height, cnn.arch.width) != tuple(resolution):
        raise InputError(f"resolution {tuple(resolution)} does not match the perception CNN's {(cnn.arch.height, cnn.arch.width)} ({path})")
    return cnn, str(path)


def check_initial(initial: tuple[float, float]) -> tuple[float, float]:
    """The initial position interval as floats; it must lie in the position domain with LO <= HI."""
    lo, hi = (float(v) for v in initial)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InputError(f"initial position interval must be finite, got [{lo}, {hi}]")
    if lo > hi:
        raise InputError(f"initial position interval [{lo}, {hi}] is empty (need LO <= HI)")
    if not MIN_POS <= lo <= hi <= MAX_POS:
        raise InputError(f"initial position interval [{lo}, {hi}] must lie in the position domain [{MIN_POS}, {MAX_POS}]")
    return lo, hi


# Trajectories per unit of work: fixed (not per worker) so the cars that share a CNN batch, and
# so every bit of the output, are the same for any number of workers, here or on a cluster.
BLOCK = 1024


def collect(
    n: int,
    blur: float = 0.005,
    motion_blur: float = 0.0,
    initial: tuple[float, float] = (-0.55, -0.45),
    steps: int = 90,
    seed: int = 0,
    controller: Controller | str | Path | None = None,
    perception: PerceptionCNN | str | Path | None = None,
    resolution: tuple[int, int] | None = None,
    contrast: float | None = None,
    semantics: str = "simulator",
    batch: int = 1024,
    progress: bool = True,
    threads: int | None = 1,
    executor: Local | RayCluster | None = None,
) -> TrajectorySet:
    """Simulate `n` closed-loop trajectories of at most `steps` steps; see the module docstring.

    The initial positions are drawn once from `seed`; the cars then run in blocks of BLOCK, one
    unit of work each (on `executor`'s workers when given, a GPU there when one exists).
    `threads`: torch threads for the CNN while collecting (restored afterwards; None leaves torch's
    setting). 1 is the default because extra threads only spin on a shared 2-core machine."""
    if int(n) != n or n < 1:
        raise InputError(f"n must be a positive integer, got {n}")
    lo, hi = check_initial(initial)
    t0 = time.perf_counter()
    p0 = np.random.default_rng(seed).uniform(lo, hi, int(n))
    ex = executor or Local(progress)
    device = "cuda" if ex.gpus else None  # a cluster's GPU: each task's CNN runs there
    here = isinstance(ex, Local) and ex.workers == 1  # in this process: each block's own progress bar
    items = [(p0[first:first + BLOCK], blur, motion_blur, steps, seed, controller, perception, resolution, contrast, semantics,
              batch, progress and here, threads, device) for first in range(0, int(n), BLOCK)]
    parts = ex.map(collect_block, items, desc="" if here else f"collect {n} trajectories", gpu=True)
    meta = {**parts[0].meta, "n": int(n), "initial": [lo, hi], "block": BLOCK, "seconds": round(time.perf_counter() - t0, 2)}
    return TrajectorySet(*(np.concatenate([getattr(t, a) for t in parts]) for a in ("states", "estimates", "controls", "lengths")), meta)


def collect_block(p0, blur, motion_blur, steps, seed, controller, perception, resolution, contrast, semantics, batch, progress,
                  threads, device=None) -> TrajectorySet:
    """One unit of work: the cars starting at positions `p0` (v0 = 0) in lockstep (the CNN on
    `device` when given)."""
    if device is not None:
        perception = _resolve_perception(perception, resolution)[0].to(device)
    with torch_threads(threads):
        return _collect(p0, blur, motion_blur, steps, seed, controller, perception, resolution, contrast, semantics, batch, progress)


def _collect(p0, blur, motion_blur, steps, seed, controller, perception, resolution, contrast, semantics, batch, progress) -> TrajectorySet:
    check_semantics(semantics)
    if int(steps) != steps or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps}")
    if not np.isfinite(blur) or blur < 0:
        raise InputError(f"blur must be finite and >= 0, got {blur}")
    if not np.isfinite(motion_blur) or motion_blur < 0:
        raise InputError(f"motion blur K must be finite and >= 0, got {motion_blur}")
    if contrast is not None and not np.isfinite(contrast):
        raise InputError(f"contrast must be finite, got {contrast}")
    t0 = time.perf_counter()
    ctrl, ctrl_path = controller_arg(controller, default_controller_path)
    if ctrl.shape[0] != 2:
        raise InputError(f"controller must map (position, velocity) to the force, it takes {ctrl.shape[0]} inputs")
    cnn, cnn_path = _resolve_perception(perception, resolution)
    h, w = cnn.arch.height, cnn.arch.width
    n, steps = len(p0), int(steps)

    def perceive(x):  # the blurred frames of the cars x = (p, v); delta = blur exactly when K = 0
        return cnn.predict(blur_input(x[:, 0], blur + motion_blur * np.abs(x[:, 1]), h, w, contrast), batch=batch)

    x0 = np.column_stack([np.array(p0, dtype=float), np.zeros(n)])  # v0 = 0
    states, estimates, controls, lengths = lockstep(
        x0, steps, perceive, control=lambda p_hat, x: ctrl(p_hat, x[:, 1]),  # the estimate and the TRUE velocity
        step=lambda x, u: np.column_stack(step(x[:, 0], x[:, 1], u, semantics)), done=lambda x: reached_goal(x[:, 0]),
        batch=batch, progress=progress, desc=f"collect {n} x {steps} steps at {h}x{w}")
    meta = {
        "what": "Mountain Car closed-loop trajectories with image perception",
        "n": n,
        "steps": steps,
        "seed": seed,
        "initial_velocity": 0.0,
        "blur": float(blur),
        "motion_blur": float(motion_blur),
        "contrast": None if contrast is None else float(contrast),
        "perception_map": "x = (0.5 x(p - d) + x(p) + 0.5 x(p + d)) / 2, x = 1 - L/255 of render(p)"
        + ("" if motion_blur == 0 else ", d = blur + motion_blur |v| (the velocity of that step)") + ("" if contrast is None else ", each frame contrasted first"),
        "resolution": [h, w],
        "semantics": semantics,
        "controller": {"path": ctrl_path, "sha256": ctrl.sha256, "shape": list(ctrl.shape)},
        "perception": {"path": cnn_path, "sha256": cnn.identity or cnn.sha256(), "architecture": {"k1": cnn.arch.k1, "k2": cnn.arch.k2, "pool": cnn.arch.pool, "stride": cnn.arch.stride}},
        "controller_input": "(estimate, true velocity)",
        "sdcp_version": __version__,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    return TrajectorySet(states, estimates, controls, lengths, meta)
