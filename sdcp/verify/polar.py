"""Feed-forward controllers from POLAR's network text (`nn_*` / `.polar` files), as Controllers.

What: `load_polar(path)` reads the input count, the output count, the hidden layer count, each
hidden layer's size, one activation per layer (hidden and output: sigmoid, tanh, ReLU, Affine),
then per layer and neuron its weights and bias, then the output offset and scale (the network's
output is (y - offset) * scale; anything but offset 0, scale 1 becomes a last linear layer).
The C++ reader (`Network::from_polar_text`, problem files' `{"polar": FILE}`) takes the same text
the same way: numbers as JSON writes them, the counts exact. Errors: InputError naming the file.
"""

from __future__ import annotations

import hashlib
import os
import re

import numpy as np

from ..errors import InputError
from ..io import read_bytes
from ..world.controller import Controller, Layer

_NUMBER = re.compile(r"-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?\Z")
_ACTIVATIONS = {"sigmoid": "sigmoid", "tanh": "tanh", "relu": "relu", "affine": "linear", "linear": "linear", "identity": "linear"}


def load_polar(path: str | os.PathLike[str]) -> Controller:
    data = read_bytes(path, "POLAR network")
    try:
        tokens = data.decode("ascii").split()
    except UnicodeDecodeError:
        raise InputError(f"POLAR network {path}: not ASCII text") from None
    at = 0

    def take(what: str) -> str:
        nonlocal at
        if at >= len(tokens):
            raise InputError(f"POLAR network {path}: ends early: expected {what} (token {at + 1})")
        at += 1
        return tokens[at - 1]

    def number(what: str) -> float:
        t = take(what)
        v = float(t) if _NUMBER.match(t) else float("nan")
        if not np.isfinite(v):
            raise InputError(f"POLAR network {path}: {what}: token {at} {t!r} is not a finite decimal number")
        return v

    def count(what: str, lo: int, hi: int) -> int:
        v = number(what)
        if not (lo <= v <= hi and v == int(v)):
            raise InputError(f"POLAR network {path}: {what} must be an integer in [{lo}, {hi}], got {tokens[at - 1]!r}")
        return int(v)

    sizes = [count("the input count", 1, 100000)]
    outputs = count("the output count", 1, 100000)
    sizes += [count("a hidden layer size", 1, 100000) for _ in range(count("the hidden layer count", 0, 1000))] + [outputs]
    acts = []
    for _ in range(len(sizes) - 1):
        name = take("an activation")
        if name.lower() not in _ACTIVATIONS:
            raise InputError(f"POLAR network {path}: unknown activation {name!r} (sigmoid, tanh, ReLU, Affine)")
        acts.append(_ACTIVATIONS[name.lower()])
    needed = sum(n_in * n_out + n_out for n_in, n_out in zip(sizes[:-1], sizes[1:])) + 2  # + offset, scale
    if needed != len(tokens) - at:  # before any allocation: the counts may be huge
        raise InputError(f"POLAR network {path}: the counts need {needed} more numbers (weights, biases, offset, scale), "
                         f"the file has {len(tokens) - at}")
    layers = []
    for n_in, n_out, act in zip(sizes[:-1], sizes[1:], acts):
        w, b = np.empty((n_out, n_in)), np.empty(n_out)
        for r in range(n_out):
            w[r] = [number("a weight") for _ in range(n_in)]
            b[r] = number("a bias")
        layers.append(Layer(w, b, act))
    offset, scale = number("the output offset"), number("the output scale")
    if offset != 0.0 or scale != 1.0:
        layers.append(Layer(np.eye(outputs) * scale, np.full(outputs, -offset * scale), "linear"))
    return Controller(tuple(layers), source=str(path), sha256=hashlib.sha256(data).hexdigest())
