"""Benchmark of partition searches over position x velocity (sdcp.conformal.guillotine): the box
tables and the exact guillotine DP for M = 2..8, with GA, SA and the uniform product grid for
comparison, and the best 1-D DP of each axis. Prints Markdown for benchmarks/BENCHMARKS.md
(## Partition bounds).

    python benchmarks/bench_partition.py                 # 2,000 synthetic trajectories x 90 steps, 24 x 24 grid

Target (issue 12): the 2-D DP on a 24 x 24 grid, M <= 8, 2,000 trajectories of 90 steps in
<= 60 s on 2 cores. All 2,000 trajectories are region-search data here (n_region = 2,000), the
largest table the calibration could build from them.
"""

from __future__ import annotations

import argparse
import time
from fractions import Fraction

import numpy as np

from sdcp.conformal.boxes import StateSamples, quantity_scales
from sdcp.conformal.guillotine import PartitionProblem, make_partition_objective, run_partition_search
from sdcp.conformal.synthetic import make_trajectories
from _machine import machine




def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--horizon", type=int, default=90)
    ap.add_argument("--cells", type=int, default=24)
    ap.add_argument("--max-regions", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    alpha = Fraction(1, 20)
    regions = range(2, args.max_regions + 1)
    traj = make_trajectories(args.n, args.horizon, args.seed, motion_blur=0.02)
    grids = {v: np.linspace(*traj.domain(v), args.cells + 1) for v in ("position", "velocity")}
    levels = [alpha / m for m in regions]
    samples = StateSamples.of(traj, list(grids))
    t0 = time.perf_counter()
    prob = PartitionProblem.build(samples, quantity_scales(samples), list(grids.values()), levels)
    build = time.perf_counter() - t0
    axis = {v: PartitionProblem.build(StateSamples.of(traj, [v]), quantity_scales(samples), [g], levels) for v, g in grids.items()}
    print(f"machine: {machine()}")
    print(f"data: {args.n} synthetic trajectories (motion_blur 0.02, seed {args.seed}) of <= {args.horizon} steps; "
          f"grid {args.cells} x {args.cells}; loss etdl; alpha 0.05 (alpha/M per box)")
    print(f"box tables for M = {regions.start}..{regions.stop - 1}: {build:.2f} s\n")
    print("| M | DP loss | DP s | GA loss | SA loss | uniform loss (shape) | best 1-D DP loss (axis) |")
    print("|---|---|---|---|---|---|---|")
    dp_total = 0.0
    for m in regions:
        obj = make_partition_objective(prob, "etdl", m, alpha)
        t = time.perf_counter()
        dp = run_partition_search("dp", obj)
        dt = time.perf_counter() - t
        dp_total += dt
        ga, sa, uni = (run_partition_search(s, obj, args.seed) for s in ("ga", "sa", "uniform"))
        one = {v: run_partition_search("dp", make_partition_objective(p, "etdl", m, alpha)).loss for v, p in axis.items()}
        best_axis = min(one, key=one.get)
        print(f"| {m} | {dp.loss:.4f} | {dt:.2f} | {ga.loss:.4f} | {sa.loss:.4f} | {uni.loss:.4f} ({'x'.join(map(str, uni.settings['shape']))}) "
              f"| {one[best_axis]:.4f} ({best_axis}) |")
    print(f"\nDP for every M = {regions.start}..{regions.stop - 1}: {dp_total:.2f} s; with the tables {build + dp_total:.2f} s")


if __name__ == "__main__":
    main()
