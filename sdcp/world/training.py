"""The training loops every world uses: the controller's imitation of an expert, the perception CNN's
minibatch regression, and where the CNN trains (this process or one Ray task on `--cluster`).

What: `fit_imitation(net, x, y, epochs, desc)` (full-batch Adam, cosine schedule: a world's expert
law into its controller network), `fit_minibatch(net, x, y, epochs, batch, lr, rng, desc)` (the
CNN), `training_bytes` (the memory a CNN's training holds, checked before it starts), `train_task`
and `train_where(cluster, train, blank, threads, **options)`: `train(**options, device=, progress=)`
-> (cnn, card) of a world, run here or as one Ray task that asks for a GPU when the cluster has one
(the weights come back to the driver and are loaded into `blank`).
Seeded by the caller (torch.manual_seed, the numpy generator `rng` that shuffles the batches).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from tqdm import tqdm

from ..errors import InputError
from .perception import CNN


def fit_imitation(net, x, y, epochs: int, desc: str, progress: bool = True) -> None:
    """Imitation of an expert: full-batch Adam (lr 1e-2, cosine schedule) on the MSE of net(x)[:, 0]
    against y, over the parameters that require gradients (torch tensors in, net trained in place)."""
    import torch

    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=1e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    bar = tqdm(range(epochs), desc=desc, disable=not progress)
    for _ in bar:
        opt.zero_grad()
        loss = torch.mean((net(x)[:, 0] - y) ** 2)
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(mse=f"{loss.item():.2e}", refresh=False)


def training_bytes(pixels: int, frames: int, features: int, hidden: int, batch: int) -> int:
    """Bytes a training run holds at its peak, roughly: its frames as uint8 and twice as float32 (the
    per-level inputs and their concatenation), a batch's activations through the layers (forward and
    backward), and the first linear layer with Adam's state (weights, gradients, two moments)."""
    return frames * pixels * (1 + 2 * 4) + min(batch, frames) * pixels * 64 + 4 * 4 * features * hidden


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


def train_task(train: Callable[..., tuple[CNN, dict]], options: dict[str, Any], threads: int,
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


def train_where(cluster: str | None, train: Callable[..., tuple[CNN, dict]], blank: CNN,
                threads: int, **options: Any) -> tuple[CNN, dict]:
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
