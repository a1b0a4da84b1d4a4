"""The paper's own printed Table 1 (max reachable set size over 90 steps, Mountain Car, from
[-0.51, -0.49] in 200 subsets, Verisig), and the section of table.md that sets it beside this run.

The numbers are copied from the paper's table `tab:verify_results` (the LaTeX source is in the
project's shared/paper/); "-" there (M = 1 of a searched method) is absent here.
"""

from __future__ import annotations

import math
from typing import Any

# method name prefix -> {M: printed max set size}
TABLE1: dict[str, dict[int, float]] = {
    "uniform": dict(zip(range(1, 8), (0.939, 0.883, 0.406, 0.230, 0.520, 0.251, 0.203))),
    "sa-el": dict(zip(range(2, 8), (0.458, 0.225, 0.226, 0.213, 0.218, 0.210))),
    "sa-etdl": dict(zip(range(2, 8), (0.448, 0.200, 0.205, 0.165, 0.164, 0.162))),
    "ga-el": dict(zip(range(2, 8), (0.458, 0.225, 0.207, 0.167, 0.167, 0.145))),
    "ga-etdl": dict(zip(range(2, 8), (0.456, 0.203, 0.168, 0.163, 0.154, 0.115))),
}
TIME_BASELINE = 0.225
LABELS = {"uniform": "Uniform", "sa-el": "SA + EL", "sa-etdl": "SA + ETDL", "ga-el": "GA + EL", "ga-etdl": "GA + ETDL"}


def comparable(steps: int, initial: tuple[float, float]) -> bool:
    """The paper's table is over 90 steps from [-0.51, -0.49]: a run of another setting has no counterpart."""
    return steps == 90 and tuple(initial) == (-0.51, -0.49)


def paper_rows() -> list[tuple[str, str, int, float]]:
    """(our method name, label, M, the paper's figure) for every printed cell."""
    out = [("time", "Time-based baseline", 0, TIME_BASELINE)]
    for prefix, cells in TABLE1.items():
        for m, v in cells.items():
            name = f"uniform-M{m}" if prefix == "uniform" else f"{prefix}-M{m}"
            out.append((name, LABELS[prefix], m, v))
    return out


def _f(x: Any, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown(rows: list[dict[str, Any]], gap_rows: list[dict[str, Any]]) -> str:
    """The paper's printed figure beside this run's for every row both have (tight model; the
    Verisig-faithful model and the lower bound where the gap table computed them)."""
    ours = {r["name"]: r for r in rows}
    gaps = {g["name"]: g for g in gap_rows}
    lines, ratios = [], []
    for name, label, m, printed in paper_rows():
        r = ours.get(name)
        if r is None:
            continue
        g = gaps.get(name, {})
        size = r["max_set_size"]
        if size:
            ratios.append(printed / size)
        lines.append(f"| {label} | {m or '-'} | {printed:.3f} | {_f(size)} | {_f(g.get('verisig'))} | {_f(g.get('lower_bound'))} |")
    if not lines:
        return ""
    spread = f"{min(ratios):.1f}-{max(ratios):.1f}x" if ratios else "-"
    tight = [g["gap_tight"] for g in gap_rows if g.get("gap_tight") is not None]
    loose = [g["gap_verisig"] for g in gap_rows if g.get("gap_verisig") is not None and math.isfinite(g["gap_verisig"])]
    gap_tight = f"{min(tight):.3f}-{max(tight):.3f}x" if tight else "-"
    gap_verisig = f"{min(loose):.1f}-{max(loose):.1f}x" if loose else "-"
    head = ["", "The paper's Table 1 beside this run (max reachable set size over 90 steps; the rows both have). They differ "
            f"by {spread} (paper / this run's tight model), for reasons the tables above measure: the paper's figures are "
            "Verisig's reach sets, which hold the tool's over-approximation (noise in the interval remainder, shrink-wrapping) - "
            f"the gap table's Verisig-faithful model is {gap_verisig} the adversarial lower bound where this project's tight "
            f"model is {gap_tight} - and they come from the authors' controller, CNN and data, not the shipped ones. "
            "Compare the orderings, not the numbers.", "",
            "| bounds | M | paper (Verisig) | this run, tight model | this run, Verisig-faithful model | lower bound |",
            "|---|---|---|---|---|---|"]
    return "\n".join(head + lines) + "\n"
