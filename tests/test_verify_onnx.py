"""ONNX controllers: a Gemm/activation chain converts to the same network as its source."""

from __future__ import annotations

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car import Controller, Layer

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from sdcp.verify.onnx import load_any_controller, load_onnx  # noqa: E402


def _controller(seed: int = 0) -> Controller:
    rng = np.random.default_rng(seed)
    return Controller((Layer(rng.normal(size=(16, 2)), rng.normal(size=16), "sigmoid"),
                       Layer(rng.normal(size=(16, 16)), rng.normal(size=16), "sigmoid"),
                       Layer(rng.normal(size=(1, 16)), rng.normal(size=1), "tanh")))


def _to_onnx(ctrl: Controller, path, matmul: bool = False) -> None:
    nodes, inits, cur = [], [], "x"
    acts = {"sigmoid": "Sigmoid", "tanh": "Tanh", "relu": "Relu"}
    for i, layer in enumerate(ctrl.layers):
        w, b = f"w{i}", f"b{i}"
        if matmul:  # MatMul + Add, weights stored in x in out
            inits += [numpy_helper.from_array(layer.weights.T.astype(np.float32), w), numpy_helper.from_array(layer.biases.astype(np.float32), b)]
            nodes += [helper.make_node("MatMul", [cur, w], [f"m{i}"]), helper.make_node("Add", [f"m{i}", b], [f"z{i}"])]
        else:  # Gemm with transB = 1 (torch's form)
            inits += [numpy_helper.from_array(layer.weights.astype(np.float32), w), numpy_helper.from_array(layer.biases.astype(np.float32), b)]
            nodes.append(helper.make_node("Gemm", [cur, w, b], [f"z{i}"], transB=1))
        nodes.append(helper.make_node(acts[layer.activation], [f"z{i}"], [f"a{i}"]))
        cur = f"a{i}"
    graph = helper.make_graph(nodes, "ctrl", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 2])],
                              [helper.make_tensor_value_info(cur, TensorProto.FLOAT, [None, 1])], inits)
    onnx.save(helper.make_model(graph), str(path))


@pytest.mark.parametrize("matmul", [False, True], ids=["gemm", "matmul-add"])
def test_onnx_chain_matches_source(tmp_path, matmul) -> None:
    ctrl = _controller()
    path = tmp_path / "ctrl.onnx"
    _to_onnx(ctrl, path, matmul)
    loaded = load_any_controller(path)
    assert loaded.shape == ctrl.shape
    x = np.random.default_rng(1).normal(size=(100, 2))
    # The file holds float32 weights: agreement to float32 precision.
    np.testing.assert_allclose(loaded.forward(x), ctrl.forward(x), atol=1e-5)


def test_onnx_unsupported_operator_is_named(tmp_path) -> None:
    graph = helper.make_graph([helper.make_node("Softmax", ["x"], ["y"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 2])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, 2])])
    path = tmp_path / "bad.onnx"
    onnx.save(helper.make_model(graph), str(path))
    with pytest.raises(InputError, match="Softmax"):
        load_onnx(path)


def test_onnx_corrupt_file(tmp_path) -> None:
    path = tmp_path / "junk.onnx"
    path.write_bytes(b"not a protobuf at all")
    with pytest.raises(InputError, match="junk.onnx"):
        load_onnx(path)


def test_save_onnx_reads_back_bit_for_bit_and_runs_the_same(tmp_path) -> None:
    """Export and re-read: the same doubles, the same outputs; onnx's own reference evaluator agrees."""
    from onnx.reference import ReferenceEvaluator

    from sdcp.verify.onnx import save_onnx

    rng = np.random.default_rng(4)
    nets = [_controller(3),
            Controller((Layer(rng.normal(size=(8, 6)), rng.normal(size=8), "relu"),  # three outputs, a linear last layer
                        Layer(rng.normal(size=(3, 8)), rng.normal(size=3), "linear")))]
    for i, ctrl in enumerate(nets):
        path = save_onnx(ctrl, tmp_path / f"n{i}.onnx")
        back = load_onnx(path)
        assert [l.activation for l in back.layers] == [l.activation for l in ctrl.layers]
        for a, b in zip(back.layers, ctrl.layers):
            np.testing.assert_array_equal(a.weights, b.weights)
            np.testing.assert_array_equal(a.biases, b.biases)
        x = rng.uniform(-2, 2, (50, ctrl.shape[0]))
        np.testing.assert_array_equal(back.forward_all(x), ctrl.forward_all(x))
        (y,) = ReferenceEvaluator(str(path)).run(None, {"x": x})
        np.testing.assert_allclose(y, ctrl.forward_all(x), rtol=1e-13, atol=1e-13)


def test_the_arch_comp_networks_go_to_onnx_and_back_unchanged(tmp_path) -> None:
    from pathlib import Path

    from sdcp.verify.onnx import save_onnx
    from sdcp.verify.polar import load_polar

    arch = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp"
    files = sorted(arch.glob("*/*.polar"))
    if not files:
        pytest.skip("../shared/reference/arch-comp absent")
    rng = np.random.default_rng(5)
    for f in files:
        ctrl = load_polar(f)
        back = load_any_controller(save_onnx(ctrl, tmp_path / (f.stem + ".onnx")))
        x = rng.uniform(-1, 1, (100, ctrl.shape[0]))
        np.testing.assert_array_equal(back.forward_all(x), ctrl.forward_all(x), err_msg=f.name)
