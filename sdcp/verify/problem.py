"""The Mountain Car closed loop as an `sdcp-problem/1` hybrid automaton (docs/problem-format.md).

What: `mountain_car_problem(controller, bounds, ...)` returns the problem dict the C++ engine reads:
the shipped SYSTEM.json of Mountain Car (`models/mountain_car.system.json`, or the paper's printed
form) through `sdcp.System.problem`, the one path every closed loop takes.
Inputs: a controller (Verisig YAML or ONNX path, or `sdcp.mountain_car.Controller`; inlined as exact
doubles so the problem file stands alone), a perception bound in BOUNDS.json form (region or time
over the position, or a partition over position and velocity), the initial position interval
(velocity 0) split into equal subsets, the horizon, the step semantics and engine options.
Model: per step y = position + [-e, e] (e by region or box of the true state, or by step), u =
controller(y, velocity) with the true velocity, then the plant in the simulator order (velocity
clip, position clip with the left wall, goal as an absorbing mode) or the paper's printed form.
"""

from __future__ import annotations

import os
from typing import Any

from ..conformal.bounds import Bounds
from ..errors import InputError
from ..mountain_car import MAX_POS, MIN_POS, Controller
from ..mountain_car.dynamics import check_semantics
from ..world.shipped import system_path
from ..system import MERGES, MODELS, System
from .lower_bound import load_bound
from .onnx import load_any_controller

__all__ = ["MERGES", "MODELS", "mountain_car_problem", "mountain_car_system"]


def mountain_car_system(semantics: str = "simulator", controller: Any = None) -> System:
    """The shipped Mountain Car System (simulator step order, or the paper's printed form)."""
    check_semantics(semantics)
    return System.load(system_path("mountain_car" if semantics == "simulator" else "mountain_car_paper"), controller=controller)


def mountain_car_problem(
    controller: str | os.PathLike[str] | Controller,
    bounds: Any,
    initial: tuple[float, float] = (-0.51, -0.49),
    subsets: int = 200,
    steps: int = 90,
    *,
    semantics: str = "simulator",
    model: str = "tight",
    merge: str | None = None,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The problem dict for `sdcp._core.verify` / `sdcp-verify`; bad input raises InputError."""
    check_semantics(semantics)
    ctrl = controller if isinstance(controller, Controller) else load_any_controller(controller)
    if ctrl.shape[0] != 2 or ctrl.shape[-1] != 1:
        raise InputError(f"controller must map (position, velocity) to one control, its shape is {ctrl.shape}")
    lo, hi = (float(x) for x in initial)
    if not (MIN_POS <= lo <= hi <= MAX_POS):
        raise InputError(f"initial position interval [{lo}, {hi}] must satisfy {MIN_POS} <= LO <= HI <= {MAX_POS}")
    if not isinstance(subsets, int) or subsets < 1:
        raise InputError(f"subsets must be a positive integer, got {subsets!r}")
    if not isinstance(steps, int) or steps < 0:
        raise InputError(f"steps must be a non-negative integer, got {steps!r}")
    bound = bounds if isinstance(bounds, Bounds) else (Bounds.load(bounds) if isinstance(bounds, (str, os.PathLike)) else Bounds.from_json(bounds))
    if bound.kind != "partition":  # the position region and time checks of the closed loop
        bound = load_bound(bound, steps=steps, unbounded_regions=True)
    system = mountain_car_system(semantics, ctrl)
    return system.problem(bound, {"position": (lo, hi), "velocity": (0.0, 0.0)}, subsets, steps,
                          model=model, merge=merge, options=options)
