"""The engine's PROBLEM.json of a System (docs/problem-format.md) for given bounds, initial set and
subsets: the one place every path checks what a bound is valid for (Bounds.check_use)."""

from __future__ import annotations

import json
import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..conformal.bounds import Bounds
from ..conformal.boxes import box_index
from ..conformal.regions import region_index
from ..errors import InputError
from ..io import number_list, shown
from .format import _affine, _num

MODELS = ("tight", "verisig")
MERGES = ("none", "opp", "greedy", "join", "max")


class Building:
    """System's problem building (a mixin of sdcp.system.System)."""

    # ------------------------------------------------------------------ the engine's problem

    def problem(
        self,
        bounds: Bounds | Mapping[str, Any] | Sequence[Bounds | Mapping[str, Any]] | None,
        initial: Mapping[str, Sequence[float]],
        subsets: int | Mapping[str, int] = 1,
        steps: int | None = None,
        *,
        horizon: float | None = None,
        model: str = "tight",
        merge: str | None = None,
        options: Mapping[str, Any] | None = None,
        check: bool = True,
    ) -> dict[str, Any]:
        """PROBLEM.json (docs/problem-format.md) of this closed loop under `bounds`.

        bounds: one Bounds (or BOUNDS.json dict) for all perceived quantities (a partition bound
        carries one eta column per quantity), or one per quantity; None for a system that perceives
        nothing. initial: {variable: [lo, hi]} for every state variable (a disturbance left out is
        its range). subsets: equal parts of the first variable, or {variable: K}. steps: default
        `steps_for(horizon)` (the property's last time when no horizon is given).
        """
        per_quantity = self._bounds_per_quantity(bounds)
        box = self.initial_box(initial)
        if steps is None:
            steps = self.steps_for(horizon)
        elif horizon is not None:
            raise InputError("give steps or a horizon, not both")
        split = {self.variables[0]: subsets} if isinstance(subsets, int) else dict(subsets)
        for v, k in split.items():
            self.index(v)
            if not isinstance(k, int) or k < 1:
                raise InputError(f"subsets of {v} must be a positive integer, got {k!r}")
        if not isinstance(steps, int) or steps < 0:
            raise InputError(f"steps must be a non-negative integer, got {steps!r}")
        if model not in MODELS:
            raise InputError(f"model must be one of {MODELS}, got {model!r}")
        if merge is not None and merge not in MERGES:
            raise InputError(f"merge must be one of {MERGES}, got {merge!r}")
        if check:
            for b in per_quantity:
                # the one check of what a bound is valid for: every path that verifies comes here
                b.check_use(steps, {v: tuple(box[i]) for i, v in enumerate(self.variables)}, self.controller.sha256)
        engine: dict[str, Any] = {"model": model}
        if merge is not None:
            engine["merge"] = merge
        engine.update(options or {})
        update: list[dict[str, Any]] = []
        for q, b in zip(self.measured, per_quantity):
            update.append({"measure": q["name"], "expr": q["expr"], "bound": bound_entry(b, self.quantity_names.index(q["name"]))})
        call = f"controller({', '.join(self.inputs)})"
        names = self.output_names  # several outputs: one propagation of the network writes all
        update.append({"assign": names[0] if len(names) == 1 else list(names), "expr": call})
        for o in self.outputs:
            if (o.scale, o.offset) != (1.0, 0.0):  # the reals written, as expression literals
                update.append({"assign": o.name, "expr": _affine(o.name, o.scale, o.offset)})
            if o.saturation is not None:
                lo, hi = o.saturation
                update.append({"jump": {"guard": f"{o.name} > {_num(hi)}", "reset": {o.name: _num(hi)}}})
                update.append({"jump": {"guard": f"{o.name} < {_num(lo)}", "reset": {o.name: _num(lo)}}})
        if self.flow is not None:
            update.append(self.flow.to_problem())
        update += [it.to_problem() for it in self.update]
        modes: dict[str, Any] = {"run": {"update": update}}
        if self.goal:  # absorbing: the goal mode does nothing
            update.append({"jump": {"guard": self.goal, "target": "goal"}})
            modes["goal"] = {"update": []}
        problem: dict[str, Any] = {
            "format": "sdcp-problem/1",
            "description": self.description or self.name,
            "variables": list(self.variables),
            "locals": [*self.quantity_names, *self.output_names, *self.locals],
            "initial": {"mode": "run", "box": {v: list(box[i]) for i, v in enumerate(self.variables)}, "split": split},
            "steps": steps,
            "networks": {"controller": {"layers": [
                {"weights": L.weights.tolist(), "biases": L.biases.tolist(), "activation": L.activation} for L in self.controller.layers]}},
            "modes": modes,
            "options": engine,
        }
        if self.property is not None:
            problem["property"] = json.loads(json.dumps(self.property))  # a copy the caller may change
        elif self.safe:
            problem["property"] = {"kind": "stay", "box": {v: list(b) for v, b in self.safe.items()}}
        elif self.goal:
            problem["property"] = {"kind": "reach", "mode": "goal"}
        return problem

    def _bounds_per_quantity(self, bounds: Any) -> list[Bounds]:
        if not self.measured:
            if bounds is not None and not (isinstance(bounds, (list, tuple)) and not bounds):
                raise InputError(f"{self.name or 'the system'} perceives nothing (no 'measured'): it takes no bounds")
            return []
        if bounds is None:
            raise InputError(f"{self.name or 'the system'} perceives {len(self.measured)} quantities: it needs bounds")
        items = list(bounds) if isinstance(bounds, (list, tuple)) else [bounds]
        items = [b if isinstance(b, Bounds) else Bounds.from_json(b) for b in items]
        m = len(self.measured)
        if len(items) == 1 and m > 1 and items[0].kind != "partition":
            raise InputError(f"{self.name or 'the system'} perceives {m} quantities: give one bound per quantity or a partition bound with {m} columns")
        if len(items) == 1:
            items = items * m
        if len(items) != m:
            raise InputError(f"{len(items)} bounds for {m} perceived quantities")
        for b in items:
            if b.kind == "region" and b.variable not in self.variables:
                raise InputError(f"a region bound over {b.variable!r}, which is not a state variable ({', '.join(self.variables)})")
            if b.kind == "partition":
                for v in b.variables:
                    self.index(v)
                if b.eta.shape[1] != m and b.eta.shape[1] != 1:
                    raise InputError(f"the partition bound has {b.eta.shape[1]} eta columns for {m} perceived quantities")
            if not np.isfinite(b.eta).any():
                raise InputError(f"{b.unbounded()}; no entry has a bound")
        return items

    def initial_box(self, initial: Mapping[str, Sequence[float]]) -> np.ndarray:
        """(n, 2) box of {variable: [lo, hi]} in the variables' order, inside the domains; a
        disturbance left out is its whole range."""
        if not isinstance(initial, Mapping):
            raise InputError(f"the initial box must be {{variable: [lo, hi]}}, got {shown(initial)}")
        initial = {**{d: tuple(self.domains[self.index(d)]) for d in self.disturbances}, **initial}
        box = np.zeros((len(self.variables), 2))
        missing = [v for v in self.variables if v not in initial]
        if missing:
            raise InputError(f"the initial box needs every state variable; missing {', '.join(missing)}")
        for name, iv in initial.items():
            i = self.index(name)
            lo, hi = number_list(list(iv), f"initial {name}")
            if not (len(iv) == 2 and self.domains[i, 0] <= lo <= hi <= self.domains[i, 1]):
                raise InputError(f"initial {name} [{lo}, {hi}] must satisfy {self.domains[i, 0]} <= LO <= HI <= {self.domains[i, 1]}")
            box[i] = (lo, hi)
        return box


def bound_entry(bound: Bounds, quantity: int = 0) -> dict[str, Any]:
    """A Bounds as a measurement's `bound` object (null = no bound: the engine stops a subset there)."""
    def eta(values: np.ndarray) -> list[float | None]:
        return [float(e) if math.isfinite(e) else None for e in values]

    if bound.kind == "time":
        return {"kind": "time", "eta": eta(bound.eta)}
    if bound.kind == "region":
        return {"kind": "region", "variable": bound.variable, "edges": [float(b) for b in bound.edges], "eta": eta(bound.eta)}
    column = bound.eta[:, quantity if bound.eta.shape[1] > 1 else 0]
    return {"kind": "partition", "variables": list(bound.variables), "boxes": bound.boxes.tolist(), "eta": eta(column)}


def _eta(bound: Bounds, x: np.ndarray, k: int, variables: Sequence[str], column: int) -> np.ndarray:
    """The bound at states x (N, n) and step k; NaN where there is none (outside, or null)."""
    if bound.kind == "time":
        e = np.full(x.shape[0], float(bound.eta[k]) if k < bound.eta.size else np.nan)
    elif bound.kind == "region":
        idx = region_index(x[:, variables.index(bound.variable)], bound.edges)
        e = np.where(idx >= 0, bound.eta[np.clip(idx, 0, None)], np.nan)
    else:
        coords = x[:, [variables.index(v) for v in bound.variables]]
        idx = box_index(coords, bound.boxes, bound.domain)
        e = np.where(idx >= 0, bound.eta[np.clip(idx, 0, None), column], np.nan)
    return np.where(np.isfinite(e), e, np.nan)
