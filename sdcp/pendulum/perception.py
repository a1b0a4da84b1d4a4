"""Pendulum perception: the motion-blur map and the angle CNN nn(z) -> theta_hat.

Input convention (every world's, sdcp.world.perception.to_input): x = 1 - L/255 of the gray frame (background 0).
Motion blur (`motion_blur_input`): the shutter is open for `exposure` seconds before the frame is read,
  so the frame at time t averages the scene over the rotation the pendulum made during the exposure:
  x = mean_k x(theta - theta_dot * exposure * k / (K - 1)), k = 0..K-1 (K = `samples` sub-frames,
  integer sums, one rounding). The smear grows with |theta_dot| and its centroid trails by
  theta_dot * exposure / 2, so errors of a CNN trained on clean frames depend on theta and theta_dot.
  exposure = 0 is the clean frame.
CNN (`AngleCNN`): Conv(1, 8, 5, s 2) - ReLU - Conv(8, 16, 5, s 2) - ReLU - Linear(F, 64) - ReLU -
  Linear(64, 2) -> (sin, cos); theta_hat = atan2(sin, cos) in (-pi, pi]. Predicting the point on the
  circle keeps the target continuous across theta = +-pi. About 0.9 MMAC a frame at 64 x 64.
File: .npz with `resolution` [H, W], `kind` "pendulum-angle" and the tensors (conv1_weight, ...),
  a JSON card beside it (sdcp.world.perception.CNN.save).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import read_npz
from ..world import shipped
from ..world.perception import CNN, check_finite, to_input, weights_resolution
from .render import render

DEFAULT_SIZE = 64
KIND = "pendulum-angle"


def default_perception_path(size: int | None = None) -> Path:
    s = size or DEFAULT_SIZE
    return shipped.perception_path((s, s), system="pendulum")


def motion_blur_input(theta, theta_dot, exposure: float, size: int = DEFAULT_SIZE, samples: int = 5) -> np.ndarray:
    """CNN input float32 (N, size, size) of the frame blurred over the last `exposure` seconds of rotation."""
    th = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    thdot = np.broadcast_to(np.asarray(theta_dot, dtype=np.float64), th.shape)
    if not np.isfinite(exposure) or exposure < 0:
        raise InputError(f"motion blur: exposure must be finite and >= 0, got {exposure}")
    if exposure == 0:
        return to_input(render(th, size))
    if int(samples) != samples or samples < 2:
        raise InputError(f"motion blur: samples must be an integer >= 2, got {samples}")
    k = np.linspace(0.0, 1.0, int(samples))
    angles = th[:, None] - thdot[:, None] * exposure * k[None, :]
    frames = render(angles.reshape(-1), size).reshape(th.shape[0], int(samples), size, size)
    total = frames.sum(axis=1, dtype=np.uint16)  # exact: at most 255 K
    full = np.float32(255 * int(samples))
    return ((full - total.astype(np.float32)) / full).astype(np.float32)


def angle_error(theta_hat, theta) -> np.ndarray:
    """|theta_hat - theta| on the circle (in [0, pi])."""
    d = np.mod(np.asarray(theta_hat) - np.asarray(theta) + np.pi, 2 * np.pi) - np.pi
    return np.abs(d)


@dataclass(frozen=True)
class Architecture:
    height: int
    width: int
    channels: tuple[int, int] = (8, 16)
    kernel: int = 5
    stride: int = 2
    hidden: int = 64

    @property
    def feature_shape(self) -> tuple[int, int]:
        h, w = self.height, self.width
        for _ in range(2):
            h, w = (h - self.kernel) // self.stride + 1, (w - self.kernel) // self.stride + 1
        return h, w

    @property
    def features(self) -> int:
        h, w = self.feature_shape
        return self.channels[1] * h * w


def _make_module(arch: Architecture) -> Any:
    import torch

    nn = torch.nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv1 = nn.Conv2d(1, arch.channels[0], arch.kernel, stride=arch.stride)
            self.conv2 = nn.Conv2d(arch.channels[0], arch.channels[1], arch.kernel, stride=arch.stride)
            self.fc1 = nn.Linear(arch.features, arch.hidden)
            self.fc2 = nn.Linear(arch.hidden, 2)

        def forward(self, x):  # (N, H, W) -> (N, 2) = (sin, cos)
            x = torch.relu(self.conv1(x[:, None]))
            x = torch.relu(self.conv2(x))
            return self.fc2(torch.relu(self.fc1(x.flatten(1))))

    return Net()


class AngleCNN(CNN):
    """nn(z) -> theta_hat = atan2(sin, cos) at one resolution (save, sha256, to: sdcp.world.perception.CNN)."""

    def __init__(self, arch: Architecture, module: Any = None, identity: str = "", source: str = "<in memory>"):
        if min(arch.feature_shape) < 1:
            raise InputError(f"resolution {arch.height} x {arch.width} is too small for the angle CNN")
        super().__init__(arch, module, identity, source)

    @staticmethod
    def make_module(arch: Architecture) -> Any:
        return _make_module(arch)

    def predict(self, x: np.ndarray, batch: int = 1024) -> np.ndarray:
        """CNN inputs float32 (N, H, W) -> angles float64 (N,) in (-pi, pi]."""
        out = self.outputs(x, batch, 2)
        return np.arctan2(out[:, 0], out[:, 1])

    def save(self, path: str | os.PathLike[str], card: dict | None = None) -> None:
        super().save(path, card, kind=np.array(KIND))


def load_perception(path: str | os.PathLike[str] | None = None) -> AngleCNN:
    """Load an angle CNN .npz (default: the shipped one at DEFAULT_SIZE)."""
    import torch

    path = default_perception_path() if path is None else Path(path)
    arrays = read_npz(path, "perception weights")
    if str(arrays.get("kind", "")) != KIND or "resolution" not in arrays:
        raise InputError(f"perception weights {path}: not a pendulum angle CNN (needs kind {KIND!r} and resolution)")
    h, w = weights_resolution(arrays["resolution"], path)
    arch = Architecture(h, w)
    # the largest tensor must fit the resolution before a network of that size is built
    fc1 = arrays.get("fc1_weight")
    if min(arch.feature_shape) >= 1 and (fc1 is None or tuple(fc1.shape) != (arch.hidden, arch.features)):
        raise InputError(f"perception weights {path}: tensor fc1.weight missing or not of shape {(arch.hidden, arch.features)}")
    cnn = AngleCNN(arch)
    expected = {k: tuple(v.shape) for k, v in cnn.module.state_dict().items()}
    state = {}
    for k, shape in expected.items():
        a = arrays.get(k.replace(".", "_"))
        if a is None or tuple(a.shape) != shape:
            raise InputError(f"perception weights {path}: tensor {k} missing or not of shape {shape}")
        check_finite(a, f"perception weights {path}: tensor {k}")
        state[k] = torch.from_numpy(np.asarray(a, dtype=np.float32))
    cnn.module.load_state_dict(state)
    return cnn.loaded_from(path)
