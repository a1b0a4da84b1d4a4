"""The Mountain Car world: plant dynamics, controller, renderer, perception, trajectory collection.

Stable API (others build on it):
  dynamics:   MIN_POS, MAX_POS, MAX_SPEED, GOAL, POWER, GRAVITY, step(p, v, u, semantics),
              reached_goal, step_reward, simulate(p0, policy, steps, v0, semantics)
  controller: Controller, load_controller(path), save_controller(ctrl, path), default_controller_path()
"""

from .controller import Controller, Layer, default_controller_path, load_controller, save_controller
from .dynamics import (
    GOAL,
    GRAVITY,
    MAX_POS,
    MAX_SPEED,
    MIN_POS,
    POWER,
    SEMANTICS,
    Rollout,
    reached_goal,
    simulate,
    step,
    step_reward,
)

__all__ = [
    "GOAL", "GRAVITY", "MAX_POS", "MAX_SPEED", "MIN_POS", "POWER", "SEMANTICS",
    "Controller", "Layer", "Rollout", "default_controller_path", "load_controller", "save_controller",
    "reached_goal", "simulate", "step", "step_reward",
]
