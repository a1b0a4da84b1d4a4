"""Train the perception CNN as the paper does: canonical + contrasted frames, MSE, Adam.

Data (paper appendix B): `positions` equally spaced positions in [-1.2, 0.6], each rendered
canonically and at `contrasts` contrast levels equally spaced in [0.1, 2.0] (PIL semantics).
Test data: the midpoints between training positions, canonical and at random contrast levels in
[0.1, 2.0], plus the same midpoints under blur d = 0.005 (the deployment perturbation; never used
for training: the CNN meets it out of distribution, which is what makes its errors state-dependent).
Seeded: weight init, batch order and the test contrasts come from `seed`.
`train_where` runs either world's training in this process or, with `--cluster`, as one Ray task
that asks for a GPU when the cluster has one (the weights come back to the driver).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from tqdm import tqdm

from ..errors import InputError
from .dynamics import MAX_POS, MIN_POS
from .perception import Architecture, PerceptionCNN, blur_input, contrast, to_input
from .render import render


def training_bytes(pixels: int, frames: int, features: int, hidden: int, batch: int) -> int:
    """Bytes a training run holds at its peak, roughly: its frames as uint8 and twice as float32 (the
    per-level inputs and their concatenation), a batch's activations through the layers (forward and
    backward), and the first linear layer with Adam's state (weights, gradients, two moments)."""
    return frames * pixels * (1 + 2 * 4) + min(batch, frames) * pixels * 64 + 4 * 4 * features * hidden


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


def fit_minibatch(net, x, y, epochs: int, batch: int, lr: float, rng: np.random.Generator, desc: str, progress: bool = True) -> None:
    """Minibatch Adam (cosine schedule) on the MSE of net(x) against y, samples shuffled by `rng`
    every epoch (torch tensors in, on the device of net, net trained in place)."""
    import torch

    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    n = len(y)
    bar = tqdm(range(epochs), desc=desc, disable=not progress)
    for _ in bar:
        net.train()
        order = torch.from_numpy(rng.permutation(n)).to(x.device)
        total = 0.0
        for s in range(0, n, batch):
            idx = order[s : s + batch]
            opt.zero_grad()
            loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        bar.set_postfix(mse=f"{total / n:.2e}", refresh=False)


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


def train_task(train: Callable[..., tuple[PerceptionCNN, dict]], options: dict[str, Any], threads: int,
               may_use_gpu: bool) -> tuple[dict[str, np.ndarray], dict]:
    """One unit of work: `train(**options, device=...)` with `threads` torch threads; its weights
    (CPU arrays) and card. The device is chosen here, where the task runs: a GPU only on a cluster
    (`may_use_gpu`) and only when Ray gave this task one (Ray hides the GPUs from a task that did not
    ask for one); this machine's own run stays on the CPU, as it always was."""
    import torch

    torch.set_num_threads(int(threads))
    device = "cuda" if may_use_gpu and torch.cuda.is_available() else "cpu"
    cnn, card = train(**options, device=device, progress=not may_use_gpu)
    return cnn.state_arrays(), card


def train_where(cluster: str | None, train: Callable[..., tuple[PerceptionCNN, dict]], blank: PerceptionCNN,
                threads: int, **options: Any) -> tuple[PerceptionCNN, dict]:
    """`train(**options)` in this process (cluster None) or as one Ray task on `--cluster` (asking
    for a GPU when the cluster has one); the returned weights are loaded into `blank` (an untrained
    CNN of the same architecture) on the driver, which writes the files."""
    from ..cluster import Local, executor

    ex = executor(cluster)
    arrays, card = ex.map(train_task, [(train, options, threads, not isinstance(ex, Local))], gpu=True,
                          desc="" if cluster is None else "train perception (Ray task)")[0]
    card["ran_on"] = ex.describe()
    for name, a in arrays.items():  # a step size too large drives the weights to infinity, then NaN
        if not np.isfinite(a).all():
            raise InputError(f"training diverged: {name} is not finite; lower --lr (it was {options.get('lr')})")
    return blank.load_arrays(arrays), card
