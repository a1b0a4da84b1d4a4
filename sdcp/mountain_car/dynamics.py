"""Mountain Car plant: one step for a batch of cars, in numpy or torch.

What: `step(p, v, u, semantics)` advances every car by one step; `simulate` rolls a policy out.
Inputs: positions p, velocities v, controls u (arrays that broadcast; numpy or torch, not mixed).
Outputs: the next (p, v), same kind and dtype. Cars already at the goal (p >= GOAL) are frozen.
Semantics:
  "simulator" (default) - gymnasium MountainCarContinuous-v0 (and Verisig's hybrid model):
      u = clip(u, -1, 1); v += POWER u - GRAVITY cos(3 p) (old p); v = clip(v, -MAX_SPEED, MAX_SPEED);
      p += v (the NEW v); p = clip(p, MIN_POS, MAX_POS); if p == MIN_POS and v < 0: v = 0.
  "paper" - the form printed in the paper's appendix: p' = p + v (old v), v' = v + POWER u -
      GRAVITY cos(3 p); no clipping, no wall.
Source: gymnasium/envs/classic_control/continuous_mountain_car.py; paper eq. (mc_dynamics).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

MIN_POS = -1.2
MAX_POS = 0.6
MAX_SPEED = 0.07
GOAL = 0.45
POWER = 0.0015
GRAVITY = 0.0025
GOAL_REWARD = 100.0
CONTROL_COST = 0.1  # reward -= CONTROL_COST * u^2 every step (gymnasium uses the unclipped u)

SEMANTICS = ("simulator", "paper")


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


class _Ops:
    """The few array operations the step needs, for numpy or torch (same formula for both)."""

    def __init__(self, torch_mode: bool):
        if torch_mode:
            import torch

            self.cos, self.where = torch.cos, torch.where
            self.clip = lambda x, lo, hi: torch.clamp(x, lo, hi)
            self.zeros_like = torch.zeros_like
        else:
            self.cos, self.where, self.clip, self.zeros_like = np.cos, np.where, np.clip, np.zeros_like


_NUMPY, _TORCH = _Ops(False), None


def _ops(*xs: Any) -> _Ops:
    global _TORCH
    if any(_is_torch(x) for x in xs):
        if not all(_is_torch(x) for x in xs if not isinstance(x, (int, float))):
            raise InputError("step: p, v and u must be all numpy or all torch")
        if _TORCH is None:
            _TORCH = _Ops(True)
        return _TORCH
    return _NUMPY


def check_semantics(semantics: str) -> str:
    if semantics not in SEMANTICS:
        raise InputError(f"step semantics must be one of {SEMANTICS}, got {semantics!r}")
    return semantics


def step(p: Any, v: Any, u: Any, semantics: str = "simulator") -> tuple[Any, Any]:
    """One plant step for every car; a car at the goal (p >= GOAL) keeps its state."""
    check_semantics(semantics)
    ops = _ops(p, v, u)
    if ops is _NUMPY:
        p, v, u = np.asarray(p, dtype=np.float64), np.asarray(v, dtype=np.float64), np.asarray(u, dtype=np.float64)
    else:
        import torch

        like = next(x for x in (p, v, u) if _is_torch(x))
        p, v, u = (x if _is_torch(x) else torch.as_tensor(x, dtype=like.dtype, device=like.device) for x in (p, v, u))
    if semantics == "simulator":
        u = ops.clip(u, -1.0, 1.0)
        v_next = ops.clip(v + POWER * u - GRAVITY * ops.cos(3.0 * p), -MAX_SPEED, MAX_SPEED)
        p_next = ops.clip(p + v_next, MIN_POS, MAX_POS)
        v_next = ops.where((p_next == MIN_POS) & (v_next < 0), ops.zeros_like(v_next), v_next)
    else:
        v_next = v + POWER * u - GRAVITY * ops.cos(3.0 * p)
        p_next = p + v
    done = p >= GOAL
    return ops.where(done, p, p_next), ops.where(done, v, v_next)


def reached_goal(p: Any) -> Any:
    """The goal test: p >= GOAL (gymnasium also asks v >= 0, always true on arrival from the left)."""
    return p >= GOAL


def step_reward(u: Any, p_next: Any) -> Any:
    """Reward of one step: -0.1 u^2, plus 100 when the step reaches the goal."""
    return -CONTROL_COST * u**2 + GOAL_REWARD * (p_next >= GOAL)


@dataclass(frozen=True)
class Rollout:
    """Closed-loop rollouts from true states: states (N, T+1, 2), controls (N, T), NaN past the end."""

    states: np.ndarray
    controls: np.ndarray
    lengths: np.ndarray  # steps taken (the goal step included); == T when the goal was not reached
    reached: np.ndarray  # bool (N,)
    rewards: np.ndarray  # episode reward (N,)


def simulate(
    p0: Any,
    policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
    steps: int,
    v0: Any = 0.0,
    semantics: str = "simulator",
) -> Rollout:
    """Roll `policy(p, v) -> u` out from (p0, v0) for at most `steps` steps; each car stops at the goal."""
    check_semantics(semantics)
    p = np.atleast_1d(np.asarray(p0, dtype=np.float64)).copy()
    v = np.broadcast_to(np.asarray(v0, dtype=np.float64), p.shape).copy()
    if p.ndim != 1:
        raise InputError(f"simulate: p0 must be a scalar or a 1-d array, got shape {p.shape}")
    if not (np.isfinite(p).all() and np.isfinite(v).all()):
        raise InputError("simulate: initial state has a non-finite value")
    n = p.shape[0]
    states = np.full((n, steps + 1, 2), np.nan)
    controls = np.full((n, steps), np.nan)
    states[:, 0, 0], states[:, 0, 1] = p, v
    lengths = np.full(n, steps, dtype=np.int64)
    rewards = np.zeros(n)
    active = ~reached_goal(p)
    lengths[~active] = 0
    for t in range(steps):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        u = np.asarray(policy(p[idx], v[idx]), dtype=np.float64).reshape(idx.shape)
        p_next, v_next = step(p[idx], v[idx], u, semantics)
        controls[idx, t] = u
        rewards[idx] += step_reward(u, p_next)
        p[idx], v[idx] = p_next, v_next
        states[idx, t + 1, 0], states[idx, t + 1, 1] = p_next, v_next
        arrived = reached_goal(p_next)
        lengths[idx[arrived]] = t + 1
        active[idx[arrived]] = False
    return Rollout(states, controls, lengths, reached_goal(p), rewards)
