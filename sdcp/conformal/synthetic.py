"""Synthetic heteroskedastic trajectory sets (for tests, benchmarks and validity simulations).

Mountain-car dynamics in the simulator's order (DESIGN.md 3), with a stronger engine (`power`
0.0025 instead of 0.0015, so that many runs reach the goal within 90 steps) under a noisy energy-pumping
controller (push along the velocity), from p0 ~ U[-0.55, -0.45], v0 = 0; a trajectory ends when
p >= 0.45 or after T steps. Perception error e_t = sigma(p_t, t) z_t with z an AR(1) Gaussian
(correlation `rho`), sigma large near p = -0.9 and beyond p = 0.2 and a little larger early on:
heteroskedastic over the state and over time, like the paper's blurred data. With `motion_blur`
> 0 the error also grows with the velocity (sigma += motion_blur when v > 0.02), so that the best
partition needs boxes over position and velocity.
"""

from __future__ import annotations

import numpy as np

from ..data import TrajectorySet


def noise_scale(p: np.ndarray, t: np.ndarray, v: np.ndarray | None = None, motion_blur: float = 0.0) -> np.ndarray:
    moving = motion_blur * (v > 0.02) if v is not None else 0.0
    return (0.004 + 0.03 * np.exp(-(((p + 0.9) / 0.12) ** 2)) + 0.012 * (p > 0.2) + moving) * (1.0 + 0.5 * np.exp(-t / 15.0))


def make_trajectories(n: int, horizon: int = 90, seed: int = 0, rho: float = 0.7, power: float = 0.0025,
                      motion_blur: float = 0.0) -> TrajectorySet:
    """N trajectories of at most `horizon` steps, seeded."""
    rng = np.random.default_rng(seed)
    states = np.full((n, horizon + 1, 2), np.nan)
    estimates = np.full((n, horizon + 1), np.nan)
    controls = np.full((n, horizon), np.nan)
    p = rng.uniform(-0.55, -0.45, n)
    v = np.zeros(n)
    z = rng.normal(size=n)
    gain = rng.uniform(0.7, 1.0, n)
    alive = np.ones(n, dtype=bool)
    lengths = np.full(n, horizon, dtype=np.int64)
    for t in range(horizon + 1):
        states[alive, t, 0], states[alive, t, 1] = p[alive], v[alive]
        estimates[alive, t] = p[alive] + noise_scale(p[alive], np.full(alive.sum(), t), v[alive], motion_blur) * z[alive]
        if t == horizon:
            break
        done = alive & (p >= 0.45)
        lengths[done] = t
        alive &= ~done
        if not alive.any():
            break
        u = np.clip(np.where(v >= 0, 1.0, -1.0) * gain + rng.normal(0, 0.1, n), -1, 1)
        controls[alive, t] = u[alive]
        v = np.clip(v + power * u - 0.0025 * np.cos(3 * p), -0.07, 0.07)
        p = np.clip(p + v, -1.2, 0.6)
        v = np.where((p == -1.2) & (v < 0), 0.0, v)
        z = rho * z + np.sqrt(1 - rho**2) * rng.normal(size=n)
    return TrajectorySet(states, estimates, controls, lengths, {"source": "sdcp.conformal.synthetic", "seed": seed, "rho": rho,
                                                                   "motion_blur": motion_blur})


def velocity_noise_trajectories(n: int, steps: int = 90, *, controller: str | None = None, seed: int = 0, base: float = 0.002,
                                gain: float = 0.3, initial: tuple[float, float] = (-0.55, -0.45)) -> TrajectorySet:
    """The Mountain Car closed loop (shipped SYSTEM.json, `controller` or the shipped one) whose
    perception error grows with the speed: e_t ~ N(0, (base + gain |v_t|)^2), independent per step
    (a motion-blurred camera). p0 ~ U(initial), v0 = 0, seeded; the meta records the initial set and
    the controller, so its bounds are checked against them when used."""
    from ..world.shipped import system_path
    from ..system import System

    system = System.load(system_path("mountain_car"), controller=controller)
    rng = np.random.default_rng([0x7E10, int(seed)])
    x0 = np.stack([rng.uniform(initial[0], initial[1], n), np.zeros(n)], axis=1)
    sim = system.simulate(x0, steps, lambda x, k: rng.normal(0.0, 1.0, (x.shape[0], 1)) * (base + gain * np.abs(x[:, 1:2])))
    return system.trajectories(sim, {"initial": [float(initial[0]), float(initial[1])], "seed": int(seed),
                                     "noise": f"N(0, ({base} + {gain} |v|)^2) per step"})
