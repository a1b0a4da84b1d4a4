"""A perception-based closed loop described as data (SYSTEM.json, docs/system-format.md).

What:   `System.load(path)` reads and checks a SYSTEM.json: named state variables with domains, the
        perceived quantities (optional: each the linear expression of the state it estimates), the
        controller network and its inputs (expressions of estimates and true states), its outputs
        (each with an affine post-processing and a saturation), bounded disturbances, the plant
        between control instants (a `flow` of ODEs held for a period) and/or the discrete update in
        the problem format's language, an optional absorbing goal and the property (a safe box, or
        a problem-format property: time windows, avoid, half-spaces, reach at a time).
        `System.problem(...)` builds the engine's PROBLEM.json for given bounds; `System.simulate(...)`
        runs the same closed loop in float64 for given initial states and noise (or noise scales
        times the bound at the visited state), the flow by scipy's DOP853, optionally recording the
        states inside every period; `Simulation.violations()` says which runs break the property
        (falsification); `System.trajectories(...)` turns a simulation into a TrajectorySet.
Sound:  one reading of every expression: a system is checked by the C++ parser itself (a 0-step
        problem through `sdcp._core.verify`), and the float64 simulator evaluates the same items in
        the same order with the engine's semantics (jumps act on the state before their resets;
        a jump to the goal ends the step; the goal is absorbing).
"""
# The package by concept: format.py (reading and checking), problem.py (the engine's problem),
# simulate.py (float64 runs and falsification), expressions.py (the language in numpy).

from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import number
from .expressions import _compile, _compile_guard, _expression  # noqa: F401 (re-exported)
from .format import FORMAT, Flow, Item, Output, Reading, _num  # noqa: F401 (re-exported)
from .problem import MERGES, MODELS, Building, bound_entry  # noqa: F401 (re-exported)
from .simulate import ATOL, RTOL, Simulating, Simulation, noise_patterns  # noqa: F401 (re-exported)


@dataclass
class System(Reading, Building, Simulating):
    name: str
    variables: tuple[str, ...]
    domains: np.ndarray  # (n, 2)
    measured: tuple[dict[str, str], ...]  # [{"name", "expr"}]
    controller: Any  # sdcp.mountain_car.Controller (any number of inputs and outputs)
    inputs: tuple[str, ...]  # the controller's input expressions
    output: str  # the first control's name (the one of a one-output controller)
    saturation: tuple[float, float] | None  # the first control's saturation
    update: tuple[Item, ...]
    locals: tuple[str, ...] = ()
    goal: str | None = None
    safe: dict[str, tuple[float, float]] = field(default_factory=dict)
    description: str = ""
    source: str = ""
    outputs: tuple[Output, ...] = ()  # one per network output, in order (default: `output`, `saturation`)
    disturbances: tuple[str, ...] = ()  # state variables that are constant unknowns (the last ones)
    flow: Flow | None = None
    # `property` (a problem-format property; wins over safe and goal) is declared at the end of the
    # class: a field of that name would hide the builtin decorator from the methods below

    def __post_init__(self) -> None:
        if not self.outputs:
            self.outputs = (Output(self.output, saturation=self.saturation),)

    @property
    def quantity_names(self) -> tuple[str, ...]:
        return tuple(q["name"] for q in self.measured)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    @property
    def period(self) -> float:
        """The time between control instants: the flow's period, or 1 (times are step counts)."""
        return self.flow.period if self.flow is not None else 1.0

    def steps_for(self, horizon: float | None = None) -> int:
        """Steps that cover `horizon` (a time; default: the property's last instant: `at` or `to`):
        the first sample at or after it, as the reals written (0.5 s at period 0.05 is 10 steps)."""
        if horizon is None:
            pr = self.property or {}
            horizon = pr.get("at", pr.get("to"))
            if horizon is None:
                raise InputError(f"{self.name or 'the system'}: give steps (or a horizon): the property names no last time")
        h = number(horizon, "horizon")
        if not (math.isfinite(h) and h >= 0):
            raise InputError(f"horizon must be a time >= 0, got {horizon!r}")
        return int(math.ceil(Decimal(repr(h)) / Decimal(repr(self.period))))

    def index(self, variable: str) -> int:
        if variable not in self.variables:
            raise InputError(f"{variable!r} is not a state variable of {self.name or 'the system'} ({', '.join(self.variables)})")
        return self.variables.index(variable)

    property: dict[str, Any] | None = None  # noqa: A003 (the SYSTEM.json key)
