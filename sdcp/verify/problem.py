"""The Mountain Car closed loop as an `sdcp-problem/1` hybrid automaton (docs/problem-format.md).

What: `mountain_car_problem(controller, bounds, ...)` returns the problem dict the C++ engine reads.
Inputs: a controller (Verisig YAML or ONNX path, or `sdcp.mountain_car.Controller`; inlined as exact
doubles so the problem file stands alone), a perception bound in BOUNDS.json form (region or time),
the initial position interval (velocity 0) split into equal subsets, the horizon, the step
semantics and engine options.
Model: per step y = position + [-e, e] (e by region of the true position, or by step), u =
controller(y, velocity) with the true velocity, then the plant in the simulator order (velocity
clip, position clip with the left wall, goal as an absorbing mode) or the paper's printed form.
"""

from __future__ import annotations

import math
import os
from typing import Any

from ..conformal.bounds import Bounds
from ..errors import InputError
from ..mountain_car import GOAL, GRAVITY, MAX_POS, MAX_SPEED, MIN_POS, POWER, Controller
from ..mountain_car.dynamics import check_semantics
from .lower_bound import load_bound
from .onnx import load_any_controller

MODELS = ("tight", "verisig")
MERGES = ("none", "opp", "greedy", "join", "max")


def controller_layers(controller: Controller) -> list[dict[str, Any]]:
    """A controller as inline problem-format layers (weights out x in, exact doubles)."""
    return [
        {"weights": layer.weights.tolist(), "biases": layer.biases.tolist(), "activation": layer.activation}
        for layer in controller.layers
    ]


def bound_entry(bound: Bounds) -> dict[str, Any]:
    """A checked bound as the measurement's `bound` object; a region without bound is null (the
    engine ends a subset that meets it with status no_bound)."""
    eta = [float(e) if math.isfinite(e) else None for e in bound.eta]
    if bound.kind == "time":
        return {"kind": "time", "eta": eta}
    return {"kind": "region", "variable": "position", "edges": [float(b) for b in bound.edges], "eta": eta}


def _plant(semantics: str) -> list[dict[str, Any]]:
    cos_term = f"{POWER}*u - {GRAVITY}*cos(3*position)"
    if semantics == "paper":  # p' = p + v with the old v; no clipping, no wall
        return [
            {"assign": "v_next", "expr": f"velocity + {cos_term}"},
            {"assign": "position", "expr": "position + velocity"},
            {"assign": "velocity", "expr": "v_next"},
        ]
    return [
        {"jump": {"guard": "u > 1", "reset": {"u": "1"}}},
        {"jump": {"guard": "u < -1", "reset": {"u": "-1"}}},
        {"assign": "velocity", "expr": f"velocity + {cos_term}"},
        {"jump": {"guard": f"velocity > {MAX_SPEED}", "reset": {"velocity": f"{MAX_SPEED}"}}},
        {"jump": {"guard": f"velocity < -{MAX_SPEED}", "reset": {"velocity": f"-{MAX_SPEED}"}}},
        {"assign": "position", "expr": "position + velocity"},
        # After the clip p = MIN_POS with v < 0 the wall stops the car; p <= MIN_POS implies v <= 0.
        {"jump": {"guard": f"position <= {MIN_POS}", "reset": {"position": f"{MIN_POS}", "velocity": "0"}}},
        {"jump": {"guard": f"position > {MAX_POS}", "reset": {"position": f"{MAX_POS}"}}},
    ]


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
    if model not in MODELS:
        raise InputError(f"model must be one of {MODELS}, got {model!r}")
    if merge is not None and merge not in MERGES:
        raise InputError(f"merge must be one of {MERGES}, got {merge!r}")
    bound = load_bound(bounds, steps=steps, unbounded_regions=True)
    bound.check_use(steps, (lo, hi), ctrl.sha256)
    # Unset merge and order take the engine's defaults for the model (docs/problem-format.md).
    engine_options: dict[str, Any] = {"model": model}
    if merge is not None:
        engine_options["merge"] = merge
    engine_options.update(options or {})
    update = [
        {"measure": "y", "expr": "position", "bound": bound_entry(bound)},
        {"assign": "u", "expr": "controller(y, velocity)"},
        *_plant(semantics),
        {"jump": {"guard": f"position >= {GOAL}", "target": "goal"}},
    ]
    return {
        "format": "sdcp-problem/1",
        "description": f"Mountain Car ({semantics} step order), controller {ctrl.source or 'inline'}",
        "variables": ["position", "velocity"],
        "locals": ["y", "u"] + (["v_next"] if semantics == "paper" else []),
        "initial": {"mode": "run", "box": {"position": [lo, hi], "velocity": [0.0, 0.0]}, "split": {"position": subsets}},
        "steps": steps,
        "networks": {"controller": {"layers": controller_layers(ctrl)}},
        "modes": {"run": {"update": update}, "goal": {"update": []}},
        "property": {"kind": "reach", "mode": "goal"},
        "options": engine_options,
    }
