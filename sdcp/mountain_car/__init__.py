"""The Mountain Car world: plant dynamics, controller, renderer, perception, trajectory collection.

Stable API (others build on it):
  dynamics:   MIN_POS, MAX_POS, MAX_SPEED, GOAL, POWER, GRAVITY, step(p, v, u, semantics),
              reached_goal, step_reward, simulate(p0, policy, steps, v0, semantics)
  controller: Controller, load_controller(path), save_controller(ctrl, path), default_controller_path()
  render:     render(positions, height=400, width=600) -> uint8 (N, H, W)
  perception: contrast, blur_input, to_input, PerceptionCNN, load_perception, default_perception_path
  shipped:    DEFAULT_RESOLUTION, models_dir(), shipped_models() (the shipped model files)
  collect:    collect(n, blur, initial, steps, seed, controller, perception, ...) -> TrajectorySet
(torch is imported only when a CNN or a torch tensor is used.)
"""

from .collect import collect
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
from .perception import PerceptionCNN, blur_input, contrast, default_perception_path, load_perception, to_input
from .render import render, to_gray
from .shipped import DEFAULT_RESOLUTION

__all__ = [
    "GOAL", "GRAVITY", "MAX_POS", "MAX_SPEED", "MIN_POS", "POWER", "SEMANTICS", "DEFAULT_RESOLUTION",
    "Controller", "Layer", "PerceptionCNN", "Rollout",
    "blur_input", "collect", "contrast", "default_controller_path", "default_perception_path",
    "load_controller", "load_perception", "reached_goal", "render", "save_controller", "simulate",
    "step", "step_reward", "to_gray", "to_input",
]
