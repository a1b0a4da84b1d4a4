"""Engine time per subset: an 8-box (position, velocity) partition against 7 position regions.

Mountain Car, shipped controller, tight model, max and opp merging, 1 thread, [-0.51, -0.49] in K
subsets, 90 steps; both bounds are illustrative (not calibrated) with the same eta range. Reports
the median engine time per subset (the engine's own per-subset timer) and the ratio, measured in one
run, alternating the two bounds so machine load hits both alike.

usage: python benchmarks/bench_partition_engine.py [--subsets 40] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics

import numpy as np

from sdcp.conformal.bounds import Bounds
from sdcp.world.shipped import controller_path
from sdcp.verify.problem import mountain_car_problem
from sdcp.verify.reach import reach

REGIONS = Bounds("region", np.array([0.02, 0.015, 0.01, 0.012, 0.015, 0.02, 0.025]), 0.05,
                 np.array([-1.2, -0.9, -0.6, -0.45, -0.3, -0.1, 0.2, 0.6]))
# 8 boxes: the position cuts of REGIONS (less one), the middle ones split at a velocity.
PARTITION = Bounds(
    "partition", np.array([[0.02], [0.015], [0.008], [0.012], [0.01], [0.014], [0.02], [0.025]]), 0.05,
    variables=("position", "velocity"), domain=[[-1.2, 0.6], [-0.07, 0.07]],
    boxes=[[[-1.2, -0.9], [-0.07, 0.07]], [[-0.9, -0.6], [-0.07, 0.07]],
           [[-0.6, -0.45], [-0.07, 0.0]], [[-0.6, -0.45], [0.0, 0.07]],
           [[-0.45, -0.1], [-0.07, 0.01]], [[-0.45, -0.1], [0.01, 0.07]],
           [[-0.1, 0.2], [-0.07, 0.07]], [[0.2, 0.6], [-0.07, 0.07]]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subsets", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    times: dict[tuple[str, str], list[float]] = {}
    sizes: dict[tuple[str, str], float] = {}
    for _ in range(args.repeats):
        for merge in ("max", "opp"):
            for name, bound in (("7 regions", REGIONS), ("8 boxes", PARTITION)):
                prob = mountain_car_problem(controller_path(), bound, (-0.51, -0.49), args.subsets, 90, merge=merge,
                                            options={"record_branches": False, "threads": 1})
                r = reach(prob, threads=1)
                assert r.status == "ok", r.raw["status"]
                times.setdefault((name, merge), []).extend(s["time_s"] for s in r.raw["subsets"])
                sizes[(name, merge)] = r.max_set_size()
    print("| bound | merge | median ms / subset | max set size |")
    print("|---|---|---|---|")
    for (name, merge), t in times.items():
        print(f"| {name} | {merge} | {1e3 * statistics.median(t):.2f} | {sizes[(name, merge)]:.4f} |")
    for merge in ("max", "opp"):
        ratio = statistics.median(times[("8 boxes", merge)]) / statistics.median(times[("7 regions", merge)])
        print(f"ratio 8 boxes / 7 regions ({merge}): {ratio:.2f}")


if __name__ == "__main__":
    main()
