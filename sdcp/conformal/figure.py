"""Figure like the paper's figure 2(b): regional bounds against time-based bounds along one trajectory."""

from __future__ import annotations

import io
import os
from typing import Sequence

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError
from ..io import atomic_write
from .bounds import Bounds
from .samples import ErrorSamples, as_samples


def bounds_along(bounds: Bounds, positions: np.ndarray) -> np.ndarray:
    """The bound at each step of one trajectory (positions (L+1,))."""
    return bounds.at(positions, np.arange(positions.size))


def plot_bounds_along_trajectory(
    trajectories: TrajectorySet | ErrorSamples,
    index: int,
    bounds: Sequence[Bounds],
    labels: Sequence[str],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> None:
    """PNG: top, the trajectory's perception error and each bound along it (step by step);
    bottom, its position with the regions of the region-kind bounds. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = as_samples(trajectories)
    if not 0 <= index < s.n:
        raise InputError(f"trajectory index {index} is outside 0..{s.n - 1}")
    if len(bounds) != len(labels) or not bounds:
        raise InputError("give one label per bound (at least one bound)")
    steps = np.flatnonzero(s.valid[index])
    p, e = s.positions[index, steps], s.errors[index, steps]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    top.plot(steps, e, color="black", lw=1, label="perception error |p̂ - p|")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for b, lab, c in zip(bounds, labels, colors):
        top.step(steps, bounds_along(b, p), where="mid", color=c, lw=1.6, label=lab)
    top.set_ylabel("error bound")
    top.legend(fontsize=8, loc="upper right")
    top.set_title(title or f"bounds along trajectory {index}")
    bottom.plot(steps, p, color="black", lw=1)
    shown = False
    for b, c in zip(bounds, colors):
        if b.kind == "region" and not shown:
            for edge in b.edges[1:-1]:
                bottom.axhline(edge, color=c, lw=0.8, ls="--")
            shown = True
    bottom.set_ylabel("position p (dashed: region edges)")
    bottom.set_xlabel("time step")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
