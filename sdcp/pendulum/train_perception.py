"""Train the pendulum's angle CNN on clean frames, and measure its errors per region.

Data: `angles` equally spaced angles over the whole turn [-pi, pi), rendered clean (no motion blur:
  deployment blur is out of distribution, which is what makes the errors state-dependent); targets
  (sin theta, cos theta); MSE, Adam with a cosine schedule, seeded (weights and batch order).
Evaluation (`region_errors`): for every (theta, theta_dot) box of a grid, `per_box` states drawn
  uniformly in the box (seeded), the angle error |theta_hat - theta| (on the circle) of the clean and
  of the motion-blurred frame: mean, 95 % quantile and max per box.
"""

from __future__ import annotations

import time

import numpy as np

from ..world.perception import to_input
from ..world.training import fit_minibatch
from .perception import DEFAULT_SIZE, AngleCNN, Architecture, angle_error, motion_blur_input
from .render import render

# The evaluation grid: the controller's operating region (initial set |theta| <= 0.3, |theta_dot| <= 0.5).
THETA_EDGES = (-0.6, -0.3, -0.1, 0.1, 0.3, 0.6)
THETA_DOT_EDGES = (-3.0, -1.5, -0.5, 0.5, 1.5, 3.0)


def region_errors(cnn: AngleCNN, exposure: float, samples: int = 5, theta_edges=THETA_EDGES, theta_dot_edges=THETA_DOT_EDGES,
                  per_box: int = 200, seed: int = 0) -> list[dict]:
    """One row per (theta, theta_dot) box: its edges and the mean / q95 / max angle error."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(len(theta_edges) - 1):
        for j in range(len(theta_dot_edges) - 1):
            th = rng.uniform(theta_edges[i], theta_edges[i + 1], per_box)
            thdot = rng.uniform(theta_dot_edges[j], theta_dot_edges[j + 1], per_box)
            err = angle_error(cnn.predict(motion_blur_input(th, thdot, exposure, cnn.arch.height, samples)), th)
            rows.append({"theta": [theta_edges[i], theta_edges[i + 1]], "theta_dot": [theta_dot_edges[j], theta_dot_edges[j + 1]],
                         "mean": float(err.mean()), "q95": float(np.quantile(err, 0.95)), "max": float(err.max())})
    return rows


def train_perception(size: int = DEFAULT_SIZE, seed: int = 0, epochs: int = 60, angles: int = 3600, batch: int = 64,
                     lr: float = 2e-3, exposure: float = 0.05, samples: int = 5, progress: bool = True,
                     device: str = "cpu") -> tuple[AngleCNN, dict]:
    """Train at size x size on torch `device`; return the CNN (on the CPU) and its card (data, training,
    per-region errors, seconds).
    `exposure`/`samples` only choose the blurred evaluation recorded in the card."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    th = np.linspace(-np.pi, np.pi, angles, endpoint=False)
    xt = torch.from_numpy(to_input(render(th, size))).to(device)
    yt = torch.from_numpy(np.stack([np.sin(th), np.cos(th)], axis=1).astype(np.float32)).to(device)
    cnn = AngleCNN(Architecture(size, size)).to(device)  # initialised on the CPU (seeded), then moved
    net = cnn.module
    fit_minibatch(net, xt, yt, epochs, batch, lr, rng, f"train pendulum perception {size}x{size}", progress)
    cnn.to("cpu")
    seconds = time.perf_counter() - t0
    mid = th + np.pi / angles  # held out: between the training angles
    whole_turn = angle_error(cnn.predict(to_input(render(mid, size))), mid)
    arch = cnn.arch
    card = {
        "what": f"pendulum angle CNN nn(z) -> (sin, cos), theta_hat = atan2; Conv(1,{arch.channels[0]},{arch.kernel},s{arch.stride})-ReLU-"
                f"Conv({arch.channels[0]},{arch.channels[1]},{arch.kernel},s{arch.stride})-ReLU-Linear({arch.features},{arch.hidden})-ReLU-Linear({arch.hidden},2)",
        "resolution": [size, size],
        "input": "1 - L/255 of sdcp.pendulum.render frames",
        "data": {"angles": angles, "range": "[-pi, pi), equally spaced", "frames": "clean (no motion blur)"},
        "training": {"loss": "MSE on (sin, cos)", "optimizer": "Adam", "lr": lr, "schedule": "cosine", "batch": batch, "epochs": epochs, "seed": seed},
        "train_seconds": round(seconds, 1),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "test": {
            "whole_turn_clean": {"mean": float(whole_turn.mean()), "max": float(whole_turn.max()), "n": angles},
            "regions_clean": region_errors(cnn, 0.0, seed=seed + 1),
            "regions_blur": {"exposure": exposure, "samples": samples, "rows": region_errors(cnn, exposure, samples, seed=seed + 1)},
        },
    }
    return cnn, card
