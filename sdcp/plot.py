"""`sdcp plot REACH.json`: the picture readers of POLAR, CORA and JuliaReach results expect, for any system.

Left, one panel per state variable: its reach tube over the steps (the hull of every branch of
every subset), and where the plant flows (a `flowpipe` box per step, docs/problem-format.md) the
flowpipe of each step over its period. Right, a phase plane of two variables (`--vars x y`; the
first two by default): the boxes of every step - each recorded branch's box, else each subset's
hull, else the step's hull - shaded by step, flowpipe boxes outlined, the property's box drawn (a
goal mode's guard too, given the problem with `--problem`), and trajectories on top
(`--trajectories TRAJ.npz`, their variables matched by name).
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .io import atomic_write, read_json

# Trajectories drawn at most (chosen with --seed): more only darken the picture.
MAX_TRAJECTORIES = 100


def _pairs(obj: Any, n: int, what: str) -> np.ndarray | None:
    """A box [[lo, hi], ...] of n variables (None for null) as an (n, 2) array; NaN where null."""
    if obj is None:
        return None
    if not isinstance(obj, list) or len(obj) != n or not all(isinstance(p, list) and len(p) == 2 for p in obj):
        raise InputError(f"{what}: expected [[lo, hi], ...] for {n} variables, got {str(obj)[:60]}")
    try:
        return np.array([[np.nan if v is None else float(v) for v in p] for p in obj], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: the box holds something that is not a number") from None


class Reach:
    """What the figure needs from a REACH.json (`sdcp-result/1`): variables, per-step hulls and
    flowpipes (T+1, n, 2; NaN where none), the boxes of each step, the property."""

    def __init__(self, obj: Any, name: str) -> None:
        if not isinstance(obj, dict) or not str(obj.get("format", "")).startswith("sdcp-result/"):
            raise InputError(f"{name}: not an sdcp result (REACH.json with format sdcp-result/1; docs/problem-format.md)")
        variables = obj.get("variables")
        steps = obj.get("steps")
        if not isinstance(variables, list) or not variables or not all(isinstance(v, str) for v in variables):
            raise InputError(f"{name}: 'variables' must be a list of names")
        if not isinstance(steps, list) or not steps:
            raise InputError(f"{name}: 'steps' must be a non-empty list")
        self.variables, n = tuple(variables), len(variables)
        nan = np.full((n, 2), np.nan)

        def box(step: Any, key: str, where: str) -> np.ndarray:
            if not isinstance(step, dict):
                raise InputError(f"{where}: a step must be an object")
            b = _pairs(step.get(key), n, f"{where}.{key}")
            return nan if b is None else b

        self.hull = np.stack([box(s, "hull", f"{name}: steps[{k}]") for k, s in enumerate(steps)])
        self.flowpipe = np.stack([box(s, "flowpipe", f"{name}: steps[{k}]") for k, s in enumerate(steps)])
        self.has_flowpipe = bool(np.isfinite(self.flowpipe).any())
        # The finest boxes recorded: (k, box) for each branch, else each subset's hull, else the step's.
        self.boxes: list[tuple[int, np.ndarray]] = []
        self.box_kind = "step hulls"
        # sdcp-verify writes the per-subset results as "subsets"; `sdcp verify` as "subset_results" (a count in "subsets")
        subsets = obj.get("subsets") if isinstance(obj.get("subsets"), list) else obj.get("subset_results") or []
        if not isinstance(subsets, list):
            raise InputError(f"{name}: 'subset_results' must be a list")
        for i, sub in enumerate(subsets):
            for k, s in enumerate((sub or {}).get("steps") or []):
                where = f"{name}: subsets[{i}].steps[{k}]"
                branches = s.get("branches") if isinstance(s, dict) else None
                if isinstance(branches, list) and branches:
                    self.box_kind = "branch boxes"
                    for j, br in enumerate(branches):
                        b = _pairs(br.get("box") if isinstance(br, dict) else None, n, f"{where}.branches[{j}].box")
                        if b is not None and np.isfinite(b).all():
                            self.boxes.append((k, b))
                elif self.box_kind != "branch boxes":
                    b = box(s, "hull", where)
                    if np.isfinite(b).all():
                        self.box_kind = "subset hulls"
                        self.boxes.append((k, b))
        if not self.boxes:
            self.boxes = [(k, h) for k, h in enumerate(self.hull) if np.isfinite(h).all()]
        prop = (obj.get("conditional_on") or {}).get("property") if isinstance(obj.get("conditional_on"), dict) else None
        self.property = prop if isinstance(prop, dict) else None
        self.status = str(obj.get("status", ""))
        self.verdict = str(obj.get("verdict", ""))

    def index(self, variable: str) -> int:
        if variable not in self.variables:
            raise InputError(f"--vars {variable}: the result has no variable {variable!r} (variables: {', '.join(self.variables)})")
        return self.variables.index(variable)


def goal_guards(problem: Any, name: str) -> dict[str, list[tuple[str, float]]]:
    """Single-variable guards of the jumps into the property's goal mode: variable -> [(op, value)]."""
    if not isinstance(problem, dict) or not isinstance(problem.get("modes"), dict):
        raise InputError(f"{name}: not a problem (PROBLEM.json with modes; docs/problem-format.md)")
    goal = (problem.get("property") or {}).get("mode")
    out: dict[str, list[tuple[str, float]]] = {}
    for mode in problem["modes"].values():
        for item in (mode or {}).get("update") or []:
            jump = item.get("jump") if isinstance(item, dict) else None
            if isinstance(jump, dict) and goal is not None and jump.get("target") == goal:
                m = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*(<=|>=|<|>)\s*([-+0-9.eE]+)\s*", str(jump.get("guard", "")))
                if m:
                    out.setdefault(m.group(1), []).append((m.group(2), float(m.group(3))))
    return out


# A property's or goal's line widens the view up to this many times the sets' own span; beyond, it
# is named in the legend as beyond the view (the sets would shrink to a speck).
MAX_WIDEN = 3.0


def widened(lim: tuple[float, float], levels: list[float]) -> tuple[float, float]:
    """The view `lim` widened to the finite `levels` (with a margin) when that stays within MAX_WIDEN x its span."""
    lo, hi = lim
    finite = [float(x) for x in levels if np.isfinite(x)]
    if not finite:
        return lo, hi
    a, b = min(lo, *finite), max(hi, *finite)
    pad = 0.04 * (b - a)
    return (a - pad, b + pad) if b - a <= MAX_WIDEN * (hi - lo) else (lo, hi)


def _property_text(prop: dict[str, Any] | None) -> str:
    if not prop:
        return "no property"
    return str(prop.get("text") or prop.get("kind"))


def plot_reach(reach: Reach, path: str | os.PathLike[str], *, vars_: tuple[str, ...] | None = None,
               trajectories: Any = None, goal: dict[str, list[tuple[str, float]]] | None = None, seed: int = 0,
               title: str = "") -> dict[str, Any]:
    """Write the figure (PNG, atomically); returns what it drew (panels, legend entries) for callers and tests."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    names = vars_ or reach.variables[:2]
    axes_ix = [reach.index(v) for v in names]
    n = len(reach.variables)
    steps = np.arange(len(reach.hull))
    traj_idx: list[int] = []
    traj_states = None
    if trajectories is not None:
        missing = [v for v in reach.variables if v not in trajectories.variables]
        if missing:
            raise InputError(f"--trajectories: no state variable {missing[0]!r} (theirs: {', '.join(trajectories.variables)})")
        order = [trajectories.variables.index(v) for v in reach.variables]
        traj_states = trajectories.states[:, :, order]
        # those that start in the reach set's initial box (all of them when none does)
        start = reach.hull[0]
        inside = np.flatnonzero(((traj_states[:, 0] >= start[:, 0]) & (traj_states[:, 0] <= start[:, 1])).all(axis=1))
        pool = inside if inside.size else np.arange(trajectories.n)
        traj_from = "from the initial set" if inside.size else "(none starts in the initial set: all)"
        traj_idx = list(pool[np.random.default_rng(seed).permutation(pool.size)[:MAX_TRAJECTORIES]])
    prop_box = (reach.property or {}).get("box") or {}

    rows = max(n, 2)
    fig = plt.figure(figsize=(12, max(5.0, 2.2 * rows)), dpi=110)
    grid = fig.add_gridspec(rows, 2, width_ratios=[1.0, 1.1])
    tube_axes = [fig.add_subplot(grid[i, 0]) for i in range(n)]
    drawn: dict[str, Any] = {"tubes": [], "phase": None}
    for i, ax in enumerate(tube_axes):
        v = reach.variables[i]
        h = reach.hull[:, i]
        ax.fill_between(steps, h[:, 0], h[:, 1], color="tab:blue", alpha=0.45, lw=0, zorder=2, label="reach tube (hull per step)")
        labels = ["reach tube (hull per step)"]
        if reach.has_flowpipe:
            fp = reach.flowpipe[:, i]
            polys = [[(k - 1, lo), (k, lo), (k, hi), (k - 1, hi)] for k, (lo, hi) in enumerate(fp) if np.isfinite([lo, hi]).all()]
            ax.add_collection(PolyCollection(polys, facecolor="tab:orange", edgecolor="none", alpha=0.3, label="flowpipe per step"))
            labels.append("flowpipe per step")
        if traj_states is not None:
            for j in traj_idx:
                L = int(trajectories.lengths[j]) + 1
                ax.plot(np.arange(L), traj_states[j, :L, i], color="0.3", lw=0.3, alpha=0.5, zorder=3)
            ax.plot([], [], color="0.3", lw=0.5, label=f"{len(traj_idx)} trajectories {traj_from}")
            labels.append(f"{len(traj_idx)} trajectories")
        ax.autoscale_view()
        levels = list(prop_box.get(v, [])) + [val for _, val in (goal or {}).get(v, [])]
        view = widened(ax.get_ylim(), levels)  # a line far away would shrink the tube to a line: left out of the view

        def away(val: float) -> str:
            return "" if view[0] <= val <= view[1] else " (beyond this view)"
        for lo_hi in [prop_box.get(v)] if v in prop_box else []:
            for b in lo_hi:
                ax.axhline(b, color="tab:red", ls="--", lw=1)
            ax.plot([], [], color="tab:red", ls="--", label=f"property box {v} in [{lo_hi[0]:g}, {lo_hi[1]:g}]"
                    + ("" if any(not away(b) for b in lo_hi) else " (beyond this view)"))
            labels.append("property box")
        for op, val in (goal or {}).get(v, []):
            ax.axhline(val, color="tab:green", ls="-.", lw=1)
            ax.plot([], [], color="tab:green", ls="-.", label=f"goal: {v} {op} {val:g}{away(val)}")
            labels.append(f"goal: {v} {op} {val:g}")
        ax.set_ylim(*view)
        ax.set_ylabel(v)
        if i == n - 1:
            ax.set_xlabel("step k")
        ax.legend(loc="best", fontsize=7)
        drawn["tubes"].append({"variable": v, "legend": labels})

    if len(axes_ix) == 2:
        a, b = axes_ix
        ax = fig.add_subplot(grid[:, 1])
        cmap = matplotlib.colormaps["viridis"]
        norm = matplotlib.colors.Normalize(0, max(1, len(steps) - 1))
        polys = [[(bx[a, 0], bx[b, 0]), (bx[a, 1], bx[b, 0]), (bx[a, 1], bx[b, 1]), (bx[a, 0], bx[b, 1])] for _, bx in reach.boxes]
        colors = [cmap(norm(k)) for k, _ in reach.boxes]
        coll = PolyCollection(polys, facecolor=colors, edgecolor=colors, lw=0.5, alpha=0.7, zorder=2)
        ax.add_collection(coll)
        labels = [f"{reach.box_kind} ({len(polys)}), shaded by step"]
        ax.fill([], [], color=cmap(0.5), alpha=0.6, label=labels[0])
        if reach.has_flowpipe:
            fp = [f for f in reach.flowpipe if np.isfinite(f[[a, b]]).all()]
            ax.add_collection(PolyCollection([[(f[a, 0], f[b, 0]), (f[a, 1], f[b, 0]), (f[a, 1], f[b, 1]), (f[a, 0], f[b, 1])] for f in fp],
                                             facecolor="none", edgecolor="tab:orange", lw=0.6))
            ax.plot([], [], color="tab:orange", lw=0.8, label="flowpipe boxes")
            labels.append("flowpipe boxes")
        if traj_states is not None:
            for j in traj_idx:
                L = int(trajectories.lengths[j]) + 1
                ax.plot(traj_states[j, :L, a], traj_states[j, :L, b], color="0.3", lw=0.3, alpha=0.5, zorder=3)
            ax.plot([], [], color="0.3", lw=0.5, label=f"{len(traj_idx)} trajectories {traj_from}")
            labels.append(f"{len(traj_idx)} trajectories")
        ax.autoscale_view()
        va, vb = names
        view = tuple(widened(lim, list(prop_box.get(v, [])) + [val for _, val in (goal or {}).get(v, [])])
                     for lim, v in ((ax.get_xlim(), va), (ax.get_ylim(), vb)))
        if va in prop_box or vb in prop_box:
            x0, x1 = prop_box.get(va, [-np.inf, np.inf])
            y0, y1 = prop_box.get(vb, [-np.inf, np.inf])
            xs = [x for x in (x0, x1) if np.isfinite(x)]
            ys = [y for y in (y0, y1) if np.isfinite(y)]
            for x in xs:
                ax.axvline(x, color="tab:red", ls="--", lw=1)
            for y in ys:
                ax.axhline(y, color="tab:red", ls="--", lw=1)
            ax.plot([], [], color="tab:red", ls="--", label=f"property: {_property_text(reach.property)[:50]}")
            labels.append("property box")
        for v, line in ((va, ax.axvline), (vb, ax.axhline)):
            for op, val in (goal or {}).get(v, []):
                line(val, color="tab:green", ls="-.", lw=1)
                lim = view[0] if v == va else view[1]
                away = "" if lim[0] <= val <= lim[1] else " (beyond this view)"
                ax.plot([], [], color="tab:green", ls="-.", label=f"goal: {v} {op} {val:g}{away}")
                labels.append(f"goal: {v} {op} {val:g}")
        ax.set_xlim(*view[0])
        ax.set_ylim(*view[1])
        ax.set_xlabel(va)
        ax.set_ylabel(vb)
        ax.legend(loc="best", fontsize=7)
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="step k")
        drawn["phase"] = {"x": va, "y": vb, "legend": labels}
    fig.suptitle(title or f"reach sets ({reach.status}, verdict {reach.verdict}): {_property_text(reach.property)}", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return drawn


# -- the command ----------------------------------------------------------------------------------


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("plot", help="figure of a REACH.json: a tube per variable over the steps and a phase plane",
                       description="Draw a reach result of any system (REACH.json from `sdcp verify` or `sdcp-verify`): "
                       "each state variable's reach tube over the steps (and the flowpipe of each step when the plant "
                       "flows), and a phase plane of two variables with the boxes of every step shaded by step, the "
                       "property's box (and with --problem the goal mode's guard) and optional trajectories on top.")
    p.add_argument("reach", metavar="REACH.json", help="the result to draw (format sdcp-result/1)")
    p.add_argument("--vars", nargs=2, metavar=("X", "Y"), help="the phase plane's variables (default: the first two)")
    p.add_argument("--trajectories", metavar="TRAJ.npz", help="trajectories to draw on top (their variables matched by name)")
    p.add_argument("--problem", metavar="PROBLEM.json", help="the problem, to draw a goal mode's guard (e.g. position >= 0.45)")
    p.add_argument("--seed", type=int, default=0, help="which trajectories are drawn when there are more than 100 (default 0)")
    p.add_argument("--out", required=True, metavar="FIG.png", help="the PNG to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .io import check_paths

    out = Path(args.out)
    check_paths([("REACH.json", args.reach), ("--trajectories", args.trajectories), ("--problem", args.problem)], [("--out", args.out)])
    if out.suffix.lower() != ".png":
        raise InputError(f"--out {args.out}: the figure is a PNG (name it FIG.png)")
    reach = Reach(read_json(args.reach), args.reach)
    if reach.variables and len(reach.variables) < 2 and args.vars:
        raise InputError(f"--vars: the result has one variable ({reach.variables[0]}), no phase plane")
    if args.vars and args.vars[0] == args.vars[1]:
        raise InputError(f"--vars {args.vars[0]} {args.vars[1]}: two different variables")
    names = tuple(args.vars) if args.vars else None
    for v in names or ():
        reach.index(v)
    trajs = None
    if args.trajectories:
        from .data import load

        trajs = load(args.trajectories)
    goal = goal_guards(read_json(args.problem), args.problem) if args.problem else None
    drawn = plot_reach(reach, out, vars_=names, trajectories=trajs, goal=goal, seed=args.seed)
    phase = f"; phase plane {drawn['phase']['x']} x {drawn['phase']['y']} ({reach.box_kind})" if drawn["phase"] else ""
    print(f"wrote {out}: tubes of {', '.join(reach.variables)}{phase}")
    return 0
