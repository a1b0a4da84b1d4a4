"""A perception-based closed loop described as data (SYSTEM.json, docs/system-format.md).

What:   `System.load(path)` reads and checks a SYSTEM.json: named state variables with domains, the
        perceived quantities (each the linear expression of the state it estimates), the controller
        network and its inputs (expressions of estimates and true states), its output and
        saturation, the plant update in the problem format's language, an optional absorbing goal
        and an optional safe box. `System.problem(...)` builds the engine's PROBLEM.json for given
        bounds; `System.simulate(...)` runs the same closed loop in float64 for given initial states
        and noise (or noise scales times the bound at the visited state); `System.trajectories(...)`
        turns a simulation into a TrajectorySet (TRAJ.npz) for `sdcp calibrate`.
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .conformal.bounds import Bounds
from .conformal.boxes import box_index
from .conformal.regions import region_index
from .errors import InputError
from .io import interval, number_list, read_json, shown
from .measured import Linear, check_name, parse

FORMAT = "sdcp-system/1"
MODELS = ("tight", "verisig")
MERGES = ("none", "opp", "greedy", "join", "max")
_FUNCS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "cos": np.cos, "sin": np.sin, "exp": np.exp, "tanh": np.tanh,
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)), "relu": lambda x: np.maximum(x, 0.0),
}
_KEYS = {"format", "name", "description", "variables", "measured", "controller", "locals", "update", "goal", "safe"}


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


@dataclass
class System:
    name: str
    variables: tuple[str, ...]
    domains: np.ndarray  # (n, 2)
    measured: tuple[dict[str, str], ...]  # [{"name", "expr"}]
    controller: Any  # sdcp.mountain_car.Controller (any number of inputs, one output)
    inputs: tuple[str, ...]  # the controller's input expressions
    output: str
    saturation: tuple[float, float] | None
    update: tuple[Item, ...]
    locals: tuple[str, ...] = ()
    goal: str | None = None
    safe: dict[str, tuple[float, float]] = field(default_factory=dict)
    description: str = ""
    source: str = ""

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
        measured = []
        for i, q in enumerate(listed("measured", need(obj, "measured", "the system"), '{"name", "expr"}')):
            if not isinstance(q, dict) or set(q) != {"name", "expr"}:
                raise InputError(f"{what}: measured[{i}] must be {{\"name\": ..., \"expr\": ...}}")
            try:
                parse(_expression(q["expr"], f"{what}: measured[{i}].expr"), variables)  # a linear expression of the state
            except InputError as e:
                raise InputError(f"{what}: measured[{i}].expr: {e}") from None
            measured.append({"name": check_name(q["name"], f"{what}: measured[{i}].name"), "expr": q["expr"]})
        if not measured:
            raise InputError(f"{what}: 'measured' needs at least one perceived quantity")
        c = need(obj, "controller", "the system")
        if not isinstance(c, dict) or not set(c) <= {"network", "inputs", "output", "saturation"}:
            raise InputError(f"{what}: 'controller' must be {{\"network\", \"inputs\", \"output\", \"saturation\"}}")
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
        if len(inputs) != ctrl.shape[0] or ctrl.shape[-1] != 1:
            raise InputError(f"{what}: the controller network maps {ctrl.shape[0]} inputs to {ctrl.shape[-1]} outputs, "
                             f"but controller.inputs lists {len(inputs)} (one output is needed)")
        output = check_name(need(c, "output", "the controller"), f"{what}: controller.output")
        sat = c.get("saturation")
        if sat is not None:
            sat = interval(sat, f"{what}: controller.saturation", exact=True)
        locals_ = tuple(check_name(n, f"{what}: locals[{i}]") for i, n in enumerate(listed("locals", obj.get("locals", []), "names")))
        items = []
        for i, it in enumerate(listed("update", need(obj, "update", "the system"), "update items")):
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
        system = System(name=str(obj.get("name", "")), variables=tuple(variables), domains=np.array(domains),
                        measured=tuple(measured), controller=ctrl, inputs=tuple(inputs), output=output, saturation=sat,
                        update=tuple(items), locals=locals_, goal=obj.get("goal"), safe=safe,
                        description=str(obj.get("description", "")), source=str(what))
        system._check(what)
        return system

    def _check(self, what: str) -> None:
        """Names and expressions: the engine's own parser reads a 0-step problem of this system."""
        from . import _core

        names = [*self.variables, *self.quantity_names, self.output, *self.locals]
        if len(set(names)) != len(names):
            raise InputError(f"{what}: names must be unique across variables, measured, controller.output and locals")
        # one time bound per perceived quantity: any number of them is a valid system
        probe = self.problem([Bounds("time", np.zeros(1), 0.05)] * len(self.measured),
                             {v: tuple(d) for v, d in zip(self.variables, self.domains)}, steps=0, check=False)
        try:
            _core.verify(json.dumps(probe))
        except ValueError as e:
            raise InputError(f"{what}: {str(e).replace('problem.modes.run.', '')}") from None
        self.compiled  # the simulator reads every expression too (deterministic plant only)

    @property
    def quantity_names(self) -> tuple[str, ...]:
        return tuple(q["name"] for q in self.measured)

    def index(self, variable: str) -> int:
        if variable not in self.variables:
            raise InputError(f"{variable!r} is not a state variable of {self.name or 'the system'} ({', '.join(self.variables)})")
        return self.variables.index(variable)

    # ------------------------------------------------------------------ the engine's problem

    def problem(
        self,
        bounds: Bounds | Mapping[str, Any] | Sequence[Bounds | Mapping[str, Any]],
        initial: Mapping[str, Sequence[float]],
        subsets: int | Mapping[str, int] = 1,
        steps: int = 90,
        *,
        model: str = "tight",
        merge: str | None = None,
        options: Mapping[str, Any] | None = None,
        check: bool = True,
    ) -> dict[str, Any]:
        """PROBLEM.json (docs/problem-format.md) of this closed loop under `bounds`.

        bounds: one Bounds (or BOUNDS.json dict) for all perceived quantities (a partition bound
        carries one eta column per quantity), or one per quantity. initial: {variable: [lo, hi]}
        for every state variable. subsets: equal parts of the first variable, or {variable: K}.
        """
        per_quantity = self._bounds_per_quantity(bounds)
        box = self._initial_box(initial)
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
        update.append({"assign": self.output, "expr": f"controller({', '.join(self.inputs)})"})
        if self.saturation is not None:
            lo, hi = self.saturation
            update.append({"jump": {"guard": f"{self.output} > {_num(hi)}", "reset": {self.output: _num(hi)}}})
            update.append({"jump": {"guard": f"{self.output} < {_num(lo)}", "reset": {self.output: _num(lo)}}})
        update += [it.to_problem() for it in self.update]
        modes: dict[str, Any] = {"run": {"update": update}}
        if self.goal:  # absorbing: the goal mode does nothing
            update.append({"jump": {"guard": self.goal, "target": "goal"}})
            modes["goal"] = {"update": []}
        problem: dict[str, Any] = {
            "format": "sdcp-problem/1",
            "description": self.description or self.name,
            "variables": list(self.variables),
            "locals": [*self.quantity_names, self.output, *self.locals],
            "initial": {"mode": "run", "box": {v: list(box[i]) for i, v in enumerate(self.variables)}, "split": split},
            "steps": steps,
            "networks": {"controller": {"layers": [
                {"weights": L.weights.tolist(), "biases": L.biases.tolist(), "activation": L.activation} for L in self.controller.layers]}},
            "modes": modes,
            "options": engine,
        }
        if self.safe:
            problem["property"] = {"kind": "stay", "box": {v: list(b) for v, b in self.safe.items()}}
        elif self.goal:
            problem["property"] = {"kind": "reach", "mode": "goal"}
        return problem

    def _bounds_per_quantity(self, bounds: Any) -> list[Bounds]:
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

    def _initial_box(self, initial: Mapping[str, Sequence[float]]) -> np.ndarray:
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
        """The update as numpy callables over a name -> array environment (cached)."""
        cache = self.__dict__.get("_compiled")
        if cache is None:
            names = {*self.variables, *self.quantity_names, self.output, *self.locals}
            cache = [("input", [_compile(e, names, self.source) for e in self.inputs])]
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
    ) -> "Simulation":
        """Closed-loop runs from x0 (N, n): at every visited state estimate_q = expr_q(x) + w_q; for
        k < T the controller reads the estimates, then its saturation, the plant and the goal act.
        The noise w is `noise` (N, T+1, m), or `noise(x, k)` -> (N, m) of the states x (N, n) at
        step k (a perception error model, to make data), or `scale` (N, T+1, m) in [-1, 1] times
        the bound at the current state and step (`bounds` as for `problem`); a run that reaches a
        state without a bound stops there (alive False, NaN after). A run at the goal stays there."""
        x0 = np.asarray(x0, dtype=np.float64)
        n, m = len(self.variables), len(self.measured)
        if x0.ndim != 2 or x0.shape[1] != n:
            raise InputError(f"x0 must have shape (N, {n}), got {x0.shape}")
        N = x0.shape[0]
        per_quantity = self._bounds_per_quantity(bounds) if bounds is not None else None
        if (noise is None) == (scale is None) or (scale is not None and per_quantity is None):
            raise InputError("give either noise, or bounds and scale")
        shape = (N, steps + 1, m)
        model = noise if callable(noise) else None
        given = None if model else np.asarray(noise if noise is not None else scale, dtype=np.float64)
        if given is not None and given.shape != shape:
            raise InputError(f"{'noise' if noise is not None else 'scale'} must have shape {shape}, got {given.shape}")
        measure = [parse(q["expr"], self.variables) for q in self.measured]
        states = np.full((N, steps + 1, n), np.nan)
        states[:, 0] = x0
        estimates = np.full(shape, np.nan)
        controls = np.full((N, steps), np.nan)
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
            estimates[:, k] = np.stack([env[qn] for qn in self.quantity_names], axis=1)
            if k == steps:
                break
            u = self.controller.forward(np.stack([f(env) for f in prog[0][1]], axis=1))
            if self.saturation is not None:
                u = np.clip(u, *self.saturation)
            env[self.output] = u
            controls[:, k] = u
            for kind, payload in prog[1:-1]:
                if kind == "assign":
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
        return Simulation(self, states, estimates, controls, used, goal_step, alive)

    def trajectories(self, sim: "Simulation", meta: Mapping[str, Any] | None = None) -> Any:
        """A TrajectorySet (sdcp.data) of a simulation; a run ends at the goal (its length), as in
        `sdcp collect`. Every run must have stayed where the bound has a value."""
        from .data import TrajectorySet

        if not sim.alive.all():
            raise InputError(f"{int((~sim.alive).sum())} runs met a state without a bound; they cannot be trajectories")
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


@dataclass(frozen=True)
class Simulation:
    system: System
    states: np.ndarray  # (N, T+1, n); NaN after a run stopped (no bound at its state)
    estimates: np.ndarray  # (N, T+1, m): the perceived values at every visited state
    controls: np.ndarray  # (N, T): the saturated control
    noise: np.ndarray  # (N, T+1, m): the noise that was added
    goal_step: np.ndarray  # (N,): first step at the goal, -1 if never
    alive: np.ndarray  # (N,): False when the run met a state without a bound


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
