"""What a figure drew, read from the matplotlib Figure itself as the code closes it: per axes its
labels, title and legend entries (the PNG's pixels say little a test can check)."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator


def describe(fig: Any) -> list[dict[str, Any]]:
    out = []
    for ax in fig.axes:
        legend = ax.get_legend()
        out.append({"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(), "title": ax.get_title(),
                    "legend": [t.get_text() for t in legend.get_texts()] if legend else []})
    return out


@contextmanager
def captured() -> Iterator[list[list[dict[str, Any]]]]:
    """Inside: every figure closed with plt.close(fig) is described (in order) in the yielded list."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seen: list[list[dict[str, Any]]] = []
    real = plt.close

    def close(fig: Any = None) -> None:
        if hasattr(fig, "axes"):
            seen.append(describe(fig))
        real(fig)

    plt.close = close
    try:
        yield seen
    finally:
        plt.close = real


def find(figures: list[list[dict[str, Any]]], xlabel: str, ylabel: str) -> list[dict[str, Any]]:
    """The first figure with an axes of these labels."""
    for fig in figures:
        if any(a["xlabel"] == xlabel and a["ylabel"] == ylabel for a in fig):
            return fig
    raise AssertionError(f"no figure has axes {xlabel!r} x {ylabel!r}: {[[(a['xlabel'], a['ylabel']) for a in f] for f in figures]}")
