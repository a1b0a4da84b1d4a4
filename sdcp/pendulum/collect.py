"""The pendulum closed loop with image perception, all pendulums in lockstep, and `collect`.

What: `closed_loop(theta0, theta_dot0, steps, controller, cnn, exposure, samples)` -> states (N, T+1, 2),
  estimates (N, T+1), controls (N, T) (the loop: sdcp.world.collect.lockstep). Each step: render the motion-blurred frame of (theta, theta_dot)
  -> CNN -> theta_hat; u = h(theta_hat, theta_dot) (the TRUE angular velocity); gymnasium's step.
  `collect(n, ...)` draws the starts uniformly from a box over (theta, theta_dot) (seeded) and returns a
  TrajectorySet (sdcp.data) with meta variables [theta, theta_dot], measured y = theta, domains, the
  blur, resolution and the models' sha256 identities. No trajectory ends early (lengths = T).
Estimates are angles in (-pi, pi] (atan2); the error |theta_hat - theta| is the angular error while
  |theta| < pi, which the stabilising controller keeps (its property: |theta| <= THETA_MAX).
Soundness of the data: stored controls are exactly the controller on the stored (estimate, theta_dot),
  and the states follow `dynamics.step` exactly (tests check both).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..data import TrajectorySet
from ..errors import InputError
from ..world import shipped
from ..world.collect import controller_arg, lockstep, torch_threads
from ..world.controller import Controller
from .dynamics import DOMAINS, VARIABLES, step
from .perception import DEFAULT_SIZE, AngleCNN, default_perception_path, load_perception, motion_blur_input

INITIAL = ((-0.2, 0.2), (-0.3, 0.3))  # the initial set: theta, theta_dot boxes (well inside |theta| < asin(0.4))
EXPOSURE = 0.05  # seconds: the shutter is open for one control period
BLUR_SAMPLES = 5


def default_controller_path() -> Path:
    return shipped.controller_path("pendulum")


def check_initial(initial) -> tuple[tuple[float, float], tuple[float, float]]:
    """The initial box ((theta lo, hi), (theta_dot lo, hi)): finite, LO <= HI, inside the domains."""
    box = tuple((float(lo), float(hi)) for lo, hi in initial)
    for name, (lo, hi) in zip(VARIABLES, box):
        d_lo, d_hi = DOMAINS[name]
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InputError(f"initial {name} interval must be finite, got [{lo}, {hi}]")
        if lo > hi:
            raise InputError(f"initial {name} interval [{lo}, {hi}] is empty (need LO <= HI)")
        if not d_lo <= lo <= hi <= d_hi:
            raise InputError(f"initial {name} interval [{lo}, {hi}] must lie in its domain [{d_lo:.6g}, {d_hi:.6g}]")
    return box


def closed_loop(theta0, theta_dot0, steps: int, controller: Controller, cnn: AngleCNN, exposure: float = EXPOSURE,
                samples: int = BLUR_SAMPLES, batch: int = 4096, progress: bool = False):
    """Simulate from every start for `steps` steps; see the module docstring."""
    x0 = np.column_stack([np.asarray(theta0, dtype=np.float64), np.broadcast_to(np.asarray(theta_dot0, dtype=np.float64), np.shape(theta0))])
    size = cnn.arch.height
    states, estimates, controls, _ = lockstep(
        x0, steps, lambda x: cnn.predict(motion_blur_input(x[:, 0], x[:, 1], exposure, size, samples)),
        control=lambda theta_hat, x: controller(theta_hat, x[:, 1]),  # the estimate and the TRUE theta_dot
        step=lambda x, u: np.column_stack(step(x[:, 0], x[:, 1], u)), batch=batch, progress=progress,
        desc=f"pendulum closed loop {x0.shape[0]} x {steps} steps at {size}x{size}")
    return states, estimates, controls


def resolve_models(controller, perception, resolution: int | None) -> tuple[Controller, str, AngleCNN, str]:
    """Load the controller and CNN (defaults: the shipped pendulum models) and check the resolution."""
    ctrl, ctrl_path = controller_arg(controller, default_controller_path)
    if isinstance(perception, AngleCNN):
        cnn = perception
    else:
        path = perception if perception is not None else default_perception_path(resolution)
        if perception is None and not Path(path).exists():
            s = resolution or DEFAULT_SIZE
            raise InputError(f"no shipped pendulum CNN for {s} x {s} ({path}); train one with `sdcp train-perception --system pendulum --resolution {s} {s}` and pass --perception PATH")
        cnn = load_perception(path)
    if resolution is not None and (cnn.arch.height, cnn.arch.width) != (resolution, resolution):
        raise InputError(f"resolution {resolution} does not match the pendulum CNN's {cnn.arch.height} x {cnn.arch.width} ({cnn.source})")
    return ctrl, ctrl_path, cnn, cnn.source


def collect(n: int, steps: int = 100, initial=INITIAL, seed: int = 0, exposure: float = EXPOSURE, samples: int = BLUR_SAMPLES,
            controller: Controller | str | Path | None = None, perception: AngleCNN | str | Path | None = None,
            resolution: int | None = None, progress: bool = True, threads: int | None = 1) -> TrajectorySet:
    """`n` closed-loop trajectories of `steps` steps from uniform starts in `initial`; see the module docstring."""
    if int(n) != n or n < 1:
        raise InputError(f"n must be a positive integer, got {n}")
    if int(steps) != steps or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps}")
    box = check_initial(initial)
    if not np.isfinite(exposure) or exposure < 0:
        raise InputError(f"exposure must be finite and >= 0, got {exposure}")
    t0 = time.perf_counter()
    ctrl, ctrl_path, cnn, cnn_path = resolve_models(controller, perception, resolution)
    rng = np.random.default_rng(seed)
    th0, thdot0 = rng.uniform(*box[0], int(n)), rng.uniform(*box[1], int(n))
    with torch_threads(threads):
        states, estimates, controls = closed_loop(th0, thdot0, int(steps), ctrl, cnn, exposure, samples, progress=progress)
    size = cnn.arch.height
    meta = {
        "what": "pendulum (gymnasium Pendulum-v1) closed-loop trajectories with image perception",
        "system": "pendulum",
        "variables": list(VARIABLES),
        "measured": [{"name": "y", "expr": "theta"}],
        "domains": {k: [float(lo), float(hi)] for k, (lo, hi) in DOMAINS.items()},
        "n": int(n),
        "steps": int(steps),
        "seed": seed,
        "initial": {"theta": list(box[0]), "theta_dot": list(box[1])},
        "blur": {"exposure": float(exposure), "samples": int(samples)},
        "perception_map": "x = mean_k x(theta - theta_dot * exposure * k / (K - 1)), k = 0..K-1, x = 1 - L/255 of render(theta)",
        "resolution": [size, size],
        "semantics": "gymnasium Pendulum-v1 (clip u to [-2, 2]; thdot += (15 sin th + 3 u) 0.05; clip thdot to [-8, 8]; th += thdot 0.05)",
        "controller": {"path": ctrl_path, "sha256": ctrl.sha256, "shape": list(ctrl.shape)},
        "perception": {"path": cnn_path, "sha256": cnn.identity or cnn.sha256()},
        "controller_input": "(estimate, true theta_dot)",
        "sdcp_version": __version__,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    return TrajectorySet(states, estimates, controls, np.full(int(n), int(steps), dtype=np.int64), meta)
