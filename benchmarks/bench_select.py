"""Selection by reach (`sdcp calibrate --select reach`): its wall time, and the reach set of the bound it
selects against every loss-based candidate and the time baseline, each calibrated as `sdcp calibrate`
makes it and verified in the full setting.

Data (one of):
  default          Mountain Car with velocity-dependent perception noise N(0, (0.002 + 0.3 |v|)^2)
                   (sdcp.conformal.synthetic.velocity_noise_trajectories), 4,000 x 90 steps, the paper's
                   controller from ../shared/reference/verisig/sig16x16.yml when present, else the shipped one
  --trajectories F a TRAJ.npz (e.g. `sdcp collect` with the shipped models)
  --system pendulum   with --trajectories F from `sdcp collect --system pendulum`: the pendulum study's setting

Selection: M = 2..8, EL and ETDL, DP, the axes together (2-D) and each alone (1-D), 4 subsets (pendulum
2 x 2), metric (--metric) max set size of the first variable; optionally --budget S of engine-in-the-loop GA.
Then every candidate, and the time baseline, is calibrated on the bound split and run on the full
verification (Mountain Car: 20 subsets of [-0.51, -0.49], 90 steps). "Scatter" is the standard
deviation over candidates of (full-verification value - selection value): how far the selection's
cheap estimate (eta of the region split, few subsets) is from what is finally proved.

With --baseline the time-series baseline is a candidate too (scored on the region split, calibrated on the
bound split when chosen), as `sdcp calibrate --select reach` has it unless --select-partitions-only.

    python benchmarks/bench_select.py [--n 4000] [--budget 0] [--baseline] [--trajectories F [--system pendulum]]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from sdcp.conformal import Calibration  # noqa: E402
from sdcp.conformal.select import Choice, Selection, Setting, score_hull  # noqa: E402
from sdcp.conformal.synthetic import velocity_noise_trajectories  # noqa: E402
from sdcp.data import load  # noqa: E402
from sdcp.verify.reach import reach  # noqa: E402

VERISIG = Path(__file__).resolve().parents[2] / "shared" / "reference" / "verisig" / "sig16x16.yml"


def settings(system: str, controller: str | None, steps: int, metric: str) -> tuple[Setting, Setting]:
    """(selection setting, full verification setting)."""
    if system == "pendulum":
        from sdcp.world.shipped import system_path
        from sdcp.system import System

        path = str(system_path("pendulum"))
        sysm = System.load(path)
        box = {"theta": (-0.05, 0.05), "theta_dot": (-0.05, 0.05)}
        opts = dict(merge="max", options={"order": 1, "neuron_slope": "secant"}, system_file=path, metric=metric)
        split = {"theta": 2, "theta_dot": 2}
        return Setting(sysm, box, split, steps, **opts), Setting(sysm, box, split, steps, **opts)
    return (Setting.mountain_car(controller, (-0.51, -0.49), steps, subsets=4, metric=metric),
            Setting.mountain_car(controller, (-0.51, -0.49), steps, subsets=20, metric=metric))


def full_value(setting: Setting, bounds) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = reach(setting.problem(bounds), threads=0)
    return score_hull(r.hull, r.variables, setting.metric, setting.variable, dict(setting.system.safe))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=90)
    ap.add_argument("--trajectories")
    ap.add_argument("--controller", help="with --trajectories: the controller the data were collected with (default the shipped one)")
    ap.add_argument("--system", choices=("mountain_car", "pendulum"), default="mountain_car")
    ap.add_argument("--budget", type=float, default=0.0, help="engine-in-the-loop GA seconds (default 0)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--metric", choices=("max-set-size", "final-width", "margin"), default="max-set-size")
    ap.add_argument("--baseline", action="store_true", help="the time-series baseline a candidate too (as `sdcp calibrate --select reach` has it)")
    a = ap.parse_args()
    controller = a.controller
    if a.trajectories:
        trajs = load(a.trajectories)
        what = a.trajectories
    else:
        controller = str(VERISIG) if VERISIG.is_file() else None
        t0 = time.perf_counter()
        trajs = velocity_noise_trajectories(a.n, a.steps, controller=controller, seed=a.seed)
        what = (f"velocity-noise Mountain Car {a.n} x {a.steps}, controller {'verisig sig16x16' if controller else 'shipped'} "
                f"({time.perf_counter() - t0:.1f} s to simulate)")
    steps = min(a.steps, trajs.horizon)
    over = list(trajs.variables[:2])
    sel_setting, full = settings(a.system, controller, steps, a.metric)
    print(f"# {machine()}\n# data: {what}; axes {over}; M 2..8, el + etdl, dp; budget {a.budget} s; metric {a.metric}")
    from sdcp.cluster import Local

    t0 = time.perf_counter()
    domains = {"theta": (-0.5, 0.5), "theta_dot": (-1.0, 1.0)} if a.system == "pendulum" else {}  # the pendulum study's
    sel = Selection(trajs, sel_setting, over, regions=range(2, 9), searches=["dp"], losses=["el", "etdl"], seed=a.seed,
                    domains=domains, executor=Local(progress=False, jobs=a.jobs), baseline=a.baseline)
    choice = sel.select(budget_s=a.budget)
    chosen = sel.calibrate(choice)
    wall = time.perf_counter() - t0
    print(f"select + calibrate: {wall:.1f} s wall ({choice.seconds:.1f} s selection, {sel.evaluations} reach runs)")
    rows = []
    for e in choice.candidates:
        if e.score is None:
            rows.append((e.candidate.name, None, None, e.reason))
            continue
        b = chosen if e is choice.chosen else sel.calibrate(Choice(e, choice.candidates, None, 0.0))
        rows.append((e.candidate.name, e.score, full_value(full, b), ""))
    time_bound = Calibration(trajs, seed=a.seed, variable=None).time()
    if a.system == "pendulum":
        time_bound.variable = "theta"
    tb = full_value(full, time_bound)
    print("\n| candidate | selection value (region-split eta, few subsets) | full verification value | steps reached |")
    print("|---|---|---|---|")
    for name, s, f, why in rows:
        mark = " **(selected)**" if name == choice.chosen.candidate.name else ""
        if s is None:
            print(f"| {name} | - ({why[:60]}) | - | - |")
        else:
            print(f"| {name}{mark} | {s['value']:.4f} | {f['value']:.4f} | {f['steps_reached']} |")
    print(f"| time baseline | - | {tb['value']:.4f} | {tb['steps_reached']} |")
    got = [(n, s, f) for n, s, f, _ in rows if s is not None]
    loss_based = [(n, s, f) for n, s, f in got if not n.startswith("engine") and n != "time-series baseline"]
    best = min(loss_based, key=lambda r: tuple(r[2]["key"]))  # by the full verification: the best a user could have had
    sel_full = next(f for n, s, f in got if n == choice.chosen.candidate.name)
    d = np.array([f["value"] - s["value"] for _, s, f in got if np.isfinite(f["value"]) and np.isfinite(s["value"])])
    scatter = float(d.std(ddof=1)) if d.size > 1 else float("nan")
    print(f"\nselected {choice.chosen.candidate.name}: full {sel_full['value']:.4f} ({sel_full['steps_reached']} steps); best loss-based "
          f"{best[0]}: {best[2]['value']:.4f} ({best[2]['steps_reached']} steps); time baseline {tb['value']:.4f}; scatter "
          f"(sd of full - selection) {scatter:.4f}; selected - best = {sel_full['value'] - best[2]['value']:+.4f}; test coverage "
          f"{chosen.info['coverage']['fraction']:.4f}")
    if choice.engine_search:
        for r in choice.engine_search["runs"]:
            print(f"engine search over {r['over']} M={r['regions']}: {r['rounds']} rounds, {r['evaluations']} reach runs, "
                  f"{r['seconds']:.1f} s, best {r['best']}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
