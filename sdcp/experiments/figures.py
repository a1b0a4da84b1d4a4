"""Report figures of both studies: reach tubes of a few bounds over the steps, their widths against
the step with lower bounds and a zoomed band (where the max set sizes are decided), and a
partition bound's boxes coloured by eta with trajectories on top."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..data import TrajectorySet
from ..io import atomic_write


COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")


def plot_tubes(tubes: dict[str, np.ndarray], trajs: TrajectorySet, path: str | os.PathLike[str], *,
               title: str = "", max_trajectories: int = 200, seed: int = 0, ylabel: str = "position",
               ylim: tuple[float, float] | None = None, variable: int = 0,
               lines: dict[str, tuple[float, ...]] | None = None) -> None:
    """tubes: label -> (T+1, 2) [lo, hi] of one state variable per step. Up to `max_trajectories` of
    `trajs` (chosen with `seed`) as thin grey lines underneath, each tube as a band with its edges on
    top, and `lines` (label -> levels, e.g. a safe bound) as dashed lines; writes a PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    rng = np.random.default_rng(seed)
    idx = rng.permutation(trajs.n)[:max_trajectories]
    steps = min(trajs.states.shape[1], max(len(t) for t in tubes.values()))
    for j in idx:
        ax.plot(np.arange(steps), trajs.states[j, :steps, variable], color="0.6", lw=0.3, alpha=0.5, zorder=1)
    # a line style per tube too: two tubes that coincide stay visible (one dashed over the other)
    for (label, tube), color, ls in zip(tubes.items(), COLORS, ("-", "--", ":", "-.", "-")):
        k = np.arange(len(tube))
        ax.fill_between(k, tube[:, 0], tube[:, 1], color=color, alpha=0.12, lw=0, zorder=2)
        ax.plot(k, tube[:, 0], color=color, lw=1.6, ls=ls, zorder=3, label=f"{label} (max width {np.nanmax(tube[:, 1] - tube[:, 0]):.3f})")
        ax.plot(k, tube[:, 1], color=color, lw=1.6, ls=ls, zorder=3)
    ax.plot([], [], color="0.6", lw=0.5, label=f"{len(idx)} test trajectories")
    for label, levels in (lines or {}).items():
        for y in levels:
            ax.axhline(y, color="black", ls="-.", lw=1.2, zorder=4)
        ax.plot([], [], color="black", ls="-.", lw=1.2, label=label)
    ax.set_xlabel("step k")
    ax.set_ylabel(ylabel)
    if ylim is not None:  # a tube the engine lost can reach any size before it stops
        ax.set_ylim(*ylim)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def width(tube: np.ndarray) -> np.ndarray:
    """(T+1, 2) [lo, hi] -> (T+1,) width, NaN where there is no set."""
    return tube[:, 1] - tube[:, 0]


def zoom_window(series: list[np.ndarray], fraction: float = 0.85) -> tuple[tuple[int, int], tuple[float, float]]:
    """The steps where the widest series is within `fraction` of its peak, and the widths there:
    the band where a small difference between methods decides the max set size."""
    stack = np.vstack(series)
    top = np.nanmax(stack, axis=0)
    peak = np.nanmax(top)
    near = np.flatnonzero(top >= fraction * peak)
    k0, k1 = int(near.min()), int(near.max())
    band = stack[:, k0:k1 + 1]
    lo, hi = float(np.nanmin(band)), float(np.nanmax(band))
    pad = 0.05 * (hi - lo) if hi > lo else 0.01 * hi
    return (max(0, k0 - 1), k1 + 1), (lo - pad, hi + pad)


def plot_widths(panels: list[tuple[str, dict[str, np.ndarray], dict[str, np.ndarray]]], path: str | os.PathLike[str], *,
                title: str = "", ylabel: str = "width of the position set") -> dict[str, Any]:
    """Tube width against the step: one panel per (title, {label: (T+1,) width}, {label: (T+1,) lower
    width}); a lower width is drawn dashed in its method's colour (labels ending in the method's
    label). A last panel zooms the last panel into the steps and widths around the peak.
    Returns {panel title: legend labels} (what was drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(5.2 * (len(panels) + 1), 4.4), dpi=110)
    drawn: dict[str, Any] = {}
    # one colour per method in every panel (in the order the methods first appear)
    colors = dict(zip(dict.fromkeys(label for _, series, _ in panels for label in series), COLORS))
    for i, (ax, (name, series, lower)) in enumerate(zip(axes, panels + [panels[-1]])):
        for label, w in series.items():
            ax.plot(np.arange(len(w)), w, color=colors[label], lw=1.4, label=f"{label} (max {np.nanmax(w):.4f})")
        for label, w in lower.items():
            owner = next((m for m in series if label.endswith(m)), None)
            ax.plot(np.arange(len(w)), w, color=colors.get(owner, "black"), lw=1.0, ls="--", label=f"{label} (max {np.nanmax(w):.4f})")
        ax.set_xlabel("step k")
        ax.set_ylabel(ylabel)
        if i == len(panels):  # the zoomed band
            (k0, k1), (y0, y1) = zoom_window(list(series.values()) + list(lower.values()))
            ax.set_xlim(k0, k1)
            ax.set_ylim(y0, y1)
            name = f"zoom: steps {k0}-{k1} of the panel before"
            axes[i - 1].add_patch(matplotlib.patches.Rectangle((k0, y0), k1 - k0, y1 - y0, fill=False, ec="black", lw=0.8, ls=":"))
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
        drawn[name] = [t.get_text() for t in ax.get_legend().get_texts()]
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return drawn


def tube_array(hull: list[Any]) -> np.ndarray:
    """REACH-style per-step hulls ([[p_lo, p_hi], [v_lo, v_hi]] or None) -> (T+1, 2) position tube."""
    return np.array([[np.nan, np.nan] if h is None else h[0] for h in hull], dtype=np.float64)


def plot_partition(bound: Any, trajs: TrajectorySet, path: str | os.PathLike[str], *, title: str = "",
                   max_trajectories: int = 200, seed: int = 0, units: dict[str, str] | None = None,
                   what: str = "test trajectories") -> list[str]:
    """A partition `sdcp.conformal.Bounds` over its first two variables: each box filled by its eta
    (grey hatch where unbounded) and labelled with it (white on dark boxes, black on light), up to
    `max_trajectories` of `trajs` as paths in that plane on top; PNG, atomically. `units`: variable
    (or "eta") -> unit for the axes ("rad"). Returns the legend's labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    names = list(bound.variables[:2])
    axis = [bound.variables.index(v) for v in names]
    eta = np.asarray(bound.eta, dtype=np.float64)[:, 0]
    finite = np.isfinite(eta)
    norm = matplotlib.colors.Normalize(vmin=float(eta[finite].min()), vmax=float(eta[finite].max()) if finite.any() else 1.0)
    cmap = matplotlib.colormaps["viridis"]
    unit = {v: f" [{u}]" for v, u in (units or {}).items()}
    fig, ax = plt.subplots(figsize=(8, 4.8), dpi=120)
    for box, e in zip(np.asarray(bound.boxes), eta):
        (x0, x1), (y0, y1) = box[axis[0]], box[axis[1]]
        face = cmap(norm(e)) if np.isfinite(e) else (0.83, 0.83, 0.83, 1.0)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=face, edgecolor="black", lw=0.8,
                               hatch=None if np.isfinite(e) else "//", zorder=1))
        dark = 0.299 * face[0] + 0.587 * face[1] + 0.114 * face[2] < 0.5  # perceived brightness
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"{e:.4f}" if np.isfinite(e) else "no bound", ha="center", va="center",
                fontsize=8, color="white" if dark else "black", zorder=4,
                bbox=dict(boxstyle="round,pad=0.15", fc=face, ec="none", alpha=0.8))
    rng = np.random.default_rng(seed)
    idx = rng.permutation(trajs.n)[:max_trajectories]
    for j in idx:
        valid = trajs.valid[j]
        ax.plot(trajs.state(names[0])[j, valid], trajs.state(names[1])[j, valid], color="white", lw=0.4, alpha=0.7, zorder=2)
    ax.plot([], [], color="white", lw=1.0, label=f"{len(idx)} {what}")
    dom = np.asarray(bound.domain)
    ax.set_xlim(*dom[axis[0]])
    ax.set_ylim(*dom[axis[1]])
    ax.set_xlabel(names[0] + unit.get(names[0], ""))
    ax.set_ylabel(names[1] + unit.get(names[1], ""))
    ax.set_title(title, fontsize=9)
    legend = ax.legend(loc="upper left", fontsize=8, facecolor="0.4", labelcolor="white")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax,
                 label=f"eta: the box's perception error bound{unit.get('eta', '')}")
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return [t.get_text() for t in legend.get_texts()]
