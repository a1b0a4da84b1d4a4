"""The Mountain Car world: plant dynamics, renderer, perception, trajectory collection, and its World
(sdcp.mountain_car.world) for the registry of worlds. What every world shares (the controller network
and its files, the CNN base and training loops, the shipped models, the lockstep loop, the commands) is
the world kit, sdcp.world; the controller names below are re-exported from it for convenience.

Stable API (others build on it):
  dynamics:   MIN_POS, MAX_POS, MAX_SPEED, GOAL, POWER, GRAVITY, step(p, v, u, semantics),
              reached_goal, step_reward, simulate(p0, policy, steps, v0, semantics)
  controller: Controller, Layer, load_controller(path), save_controller(ctrl, path) (sdcp.world.controller),
              default_controller_path() (the shipped controller.yml)
  render:     render(positions, height=400, width=600) -> uint8 (N, H, W)
  perception: contrast, blur_input, to_input, PerceptionCNN, load_perception, default_perception_path,
              DEFAULT_RESOLUTION (the shipped CNN's; the shipped files: sdcp.world.shipped)
  collect:    collect(n, blur, initial, steps, seed, controller, perception, ...) -> TrajectorySet
(torch is imported only when a CNN or a torch tensor is used.)
"""

from ..world.controller import Controller, Layer, load_controller, save_controller
from .collect import collect, default_controller_path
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
from .perception import DEFAULT_RESOLUTION, PerceptionCNN, blur_input, contrast, default_perception_path, load_perception, to_input
from .render import render, to_gray

__all__ = [
    "GOAL", "GRAVITY", "MAX_POS", "MAX_SPEED", "MIN_POS", "POWER", "SEMANTICS", "DEFAULT_RESOLUTION",
    "Controller", "Layer", "PerceptionCNN", "Rollout",
    "blur_input", "collect", "contrast", "default_controller_path", "default_perception_path",
    "load_controller", "load_perception", "reached_goal", "render", "save_controller", "simulate",
    "step", "step_reward", "to_gray", "to_input",
]
