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

from __future__ import annotations

import ast
import json
import math
import os
from decimal import Decimal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .conformal.bounds import Bounds
from .conformal.boxes import box_index
from .conformal.regions import region_index
from .errors import InputError
from .io import interval, number, number_list, read_json, shown
from .measured import Linear, check_name, parse

FORMAT = "sdcp-system/1"
MODELS = ("tight", "verisig")
MERGES = ("none", "opp", "greedy", "join", "max")
_FUNCS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "cos": np.cos, "sin": np.sin, "exp": np.exp, "tanh": np.tanh,
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)), "relu": lambda x: np.maximum(x, 0.0),
}
_KEYS = {"format", "name", "description", "variables", "disturbances", "measured", "controller", "locals", "flow", "update",
         "goal", "safe", "property"}
# solve_ivp's tolerances per state component: the float64 reference of a run, far below any flowpipe width
RTOL, ATOL = 1e-10, 1e-12
_BATCH = 4096  # state components per solve_ivp system (see _integrate; benchmarks/bench_simulate.py)


@dataclass(frozen=True)
class Item:
    """One plant update item: an assignment, or a guarded jump with resets and/or the goal."""

    kind: str  # "assign" | "jump"
    target: str = ""  # assign: the variable written
    expr: str = ""  # assign: the right-hand side; jump: the guard
    resets: tuple[tuple[str, str], ...] = ()
    goal: bool = False

    def to_problem(self) -> dict[str, Any]:
        if self.kind == "assign":
            return {"assign": self.target, "expr": self.expr}
        jump: dict[str, Any] = {"guard": self.expr}
        if self.resets:
            jump["reset"] = dict(self.resets)
        if self.goal:
            jump["target"] = "goal"
        return {"jump": jump}


@dataclass(frozen=True)
class Output:
    """One network output as a control: u = scale * N(x)_k + offset, then clipped to `saturation`."""

    name: str
    scale: float = 1.0
    offset: float = 0.0
    saturation: tuple[float, float] | None = None


@dataclass(frozen=True)
class Flow:
    """The plant between control instants: x' = f(x) for `period`, every value not named held."""

    odes: tuple[tuple[str, str], ...]  # (state variable, right-hand side)
    period: float
    step: float | str = "adaptive"  # an integration step, or "adaptive" (with tolerance)
    tolerance: float | None = None
    order: int | None = None
    max_halvings: int | None = None

    def to_problem(self) -> dict[str, Any]:
        item: dict[str, Any] = {"odes": dict(self.odes), "duration": self.period, "step": self.step}
        for key in ("tolerance", "order", "max_halvings"):
            if getattr(self, key) is not None:
                item[key] = getattr(self, key)
        return {"flow": item}


@dataclass
class System:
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

    # ------------------------------------------------------------------ reading and checking

    @staticmethod
    def load(path: str | os.PathLike[str], controller: Any = None) -> "System":
        """Read SYSTEM.json; `controller` (a path or Controller) overrides the file's network."""
        obj = read_json(path, "system file", exact=True)
        return System.from_json(obj, base=Path(path).parent, controller=controller, what=f"system file {path}")

    @staticmethod
    def from_json(obj: Any, base: str | os.PathLike[str] = ".", controller: Any = None, what: str = "system") -> "System":
        from .mountain_car.controller import Controller
        from .verify.onnx import load_any_controller

        if not isinstance(obj, dict):
            raise InputError(f"{what}: expected a JSON object")
        unknown = sorted(set(obj) - _KEYS)
        if unknown:
            raise InputError(f"{what}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(_KEYS))})")
        if obj.get("format") != FORMAT:
            raise InputError(f"{what}: 'format' must be {FORMAT!r}")

        def need(o: dict, key: str, where: str) -> Any:
            if key not in o:
                raise InputError(f"{what}: {where} needs {key!r}")
            return o[key]

        def listed(key: str, value: Any, of: str) -> list:
            if not isinstance(value, list):  # a string would be iterated as its characters
                raise InputError(f"{what}: {key!r} must be a list of {of}, got {shown(value)}")
            return value

        variables, domains = [], []
        vs = need(obj, "variables", "the system")
        if not isinstance(vs, list) or not vs:
            raise InputError(f"{what}: 'variables' must be a non-empty list of {{\"name\", \"domain\"}}")
        for i, v in enumerate(vs):
            if not isinstance(v, dict) or set(v) != {"name", "domain"}:
                raise InputError(f"{what}: variables[{i}] must be {{\"name\": ..., \"domain\": [lo, hi]}}")
            variables.append(check_name(v["name"], f"{what}: variables[{i}].name"))
            domains.append(interval(v["domain"], f"{what}: variables[{i}].domain", exact=True))
        disturbances = []
        for i, d in enumerate(listed("disturbances", obj.get("disturbances", []), '{"name", "range"}')):
            if not isinstance(d, dict) or set(d) != {"name", "range"}:
                raise InputError(f"{what}: disturbances[{i}] must be {{\"name\": ..., \"range\": [lo, hi]}}")
            # a state with derivative 0 whose range is its domain and its initial interval
            disturbances.append(check_name(d["name"], f"{what}: disturbances[{i}].name"))
            domains.append(interval(d["range"], f"{what}: disturbances[{i}].range", exact=True))
        variables += disturbances
        measured = []
        if "measured" in obj and not listed("measured", obj["measured"], '{"name", "expr"}'):
            raise InputError(f"{what}: 'measured' needs at least one perceived quantity (leave it out for a controller that reads the true state)")
        for i, q in enumerate(obj.get("measured", [])):
            if not isinstance(q, dict) or set(q) != {"name", "expr"}:
                raise InputError(f"{what}: measured[{i}] must be {{\"name\": ..., \"expr\": ...}}")
            try:
                parse(_expression(q["expr"], f"{what}: measured[{i}].expr"), variables)  # a linear expression of the state
            except InputError as e:
                raise InputError(f"{what}: measured[{i}].expr: {e}") from None
            measured.append({"name": check_name(q["name"], f"{what}: measured[{i}].name"), "expr": q["expr"]})
        c = need(obj, "controller", "the system")
        if not isinstance(c, dict) or not set(c) <= {"network", "inputs", "output", "saturation", "outputs"}:
            raise InputError(f"{what}: 'controller' must be {{\"network\", \"inputs\", \"output\", \"saturation\"}} "
                             f"or {{\"network\", \"inputs\", \"outputs\"}}")
        if controller is not None:
            ctrl = controller if isinstance(controller, Controller) else load_any_controller(controller)
        else:
            net = need(c, "network", "the controller")
            if isinstance(net, str):
                ctrl = load_any_controller(Path(net) if os.path.isabs(net) else Path(base) / net)
            elif isinstance(net, dict) and set(net) == {"layers"}:
                from .mountain_car.controller import Layer

                layers = []
                for li, L in enumerate(listed("controller.network.layers", net["layers"], "layers")):
                    where = f"{what}: controller.network.layers[{li}]"
                    if not isinstance(L, dict) or set(L) != {"weights", "biases", "activation"}:
                        raise InputError(f"{where} must be {{\"weights\": [[...]], \"biases\": [...], \"activation\": NAME}}")
                    if not isinstance(L["weights"], list) or not isinstance(L["activation"], str):
                        raise InputError(f"{where}: weights must be a list of rows, activation a name")
                    # typed: "1.0" or true would otherwise become numbers through numpy
                    rows = [number_list(r, f"{where}.weights[{r_i}]") for r_i, r in enumerate(L["weights"])]
                    if len({len(r) for r in rows}) > 1:
                        raise InputError(f"{where}.weights: every row must have the same length, got {sorted({len(r) for r in rows})}")
                    layers.append((rows, number_list(L["biases"], f"{where}.biases"), L["activation"]))
                try:
                    ctrl = Controller(tuple(Layer(np.asarray(w, float), np.asarray(b, float), a) for w, b, a in layers), source="inline")
                except ValueError as e:
                    raise InputError(f"{what}: controller.network.layers: {e}") from None
            else:
                raise InputError(f"{what}: controller.network must be a file name or {{\"layers\": [...]}}")
        inputs = need(c, "inputs", "the controller")
        if not isinstance(inputs, list) or not all(isinstance(e, str) for e in inputs):
            raise InputError(f"{what}: controller.inputs must be a list of expressions")
        for i, e in enumerate(inputs):
            _expression(e, f"{what}: controller.inputs[{i}]")
        outputs = _outputs(c, what)
        if len(inputs) != ctrl.shape[0] or ctrl.outputs != len(outputs):
            raise InputError(f"{what}: the controller network maps {ctrl.shape[0]} inputs to {ctrl.outputs} outputs, "
                             f"but controller.inputs lists {len(inputs)} and controller.{'outputs' if 'outputs' in c else 'output'} "
                             f"{len(outputs)}")
        flow = _flow(obj["flow"], variables, disturbances, what) if "flow" in obj else None
        locals_ = tuple(check_name(n, f"{what}: locals[{i}]") for i, n in enumerate(listed("locals", obj.get("locals", []), "names")))
        items = []
        # with a flow the discrete update is optional (items after the flow: resets, clocks)
        for i, it in enumerate(listed("update", obj.get("update", []) if flow else need(obj, "update", "the system"), "update items")):
            where = f"{what}: update[{i}]"
            if isinstance(it, dict) and set(it) == {"assign", "expr"}:
                items.append(Item("assign", target=_expression(it["assign"], f"{where}.assign"), expr=_expression(it["expr"], f"{where}.expr")))
            elif isinstance(it, dict) and set(it) == {"jump"} and isinstance(it["jump"], dict) and set(it["jump"]) <= {"guard", "reset"}:
                j = it["jump"]
                if not isinstance(j.get("reset"), dict) or not j["reset"]:
                    raise InputError(f"{where}: a plant jump needs a guard and a reset (the goal is the system's 'goal')")
                resets = tuple((_expression(v, f"{where}.jump.reset"), _expression(e, f"{where}.jump.reset.{v}")) for v, e in j["reset"].items())
                items.append(Item("jump", expr=_expression(j.get("guard", ""), f"{where}.jump.guard"), resets=resets))
            else:
                raise InputError(f"{where}: must be {{\"assign\": NAME, \"expr\": ...}} or {{\"jump\": {{\"guard\": ..., \"reset\": {{...}}}}}}")
        safe = {}
        if not isinstance(obj.get("safe") if obj.get("safe") is not None else {}, dict):
            raise InputError(f"{what}: 'safe' must be a box {{variable: [lo, hi], ...}}, got {shown(obj['safe'])}")
        if obj.get("goal") is not None:
            _expression(obj["goal"], f"{what}: goal")
        for name, box in (obj.get("safe") or {}).items():
            if name not in variables:
                raise InputError(f"{what}: safe names {name!r}, which is not a state variable")
            safe[name] = interval(box, f"{what}: safe.{name}", exact=True, point=True)
        prop = _property(obj["property"], variables, what) if obj.get("property") is not None else None
        system = System(name=str(obj.get("name", "")), variables=tuple(variables), domains=np.array(domains),
                        measured=tuple(measured), controller=ctrl, inputs=tuple(inputs), output=outputs[0].name,
                        saturation=outputs[0].saturation, update=tuple(items), locals=locals_, goal=obj.get("goal"), safe=safe,
                        description=str(obj.get("description", "")), source=str(what), outputs=outputs,
                        disturbances=tuple(disturbances), flow=flow, property=prop)
        system._check(what)
        return system

    def _check(self, what: str) -> None:
        """Names and expressions: the engine's own parser reads a 0-step problem of this system."""
        from . import _core

        names = [*self.variables, *self.quantity_names, *self.output_names, *self.locals]
        if len(set(names)) != len(names):
            raise InputError(f"{what}: names must be unique across variables, disturbances, measured, controller outputs and locals")
        # one time bound per perceived quantity: any number of them is a valid system
        probe = self.problem([Bounds("time", np.zeros(1), 0.05)] * len(self.measured) or None,
                             {v: tuple(d) for v, d in zip(self.variables, self.domains)}, steps=0, check=False)
        if self.property is not None:  # its times at 0: the 0-step probe has no later instant
            probe["property"] = {k: (0 if k in ("at", "from", "to") else v) for k, v in self.property.items()}
        try:
            _core.verify(json.dumps(probe))
        except ValueError as e:
            raise InputError(f"{what}: {str(e).replace('problem.modes.run.', '')}") from None
        self.compiled  # the simulator reads every expression too (deterministic plant only)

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

    # ------------------------------------------------------------------ float64 simulation

    @property
    def compiled(self) -> list[tuple[str, Any]]:
        """The step as numpy callables over a name -> array environment (cached): the controller's
        inputs, the flow's right-hand sides, the update items, the goal."""
        cache = self.__dict__.get("_compiled")
        if cache is None:
            names = {*self.variables, *self.quantity_names, *self.output_names, *self.locals}
            cache = [("input", [_compile(e, names, self.source) for e in self.inputs])]
            if self.flow is not None:
                cache.append(("flow", [(v, _compile(e, names, f"{self.source}: flow.odes.{v}")) for v, e in self.flow.odes]))
            for it in self.update:
                if it.kind == "assign":
                    cache.append(("assign", (it.target, _compile(it.expr, names, self.source))))
                else:
                    cache.append(("jump", (_compile_guard(it.expr, names, self.source),
                                           [(v, _compile(e, names, self.source)) for v, e in it.resets])))
            cache.append(("goal", _compile_guard(self.goal, names, self.source) if self.goal else None))
            self.__dict__["_compiled"] = cache
        return cache

    def simulate(
        self,
        x0: np.ndarray,
        steps: int,
        noise: np.ndarray | Callable[[np.ndarray, int], np.ndarray] | None = None,
        *,
        bounds: Any = None,
        scale: np.ndarray | None = None,
        substeps: bool | int = False,
    ) -> "Simulation":
        """Closed-loop runs from x0 (N, n): at every visited state estimate_q = expr_q(x) + w_q; for
        k < T the controller reads the estimates, then its outputs' post-processing and saturation,
        the flow (scipy's DOP853 with the controls held, RTOL/ATOL per state component), the update
        and the goal act. The noise w is `noise` (N, T+1, m), or `noise(x, k)` -> (N, m) of the
        states x (N, n) at step k (a perception error model, to make data), or `scale` (N, T+1, m)
        in [-1, 1] times the bound at the current state and step (`bounds` as for `problem`); a
        system that perceives nothing takes none. A run that reaches a state without a bound stops
        there (alive False, NaN after). A run at the goal stays there.
        substeps (with a flow): also record the states inside every period: True at the flow's
        integration steps (10 parts of an adaptive one), an integer m at m equal parts; the
        property's instants inside a period are added (`Simulation.subtimes`)."""
        x0 = np.asarray(x0, dtype=np.float64)
        n, m = len(self.variables), len(self.measured)
        if x0.ndim != 2 or x0.shape[1] != n:
            raise InputError(f"x0 must have shape (N, {n}) ({', '.join(self.variables)}), got {x0.shape}")
        if not isinstance(steps, (int, np.integer)) or steps < 0:
            raise InputError(f"steps must be a non-negative integer, got {steps!r}")
        N = x0.shape[0]
        per_quantity = self._bounds_per_quantity(bounds) if bounds is not None else None
        shape = (N, steps + 1, m)
        if m == 0 and noise is None and scale is None:
            noise = np.zeros(shape)  # the controller reads the true state
        if (noise is None) == (scale is None) or (scale is not None and per_quantity is None):
            raise InputError("give either noise, or bounds and scale")
        model = noise if callable(noise) else None
        given = None if model else np.asarray(noise if noise is not None else scale, dtype=np.float64)
        if given is not None and given.shape != shape:
            raise InputError(f"{'noise' if noise is not None else 'scale'} must have shape {shape}, got {given.shape}")
        offsets = self._subtimes(substeps)
        measure = [parse(q["expr"], self.variables) for q in self.measured]
        states = np.full((N, steps + 1, n), np.nan)
        states[:, 0] = x0
        substates = None if offsets is None else np.full((N, steps, offsets.size, n), np.nan)
        estimates = np.full(shape, np.nan)
        controls = np.full((N, steps, len(self.outputs)), np.nan)
        used = np.full(shape, np.nan)
        at_goal = np.zeros(N, dtype=bool)
        alive = np.ones(N, dtype=bool)
        goal_step = np.full(N, -1)
        prog = self.compiled
        for k in range(steps + 1):
            x = states[:, k]
            if per_quantity is not None:
                eta = np.stack([_eta(b, x, k, self.variables, q if b.kind == "partition" and b.eta.shape[1] > 1 else 0)
                                for q, b in enumerate(per_quantity)], axis=1)
                if k < steps:  # the last estimate is recorded, not acted on
                    alive &= np.isfinite(eta).all(axis=1) | at_goal
                w = given[:, k] * eta
            elif model is not None:
                w = np.asarray(model(x, k), dtype=np.float64).reshape(N, m)
            else:
                w = given[:, k]
            used[:, k] = w
            env = {v: x[:, i] for i, v in enumerate(self.variables)}
            for q, lin in enumerate(measure):
                env[self.measured[q]["name"]] = lin(x) + w[:, q]
            estimates[:, k] = np.stack([env[qn] for qn in self.quantity_names], axis=1) if m else np.zeros((N, 0))
            if k == steps:
                break
            raw = self.controller.forward_all(np.stack([np.broadcast_to(f(env), (N,)) for f in prog[0][1]], axis=1))
            for j, o in enumerate(self.outputs):  # u = scale N(x)_j + offset, then the saturation
                u = raw[:, j] if (o.scale, o.offset) == (1.0, 0.0) else o.scale * raw[:, j] + o.offset
                env[o.name] = np.clip(u, *o.saturation) if o.saturation is not None else u
                controls[:, k, j] = env[o.name]
            for kind, payload in prog[1:-1]:
                if kind == "flow":  # runs at the goal stay; a stopped run (NaN) is not integrated
                    inner = self._integrate(payload, env, ~at_goal & np.isfinite(x).all(axis=1), offsets, k)
                    if substates is not None:
                        substates[:, k] = inner
                elif kind == "assign":
                    target, f = payload
                    env[target] = np.broadcast_to(f(env), (N,))
                else:  # every right-hand side sees the values before the reset
                    guard, resets = payload
                    g = guard(env)
                    new = [(v, f(env)) for v, f in resets]
                    for v, val in new:
                        env[v] = np.where(g, val, env[v])
            nxt = np.where((~at_goal)[:, None], np.stack([env[v] for v in self.variables], axis=1), x)  # the goal is absorbing
            goal = prog[-1][1]
            if goal is not None:
                reached = ~at_goal & goal({**env, **{v: nxt[:, i] for i, v in enumerate(self.variables)}})
                goal_step = np.where(reached, k + 1, goal_step)
                at_goal |= reached
            states[:, k + 1] = np.where(alive[:, None], nxt, np.nan)
        if substates is not None:  # a run that stopped at a sample has no flow after it
            substates[np.isnan(states[:, 1:]).any(axis=2)] = np.nan
        return Simulation(self, states, estimates, controls[..., 0] if len(self.outputs) == 1 else controls, used, goal_step,
                          alive, np.arange(steps + 1) * self.period, substates, offsets)

    def _subtimes(self, substeps: bool | int) -> np.ndarray | None:
        """Offsets in [0, period] (both ends) at which a period's states are recorded, or None."""
        if substeps is False or substeps is None:
            return None
        if self.flow is None:
            raise InputError("substeps need a system with a flow (the states between control instants)")
        P = self.flow.period
        if substeps is True:
            if self.flow.step == "adaptive":
                offsets = np.linspace(0.0, P, 11)
            else:  # the engine's integration steps: h, 2h, ..., the last one ending at the period
                h = float(self.flow.step)
                parts = max(1, math.ceil(P / h - 1e-9))
                offsets = np.append(np.arange(parts) * h, P)
        elif isinstance(substeps, (int, np.integer)) and not isinstance(substeps, bool) and 1 <= substeps <= 10**4:
            offsets = np.linspace(0.0, P, int(substeps) + 1)
        else:
            raise InputError(f"substeps must be True or a number of parts in [1, 10000], got {substeps!r}")
        instants = [t - math.floor(t / P) * P for key in ("at", "from", "to") if (t := (self.property or {}).get(key)) is not None]
        offsets = np.unique(np.concatenate([offsets, [t for t in instants if 0 < t < P]]))
        offsets[-1] = P
        return offsets

    def _integrate(self, odes: list[tuple[str, Callable]], env: dict[str, np.ndarray], rows: np.ndarray,
                   offsets: np.ndarray | None, k: int) -> np.ndarray | None:
        """The flow of one period for the runs `rows`, every value but the ODEs' variables held:
        env's ODE variables become their values at the period's end; returns the states at
        `offsets` (N, J, n), NaN for the other runs. Runs are integrated in batches as one system
        whose tolerances are divided by sqrt(its size): solve_ivp's error norm is the RMS over the
        components, so each component then meets RTOL/ATOL as if solved alone."""
        from scipy.integrate import solve_ivp

        N = rows.size
        names = [v for v, _ in odes]
        d, P = len(names), self.flow.period
        idx = np.flatnonzero(rows)
        inner = None if offsets is None else np.full((N, offsets.size, len(self.variables)), np.nan)
        ends = {v: np.array(env[v], dtype=np.float64, copy=True) for v in names}
        per = max(1, _BATCH // d)
        for start in range(0, idx.size, per):
            r = idx[start:start + per]
            held = {key: (val[r] if isinstance(val, np.ndarray) and val.shape[:1] == (N,) else val) for key, val in env.items()}

            def rhs(t: float, y: np.ndarray) -> np.ndarray:
                e = {**held, **dict(zip(names, y.reshape(d, r.size)))}
                return np.concatenate([np.broadcast_to(f(e), (r.size,)) for _, f in odes])

            tighten = math.sqrt(r.size * d)
            with np.errstate(all="ignore"):
                sol = solve_ivp(rhs, (0.0, P), np.concatenate([held[v] for v in names]), method="DOP853",
                                rtol=RTOL / tighten, atol=ATOL / tighten, t_eval=offsets)
            if sol.status != 0 or not np.isfinite(sol.y).all():
                raise InputError(f"{self.name or 'the system'}: the simulated flow of step {k} does not stay finite "
                                 f"({sol.message})")
            y = sol.y.reshape(d, r.size, -1)
            for j, v in enumerate(names):
                ends[v][r] = y[j, :, -1]
            if inner is not None:
                for i, v in enumerate(self.variables):
                    inner[r, :, i] = y[names.index(v)] if v in names else np.asarray(held[v])[:, None]
        env.update(ends)
        return inner

    def sample_initial(self, initial: Mapping[str, Sequence[float]], n: int, seed: int = 0) -> np.ndarray:
        """(n, len(variables)) initial states for sampled checks: the box's corners first (all of
        them when they are at most half of n, else random ones), then uniform points, every other
        one with the disturbances at random extremes of their ranges."""
        box = self.initial_box(initial)
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"the number of initial states must be a positive integer, got {n!r}")
        rng = np.random.default_rng(seed)
        d = len(self.variables)
        lo, hi = box[:, 0], box[:, 1]
        if 2 ** d <= n // 2:
            bits = (np.arange(2 ** d)[:, None] >> np.arange(d)[None, :]) & 1
        else:
            bits = rng.integers(0, 2, size=(n // 2, d))
        corners = np.where(bits == 1, hi, lo)
        inside = rng.uniform(lo, hi, size=(n - corners.shape[0], d))
        cols = [self.index(w) for w in self.disturbances]
        if cols:
            ext = rng.integers(0, 2, size=(inside.shape[0], len(cols)))
            pick = np.arange(inside.shape[0]) % 2 == 0
            inside[np.ix_(pick, cols)] = np.where(ext[pick] == 1, hi[cols], lo[cols])
        return np.concatenate([corners, inside])

    def trajectories(self, sim: "Simulation", meta: Mapping[str, Any] | None = None) -> Any:
        """A TrajectorySet (sdcp.data) of a simulation; a run ends at the goal (its length), as in
        `sdcp collect`. Every run must have stayed where the bound has a value."""
        from .data import TrajectorySet

        if not sim.alive.all():
            raise InputError(f"{int((~sim.alive).sum())} runs met a state without a bound; they cannot be trajectories")
        if sim.controls.ndim != 2:
            raise InputError(f"a TrajectorySet holds one control per step; {self.name or 'the system'} has {sim.controls.shape[2]}")
        steps = sim.controls.shape[1]
        lengths = np.where(sim.goal_step >= 0, sim.goal_step, steps).astype(np.int64)
        t = np.arange(steps + 1)[None, :]
        past = t > lengths[:, None]
        states = np.where(past[..., None], np.nan, sim.states)
        est = np.where(past[..., None], np.nan, sim.estimates)
        controls = np.where(t[:, :-1] >= lengths[:, None], np.nan, sim.controls)
        info = {"system": self.name, "variables": list(self.variables), "measured": [dict(q) for q in self.measured],
                "domains": {v: [float(d[0]), float(d[1])] for v, d in zip(self.variables, self.domains)},
                "controller": {"sha256": self.controller.sha256, "path": self.controller.source}, **(meta or {})}
        return TrajectorySet(states, est if est.shape[2] > 1 else est[..., 0], controls, lengths, info)

    property: dict[str, Any] | None = None  # noqa: A003 (the SYSTEM.json key)


@dataclass(frozen=True)
class Simulation:
    system: System
    states: np.ndarray  # (N, T+1, n); NaN after a run stopped (no bound at its state)
    estimates: np.ndarray  # (N, T+1, m): the perceived values at every visited state
    controls: np.ndarray  # (N, T): the post-processed, saturated control; (N, T, k) for k outputs
    noise: np.ndarray  # (N, T+1, m): the noise that was added
    goal_step: np.ndarray  # (N,): first step at the goal, -1 if never
    alive: np.ndarray  # (N,): False when the run met a state without a bound
    times: np.ndarray | None = None  # (T+1,): the sampling instants k * period
    # (N, T, J, n): the states inside period k (sample k to k + 1, the result's flowpipe k + 1) at
    # times k * period + subtimes[j]; NaN where a run did not flow (stopped, at the goal)
    substates: np.ndarray | None = None
    subtimes: np.ndarray | None = None  # (J,): offsets in [0, period], 0 and the period included

    def violations(self, margin: float = 0.0) -> np.ndarray:
        """(N,) True where a run breaks the system's property at a recorded state by more than
        `margin` (a counterexample: a real run of the float64 loop); NaN states are not judged.
        stay/avoid look at the samples in the window and, unless `over` is "samples", at the
        recorded substates in it; reach at a time at the state recorded at that time (an error
        when none was); the goal (or a reach-the-goal property) by the goal step; a safe box at the samples."""
        sys_ = self.system
        pr = sys_.property
        if pr is None:
            if sys_.safe:
                pr = {"kind": "stay", "box": sys_.safe}  # as the engine: flowpipes too where the plant flows
            elif sys_.goal:
                pr = {"kind": "reach", "mode": "goal"}
            else:
                raise InputError(f"{sys_.name or 'the system'} has no property to violate")
        if pr.get("mode") == "goal":
            return (self.goal_step < 0) & self.alive
        T = self.states.shape[1] - 1
        times = self.times if self.times is not None else np.arange(T + 1) * sys_.period
        pts, at = [self.states], [np.broadcast_to(times, self.states.shape[:2])]
        if self.substates is not None and pr.get("over") != "samples":
            pts.append(self.substates.reshape(self.states.shape[0], -1, self.states.shape[2]))
            at.append(np.broadcast_to((times[:-1, None] + self.subtimes[None, :]).reshape(-1), pts[-1].shape[:2]))
        x, t = np.concatenate(pts, axis=1), np.concatenate(at, axis=1)  # (N, S, n), (N, S)
        if pr["kind"] == "reach":
            here = np.isclose(t, pr["at"], rtol=0, atol=1e-9 * max(1.0, pr["at"]))
            if not here.any():
                raise InputError(f"no state was recorded at t = {pr['at']!r}: simulate with substeps=True (or to a later step)")
            judged = here
        else:
            judged = (t >= pr.get("from", 0.0) - 1e-9) & (t <= pr.get("to", math.inf) + 1e-9)
        # signed distance outside the set (box and half-space together): > 0 is outside
        out = np.full(x.shape[:2], -np.inf)
        for v, (lo, hi) in (pr.get("box") or {}).items():
            xi = x[..., sys_.index(v)]
            out = np.maximum(out, np.maximum(lo - xi, xi - hi))
        if "halfspace" in pr:
            h = pr["halfspace"]
            lhs = sum(c * x[..., sys_.index(v)] for v, c in h["coeffs"].items())
            out = np.maximum(out, lhs - h["rhs"])
        finite = np.isfinite(x).all(axis=2)
        bad = (out > margin) if pr["kind"] in ("stay", "reach") else (out < -margin)
        return (bad & judged & finite).any(axis=1)


def noise_patterns(n: int, steps: int, m: int, rng: np.random.Generator) -> np.ndarray:
    """(n, steps, m) noise scales in [-1, 1] for sampling a closed loop under a bound: a quarter
    each of extremes (random signs), uniform, the same sign every step, and one sign switch at a
    random step (the adversarial patterns of DESIGN.md, section 5)."""
    q = n // 4
    sign = rng.choice([-1.0, 1.0], size=(q, 1, m))
    switch_at = rng.integers(0, steps, size=(q, 1, 1))
    first = rng.choice([-1.0, 1.0], size=(q, 1, m))
    return np.concatenate([
        rng.choice([-1.0, 1.0], size=(q, steps, m)),
        rng.uniform(-1.0, 1.0, size=(n - 3 * q, steps, m)),
        np.broadcast_to(sign, (q, steps, m)),
        np.where(np.arange(steps)[None, :, None] < switch_at, first, -first),
    ])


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


def _outputs(c: dict, what: str) -> tuple[Output, ...]:
    """controller.outputs (name, scale, offset, saturation per network output) or the one-output
    form controller.output + controller.saturation."""
    if "outputs" not in c:
        if "output" not in c:
            raise InputError(f"{what}: the controller needs 'output' (or 'outputs', one per network output)")
        sat = c.get("saturation")
        return (Output(check_name(c["output"], f"{what}: controller.output"),
                       saturation=None if sat is None else interval(sat, f"{what}: controller.saturation", exact=True)),)
    if "output" in c or "saturation" in c:
        raise InputError(f"{what}: the controller takes 'outputs', or 'output' and 'saturation', not both")
    if not isinstance(c["outputs"], list) or not c["outputs"]:
        raise InputError(f"{what}: controller.outputs must be a non-empty list, one entry per network output")
    outputs = []
    for i, o in enumerate(c["outputs"]):
        where = f"{what}: controller.outputs[{i}]"
        if not isinstance(o, dict) or "name" not in o or not set(o) <= {"name", "scale", "offset", "saturation"}:
            raise InputError(f"{where} must be {{\"name\": ..., \"scale\": a, \"offset\": b, \"saturation\": [lo, hi]}} "
                             "(all but the name optional)")
        # the reals written: the engine reads them as decimals, so their doubles must write them back
        scale = number(o.get("scale", 1), f"{where}.scale", exact=True)
        offset = number(o.get("offset", 0), f"{where}.offset", exact=True)
        if not (math.isfinite(scale) and math.isfinite(offset)):
            raise InputError(f"{where}: scale and offset must be finite")
        sat = None if o.get("saturation") is None else interval(o["saturation"], f"{where}.saturation", exact=True)
        outputs.append(Output(check_name(o["name"], f"{where}.name"), scale, offset, sat))
    return tuple(outputs)


def _flow(f: Any, variables: Sequence[str], disturbances: Sequence[str], what: str) -> Flow:
    keys = {"odes", "period", "step", "tolerance", "order", "max_halvings"}
    if not isinstance(f, dict) or not {"odes", "period", "step"} <= set(f) or not set(f) <= keys:
        raise InputError(f"{what}: 'flow' must be {{\"odes\": {{variable: expr}}, \"period\": T, \"step\": h or \"adaptive\"}} "
                         f"(optional: tolerance, order, max_halvings)")
    if not isinstance(f["odes"], dict) or not f["odes"]:
        raise InputError(f"{what}: flow.odes must be a non-empty object {{state variable: derivative}}")
    odes = []
    for v, e in f["odes"].items():
        if v in disturbances:
            raise InputError(f"{what}: flow.odes.{v}: {v!r} is a disturbance, constant over the run (derivative 0)")
        if v not in variables:
            raise InputError(f"{what}: flow.odes names {v!r}, which is not a state variable ({', '.join(variables)})")
        odes.append((v, _expression(e, f"{what}: flow.odes.{v}")))
    period = number(f["period"], f"{what}: flow.period", exact=True)
    if not (math.isfinite(period) and period > 0):
        raise InputError(f"{what}: flow.period (the control period) must be a positive number, got {shown(f['period'])}")
    step, tol = f["step"], f.get("tolerance")
    if step == "adaptive":
        if tol is None:
            raise InputError(f"{what}: flow.step \"adaptive\" needs a 'tolerance' (the widest remainder growth per integration step)")
        tol = number(tol, f"{what}: flow.tolerance")
        if not (math.isfinite(tol) and tol > 0):
            raise InputError(f"{what}: flow.tolerance must be a positive number, got {shown(f['tolerance'])}")
    else:
        if isinstance(step, str):
            raise InputError(f"{what}: flow.step must be a number or \"adaptive\", got {shown(step)}")
        step = number(step, f"{what}: flow.step")
        if not (0 < step <= period):
            raise InputError(f"{what}: flow.step must be a number in (0, period = {period!r}], got {shown(f['step'])}")
        if tol is not None:
            raise InputError(f"{what}: flow.tolerance applies to \"step\": \"adaptive\" only")
    ints = {}
    for key, lo, hi in (("order", 2, 8), ("max_halvings", 0, 40)):
        if key in f:
            v = f[key]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise InputError(f"{what}: flow.{key} must be an integer in [{lo}, {hi}], got {shown(v)}")
            ints[key] = v
    return Flow(tuple(odes), period, step, tol, **ints)


_PROPERTY_KEYS = {"reach": {"kind", "mode", "box", "halfspace", "at"}, "stay": {"kind", "box", "halfspace", "over", "from", "to"},
                  "avoid": {"kind", "box", "halfspace", "over", "from", "to"}}


def _property(pr: Any, variables: Sequence[str], what: str) -> dict[str, Any]:
    """A problem-format property over the state variables, its numbers the reals written (the
    engine's parser checks it again with the whole problem)."""
    where = f"{what}: property"
    if not isinstance(pr, dict) or not isinstance(pr.get("kind"), str) or pr["kind"] not in _PROPERTY_KEYS:
        raise InputError(f"{where} must be an object with a 'kind': reach, stay or avoid")
    extra = sorted(set(pr) - _PROPERTY_KEYS[pr["kind"]])
    if extra:
        raise InputError(f"{where}: unknown key {extra[0]!r} for kind {pr['kind']!r} (allowed: {', '.join(sorted(_PROPERTY_KEYS[pr['kind']]))})")
    out: dict[str, Any] = {"kind": pr["kind"]}
    if "mode" in pr:
        if pr["mode"] != "goal" or len(pr) != 2:
            raise InputError(f"{where}: a reach property names the mode \"goal\" (the system's goal) alone, or a box/half-space with 'at'")
        return {"kind": "reach", "mode": "goal"}
    if "box" not in pr and "halfspace" not in pr:
        raise InputError(f"{where} needs a 'box' or a 'halfspace'")
    if "box" in pr:
        if not isinstance(pr["box"], dict) or not pr["box"]:
            raise InputError(f"{where}.box must be an object {{state variable: [lo, hi]}}")
        for v in pr["box"]:
            if v not in variables:
                raise InputError(f"{where}.box names {v!r}, which is not a state variable ({', '.join(variables)})")
        out["box"] = {v: list(interval(b, f"{where}.box.{v}", exact=True, point=True)) for v, b in pr["box"].items()}
    if "halfspace" in pr:
        h = pr["halfspace"]
        if not isinstance(h, dict) or set(h) != {"coeffs", "rhs"} or not isinstance(h["coeffs"], dict) or not h["coeffs"]:
            raise InputError(f"{where}.halfspace must be {{\"coeffs\": {{state variable: c}}, \"rhs\": r}} (sum c x <= r)")
        for v in h["coeffs"]:
            if v not in variables:
                raise InputError(f"{where}.halfspace.coeffs names {v!r}, which is not a state variable ({', '.join(variables)})")
        out["halfspace"] = {"coeffs": {v: number(c, f"{where}.halfspace.coeffs.{v}", exact=True) for v, c in h["coeffs"].items()},
                            "rhs": number(h["rhs"], f"{where}.halfspace.rhs", exact=True)}
    if pr["kind"] == "reach" and "at" not in pr:
        raise InputError(f"{where}: a reach property with a box or half-space needs 'at' (the time)")
    for key in ("at", "from", "to"):
        if key in pr:
            t = number(pr[key], f"{where}.{key}", exact=True)
            if not (math.isfinite(t) and t >= 0):
                raise InputError(f"{where}.{key} must be a time >= 0, got {shown(pr[key])}")
            out[key] = t
    if out.get("from", 0.0) > out.get("to", math.inf):
        raise InputError(f"{where} needs from <= to")
    if "over" in pr:
        if pr["over"] not in ("samples", "flowpipe"):
            raise InputError(f"{where}.over must be \"samples\" or \"flowpipe\"")
        out["over"] = pr["over"]
    return out


def _affine(name: str, scale: float, offset: float) -> str:
    """`scale * name + offset` as problem-format text (the reals written)."""
    text = name if scale == 1.0 else f"{_num(scale)} * {name}"
    return text if offset == 0.0 else f"{text} + {_num(offset)}" if offset > 0 else f"{text} - {_num(-offset)}"


def _num(x: float) -> str:
    """A double as exact problem-format text (shortest repr; integers without '.0')."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 2**53 else repr(x)


# ---------------------------------------------------------------------- expressions in numpy

_BIN = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_CMP = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal}


def _expression(text: Any, where: str) -> str:
    """An expression of the file: a string of ASCII (the engine's grammar). Checked here so that a
    character outside it is named whole, not as a byte of the engine's message."""
    if not isinstance(text, str):
        raise InputError(f"{where} must be an expression (a string), got {shown(text)}")
    for i, ch in enumerate(text):
        if not (" " <= ch <= "~" or ch in "\t\n\r"):
            raise InputError(f"{where}: the character {ch!r} (U+{ord(ch):04X}, position {i + 1}) is not allowed in an expression")
    return text


def _tree(text: str, what: str) -> ast.expr:
    if not isinstance(text, str) or len(text) > 100_000:
        raise InputError(f"{what}: an expression must be a string (at most 100,000 characters)")
    try:
        return ast.parse(text.replace("^", "**"), mode="eval").body
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise InputError(f"{what}: cannot read the expression {text[:60]!r}") from None


def _compile(text: str, names: set[str], what: str) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """A numpy function of the environment for an update expression (no interval constants: the
    plant is deterministic; perception noise enters through the measured quantities)."""
    def build(node: ast.AST) -> Callable[[dict], Any]:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            c = float(node.value)
            return lambda env: c
        if isinstance(node, ast.Name):
            if node.id not in names:
                raise InputError(f"{what}: unknown name {node.id!r} in {text!r}")
            name = node.id
            return lambda env: env[name]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            a = build(node.operand)
            return (lambda env: -a(env)) if isinstance(node.op, ast.USub) else a
        if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
            op, a, b = _BIN[type(node.op)], build(node.left), build(node.right)
            return lambda env: op(a(env), b(env))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS and len(node.args) == 1 and not node.keywords:
            f, a = _FUNCS[node.func.id], build(node.args[0])
            return lambda env: f(a(env))
        raise InputError(f"{what}: {text!r}: only numbers, names, + - * / ^, and {', '.join(_FUNCS)} can be simulated")

    try:
        return build(_tree(text, what))
    except RecursionError:
        raise InputError(f"{what}: the expression {text[:60]!r} is nested too deeply") from None


def _compile_guard(text: str, names: set[str], what: str) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    node = _tree(text, what)
    if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _CMP):
        raise InputError(f"{what}: a guard is one comparison with < <= > >=, got {text!r}")
    op = _CMP[type(node.ops[0])]
    left = _compile(ast.unparse(node.left), names, what)
    right = _compile(ast.unparse(node.comparators[0]), names, what)
    return lambda env: op(left(env), right(env))
