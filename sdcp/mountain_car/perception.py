"""Perception: the maps that perturb frames, and the position-regression CNN nn(z) -> p_hat.

Input convention (the authors', every world's: sdcp.world.perception.to_input): the CNN sees
x = 1 - L/255 (background 0, car and track near 1).
Maps (paper appendix B; authors' code):
  contrast(frames, alpha)  PIL.ImageEnhance.Contrast(img).enhance(alpha), vectorised and equal to
                           PIL: degenerate = int(mean + 0.5); out = (uint8)(deg + alpha (img - deg))
                           in float32, clipped to [0, 255] when alpha is outside [0, 1].
  blur_input(p, delta)     z = 0.5 s(p - d) + s(p) + 0.5 s(p + d), normalised to [0, 1] (d one number,
                           or one per frame for motion blur). The authors
                           sum the L/255 frames, divide by the max (2: white background) and invert;
                           in CNN-input terms that is (0.5 x(p - d) + x(p) + 0.5 x(p + d)) / 2 (the
                           same whenever some pixel is white in all three frames, as the background
                           always is), which is what this returns: 0 background, 1 dark in all three.
CNN (paper appendix B; exact at 400 x 600, reference/PROVENANCE.md): Conv(1, 16, k1, s 2) - ReLU -
  MaxPool(q, s 2) - Conv(16, 16, k2, s 2) - ReLU - MaxPool(q, s 2) - Linear(F, 100) - ReLU -
  Linear(100, 1) - tanh; p_hat = 0.9 out - 0.3 (range [-1.2, 0.6]).
  Scaling rule: with f = width / 600, kernels k1 = round(32 f), k2 = round(24 f), q = round(16 f)
  (at least 2 each); strides stay 2 (they cannot shrink below 1, and 2 keeps F small); F follows
  from the resolution. At 400 x 600 this is the authors' network (F = 2688) and loads their npz.
  Unpadded strided layers ignore the last rows/columns that do not fill a window
  (`Architecture.seen`); pick resolutions whose seen area covers the track up to the goal.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import read_json, read_npz
from ..world import shipped
from ..world.perception import CNN, check_finite, to_input, weights_resolution
from .render import render

# height, width: small for speed (BENCHMARKS.md), 2:3 like the scene, and one whose strided layers
# see the frame up to the goal (Architecture.seen): 62 x 93 sees 91 of 93 columns, 60 x 90 only 75.
DEFAULT_RESOLUTION = (62, 93)

# authors' npz tensor names -> our module's state_dict names
_NPZ_NAMES = {
    "feature_extractor_0_weight": "conv1.weight",
    "feature_extractor_0_bias": "conv1.bias",
    "feature_extractor_3_weight": "conv2.weight",
    "feature_extractor_3_bias": "conv2.bias",
    "classifier_0_weight": "fc1.weight",
    "classifier_0_bias": "fc1.bias",
    "classifier_2_weight": "fc2.weight",
    "classifier_2_bias": "fc2.bias",
}


def default_perception_path(resolution: tuple[int, int] | None = None) -> Path:
    """The shipped CNN for a resolution (default: DEFAULT_RESOLUTION); a JSON card sits beside it."""
    return shipped.perception_path(resolution or DEFAULT_RESOLUTION)


# ----------------------------------------------------------------------------- perception maps


def contrast(frames: np.ndarray, alpha: float) -> np.ndarray:
    """PIL.ImageEnhance.Contrast(frame).enhance(alpha) for every frame of a uint8 (N, H, W) batch."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 3:
        raise InputError(f"contrast: frames must be uint8 (N, H, W), got {frames.dtype} {frames.shape}")
    if not np.isfinite(alpha):
        raise InputError("contrast: alpha must be finite")
    # ImageStat mean of an L image (exact: integer sums), rounded as PIL does
    mean = (frames.reshape(frames.shape[0], -1).sum(axis=1, dtype=np.int64) / frames[0].size + 0.5).astype(np.int64)
    deg = mean.astype(np.float32)[:, None, None]
    a = np.float32(alpha)
    val = deg + a * (frames.astype(np.float32) - deg)  # Pillow's ImagingBlend in C float
    if 0.0 <= alpha <= 1.0:
        return val.astype(np.uint8)  # (UINT8) cast: truncation, never out of range here
    return np.where(val <= 0, 0, np.where(val >= 255, 255, val)).astype(np.uint8)


def blur_input(positions, delta, height: int, width: int, alpha: float | None = None) -> np.ndarray:
    """The blur perception map as CNN input, float32 (N, H, W).

    (0.5 x(p - d) + x(p) + 0.5 x(p + d)) / 2 with x = 1 - L/255 is (1020 - S) / 1020 for the integer
    S = L(p - d) + 2 L(p) + L(p + d): computed that way (exact sums, one rounding). `delta` is one
    shift for all frames or one per frame (motion blur: each car's own shift); d = 0 is the
    canonical map; `alpha` (optional) contrasts each rendered frame first."""
    p = np.atleast_1d(np.asarray(positions, dtype=np.float64))
    d = np.asarray(delta, dtype=np.float64)
    if d.ndim > 1 or (d.ndim == 1 and d.shape != p.shape):
        raise InputError(f"blur: delta must be one number or one per position ({p.shape[0]}), got shape {d.shape}")
    if not np.isfinite(d).all() or (d < 0).any():
        raise InputError(f"blur: delta must be finite and >= 0, got {delta}")

    def frames(q):
        f = render(q, height, width)
        return f if alpha is None else contrast(f, alpha)

    centre = frames(p)
    if not d.any():
        return to_input(centre)
    s = frames(p - d).astype(np.uint16)
    s += frames(p + d)
    s += centre
    s += centre
    x = (np.uint16(1020) - s).astype(np.float32)
    x *= np.float32(1.0 / 1020.0)
    if d.ndim == 1 and not d.all():  # frames with d = 0 are canonical, as with a scalar 0
        x[d == 0] = to_input(centre[d == 0])
    return x


# ----------------------------------------------------------------------------- the CNN


@dataclass(frozen=True)
class Architecture:
    height: int
    width: int
    k1: int
    k2: int
    pool: int
    stride: int = 2

    @staticmethod
    def at(height: int, width: int) -> "Architecture":
        f = width / 600.0
        k1, k2, q = (max(2, int(round(k * f))) for k in (32, 24, 16))
        arch = Architecture(int(height), int(width), k1, k2, q)
        if min(arch.feature_shape) < 1:
            raise InputError(f"resolution {height} x {width} is too small for the perception CNN")
        return arch

    @property
    def feature_shape(self) -> tuple[int, int]:
        h, w = self.height, self.width
        for k in (self.k1, self.pool, self.k2, self.pool):
            h, w = (h - k) // self.stride + 1, (w - k) // self.stride + 1
        return h, w

    @property
    def seen(self) -> tuple[int, int]:
        """(rows, columns) of the frame the features depend on: valid strided layers drop the last
        rows/columns that do not fill a window, and the CNN is blind there (at 60 x 90 it saw only
        columns 0..74, so the car near the goal was invisible)."""

        def last(n: int) -> int:
            sizes = [n]
            for k in (self.k1, self.pool, self.k2, self.pool):
                sizes.append((sizes[-1] - k) // self.stride + 1)
            i = sizes[-1] - 1
            for k in (self.pool, self.k2, self.pool, self.k1):
                i = i * self.stride + k - 1
            return i + 1

        return last(self.height), last(self.width)

    @property
    def features(self) -> int:
        h, w = self.feature_shape
        return 16 * h * w


class PerceptionCNN(CNN):
    """nn(z) -> p_hat at one resolution; wraps a torch module (float32)."""

    @staticmethod
    def make_module(arch: Architecture) -> Any:
        return _make_module(arch)

    def predict(self, x: np.ndarray, batch: int = 1024) -> np.ndarray:
        """CNN inputs float32 (N, H, W) -> positions float64 (N,)."""
        return self.outputs(x, batch, 1)


def _make_module(arch: Architecture):
    import torch

    nn = torch.nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv1 = nn.Conv2d(1, 16, arch.k1, stride=arch.stride)
            self.conv2 = nn.Conv2d(16, 16, arch.k2, stride=arch.stride)
            self.pool = nn.MaxPool2d(arch.pool, stride=arch.stride)
            self.fc1 = nn.Linear(arch.features, 100)
            self.fc2 = nn.Linear(100, 1)

        def forward(self, x):
            x = x[:, None]
            x = self.pool(torch.relu(self.conv1(x)))
            x = self.pool(torch.relu(self.conv2(x)))
            x = torch.relu(self.fc1(x.flatten(1)))
            return 0.9 * torch.tanh(self.fc2(x))[:, 0] - 0.3

    return Net()


def load_perception(path: str | os.PathLike[str] | None = None) -> PerceptionCNN:
    """Load CNN weights from .npz: ours (with `resolution`) or the authors' (400 x 600, their tensor names)."""
    import torch

    path = default_perception_path() if path is None else Path(path)
    arrays = read_npz(path, "perception weights")
    if "resolution" in arrays:
        h, w = weights_resolution(arrays.pop("resolution"), path)
        state = {k.replace("_", ".", 1) if k.startswith(("conv", "fc")) else k: v for k, v in arrays.items()}
    elif set(_NPZ_NAMES) <= set(arrays):
        h, w = 400, 600
        state = {_NPZ_NAMES[k]: arrays[k] for k in _NPZ_NAMES}
    else:
        raise InputError(f"perception weights {path}: neither our format (with 'resolution') nor the authors' tensor names")
    arch = Architecture.at(h, w)
    # the largest tensor must fit the resolution before a network of that size is built
    fc1 = state.get("fc1.weight")
    if fc1 is None or tuple(fc1.shape) != (100, arch.features):
        raise InputError(f"perception weights {path}: fc1.weight {'is missing' if fc1 is None else f'has shape {tuple(fc1.shape)}'}, "
                         f"the {h} x {w} network needs {(100, arch.features)}")
    cnn = PerceptionCNN(arch)
    expected = {k: tuple(v.shape) for k, v in cnn.module.state_dict().items()}
    for k, shape in expected.items():
        if k not in state:
            raise InputError(f"perception weights {path}: missing tensor {k}")
        if tuple(state[k].shape) != shape:
            raise InputError(f"perception weights {path}: {k} has shape {tuple(state[k].shape)}, the {h} x {w} network needs {shape}")
        check_finite(state[k], f"perception weights {path}: tensor {k}")
    cnn.module.load_state_dict({k: torch.from_numpy(np.asarray(state[k], dtype=np.float32)) for k in expected})
    return cnn.loaded_from(path)


def read_card(path: str | os.PathLike[str]) -> dict:
    p = Path(path).with_suffix(".json")
    return read_json(p, "perception card") if p.exists() else {}
