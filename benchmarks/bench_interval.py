"""Tightness and speed of sdcp.interval.

Tightness: width of the enclosure of each elementary function at thin (point) arguments, in ulps of
the true value (mpmath at 200 bits, rounded to a double), over two stated distributions; median,
90th percentile and max.

Speed: runs the C++ program benchmarks/bench_interval.cpp (built by CMake with
-DSDCP_BUILD_BENCHMARKS=ON; this script builds it in build/bench when --binary is not given) and
reports interval operations per second against plain double arithmetic.

    python benchmarks/bench_interval.py [--binary build/bench/bench_interval] [--points 20000]
        [--seed 0] [--out benchmarks/results/interval.json] [--skip-speed] [--skip-tightness]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import mpmath
import numpy as np
from tqdm import tqdm

from sdcp import interval as iv
from sdcp.io import write_json

ROOT = Path(__file__).resolve().parents[1]

TRUE = {
    "exp": mpmath.exp,
    "log": mpmath.log,
    "sin": mpmath.sin,
    "cos": mpmath.cos,
    "tanh": mpmath.tanh,
    "sigmoid": lambda x: 1 / (1 + mpmath.exp(-x)),
}

# name -> (description, sampler(rng, n))
DISTRIBUTIONS = {
    "moderate": {
        "exp": ("U(-20, 20)", lambda r, n: r.uniform(-20, 20, n)),
        "log": ("log-uniform [1e-3, 1e3]", lambda r, n: 10.0 ** r.uniform(-3, 3, n)),
        "sin": ("U(-20, 20)", lambda r, n: r.uniform(-20, 20, n)),
        "cos": ("U(-20, 20)", lambda r, n: r.uniform(-20, 20, n)),
        "tanh": ("U(-20, 20)", lambda r, n: r.uniform(-20, 20, n)),
        "sigmoid": ("U(-20, 20)", lambda r, n: r.uniform(-20, 20, n)),
    },
    "wide": {
        "exp": ("U(-708, 709)", lambda r, n: r.uniform(-708, 709, n)),
        "log": ("log-uniform [1e-300, 1e300]", lambda r, n: 10.0 ** r.uniform(-300, 300, n)),
        "sin": ("U(-1e5, 1e5)", lambda r, n: r.uniform(-1e5, 1e5, n)),
        "cos": ("U(-1e5, 1e5)", lambda r, n: r.uniform(-1e5, 1e5, n)),
        "tanh": ("+-10^U(-300, 1.5)", lambda r, n: np.where(r.random(n) < 0.5, -1, 1) * 10.0 ** r.uniform(-300, 1.5, n)),
        "sigmoid": ("U(-700, 40)", lambda r, n: r.uniform(-700, 40, n)),
    },
}


def tightness(points: int, seed: int) -> list[dict]:
    rows = []
    with mpmath.workprec(200):
        for dist, table in DISTRIBUTIONS.items():
            for fn, (desc, sample) in table.items():
                rng = np.random.default_rng(seed)
                xs = sample(rng, points)
                lo, hi = iv.apply(fn, xs, xs)
                widths = np.empty(points)
                for i, (x, a, b) in enumerate(tqdm(zip(xs.tolist(), lo.tolist(), hi.tolist()), total=points,
                                                   desc=f"{fn} {dist}", leave=False)):
                    t = TRUE[fn](mpmath.mpf(x))
                    if not mpmath.mpf(a) <= t <= mpmath.mpf(b):
                        raise AssertionError(f"{fn}({x!r}) = [{a!r}, {b!r}] misses the true value")
                    widths[i] = (b - a) / math.ulp(float(t))
                rows.append({
                    "function": fn, "distribution": dist, "arguments": desc, "points": points,
                    "median_ulps": float(np.median(widths)), "p90_ulps": float(np.percentile(widths, 90)),
                    "max_ulps": float(np.max(widths)),
                })
    return rows


def build_binary() -> Path:
    build = ROOT / "build" / "bench"
    cfg = ["cmake", "-S", str(ROOT), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
           "-DSDCP_BUILD_BENCHMARKS=ON", "-DSDCP_BUILD_PYTHON=OFF"]
    subprocess.run(cfg, check=True, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", str(build), "--target", "bench_interval"], check=True, stdout=subprocess.DEVNULL)
    return build / "bench_interval"


def speed(binary: Path, n: int, reps: int) -> list[dict]:
    out = subprocess.run([str(binary), "--n", str(n), "--reps", str(reps)], check=True, capture_output=True, text=True)
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def machine() -> str:
    try:
        model = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor() or "unknown CPU"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{model}, {os.cpu_count()} cores, load {load:.1f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--binary", type=Path, help="bench_interval executable (default: build it in build/bench)")
    p.add_argument("--points", type=int, default=20000, help="points per function and distribution")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n", type=int, default=1 << 14, help="inputs per operation in the speed benchmark")
    p.add_argument("--reps", type=int, default=20, help="passes over the inputs per timing")
    p.add_argument("--out", type=Path, help="write the results here as JSON")
    p.add_argument("--skip-speed", action="store_true")
    p.add_argument("--skip-tightness", action="store_true")
    a = p.parse_args(argv)
    if a.points <= 0 or a.n <= 0 or a.reps <= 0:
        p.error("--points, --n and --reps must be positive")

    result: dict = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "command": " ".join(["python", "benchmarks/bench_interval.py"] + (argv if argv is not None else sys.argv[1:]))}
    if not a.skip_tightness:
        result["tightness"] = tightness(a.points, a.seed)
        print("| function | arguments | median ulps | p90 | max |\n|---|---|---|---|---|")
        for r in result["tightness"]:
            print(f"| {r['function']} | {r['arguments']} | {r['median_ulps']:g} | {r['p90_ulps']:g} | {r['max_ulps']:g} |")
    if not a.skip_speed:
        binary = a.binary if a.binary is not None else build_binary()
        if not binary.exists():
            p.error(f"--binary {binary} does not exist")
        result["speed"] = speed(binary, a.n, a.reps)
        print("\n| operation | interval Mops/s | double Mops/s | slowdown (double / interval) |\n|---|---|---|---|")
        for r in result["speed"]:
            print(f"| {r['op']} | {r['interval_mops']:.3g} | {r['double_mops']:.4g} | {r['ratio']:.0f}x |")
    print(f"\nmachine: {result['machine']}; date: {result['date']}")
    if a.out is not None:
        write_json(a.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
