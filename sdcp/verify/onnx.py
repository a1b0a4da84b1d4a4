"""Feed-forward controllers from ONNX, as `sdcp.mountain_car.Controller` (then inlined in problems).

What: `load_onnx(path)` reads a chain of Gemm (or MatMul + Add) nodes with Sigmoid / Tanh / Relu
activations between them, the form `torch.onnx.export` gives for an nn.Sequential of Linear layers.
Inputs: an .onnx file with one input and one output. Outputs: a Controller (weights out x in,
float64). Anything else (convolutions, branches, unknown operators) raises InputError naming the
node. `save_onnx(controller, path)` writes any Controller (several outputs too) as that chain in
float64 (Gemm with transB = 1, then the activation), so reading it back gives the same weights bit
for bit and the same outputs. Needs the `onnx` package (`pip install onnx`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import atomic_write, input_file
from ..world.controller import Controller, Layer

_ACTIVATIONS = {"Sigmoid": "sigmoid", "Tanh": "tanh", "Relu": "relu", "Identity": "linear"}


def _attr(node: Any, name: str, default: Any) -> Any:
    import onnx

    for a in node.attribute:
        if a.name == name:
            return onnx.helper.get_attribute_value(a)
    return default


def _constant(node: Any) -> np.ndarray:
    """The value of a Constant node: a tensor, or the scalar / list forms value_float(s), value_int(s)."""
    import onnx
    from onnx import numpy_helper

    for a in node.attribute:
        v = onnx.helper.get_attribute_value(a)
        if a.name == "value":
            return numpy_helper.to_array(v).astype(np.float64)
        if a.name in ("value_float", "value_int", "value_floats", "value_ints"):
            return np.asarray(v, dtype=np.float64)
    raise ValueError(f"Constant node {node.name!r} has no value, value_float(s) or value_int(s)")


def load_onnx(path: str | os.PathLike[str]) -> Controller:
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError:
        raise InputError("reading ONNX networks needs the onnx package: please install onnx (pip install onnx)") from None
    input_file(path, "ONNX file")
    try:
        model = onnx.load(os.fspath(path))
    except Exception as e:  # onnx raises DecodeError and friends for a corrupt file
        raise InputError(f"ONNX file {path}: cannot be parsed ({e})") from None
    graph = model.graph
    try:
        consts = {t.name: numpy_helper.to_array(t).astype(np.float64) for t in graph.initializer}
        for node in graph.node:  # Constant nodes carry weights in some exporters
            if node.op_type == "Constant":
                consts[node.output[0]] = _constant(node)
    except (TypeError, ValueError) as e:
        raise InputError(f"ONNX file {path}: a constant is not numeric ({e})") from None
    inputs = [i.name for i in graph.input if i.name not in consts]
    if len(inputs) != 1 or len(graph.output) != 1:
        raise InputError(f"ONNX file {path}: expected one input and one output, got {len(inputs)} and {len(graph.output)}")

    layers: list[Layer] = []
    pending: list[np.ndarray] | None = None  # [weights (out x in), biases] awaiting an activation
    current = inputs[0]

    def flush(activation: str) -> None:
        nonlocal pending
        if pending is None:
            raise InputError(f"ONNX file {path}: activation {activation} without a preceding linear layer")
        layers.append(Layer(pending[0], pending[1], activation))
        pending = None

    for i, node in enumerate(n for n in graph.node if n.op_type != "Constant"):
        where = f"ONNX file {path}: node {i} ({node.op_type} {node.name!r})"
        data = [x for x in node.input if x not in consts]
        if data != [current]:
            raise InputError(f"{where}: not a simple chain (reads {list(node.input)})")
        if node.op_type == "Gemm":
            if pending is not None:
                flush("linear")
            w = consts[node.input[1]]
            if _attr(node, "transB", 0) == 0:
                w = w.T  # Gemm computes x @ B (+ C); we store weights out x in
            if _attr(node, "transA", 0) != 0:
                raise InputError(f"{where}: transA is not supported")
            w = w * float(_attr(node, "alpha", 1.0))
            b = consts[node.input[2]] * float(_attr(node, "beta", 1.0)) if len(node.input) > 2 else np.zeros(w.shape[0])
            pending = [w, np.broadcast_to(b, (w.shape[0],)).copy()]
        elif node.op_type == "MatMul":
            if pending is not None:
                flush("linear")
            w = consts[node.input[1]].T
            pending = [w, np.zeros(w.shape[0])]
        elif node.op_type == "Add":
            if pending is None:
                raise InputError(f"{where}: Add without a preceding MatMul")
            b = next(consts[x] for x in node.input if x in consts)
            pending[1] = pending[1] + np.broadcast_to(b, pending[1].shape)
        elif node.op_type in _ACTIVATIONS:
            flush(_ACTIVATIONS[node.op_type])
        else:
            raise InputError(f"{where}: unsupported operator (supported: Gemm, MatMul, Add, {', '.join(_ACTIVATIONS)})")
        current = node.output[0]
    if pending is not None:
        flush("linear")
    if current != graph.output[0].name:
        raise InputError(f"ONNX file {path}: the chain does not end at the graph output {graph.output[0].name!r}")
    return Controller(tuple(layers), source=os.fspath(path))


def save_onnx(ctrl: Controller, path: str | os.PathLike[str]) -> Any:
    """Write `ctrl` as ONNX (opset 13, float64, a batch dimension "N"), atomically; returns the path."""
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError:
        raise InputError("writing ONNX networks needs the onnx package: please install onnx (pip install onnx)") from None
    names = {v: k for k, v in _ACTIVATIONS.items()}
    nodes, inits, cur = [], [], "x"
    for i, layer in enumerate(ctrl.layers):
        inits += [numpy_helper.from_array(np.ascontiguousarray(layer.weights, dtype=np.float64), f"W{i}"),
                  numpy_helper.from_array(np.ascontiguousarray(layer.biases, dtype=np.float64), f"b{i}")]
        nodes.append(helper.make_node("Gemm", [cur, f"W{i}", f"b{i}"], [f"z{i}"], transB=1, name=f"layer{i}"))
        cur = f"z{i}"
        if layer.activation != "linear":
            nodes.append(helper.make_node(names[layer.activation], [cur], [f"a{i}"], name=f"{layer.activation}{i}"))
            cur = f"a{i}"
    graph = helper.make_graph(nodes, "controller", [helper.make_tensor_value_info("x", TensorProto.DOUBLE, ["N", ctrl.shape[0]])],
                              [helper.make_tensor_value_info(cur, TensorProto.DOUBLE, ["N", ctrl.outputs])], inits)
    model = helper.make_model(graph, producer_name="sdcp", opset_imports=[helper.make_opsetid("", 13)])
    onnx.checker.check_model(model)
    data = model.SerializeToString()
    return atomic_write(path, lambda f: f.write(data))


def load_any_controller(path: str | os.PathLike[str]) -> Controller:
    """A controller from Verisig YAML or, by the suffix, from ONNX (.onnx) or POLAR's text (.polar)."""
    from ..world.controller import load_controller
    from .polar import load_polar

    suffix = os.fspath(path).lower()
    return load_onnx(path) if suffix.endswith(".onnx") else load_polar(path) if suffix.endswith(".polar") else load_controller(path)
