"""A PNG per instance: the flowpipe boxes of two coordinates (a state variable over time, or a phase
plane) of every part of the initial set, sampled runs (samples and integration sub-steps), the
initial set and the specification's sets; a property with a half-space gets a second panel with
its margin rhs - sum c x over time (interval arithmetic on the boxes: what the verdict checks)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _pipes(leaves: list[dict], key: str) -> np.ndarray:
    """(L, T+1, n, 2) boxes of every part; NaN where absent."""
    T = len(leaves[0]["steps"]) - 1
    n = len(leaves[0]["initial"])
    out = np.full((len(leaves), T + 1, n, 2), np.nan)
    for j, leaf in enumerate(leaves):
        for k, s in enumerate(leaf["steps"]):
            if s.get(key) is not None:
                out[j, k] = np.array([[np.nan if v is None else v for v in iv] for iv in s[key]], dtype=float)
    return out


def _paths(sim: Any, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times (S,) and states (R, S, n) of runs in time order: each period's sub-steps."""
    T = sim.states.shape[1] - 1
    t = (sim.times[:T, None] + sim.subtimes[None, :]).reshape(-1)
    x = sim.substates[rows].reshape(rows.size, -1, sim.states.shape[2])
    return t, x


def draw(path: Path, title: str, system: Any, leaves: list[dict], sim: Any, plot: tuple[str, str], max_runs: int = 40) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    pr = system.property or {}
    P = system.period
    pipe, hull = _pipes(leaves, "flowpipe"), _pipes(leaves, "hull")
    L, T1 = pipe.shape[:2]
    half = "halfspace" in pr
    fig, axes = plt.subplots(1, 2 if half else 1, figsize=(12 if half else 7, 5), squeeze=False)
    ax = axes[0, 0]
    a, b = plot
    ib = system.index(b)
    rows = np.arange(min(max_runs, sim.states.shape[0]))
    t, x = _paths(sim, rows)
    rects = []
    if a == "time":
        for j in range(L):
            for k in range(1, T1):
                lo, hi = pipe[j, k, ib]
                if np.isfinite(lo):
                    rects.append(Rectangle(((k - 1) * P, lo), P, hi - lo))
        for r in range(rows.size):
            ax.plot(t, x[r, :, ib], color="black", lw=0.5, alpha=0.6)
        ax.set_xlabel("t")
    else:
        ia = system.index(a)
        for j in range(L):
            for k in range(1, T1):
                (alo, ahi), (blo, bhi) = pipe[j, k, ia], pipe[j, k, ib]
                if np.isfinite(alo) and np.isfinite(blo):
                    rects.append(Rectangle((alo, blo), ahi - alo, bhi - blo))
        for r in range(rows.size):
            ax.plot(x[r, :, ia], x[r, :, ib], color="black", lw=0.5, alpha=0.6)
        box0 = hull[:, 0]
        lo0, hi0 = np.nanmin(box0[..., 0], axis=0), np.nanmax(box0[..., 1], axis=0)
        ax.add_patch(Rectangle((lo0[ia], lo0[ib]), hi0[ia] - lo0[ia], hi0[ib] - lo0[ib], fill=False, ec="tab:blue", lw=1.5, label="initial set"))
        ax.set_xlabel(a)
    ax.add_collection(PatchCollection(rects, facecolor="gold", edgecolor="darkorange", lw=0.3, alpha=0.6, label="flowpipe boxes"))
    ax.set_ylabel(b)
    _spec(ax, pr, a, b, P * (T1 - 1))
    ax.autoscale_view()
    ax.set_title(title)
    ax.plot([], [], color="black", lw=0.5, label=f"{rows.size} simulated runs")
    ax.legend(loc="best", fontsize=8)
    if half:
        _margin(axes[0, 1], system, pr["halfspace"], pipe, hull, sim, t, rows, P)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _spec(ax: Any, pr: dict, a: str, b: str, end: float) -> None:
    from matplotlib.patches import Rectangle

    box = pr.get("box") or {}
    if b not in box:
        return
    blo, bhi = box[b]
    colour = {"reach": "tab:green", "stay": "tab:green", "avoid": "tab:red"}[pr["kind"]]
    label = {"reach": "goal", "stay": "safe set", "avoid": "unsafe set"}[pr["kind"]]
    if a == "time":
        t0, t1 = (pr["at"], pr["at"]) if pr["kind"] == "reach" else (pr.get("from", 0.0), min(pr.get("to", end), end))
        width = max(t1 - t0, end / 200)
        ax.add_patch(Rectangle((t0 - (width / 2 if t1 == t0 else 0), blo), width, bhi - blo, color=colour, alpha=0.25, label=label))
    elif a in box:
        alo, ahi = box[a]
        ax.add_patch(Rectangle((alo, blo), ahi - alo, bhi - blo, color=colour, alpha=0.25, label=label))
    else:
        ax.axhspan(blo, bhi, color=colour, alpha=0.15, label=label)


def _margin(ax: Any, system: Any, h: dict, pipe: np.ndarray, hull: np.ndarray, sim: Any, t: np.ndarray, rows: np.ndarray, P: float) -> None:
    """rhs - sum c x over the flowpipe boxes (an interval per period) and along the runs."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    rects = []
    for j in range(pipe.shape[0]):
        for k in range(1, pipe.shape[1]):
            lo = hi = h["rhs"]
            for v, c in h["coeffs"].items():
                xlo, xhi = pipe[j, k, system.index(v)]
                lo, hi = lo - max(c * xlo, c * xhi), hi - min(c * xlo, c * xhi)
            if np.isfinite(lo):
                rects.append(Rectangle(((k - 1) * P, lo), P, hi - lo))
    ax.add_collection(PatchCollection(rects, facecolor="gold", edgecolor="darkorange", lw=0.3, alpha=0.6))
    x = sim.substates[rows].reshape(rows.size, -1, sim.states.shape[2])
    m = h["rhs"] - sum(c * x[..., system.index(v)] for v, c in h["coeffs"].items())
    for r in range(rows.size):
        ax.plot(t, m[r], color="black", lw=0.5, alpha=0.6)
    ax.axhline(0.0, color="tab:red", lw=1, label="margin 0 (the half-space's edge)")
    terms = " ".join(f"{'+' if c >= 0 else '-'} {abs(c):g} {v}" for v, c in h["coeffs"].items())
    ax.set_title(f"half-space margin {h['rhs']:g} - ({terms}) >= 0")
    ax.set_xlabel("t")
    ax.autoscale_view()
    ax.legend(loc="best", fontsize=8)
