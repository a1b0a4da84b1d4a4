"""Train the perception CNN as the paper does: canonical + contrasted frames, MSE, Adam.

Data (paper appendix B): `positions` equally spaced positions in [-1.2, 0.6], each rendered
canonically and at `contrasts` contrast levels equally spaced in [0.1, 2.0] (PIL semantics).
Test data: the midpoints between training positions, canonical and at random contrast levels in
[0.1, 2.0], plus the same midpoints under blur d = 0.005 (the deployment perturbation; never used
for training: the CNN meets it out of distribution, which is what makes its errors state-dependent).
Seeded: weight init, batch order and the test contrasts come from `seed`.
The loop and `--cluster` (one Ray task, on a GPU when the cluster has one): sdcp.world.training.
"""

from __future__ import annotations

import time

import numpy as np

from ..world.training import fit_minibatch
from .dynamics import MAX_POS, MIN_POS
from .perception import Architecture, PerceptionCNN, blur_input, contrast, to_input
from .render import render


def training_set(height: int, width: int, positions: int = 100, contrasts: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """(inputs float32 (M, H, W), targets (M,)): canonical frames plus `contrasts` contrast levels."""
    p = np.linspace(MIN_POS, MAX_POS, positions)
    frames = render(p, height, width)
    xs, ys = [to_input(frames)], [p]
    for a in np.linspace(0.1, 2.0, contrasts):
        xs.append(to_input(contrast(frames, float(a))))
        ys.append(p)
    return np.concatenate(xs), np.concatenate(ys)


def evaluate(cnn: PerceptionCNN, seed: int = 0, positions: int = 100, blur: float = 0.005) -> dict:
    """Mean and max |error| on held-out positions: canonical, contrasted, blurred."""
    h, w = cnn.arch.height, cnn.arch.width
    grid = np.linspace(MIN_POS, MAX_POS, positions)
    mid = (grid[:-1] + grid[1:]) / 2
    mid = mid[(mid > -1.1) & (mid < 0.5)]  # away from the walls, where the car leaves the picture
    rng = np.random.default_rng(seed + 1)
    frames = render(mid, h, w)
    out = {}
    cases = {
        "canonical": to_input(frames),
        "contrast": np.concatenate([to_input(contrast(frames[i : i + 1], float(a))) for i, a in enumerate(rng.uniform(0.1, 2.0, len(mid)))]),
        f"blur_{blur}": blur_input(mid, blur, h, w),
    }
    for name, x in cases.items():
        err = np.abs(cnn.predict(x) - mid)
        out[name] = {"mean_abs_error": float(err.mean()), "max_abs_error": float(err.max()), "n": int(len(mid))}
    return out


def train_perception(
    height: int,
    width: int,
    seed: int = 0,
    epochs: int = 300,
    positions: int = 100,
    contrasts: int = 9,
    batch: int = 32,
    lr: float = 1e-3,
    progress: bool = True,
    device: str = "cpu",
) -> tuple[PerceptionCNN, dict]:
    """Train a CNN at (height, width) on torch `device`; returns it (on the CPU) and its card (data,
    epochs, seed, test errors, seconds)."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    x, y = training_set(height, width, positions, contrasts)
    arch = Architecture.at(height, width)
    cnn = PerceptionCNN(arch).to(device)  # initialised on the CPU (seeded), then moved
    net = cnn.module
    xt, yt = torch.from_numpy(x).to(device), torch.from_numpy(y.astype(np.float32)).to(device)
    fit_minibatch(net, xt, yt, epochs, batch, lr, rng, f"train perception {height}x{width}", progress)
    cnn.to("cpu")
    seconds = time.perf_counter() - t0
    card = {
        "what": "Mountain Car perception CNN nn(z) -> p_hat (paper appendix B architecture, scaled by resolution)",
        "resolution": [height, width],
        "architecture": {"k1": arch.k1, "k2": arch.k2, "pool": arch.pool, "stride": arch.stride, "features": arch.features},
        "input": "1 - L/255 of sdcp.mountain_car.render frames",
        "data": {"positions": positions, "position_range": [MIN_POS, MAX_POS], "contrast_levels": np.linspace(0.1, 2.0, contrasts).round(6).tolist(), "canonical": True, "samples": int(len(y))},
        "training": {"loss": "MSE", "optimizer": "Adam", "lr": lr, "schedule": "cosine", "batch": batch, "epochs": epochs, "seed": seed},
        "train_seconds": round(seconds, 1),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
    }
    card["test"] = evaluate(cnn, seed, positions)
    return cnn, card
