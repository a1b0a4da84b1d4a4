"""The neural controller of every world, h(estimate, state...) -> u, and its Verisig DNN YAML file format.

What: `Controller` (a feed-forward network act(W a + b) per layer), `load_controller`,
`save_controller`, `from_yaml`, `to_yaml` (ONNX and POLAR files: sdcp.verify.onnx, sdcp.verify.polar).
Format (Verisig `examples/mountain_car/sig16x16.yml`): a YAML mapping with `activations`
{1: Sigmoid, ...}, `offsets` {1: [b...]}, `weights` {1: [[row...] ...]} keyed by layer 1..L;
`weights[l]` is out x in; inputs are raw (Mountain Car: [position, velocity]); the output is the control u.
Activations read case-insensitively: sigmoid, tanh, relu, linear.
Numbers: JSON's decimal grammar only (`0`, `-0.5`, `1e-3`), read the same by the C++ reader;
forms YAML 1.1 would turn into other numbers (`010` octal = 8, `0x1f`, `1:30` sexagesimal,
`1_000`, `.inf`, `.nan`, `+1`) and quoted numbers are refused, and so are duplicate keys.
Numerics: float64 throughout; the numpy forward pass is the reference (collected controls are
computed with it); the torch forward pass is the same formula, for differentiable use.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import InputError
from ..io import input_file, write_text
from . import shipped

ACTIVATIONS = ("sigmoid", "tanh", "relu", "linear")
_YAML_NAMES = {"sigmoid": "Sigmoid", "tanh": "Tanh", "relu": "Relu", "linear": "Linear"}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # exp(-|x|) never overflows; both branches are the exact logistic function.
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


_NUMPY_ACT = {"sigmoid": _sigmoid, "tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "linear": lambda x: x}


@dataclass(frozen=True)
class Layer:
    weights: np.ndarray  # (out, in) float64
    biases: np.ndarray  # (out,) float64
    activation: str


@dataclass(frozen=True)
class Controller:
    """u = h(inputs): a feed-forward network (Mountain Car: one output, h(p_hat, v); an ARCH-COMP
    controller may have several: `forward_all`); `source`/`sha256` identify the file it came from."""

    layers: tuple[Layer, ...]
    source: str = ""
    sha256: str = field(default="")

    def __post_init__(self) -> None:
        if not self.layers:
            raise InputError("controller: a network needs at least one layer")
        fixed = []
        for i, layer in enumerate(self.layers, start=1):
            w = np.asarray(layer.weights, dtype=np.float64)
            b = np.asarray(layer.biases, dtype=np.float64).reshape(-1)
            if w.ndim != 2:
                raise InputError(f"controller layer {i}: weights must be a matrix (out x in), got shape {w.shape}")
            if b.shape != (w.shape[0],):
                raise InputError(f"controller layer {i}: {b.shape[0]} offsets for {w.shape[0]} outputs")
            if i > 1 and w.shape[1] != fixed[-1].weights.shape[0]:
                raise InputError(
                    f"controller layer {i}: weights take {w.shape[1]} inputs but layer {i - 1} has {fixed[-1].weights.shape[0]} outputs"
                )
            act = str(layer.activation).lower()
            if act not in ACTIVATIONS:
                raise InputError(f"controller layer {i}: unknown activation {layer.activation!r} (known: {', '.join(ACTIVATIONS)})")
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise InputError(f"controller layer {i}: non-finite weight or offset")
            fixed.append(Layer(w, b, act))
        object.__setattr__(self, "layers", tuple(fixed))
        if not self.sha256:
            object.__setattr__(self, "sha256", hashlib.sha256(to_yaml(self).encode()).hexdigest())

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.layers[0].weights.shape[1], *(l.weights.shape[0] for l in self.layers))

    @property
    def outputs(self) -> int:
        return int(self.layers[-1].weights.shape[0])

    def forward(self, x: np.ndarray) -> np.ndarray:
        """x (N, k) raw inputs (Mountain Car: [p_hat, v]) -> u (N,), numpy float64; one-output networks."""
        if self.outputs != 1:  # a silent first output would be a wrong control
            raise InputError(f"controller {self.source or ''}: the network has {self.outputs} outputs where one is needed")
        return self.forward_all(x)[:, 0]

    def forward_all(self, x: np.ndarray) -> np.ndarray:
        """x (N, k) raw inputs -> (N, outputs): every output of one pass, numpy float64."""
        a = np.asarray(x, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.shape[0]:
            raise InputError(f"controller input must have shape (N, {self.shape[0]}), got {a.shape}")
        for layer in self.layers:
            a = _NUMPY_ACT[layer.activation](a @ layer.weights.T + layer.biases)
        return a

    def __call__(self, p_hat: Any, v: Any) -> np.ndarray:
        """u = h(p_hat, v) for arrays that broadcast; the result has their broadcast shape."""
        p_hat, v = np.broadcast_arrays(np.asarray(p_hat, dtype=np.float64), np.asarray(v, dtype=np.float64))
        return self.forward(np.stack([p_hat.reshape(-1), v.reshape(-1)], axis=1)).reshape(p_hat.shape)

    def torch_forward(self, x: Any) -> Any:
        """Differentiable forward pass: x tensor (..., 2) -> u (...); same dtype/device as x."""
        import torch

        a = x
        for layer in self.layers:
            w = torch.as_tensor(layer.weights, dtype=x.dtype, device=x.device)
            b = torch.as_tensor(layer.biases, dtype=x.dtype, device=x.device)
            a = _torch_act(layer.activation)(a @ w.T + b)
        return a[..., 0]

    def to_torch_module(self) -> Any:
        """A trainable torch.nn.Sequential (float64) with this network's weights."""
        import torch

        mods: list[Any] = []
        for layer in self.layers:
            lin = torch.nn.Linear(layer.weights.shape[1], layer.weights.shape[0], dtype=torch.float64)
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(layer.weights))
                lin.bias.copy_(torch.from_numpy(layer.biases))
            mods.append(lin)
            mods.append(_torch_act_module(layer.activation))
        return torch.nn.Sequential(*mods)

    @classmethod
    def from_torch_module(cls, module: Any, source: str = "") -> "Controller":
        """Inverse of `to_torch_module` (a Sequential of Linear + activation modules)."""
        import torch

        names = {torch.nn.Sigmoid: "sigmoid", torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu", torch.nn.Identity: "linear"}
        layers, pending = [], None
        for m in module:
            if isinstance(m, torch.nn.Linear):
                if pending is not None:
                    layers.append(Layer(*pending, "linear"))
                pending = (m.weight.detach().double().cpu().numpy().copy(), m.bias.detach().double().cpu().numpy().copy())
            elif type(m) in names and pending is not None:
                layers.append(Layer(*pending, names[type(m)]))
                pending = None
            else:
                raise InputError(f"controller: cannot convert torch module {type(m).__name__}")
        if pending is not None:
            layers.append(Layer(*pending, "linear"))
        return cls(tuple(layers), source=source)


def _torch_act(name: str) -> Any:
    import torch

    return {"sigmoid": torch.sigmoid, "tanh": torch.tanh, "relu": torch.relu, "linear": lambda x: x}[name]


_DECIMAL = re.compile(r"^-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?$")
_DECIMAL_TAG, _REFUSED_TAG = "tag:sdcp,2026:decimal", "tag:sdcp,2026:refused-number"


def _decimal(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int | float:
    value = float(node.value) if any(c in node.value for c in ".eE") else int(node.value)
    if not math.isfinite(value):
        raise yaml.constructor.ConstructorError(None, None, f"number {node.value} is out of range", node.start_mark)
    return value


def _refused(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> None:
    raise yaml.constructor.ConstructorError(
        None, None, f"{node.value!r} is not a plain decimal number (leading zeros, hex, octal, sexagesimal, "
        "underscores, a + sign, .inf and .nan are refused)", node.start_mark)


def _network_loader(base: type) -> type:
    """The YAML loader for network files on `base`'s parser (yaml.SafeLoader or yaml.CSafeLoader): a
    plain decimal is a number, any other YAML 1.1 number form is an error, a key given twice too."""

    class Loader(base):  # type: ignore[misc, valid-type]
        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            mapping = super().construct_mapping(node, deep)
            if len(mapping) != len(node.value):  # the last of two equal keys would win silently
                seen: set = set()
                for key_node, _ in node.value:
                    key = self.construct_object(key_node)
                    if key in seen:
                        raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
                    seen.add(key)
            return mapping

    Loader.yaml_implicit_resolvers = {
        ch: [(_REFUSED_TAG if tag in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float") else tag, rx) for tag, rx in rs]
        for ch, rs in base.yaml_implicit_resolvers.items()
    }
    for ch in "-0123456789":  # tried first, so only what _DECIMAL rejects reaches the refused forms
        Loader.yaml_implicit_resolvers.setdefault(ch, []).insert(0, (_DECIMAL_TAG, _DECIMAL))
    Loader.add_constructor(_DECIMAL_TAG, _decimal)
    Loader.add_constructor(_REFUSED_TAG, _refused)
    return Loader


# On libyaml's parser where PyYAML was built with it: the resolvers and constructors are the same
# Python, the parsing 7-9x faster (a 2-300-300-1 network, 2.3 MB: 1.3 s instead of 9.1 s).
_NetworkLoader = _network_loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def _numbers(value: Any, what: str) -> Any:
    """`value` if it is a number or nested lists of numbers (never a bool or a string), else InputError."""
    if isinstance(value, list):
        for v in value:
            _numbers(v, what)
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{what}: {value!r} is not a number")
    return value


def _torch_act_module(name: str) -> Any:
    import torch

    return {"sigmoid": torch.nn.Sigmoid, "tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "linear": torch.nn.Identity}[name]()


def _layer_list(doc: dict, key: str, path: str) -> dict[int, Any]:
    part = doc.get(key)
    if not isinstance(part, dict) or not part:
        raise InputError(f"controller file {path}: missing or empty '{key}' mapping")
    try:
        return {int(k): v for k, v in part.items()}
    except (TypeError, ValueError):
        raise InputError(f"controller file {path}: '{key}' keys must be layer numbers 1..L") from None


def from_yaml(text: str, path: str = "<string>") -> Controller:
    try:
        doc = yaml.load(text, Loader=_NetworkLoader)
    except yaml.YAMLError as e:
        raise InputError(f"controller file {path}: not valid YAML ({e})") from None
    except RecursionError:  # PyYAML's own parser on deep nesting (libyaml stops at its depth limit)
        raise InputError(f"controller file {path}: not valid YAML (nested too deeply)") from None
    if not isinstance(doc, dict):
        raise InputError(f"controller file {path}: expected a mapping with activations, offsets, weights")
    acts, offs, ws = (_layer_list(doc, k, path) for k in ("activations", "offsets", "weights"))
    n = len(ws)
    if sorted(ws) != list(range(1, n + 1)) or sorted(acts) != sorted(ws) or sorted(offs) != sorted(ws):
        raise InputError(
            f"controller file {path}: activations, offsets and weights must all be keyed by layers 1..{n} "
            f"(got {sorted(acts)}, {sorted(offs)}, {sorted(ws)})"
        )
    layers = []
    for i in range(1, n + 1):
        try:
            w = np.array(_numbers(ws[i], f"controller file {path}: layer {i} weights"), dtype=np.float64)
            b = np.array(_numbers(offs[i], f"controller file {path}: layer {i} offsets"), dtype=np.float64)
        except (TypeError, ValueError) as e:
            if isinstance(e, InputError):
                raise
            raise InputError(f"controller file {path}: layer {i} weights/offsets are not numeric (or ragged)") from None
        if w.ndim == 1 and b.size == 1:  # a one-output layer may be written as a single row
            w = w[None, :]
        layers.append(Layer(w, b, str(acts[i])))
    try:
        sha = hashlib.sha256(text.encode()).hexdigest()
        return Controller(tuple(layers), source=str(path), sha256=sha)
    except InputError as e:
        raise InputError(f"controller file {path}: {e}") from None


def to_yaml(ctrl: Controller) -> str:
    """Verisig DNN YAML; floats are written with repr precision, so load(save(c)) == c exactly."""
    doc = {
        "activations": {i: _YAML_NAMES[l.activation] for i, l in enumerate(ctrl.layers, 1)},
        "offsets": {i: [float(x) for x in l.biases] for i, l in enumerate(ctrl.layers, 1)},
        "weights": {i: [[float(x) for x in row] for row in l.weights] for i, l in enumerate(ctrl.layers, 1)},
    }
    return yaml.safe_dump(doc, default_flow_style=False, sort_keys=True)


def load_controller(path: str | os.PathLike[str] | None = None) -> Controller:
    """Read a Verisig DNN YAML file (default: the shipped models/controller.yml, Mountain Car's)."""
    path = shipped.controller_path() if path is None else Path(path)
    try:
        text = input_file(path, "controller file").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"controller file {path}: cannot be read ({e})") from None
    return from_yaml(text, str(path))


def save_controller(ctrl: Controller, path: str | os.PathLike[str]) -> Path:
    """Write `ctrl` as Verisig DNN YAML, atomically."""
    return write_text(path, to_yaml(ctrl))
