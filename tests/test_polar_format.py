"""POLAR's network text (`.polar`): one reading in Python (`load_polar`) and the engine
(`{"polar": FILE}` in a problem), the ARCH-COMP networks of ../shared/reference, bad files refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdcp import _core
from sdcp.errors import InputError
from sdcp.verify.onnx import load_any_controller
from sdcp.verify.polar import load_polar

ARCH = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp"
# 2 inputs, 1 output, one hidden layer of 2: h = relu(W1 x + b1), y = tanh(W2 h + b2)
SMALL = "2\n1\n1\n2\nReLU\ntanh\n1.0\n-2.0\n0.5\n0.25\n3.0\n-1.0\n1.5\n-0.5\n0.0\n0.0\n1.0\n"


def engine_value(net_file: Path, x: np.ndarray) -> tuple[float, float]:
    """The engine's enclosure of the network's single output at the point x."""
    names = [f"x{i}" for i in range(len(x))]
    problem = {"format": "sdcp-problem/1", "variables": names, "locals": ["u"],
               "networks": {"c": {"polar": str(net_file)}},
               "initial": {"mode": "m", "box": {n: [float(v), float(v)] for n, v in zip(names, x)}}, "steps": 1,
               "modes": {"m": {"update": [{"assign": "u", "expr": f"c({', '.join(names)})"},
                                          {"assign": names[0], "expr": "u"}]}}}
    res = json.loads(_core.verify(json.dumps(problem), ".", 1))
    lo, hi = res["steps"][1]["hull"][0]
    return lo, hi


def test_the_small_network_reads_as_written(tmp_path: Path) -> None:
    f = tmp_path / "n.polar"
    f.write_text(SMALL)
    c = load_polar(f)
    assert [l.activation for l in c.layers] == ["relu", "tanh"]
    np.testing.assert_array_equal(c.layers[0].weights, [[1.0, -2.0], [0.25, 3.0]])
    np.testing.assert_array_equal(c.layers[0].biases, [0.5, -1.0])
    x = np.array([0.3, -0.2])
    y = np.tanh(np.array([1.5, -0.5]) @ np.maximum(c.layers[0].weights @ x + c.layers[0].biases, 0))
    lo, hi = engine_value(f, x)
    assert lo <= y <= hi and hi - lo < 1e-12
    assert load_any_controller(f).sha256 == c.sha256


def test_offset_and_scale_become_a_last_linear_layer(tmp_path: Path) -> None:
    f = tmp_path / "n.polar"
    f.write_text(SMALL[: -len("0.0\n1.0\n")] + "2.0\n3.0\n")
    c = load_polar(f)
    assert len(c.layers) == 3 and c.layers[2].activation == "linear"
    x = np.array([0.1, 0.4])
    lo, hi = engine_value(f, x)
    h = np.maximum(c.layers[0].weights @ x + c.layers[0].biases, 0)
    y = (np.tanh(c.layers[1].weights @ h + c.layers[1].biases)[0] - 2.0) * 3.0
    assert lo <= y <= hi
    assert abs(float(np.ravel(c.forward(x[None, :]))[0]) - y) < 1e-12


@pytest.mark.parametrize("text, message", [
    (SMALL + "7\n", "the counts need 11 more numbers"),
    (SMALL[:-4], "the counts need 11 more numbers"),
    ("2\n1\n1\n100000\nReLU\ntanh\n1.0\n", "the counts need 400003 more numbers"),  # huge counts, few numbers: no allocation
    ("2\n1\n1\n2.5\n", "hidden layer size must be an integer"),
    ("2\n1\n1\n2\nswish\ntanh\n", "unknown activation"),
    (SMALL.replace("0.25", "0x1p"), "is not a finite decimal number"),
    (SMALL.replace("0.25", "010"), "is not a finite decimal number"),
])
def test_bad_files_are_one_clear_error_in_both_readers(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "bad.polar"
    f.write_text(text)
    with pytest.raises(InputError, match=message):
        load_polar(f)
    with pytest.raises(ValueError, match=message):
        engine_value(f, np.zeros(2))


@pytest.mark.skipif(not ARCH.exists(), reason="../shared/reference/arch-comp absent")
@pytest.mark.parametrize("name", ["TORA/TORA_sigmoid_controller.polar", "TORA/TORA_ReLUtanh_controller.polar",
                                  "ACC/ACC_controller_relu.polar", "ACC/ACC_controller_tanh.polar",
                                  "InvertedPendulum/InvertedPendulum_controller.polar"])
def test_the_arch_comp_networks_read_the_same_in_both(name: str) -> None:
    f = ARCH / name
    c = load_polar(f)
    rng = np.random.default_rng(4)
    n_in = c.layers[0].weights.shape[1]
    for x in rng.uniform(-1, 1, (3, n_in)):
        a = x
        for layer in c.layers:
            z = layer.weights @ a + layer.biases
            a = {"sigmoid": lambda v: 1 / (1 + np.exp(-v)), "tanh": np.tanh, "relu": lambda v: np.maximum(v, 0),
                 "linear": lambda v: v}[layer.activation](z)
        lo, hi = engine_value(f, x)
        assert lo - 1e-12 <= a[0] <= hi + 1e-12 and hi - lo < 1e-9


@pytest.mark.skipif(not ARCH.exists(), reason="../shared/reference/arch-comp absent")
def test_a_network_with_several_outputs_gives_all_in_one_pass() -> None:
    """AttitudeControl's controller has 3 outputs: forward_all gives them; forward (one control) refuses."""
    c = load_polar(ARCH / "AttitudeControl" / "AttitudeControl_controller.polar")
    assert c.shape[0] == 6 and c.outputs == 3
    x = np.random.default_rng(0).uniform(-0.5, 0.5, (5, 6))
    y = c.forward_all(x)
    assert y.shape == (5, 3) and np.isfinite(y).all()
    a = x.T
    for layer in c.layers:  # the formula by hand, column by column
        z = layer.weights @ a + layer.biases[:, None]
        a = {"sigmoid": lambda v: 1 / (1 + np.exp(-v)), "tanh": np.tanh, "relu": lambda v: np.maximum(v, 0),
             "linear": lambda v: v}[layer.activation](z)
    np.testing.assert_allclose(y, a.T, rtol=1e-12, atol=1e-12)
    with pytest.raises(InputError, match="3 outputs where one is needed"):
        c.forward(x)
