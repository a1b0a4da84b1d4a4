"""The pendulum world (gymnasium Pendulum-v1, theta = 0 upright): plant, renderer, angle perception
under motion blur, stabilising controller, trajectory collection, and its World (sdcp.pendulum.world)
for the registry of worlds. What every world shares is the world kit, sdcp.world.

API:
  dynamics:   G, M, L, DT, MAX_TORQUE, MAX_SPEED, VARIABLES, DOMAINS, PLANT (problem-format update), step
  render:     render(theta, size=500) -> uint8 (N, size, size)
  perception: motion_blur_input, angle_error, AngleCNN, load_perception, default_perception_path
  collect:    closed_loop(...), collect(n, steps, initial, seed, exposure, ...) -> TrajectorySet
(torch is imported only when a CNN is used.)
"""

from .collect import closed_loop, collect
from .dynamics import DOMAINS, DT, MAX_SPEED, MAX_TORQUE, PLANT, VARIABLES, step
from .perception import AngleCNN, angle_error, default_perception_path, load_perception, motion_blur_input
from .render import render

__all__ = [
    "DOMAINS", "DT", "MAX_SPEED", "MAX_TORQUE", "PLANT", "VARIABLES", "AngleCNN", "angle_error", "closed_loop", "collect",
    "default_perception_path", "load_perception", "motion_blur_input", "render", "step",
]
