"""Report figures: the position tube of two bounds against each other, and a partition bound over
(position, velocity) coloured by eta; trajectories on top of both."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..data import TrajectorySet
from ..io import atomic_write


def plot_tubes(tubes: dict[str, np.ndarray], trajs: TrajectorySet, path: str | os.PathLike[str], *,
               title: str = "", max_trajectories: int = 200, seed: int = 0, ylabel: str = "position",
               ylim: tuple[float, float] | None = None) -> None:
    """tubes: label -> (T+1, 2) [lo, hi] of the first state variable per step. Draws each tube as a band and up to
    `max_trajectories` of `trajs` (chosen with `seed`) as thin lines; writes a PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    colors = ["tab:red", "tab:blue", "tab:green", "tab:purple"]
    for (label, tube), color in zip(tubes.items(), colors):
        k = np.arange(len(tube))
        ax.fill_between(k, tube[:, 0], tube[:, 1], color=color, alpha=0.25, label=f"{label} (max width {np.nanmax(tube[:, 1] - tube[:, 0]):.3f})")
        ax.plot(k, tube[:, 0], color=color, lw=0.8)
        ax.plot(k, tube[:, 1], color=color, lw=0.8)
    rng = np.random.default_rng(seed)
    idx = rng.permutation(trajs.n)[:max_trajectories]
    steps = min(trajs.states.shape[1], max(len(t) for t in tubes.values()))
    for j in idx:
        ax.plot(np.arange(steps), trajs.states[j, :steps, 0], color="black", lw=0.3, alpha=0.5)
    ax.plot([], [], color="black", lw=0.5, label=f"{len(idx)} test trajectories")
    ax.set_xlabel("step k")
    ax.set_ylabel(ylabel)
    if ylim is not None:  # a tube the engine lost can reach any size before it stops
        ax.set_ylim(*ylim)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def tube_array(hull: list[Any]) -> np.ndarray:
    """REACH-style per-step hulls ([[p_lo, p_hi], [v_lo, v_hi]] or None) -> (T+1, 2) position tube."""
    return np.array([[np.nan, np.nan] if h is None else h[0] for h in hull], dtype=np.float64)


def plot_partition(bound: Any, trajs: TrajectorySet, path: str | os.PathLike[str], *, title: str = "",
                   max_trajectories: int = 200, seed: int = 0) -> None:
    """A partition `sdcp.conformal.Bounds` over (position, velocity): each box filled by its eta
    (grey hatch where unbounded), up to `max_trajectories` of `trajs` as (p, v) paths; PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    axis = [bound.variables.index(v) for v in ("position", "velocity")]
    eta = bound.eta[:, 0]
    finite = np.isfinite(eta)
    norm = matplotlib.colors.Normalize(vmin=float(eta[finite].min()), vmax=float(eta[finite].max()))
    cmap = matplotlib.colormaps["viridis"]
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    for box, e in zip(bound.boxes, eta):
        (p0, p1), (v0, v1) = box[axis[0]], box[axis[1]]
        style = dict(facecolor=cmap(norm(e)), alpha=0.8) if np.isfinite(e) else dict(facecolor="lightgrey", hatch="//")
        ax.add_patch(Rectangle((p0, v0), p1 - p0, v1 - v0, edgecolor="black", lw=0.8, **style))
        ax.text((p0 + p1) / 2, (v0 + v1) / 2, f"{e:.4f}" if np.isfinite(e) else "none", ha="center", va="center", fontsize=7)
    rng = np.random.default_rng(seed)
    idx = rng.permutation(trajs.n)[:max_trajectories]
    for j in idx:
        valid = trajs.valid[j]
        ax.plot(trajs.states[j, valid, 0], trajs.states[j, valid, 1], color="white", lw=0.3, alpha=0.6)
    ax.plot([], [], color="white", lw=0.5, label=f"{len(idx)} test trajectories")
    ax.set_xlim(*bound.domain[axis[0]])
    ax.set_ylim(*bound.domain[axis[1]])
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=8, facecolor="grey")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="eta (position error bound)")
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
