"""Figures of the world's data: perception error against position and against time (paper fig. 2a),
as quantile bands over the state (500 overplotted lines would be a solid mass)."""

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


# Nested bands, widest first: (lower quantile, upper quantile, legend label, shade of blue)
BANDS = ((0.99, 1.0, "99 % - max", 0.15), (0.9, 0.99, "90 - 99 %", 0.3), (0.5, 0.9, "median - 90 %", 0.5), (0.0, 0.5, "min - median", 0.75))


def quantile_bands(x: np.ndarray, err: np.ndarray, edges: np.ndarray) -> dict[str, np.ndarray]:
    """Per bin of x (edges): the steps there and the error's quantiles 0, .5, .9, .99, 1 (NaN in an empty bin)."""
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    qs = (0.0, 0.5, 0.9, 0.99, 1.0)
    out = {f"q{q:g}": np.full(len(edges) - 1, np.nan) for q in qs}
    out["steps"] = np.bincount(which, minlength=len(edges) - 1)
    for b in np.flatnonzero(out["steps"]):
        e = err[which == b]
        for q in qs:
            out[f"q{q:g}"][b] = np.quantile(e, q)
    return out


def plot_perception_errors(trajs: TrajectorySet, path: str | os.PathLike[str], max_trajectories: int | None = None,
                           title: str | None = None, bins: int = 40) -> list[str]:
    """Two panels: |p_hat - p| against position and against the time step, as quantile bands over
    all valid steps of (the first `max_trajectories` of) the trajectories (PNG). Returns the legend's labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sub = trajs if max_trajectories is None else trajs.subset(np.arange(min(trajs.n, max_trajectories)))
    valid = sub.valid
    p, e = sub.positions[valid], sub.errors[valid]
    k = np.broadcast_to(np.arange(sub.horizon + 1), valid.shape)[valid]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, x, edges, xlabel in ((axes[0], p, np.linspace(p.min(), p.max(), bins + 1), "position p"),
                                 (axes[1], k, np.arange(sub.horizon + 2) - 0.5, "time step k")):
        q = quantile_bands(x, e, edges)
        mid = 0.5 * (edges[:-1] + edges[1:])
        for lo, hi, label, shade in BANDS:
            ax.fill_between(mid, q[f"q{lo:g}"], q[f"q{hi:g}"], color=plt.cm.Blues(shade), lw=0, label=label, step="mid")
        ax.plot(mid, q["q0.5"], color="navy", lw=1.0, drawstyle="steps-mid", label="median")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("perception error |p_hat - p|")
        ax.set_ylim(bottom=0)
    labels = [t.get_text() for t in axes[0].legend(title="error quantiles per bin", fontsize=8, title_fontsize=8, loc="upper left").get_texts()]
    m = trajs.meta
    fig.suptitle(title or f"perception error of {int(valid.sum())} steps of {sub.n} trajectories, blur {m.get('blur')}, "
                 f"resolution {m.get('resolution')}", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
    return labels
