"""Figures of the pendulum study: the perception error over the (theta, theta_dot) plane, and a
partition bound's boxes coloured by their eta."""

from __future__ import annotations

import os

import numpy as np

from ..conformal import Bounds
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


def plot_partition(bounds: Bounds, path: str | os.PathLike[str], *, trajs: TrajectorySet | None = None, title: str = "") -> None:
    """The boxes of a 2-D partition bound coloured by eta (first quantity), visited states on top (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    eta = np.asarray(bounds.eta, dtype=np.float64)[:, 0]
    finite = np.isfinite(eta)
    norm = matplotlib.colors.Normalize(eta[finite].min(), eta[finite].max()) if finite.any() else None
    cmap = matplotlib.colormaps["plasma"]
    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    for box, e in zip(np.asarray(bounds.boxes), eta):
        (x0, x1), (y0, y1) = box
        face = cmap(norm(e)) if np.isfinite(e) and norm is not None else "lightgray"
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=face, edgecolor="black", lw=0.8))
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"{e:.4f}" if np.isfinite(e) else "inf", ha="center", va="center", fontsize=7)
    if trajs is not None:
        valid = trajs.valid
        ax.plot(trajs.state("theta")[valid][::20], trajs.state("theta_dot")[valid][::20], ",", color="white", alpha=0.5)
    dom = np.asarray(bounds.domain)
    ax.set_xlim(*dom[0])
    ax.set_ylim(*dom[1])
    if norm is not None:
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="eta [rad]")
    ax.set_xlabel(bounds.variables[0])
    ax.set_ylabel(bounds.variables[1])
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)
