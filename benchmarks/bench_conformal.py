"""Benchmark of sdcp.conformal: speed of every region search and of the baselines, and validity by
simulation. Prints Markdown for benchmarks/BENCHMARKS.md (## Conformal bounds).

    python benchmarks/bench_conformal.py                       # speed, synthetic 4,000 x 90 steps
    python benchmarks/bench_conformal.py --trajectories T.npz  # speed on a real trajectory file
    python benchmarks/bench_conformal.py --validity 500        # + validity over 500 re-draws

Targets (issue 5): all searches (GA, SA, DE, DP) x losses (EL, ETDL) x M = 2..7 on 500 region-search
trajectories of 90 steps in <= 60 s on 2 cores; the time baseline on 100 / 1,900 in <= 5 s.
"""

from __future__ import annotations

import argparse
import subprocess
import time


from sdcp.conformal import Calibration
from sdcp.conformal.synthetic import make_trajectories
from sdcp.conformal.validity import simulate_validity
from sdcp.data import load
from sdcp.io import write_json
from _machine import machine

SEARCHES = ("ga", "sa", "de", "dp")
LOSSES = ("el", "etdl")


def speed(traj, seed: int, grid_cells: int) -> dict:
    t0 = time.perf_counter()
    cal = Calibration(traj, alpha=0.05, seed=seed, grid_cells=grid_cells)
    _ = cal.problem
    precompute = time.perf_counter() - t0
    rows, per_search = [], {s: 0.0 for s in SEARCHES}
    t_all = time.perf_counter()
    for search in SEARCHES:
        for loss in LOSSES:
            for m in range(2, 8):
                t = time.perf_counter()
                b = cal.state(search, loss, m)
                dt = time.perf_counter() - t
                per_search[search] += dt
                rows.append({"search": search, "loss": loss, "M": m, "loss_value": b.info["loss"], "seconds": dt,
                             "evaluations": b.info["evaluations"], "coverage": b.info["coverage"]["fraction"]})
    searches_total = time.perf_counter() - t_all
    t = time.perf_counter()
    uniform = [cal.uniform(m) for m in range(1, 8)]
    uniform_s = time.perf_counter() - t
    t = time.perf_counter()
    tb = cal.time()
    time_s = time.perf_counter() - t
    tm = cal.time(milp_time_limit=60)
    t = time.perf_counter()
    ub = cal.union(allow_infinite=True)
    union_s = time.perf_counter() - t
    # the DP optimum vs the best of the other searches, per (loss, M)
    gaps = {}
    for loss in LOSSES:
        for m in range(2, 8):
            sel = {r["search"]: r["loss_value"] for r in rows if r["loss"] == loss and r["M"] == m}
            gaps[f"{loss} M={m}"] = {s: sel[s] / sel["dp"] for s in SEARCHES}
    return {
        "splits": cal.splits.sizes(), "horizon": cal.samples.horizon, "grid_cells": grid_cells,
        "precompute_s": precompute, "searches_total_s": searches_total + precompute, "per_search_s": per_search,
        "uniform_1_7_s": uniform_s, "time_baseline_s": time_s, "union_s": union_s, "rows": rows, "loss_ratio_to_dp": gaps,
        "time": {"greedy_quantile": tm.info["greedy"]["quantile"], "milp_quantile": tm.info["milp"]["quantile"],
                 "milp_seconds": tm.info["milp"]["seconds"], "milp_optimal": tm.info["milp"]["optimal"],
                 "coverage": tb.info["coverage"]["fraction"]},
        "union_coverage": ub.info["coverage"]["fraction"], "union_finite": ub.finite,
        "uniform_coverage": [u.info["coverage"]["fraction"] for u in uniform],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trajectories", help="trajectory file (default: synthetic 4,000 x 90 steps, seed 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid-cells", type=int, default=180)
    ap.add_argument("--validity", type=int, default=0, help="also simulate validity over this many re-draws")
    ap.add_argument("--out", help="write all figures as JSON")
    args = ap.parse_args()
    traj = load(args.trajectories) if args.trajectories else make_trajectories(4000, 90, seed=1)
    source = args.trajectories or "synthetic (sdcp.conformal.synthetic, 4,000 x 90 steps, seed 1)"
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = "?"
    res = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "commit": rev, "data": source}
    res["speed"] = sp = speed(traj, args.seed, args.grid_cells)
    print(f"machine: {res['machine']}; {res['date']}; commit {rev}; data: {source}")
    print(f"splits {sp['splits']}, grid {sp['grid_cells']} cells\n")
    print(f"- all searches x losses x M=2..7 (48 calibrations incl. bounds + test coverage): {sp['searches_total_s']:.2f} s "
          f"(precompute {sp['precompute_s']:.2f} s; " + ", ".join(f"{s.upper()} {t:.2f} s" for s, t in sp["per_search_s"].items()) + ")")
    print(f"- uniform M=1..7: {sp['uniform_1_7_s']:.2f} s; time baseline (greedy weights on {sp['splits']['weights']}, bound on "
          f"{sp['splits']['time_bound']}): {sp['time_baseline_s']:.3f} s; union bound: {sp['union_s']:.3f} s")
    t = sp["time"]
    print(f"- Cleaveland weights objective: greedy {t['greedy_quantile']:.6g}, MILP {t['milp_quantile']:.6g} "
          f"({'optimal' if t['milp_optimal'] else 'not proven optimal'}, {t['milp_seconds']:.2f} s); greedy/MILP = {t['greedy_quantile'] / t['milp_quantile']:.4f}")
    print("\n| loss, M | GA/DP | SA/DP | DE/DP |\n|---|---|---|---|")
    for key, g in sp["loss_ratio_to_dp"].items():
        print(f"| {key} | {g['ga']:.4f} | {g['sa']:.4f} | {g['de']:.4f} |")
    print(f"\ntest coverage: time {t['coverage']:.4f}, union {sp['union_coverage']:.4f}"
          f"{'' if sp['union_finite'] else ' (union bound infinite)'}, uniform M=1..7 {[round(c, 4) for c in sp['uniform_coverage']]}")
    if args.validity:
        t0 = time.perf_counter()
        v = simulate_validity(args.validity)
        res["validity"] = {"redraws": args.validity, "seconds": time.perf_counter() - t0, "summary": v.summary(),
                           "settings": "n=2000 (test 1000, region 250, bound 750, weights 50, time_bound 950), T=45, alpha=0.05"}
        print(f"\nvalidity: {args.validity} re-draws ({res['validity']['settings']}), {res['validity']['seconds']:.0f} s")
        print("\n| method | mean coverage | s.e. | min | mean - 0.95 in s.e. |\n|---|---|---|---|---|")
        for label, s in v.summary().items():
            print(f"| {label} | {s['mean']:.4f} | {s['se']:.4f} | {s['min']:.3f} | {(s['mean'] - 0.95) / s['se']:+.1f} |")
    if args.out:
        write_json(args.out, res)


if __name__ == "__main__":
    main()
