"""Re-drawn calibrations (`sdcp reproduce --draws K`): does a comparison survive the calibration draw?

One table run rests on one calibration/test split. Here the split is re-drawn K times (seeds
seed, seed + 1, ..., the trajectories stay), every bound and its reach set is recomputed on each
draw (one unit of work per draw, through sdcp.cluster), and per method we report the mean and
standard deviation over the draws of the max set size and of the test coverage, and, paired
against the time-based baseline of the same draw, the ratio method / baseline: its mean, a 95 %
t-interval of that mean, and in how many draws the method was smaller. An interval that holds 1 is
a tie: one draw's 1 % difference is not a result.

The two studies differ only in their unit (`draw_fn(shared, seed)` -> {"seed", "methods": {name:
{"max_set_size", "coverage"}}}) and their method rows; rows are (name, label) pairs so that a
caller can add one (e.g. a bound chosen by some rule) without touching this module.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..io import read_json, write_json

# Two-sided 95 %: the interval of a mean ratio over K paired draws is mean +- t(0.975, K - 1) * sd / sqrt(K).
CONFIDENCE = 0.95


def seeds(first: int, k: int) -> list[int]:
    """The draws' split seeds: the run's own seed first (draw 0 is the table above), then the next ones."""
    return [int(first) + d for d in range(int(k))]


def run_draws(out: Path, executor: Any, draw_fn: Callable[..., dict[str, Any]], shared: Any, draw_seeds: list[int],
              timings: dict[str, float], desc: str = "draws") -> list[dict[str, Any]]:
    """draws/seed-S.json for every seed: the missing ones computed as units on `executor` (each file
    written as its unit finishes, so an interrupted run keeps its finished draws; a later run with a
    larger K reuses them). Their compute time is added to timings["draws_s"]."""
    from .study import timed

    paths = [out / "draws" / f"seed-{s}.json" for s in draw_seeds]
    todo = [i for i, p in enumerate(paths) if not p.exists()]
    if todo:
        ref = executor.put(shared)
        executor.map(timed, [(draw_fn, ref, draw_seeds[i]) for i in todo], desc=desc,
                     done=lambda j, obj: write_json(paths[todo[j]], obj))
    objs = [read_json(p) for p in paths]
    timings["draws_s"] = timings.get("draws_s", 0.0) + sum(float(o.get("compute_s", 0.0)) for o in objs)
    return objs


def _t_quantile(df: int) -> float:
    from scipy.stats import t  # here: scipy.stats takes seconds to import

    return float(t.ppf(0.5 + CONFIDENCE / 2, df))


def _size(x: Any) -> float:
    """A stored max set size: null is a lost set or no bound, an infinite size."""
    return float("inf") if x is None else float(x)


def method_stats(draws: list[dict[str, Any]], name: str, baseline: str) -> dict[str, Any]:
    """One method over the draws: mean and sd of max set size and coverage (over the draws where it
    has a finite set), and the paired ratio against `baseline` (over the draws where both have one)."""
    size = np.array([_size(d["methods"][name]["max_set_size"]) for d in draws])
    base = np.array([_size(d["methods"][baseline]["max_set_size"]) for d in draws])
    cov = np.array([np.nan if d["methods"][name]["coverage"] is None else d["methods"][name]["coverage"] for d in draws])
    finite = np.isfinite(size)
    both = finite & np.isfinite(base)
    out: dict[str, Any] = {"draws": len(draws), "finite_draws": int(finite.sum()),
                           "size_mean": float(size[finite].mean()) if finite.any() else None,
                           "size_sd": float(size[finite].std(ddof=1)) if finite.sum() > 1 else None,
                           "coverage_mean": float(np.nanmean(cov)) if np.isfinite(cov).any() else None,
                           "coverage_sd": float(np.nanstd(cov, ddof=1)) if np.isfinite(cov).sum() > 1 else None,
                           "paired_draws": int(both.sum()), "ratio_mean": None, "ratio_ci": [None, None],
                           "smaller": int((size[both] < base[both]).sum()), "verdict": "-"}
    if both.sum() >= 2:
        ratio = size[both] / base[both]
        mean, sd = float(ratio.mean()), float(ratio.std(ddof=1))
        half = _t_quantile(int(both.sum()) - 1) * sd / math.sqrt(both.sum())
        lo, hi = mean - half, mean + half
        out.update(ratio_mean=mean, ratio_ci=[lo, hi],
                   verdict="smaller" if hi < 1 else "larger" if lo > 1 else "tie")
    return out


def summarise(draws: list[dict[str, Any]], rows: list[tuple[str, str]], baseline: str = "time") -> list[dict[str, Any]]:
    """rows: (name, label) in table order -> one dict per row with its statistics."""
    return [{"name": name, "label": label, **method_stats(draws, name, baseline)} for name, label in rows
            if all(name in d["methods"] for d in draws)]


def _f(x: Any, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown(stats: list[dict[str, Any]], draw_seeds: list[int], what: str) -> str:
    """The section of table.md: one line of method, then one row per method."""
    k = len(draw_seeds)
    lines = ["", f"Over {k} re-drawn calibrations (split seeds {draw_seeds[0]}..{draw_seeds[-1]}; the trajectories stay, "
             f"every bound and reach set is recomputed on each draw): {what}; mean and standard deviation over the draws, and "
             "paired with the time-based baseline of the same draw, the ratio max set size / baseline's: its mean, a "
             f"{CONFIDENCE:.0%} t-interval of that mean, and in how many draws the method was smaller. A method is **smaller** "
             "or **larger** only where the interval excludes 1; otherwise it is a tie. A draw with no bound or a lost set "
             "is left out of that method's figures (finite draws).", "",
             "| bounds | finite draws | max set size mean (sd) | coverage mean (sd) | ratio to baseline | 95% CI | smaller in | vs baseline |",
             "|---|---|---|---|---|---|---|---|"]
    for s in stats:
        base = s["name"] == "time"
        lines.append(f"| {s['label']} | {s['finite_draws']}/{s['draws']} | {_f(s['size_mean'])} ({_f(s['size_sd'])}) | "
                     f"{_f(s['coverage_mean'])} ({_f(s['coverage_sd'])}) | "
                     + ("1 | - | - | baseline |" if base else
                        f"{_f(s['ratio_mean'])} | [{_f(s['ratio_ci'][0])}, {_f(s['ratio_ci'][1])}] | "
                        f"{s['smaller']}/{s['paired_draws']} | {'**' + s['verdict'] + '**' if s['verdict'] in ('smaller', 'larger') else s['verdict']} |"))
    return "\n".join(lines) + "\n"
