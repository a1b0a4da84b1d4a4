"""Cluster overhead: `sdcp verify` (200 subsets) and `sdcp reproduce --quick` here (in this process,
and `reproduce --jobs 2`: the local process pool) and on a private Ray of 1 and 2 workers on this
machine (sdcp.cluster). Prints the machine, the date and a markdown table for BENCHMARKS.md.

    OMP_NUM_THREADS=1 python benchmarks/bench_cluster.py [--steps 90] [--repeat 3] [--no-reproduce]

verify: the median of --repeat wall-clock runs; reproduce: one run, with its stages' compute
seconds (summary.json timings: the sum of the units' times, so with 2 workers they add up to more
than the wall time). All in this process, Ray's start-up timed apart, a fresh output folder each
time (nothing resumed). OMP_NUM_THREADS=1 gives the local torch work the one thread a Ray
worker's task has, so the comparison is of the execution layers alone."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import ray

from _machine import machine
from sdcp.cli import main

BOUND = {"kind": "region", "variable": "position", "edges": [-1.2, -0.52, -0.48, 0.6], "eta": [0.02, 0.01, 0.02], "alpha": 0.05}


def timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    assert main(args) == 0, args
    return time.perf_counter() - t0


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=90)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-reproduce", action="store_true")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="sdcp-bench-"))
    bounds = work / "b.json"
    bounds.write_text(json.dumps(BOUND))
    n = iter(range(1000))
    load = os.getloadavg()

    def verify(*extra: str) -> tuple[float, str]:
        return statistics.median(timed(["verify", "--bounds", str(bounds), "--subsets", "200", "--steps", str(a.steps),
                                        "--out", str(work / f"r{next(n)}.json"), *extra]) for _ in range(a.repeat)), ""

    def reproduce(*extra: str) -> tuple[float, str]:
        out = work / f"q{next(n)}"
        s = timed(["reproduce", "--quick", "--no-progress", "--out", str(out), *extra])
        t = json.loads((out / "summary.json").read_text())["timings"]
        return s, ", ".join(f"{k.removesuffix('_s')} {v:.1f}" for k, v in t.items() if k.endswith("_s") and k not in ("this_invocation_s", "total_compute_s"))

    rows = [("verify, 200 subsets", "local, 1 thread", verify("--threads", "1")),
            ("verify, 200 subsets", "local, 2 threads", verify("--threads", "2"))]
    if not a.no_reproduce:
        rows.append(("reproduce --quick", "local, --jobs 1", reproduce("--jobs", "1")))
        rows.append(("reproduce --quick", "local pool, --jobs 2", reproduce("--jobs", "2")))
    for workers in (1, 2):
        t0 = time.perf_counter()
        ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1", logging_level="ERROR", log_to_driver=False)
        rows.append(("Ray start-up", f"{workers} worker(s)", (time.perf_counter() - t0, "")))
        rows.append(("verify, 200 subsets", f"Ray, {workers} worker(s)", verify("--cluster", "local", "--threads", "1")))
        if not a.no_reproduce:
            rows.append(("reproduce --quick", f"Ray, {workers} worker(s)", reproduce("--cluster", "local", "--jobs", "1")))
        ray.shutdown()
    print(f"{machine()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; Ray {ray.__version__}")
    print(f"load average before: {load[0]:.2f}, after: {os.getloadavg()[0]:.2f}")
    print("| command | where | wall s | stage compute s |\n|---|---|---|---|")
    for what, where, (s, stages) in rows:
        print(f"| {what} | {where} | {s:.2f} | {stages} |")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main_()
