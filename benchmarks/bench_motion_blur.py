"""Perception error against speed under motion blur (`sdcp collect --motion-blur K`), to choose K.

For each K, collects N closed-loop trajectories with the shipped models at the shipped resolution
(blur d_t = 0.005 + K |v_t|), then bins every valid step by |v| and prints, per bin, the mean and
the 95 % quantile of the position error |p_hat - p|, and the Spearman rank correlation of error
and |v| over all steps. Prints Markdown for benchmarks/BENCHMARKS.md (## Motion blur).

    python benchmarks/bench_motion_blur.py                     # K = 0, 0.25, 0.5, 1, 2; 300 trajectories each
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sdcp.mountain_car.collect import collect
from _machine import machine

EDGES = np.array([0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.07])  # |v| bins (|v| <= 0.07)




def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--k", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0, 2.0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"machine: {machine()}; {args.n} trajectories per K, seed {args.seed}, blur 0.005, shipped models\n")
    bins = [f"[{lo:.2f}, {hi:.2f})" for lo, hi in zip(EDGES[:-1], EDGES[1:])]
    print("| K | steps | collect s | " + " | ".join(f"|v| in {b} mean / q95" for b in bins) + " | Spearman(err, abs v) |")
    print("|---|---|---|" + "---|" * (len(bins) + 1))
    for k in args.k:
        t0 = time.perf_counter()
        trajs = collect(args.n, motion_blur=k, seed=args.seed, progress=False)
        seconds = time.perf_counter() - t0
        valid = trajs.valid
        err = trajs.errors[valid]
        speed = np.abs(trajs.states[..., 1][valid])
        cells = []
        for lo, hi in zip(EDGES[:-1], EDGES[1:]):
            e = err[(speed >= lo) & (speed < hi)]
            cells.append(f"{e.mean():.4f} / {np.quantile(e, 0.95):.4f} (n {e.size})" if e.size else "-")
        print(f"| {k:g} | {err.size} | {seconds:.0f} | " + " | ".join(cells) + f" | {spearman(err, speed):.3f} |")


if __name__ == "__main__":
    main()
