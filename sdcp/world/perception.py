"""The building blocks of a world's perception CNN: the input convention, the network wrapper, the
weights-file checks. A world's own CNN (its layers and what its outputs mean) subclasses `CNN`.

Input convention (every world's): the CNN sees x = 1 - L/255 of the gray frame (`to_input`:
background 0, the drawn object near 1).
`CNN`: wraps a torch module (float32) for one architecture (`arch.height`, `arch.width`); `outputs`
runs it in batches on its device; `predict` (the subclass's) turns outputs into estimates. Weights
files: .npz of the tensors (dots written as underscores) plus `resolution` [H, W] and any `extra`
arrays, a JSON card beside it (`save`); `sha256` hashes the weights themselves.
(torch is imported only when a CNN is built or used.)
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError


def to_input(frames: np.ndarray) -> np.ndarray:
    """uint8 gray frames (N, H, W) -> CNN input float32 1 - L/255."""
    return (1.0 - frames.astype(np.float32) / np.float32(255.0)).astype(np.float32)


def _torch():
    import torch

    return torch


class CNN:
    """A world's perception network at one resolution; subclasses give `make_module` and `predict`."""

    def __init__(self, arch: Any, module: Any = None, identity: str = "", source: str = "<in memory>"):
        self.arch = arch
        self.module = module if module is not None else self.make_module(arch)
        self.identity = identity  # sha256 of the weights file it was loaded from ("" when trained here)
        self.source = source

    @staticmethod
    def make_module(arch: Any) -> Any:
        raise NotImplementedError

    def predict(self, x: np.ndarray, batch: int = 1024) -> np.ndarray:
        raise NotImplementedError

    def outputs(self, x: np.ndarray, batch: int, width: int) -> np.ndarray:
        """CNN inputs float32 (N, H, W) -> the module's outputs float64, (N,) when `width` is 1 (the
        module returns (N,)), else (N, width); in batches of `batch`, on the module's device."""
        torch = _torch()
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.arch.height, self.arch.width):
            raise InputError(f"perception input must be (N, {self.arch.height}, {self.arch.width}), got {x.shape}")
        out = np.empty(x.shape[0] if width == 1 else (x.shape[0], width))
        device = next(self.module.parameters()).device
        self.module.eval()
        with torch.inference_mode():
            for s in range(0, x.shape[0], batch):
                out[s : s + batch] = self.module(torch.from_numpy(x[s : s + batch]).to(device)).double().cpu().numpy()
        return out

    def to(self, device: str) -> "CNN":
        """Move the network to a torch device ("cpu", "cuda"); predictions come back as numpy."""
        self.module.to(device)
        return self

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {k: v.detach().cpu().numpy() for k, v in self.module.state_dict().items()}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> "CNN":
        """Set the weights from `state_arrays()` of a CNN of the same architecture (bit for bit)."""
        torch = _torch()
        self.module.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()})  # a writable copy
        return self

    def sha256(self) -> str:
        h = hashlib.sha256()
        for k, v in sorted(self.state_arrays().items()):
            h.update(k.encode())
            h.update(np.ascontiguousarray(v, dtype=np.float32).tobytes())
        return h.hexdigest()

    def save(self, path: str | os.PathLike[str], card: dict | None = None, **extra: np.ndarray) -> None:
        """Weights as .npz (our tensor names + resolution + `extra`); `card` as JSON beside it (path.json)."""
        from ..io import write_json, write_npz

        arrays = {k.replace(".", "_"): v for k, v in self.state_arrays().items()}
        write_npz(path, resolution=np.array([self.arch.height, self.arch.width]), **extra, **arrays)
        if card is not None:
            write_json(Path(path).with_suffix(".json"), card)

    def loaded_from(self, path: str | os.PathLike[str]) -> "CNN":
        """Record the weights file it came from: its path and the sha256 of its bytes."""
        with open(path, "rb") as f:
            self.identity = hashlib.sha256(f.read()).hexdigest()
        self.source = str(path)
        return self


def weights_resolution(value: Any, path: Any) -> tuple[int, int]:
    """The `resolution` array of a weights file as (H, W): two positive integers."""
    r = np.asarray(value)
    if r.shape != (2,) or r.dtype.kind not in "iu" or (r < 1).any():
        raise InputError(f"perception weights {path}: resolution must be two positive integers H W, got {str(r.tolist())[:40]}")
    return int(r[0]), int(r[1])


def check_finite(weights: Any, what: str) -> None:
    """Refuse NaN or infinite weights where they are read: downstream they surface as a NaN estimate
    that the blur or the renderer is blamed for."""
    a = np.asarray(weights)
    if a.dtype.kind not in "fiub":
        raise InputError(f"{what}: not a real number array (dtype {a.dtype})")
    if not np.isfinite(a).all():
        raise InputError(f"{what} holds non-finite values (NaN or infinity: {int((~np.isfinite(a)).sum())} of {a.size})")
