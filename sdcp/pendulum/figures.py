"""Figures of the pendulum study's data: the perception error over the (theta, theta_dot) plane
(a partition bound's boxes: sdcp.experiments.figures.plot_partition, shared with Mountain Car)."""

from __future__ import annotations

import os

import numpy as np

from ..data import TrajectorySet
from ..io import atomic_write


def _save(fig, path: str | os.PathLike[str]) -> None:
    import matplotlib.pyplot as plt

    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def plot_error_plane(trajs: TrajectorySet, path: str | os.PathLike[str], *, bins: int = 40, title: str = "") -> None:
    """Mean |theta_hat - theta| per cell of a bins x bins grid over the visited (theta, theta_dot) (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    valid = trajs.valid
    th, thd, err = trajs.state("theta")[valid], trajs.state("theta_dot")[valid], trajs.errors[valid]
    edges = [np.linspace(th.min(), th.max(), bins + 1), np.linspace(thd.min(), thd.max(), bins + 1)]
    total, _, _ = np.histogram2d(th, thd, bins=edges, weights=err)
    count, _, _ = np.histogram2d(th, thd, bins=edges)
    with np.errstate(invalid="ignore"):
        mean = total / count
    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    mesh = ax.pcolormesh(edges[0], edges[1], mean.T, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label="mean |theta_hat - theta| [rad]")
    ax.set_xlabel("theta [rad]")
    ax.set_ylabel("theta_dot [rad/s]")
    ax.set_title(title or f"perception error over {int(valid.sum())} visited states ({trajs.n} trajectories)")
    fig.tight_layout()
    _save(fig, path)
