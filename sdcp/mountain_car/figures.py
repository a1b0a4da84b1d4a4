"""Figures of the world's data: perception error against position and against time (paper fig. 2a)."""

from __future__ import annotations

import io
import os

import numpy as np

from ..data import TrajectorySet
from ..io import atomic_write


def region_error_table(trajs: TrajectorySet, edges=(-1.2, -0.9, -0.6, -0.45, -0.3, 0.0, 0.3, 0.6), quantiles=(0.5, 0.9, 0.99, 1.0)) -> list[dict]:
    """Per-position-region perception error quantiles over all valid steps (region b_{i-1} < p <= b_i)."""
    valid = trajs.valid
    p, e = trajs.positions[valid], trajs.errors[valid]
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (p > a) & (p <= b) if a > edges[0] else (p >= a) & (p <= b)
        row = {"region": [float(a), float(b)], "steps": int(sel.sum())}
        for q in quantiles:
            row[f"q{q:g}"] = float(np.quantile(e[sel], q)) if sel.any() else None
        rows.append(row)
    return rows


def plot_perception_errors(trajs: TrajectorySet, path: str | os.PathLike[str], max_trajectories: int = 500, title: str | None = None) -> None:
    """Two panels: |p_hat - p| against position and against time step, one line per trajectory (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sub = trajs.subset(np.arange(min(trajs.n, max_trajectories)))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    t = np.arange(sub.horizon + 1)
    for j in range(sub.n):
        L = int(sub.lengths[j]) + 1
        ax1.plot(sub.positions[j, :L], sub.errors[j, :L], lw=0.4, alpha=0.3, color="C0")
        ax2.plot(t[:L], sub.errors[j, :L], lw=0.4, alpha=0.3, color="C0")
    ax1.set_xlabel("position p")
    ax1.set_ylabel("perception error |p_hat - p|")
    ax2.set_xlabel("time step k")
    ax2.set_ylabel("perception error |p_hat - p|")
    m = trajs.meta
    fig.suptitle(title or f"{sub.n} of {trajs.n} trajectories, blur {m.get('blur')}, resolution {m.get('resolution')}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
