"""Reading and checking a SYSTEM.json (docs/system-format.md): the file's keys, the plant items,
the controller's outputs, the flow and the property; the engine's own parser reads every name and
expression of the result (a 0-step problem), so the two readings cannot disagree."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..conformal.bounds import Bounds
from ..errors import InputError
from ..io import interval, number, number_list, read_json, shown
from ..measured import check_name, parse
from .expressions import _expression

if TYPE_CHECKING:
    from . import System

FORMAT = "sdcp-system/1"
_KEYS = {"format", "name", "description", "variables", "disturbances", "measured", "controller", "locals", "flow", "update",
         "goal", "safe", "property"}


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
    min_step: float | None = None  # adaptive: the step's range (the engine checks it)
    max_step: float | None = None
    precondition: bool | None = None  # preconditioned steps (default: with adaptive steps)

    def to_problem(self) -> dict[str, Any]:
        item: dict[str, Any] = {"odes": dict(self.odes), "duration": self.period, "step": self.step}
        for key in ("tolerance", "order", "max_halvings", "min_step", "max_step", "precondition"):
            if getattr(self, key) is not None:
                item[key] = getattr(self, key)
        return {"flow": item}


class Reading:
    """System's reading from JSON and its check (a mixin of sdcp.system.System)."""

    # ------------------------------------------------------------------ reading and checking

    @classmethod
    def load(cls, path: str | os.PathLike[str], controller: Any = None) -> "System":
        """Read SYSTEM.json; `controller` (a path or Controller) overrides the file's network."""
        obj = read_json(path, "system file", exact=True)
        return cls.from_json(obj, base=Path(path).parent, controller=controller, what=f"system file {path}")

    @classmethod
    def from_json(cls, obj: Any, base: str | os.PathLike[str] = ".", controller: Any = None, what: str = "system") -> "System":
        from ..world.controller import Controller
        from ..verify.onnx import load_any_controller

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
                from ..world.controller import Layer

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
        system = cls(name=str(obj.get("name", "")), variables=tuple(variables), domains=np.array(domains),
                        measured=tuple(measured), controller=ctrl, inputs=tuple(inputs), output=outputs[0].name,
                        saturation=outputs[0].saturation, update=tuple(items), locals=locals_, goal=obj.get("goal"), safe=safe,
                        description=str(obj.get("description", "")), source=str(what), outputs=outputs,
                        disturbances=tuple(disturbances), flow=flow, property=prop)
        system._check(what)
        return system

    def _check(self, what: str) -> None:
        """Names and expressions: the engine's own parser reads a 0-step problem of this system."""
        from .. import _core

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
    keys = {"odes", "period", "step", "tolerance", "order", "max_halvings", "min_step", "max_step", "precondition"}
    if not isinstance(f, dict) or not {"odes", "period", "step"} <= set(f) or not set(f) <= keys:
        raise InputError(f"{what}: 'flow' must be {{\"odes\": {{variable: expr}}, \"period\": T, \"step\": h or \"adaptive\"}} "
                         f"(optional: tolerance, min_step, max_step, order, max_halvings, precondition)")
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
            raise InputError(f"{what}: flow.step \"adaptive\" needs a 'tolerance' (the remainder growth per integration step aimed at)")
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
    steps = {}
    for key in ("min_step", "max_step"):
        if key in f:
            if step != "adaptive":
                raise InputError(f"{what}: flow.{key} applies to \"step\": \"adaptive\" only")
            v = number(f[key], f"{what}: flow.{key}")
            if not (math.isfinite(v) and 0 < v <= period):
                raise InputError(f"{what}: flow.{key} must be a number in (0, period = {period!r}], got {shown(f[key])}")
            steps[key] = v
    if steps.get("min_step", 0) > steps.get("max_step", period):
        raise InputError(f"{what}: flow.min_step must be at most max_step")
    pre = f.get("precondition")
    if pre is not None and not isinstance(pre, bool):
        raise InputError(f"{what}: flow.precondition must be true or false, got {shown(pre)}")
    return Flow(tuple(odes), period, step, tol, **ints, **steps, precondition=pre)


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
