"""Reach-tube figure: the position tube of two bounds against each other, trajectories on top."""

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
