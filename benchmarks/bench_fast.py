"""Engine speed (issue 13): fast elementary enclosures and the engine before/after, in one run.

1. Elementary functions: ns per enclosure of the fast exp, tanh, sigmoid, sin, cos
   (elementary_fast.cpp) and of the reference interval-series versions (sdcp::reference), through
   sdcp._core.interval_apply over the same 200,000 thin intervals (the kind the engine asks for: one
   endpoint of a neuron's range, the expansion point of cos(3 p)), and for sin and cos also over
   intervals 0.05 wide (the Lagrange remainder's range), best of 5 (the binding's loop, a few ns,
   is in both).
2. The engine (sdcp-verify, --threads 1): the median of the per-subset times (result `time_s` of
   each subset) over [-0.51, -0.49] in 200 subsets, Mountain Car (examples/mountain_car.json,
   simulator order, tight model) with calibrated 7-region bounds, 90 steps, merge max and opp;
   and POLAR's Mountain Car (examples/mc_polar.json, one subset, repeated); and the verisig model
   with opp on the 7-region example as it ships (examples/mountain_car.json: order 3, the
   illustrative bounds), its first --verisig-subsets of the 200 subsets (the heaviest: ~190 branches
   each), with the time 200 subsets would take on 2 threads at that median (an upper estimate:
   later subsets keep fewer branches). The old engine is a
   build of commit --old-commit (default: the commit before issue 13) in build/bench-old-<commit>,
   made on first use; old and new runs alternate so both see the same machine load. The reach
   sets of old and new are compared (max difference of the per-step hulls). The last column is the
   median wall time of one whole sdcp-verify run (parse, the engine, the result JSON written).

usage: python benchmarks/bench_fast.py [--new-bin build/dev/sdcp-verify] [--old-commit 7519fdf]
       [--reps 3] [--bounds BOUNDS.json] [--controller ../shared/reference/verisig/sig16x16.yml]
       [--verisig-subsets 4]
Skips the engine part when ../shared/reference/verisig/sig16x16.yml is absent.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from sdcp import _core

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT.parent / "shared" / "reference" / "verisig" / "sig16x16.yml"
# Calibrated bounds: sdcp collect --n 4000 --controller ../shared/reference/verisig/sig16x16.yml
# --seed 0, then sdcp calibrate --seed 0 --method state --regions 7 (dp + etdl; BENCHMARKS.md,
# "Real bounds"; coverage on the test split 0.9505).
CALIBRATED_7 = {
    "kind": "region", "variable": "position", "alpha": 0.05,
    "edges": [-1.2, -0.97, -0.8200000000000001, -0.68, -0.5800000000000001, -0.52, -0.45000000000000007, 0.6],
    "eta": [0.023523712373629158, 0.011305368987173159, 0.013237847329001462, 0.008674972242698975,
            0.00660820567292042, 0.007556075114248828, 0.022653862140817604],
}


def bench_elementary(n: int = 200_000) -> None:
    rng = np.random.default_rng(0)
    # (function, row label, lower ends, width): thin unless a width is given
    rows = [("exp", "", rng.uniform(-20, 20, n), 0.0), ("tanh", "", rng.uniform(-4, 4, n), 0.0),
            ("sigmoid", "", rng.uniform(-8, 8, n), 0.0), ("sin", "", rng.uniform(-4, 4, n), 0.0),
            ("cos", "", rng.uniform(-3.6, 1.8, n), 0.0), ("sin", ", width 0.05", rng.uniform(-4, 4, n), 0.05),
            ("cos", ", width 0.05", rng.uniform(-3.6, 1.8, n), 0.05)]

    def ns(name: str, lo: np.ndarray, hi: np.ndarray) -> float:
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            _core.interval_apply(name, lo, hi)
            best = min(best, time.perf_counter() - t0)
        return 1e9 * best / len(lo)

    print(f"elementary, ns per enclosure incl. the binding's loop (best of 5, {n} intervals)")
    print("function | arguments | fast | reference | ratio")
    for fn, label, lo, width in rows:
        hi = lo + width
        fast, ref = ns(fn, lo, hi), ns(f"reference_{fn}", lo, hi)
        print(f"{fn}{label} | [{lo.min():.1f}, {hi.max():.1f}] | {fast:.1f} | {ref:.1f} | {ref / fast:.1f}x")


def build_old(commit: str, kind: str = "old", edit: Callable[[Path], None] | None = None) -> Path:
    """sdcp-verify of `commit` in build/bench-<kind>-<commit> (made once), its sources changed by
    `edit` (given the source folder) before the build."""
    out = ROOT / "build" / f"bench-{kind}-{commit}"
    binary = out / "build" / "sdcp-verify"
    if binary.exists():
        return binary
    src = out / "src"
    src.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    if edit:
        edit(src)
    subprocess.run(["cmake", "-S", str(src), "-B", str(out / "build"), "-DCMAKE_BUILD_TYPE=Release",
                    "-DSDCP_BUILD_PYTHON=OFF", f"-DPython_EXECUTABLE={sys.executable}"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(out / "build"), "--target", "sdcp-verify", "-j2"], check=True, capture_output=True)
    return binary


def problems(controller: Path, bound: dict) -> list[tuple[str, dict, int]]:
    """The timed rows (name, problem, runs per rep): Mountain Car tight, max and opp, 200 subsets;
    POLAR's problem, one subset."""
    rows = []
    for merge in ("max", "opp"):
        mc = json.loads((ROOT / "examples" / "mountain_car.json").read_text())
        mc["networks"]["controller"]["yaml"] = str(controller)
        mc["modes"]["run"]["update"][0]["bound"] = bound
        mc["options"].update(model="tight", order=1, merge=merge, record_branches=False, threads=1)
        rows.append((f"Mountain Car, calibrated 7 regions, tight, {merge}, 200 subsets", mc, 1))
    polar = json.loads((ROOT / "examples" / "mc_polar.json").read_text())
    polar["networks"]["controller"]["yaml"] = str(controller)
    rows.append(("POLAR Mountain Car (examples/mc_polar.json), 1 subset", polar, 10))
    return rows


def run(binary: Path, problem: dict) -> tuple[dict, float]:
    """The result, and the wall time of the whole run (parse, engine, result JSON written)."""
    with tempfile.TemporaryDirectory() as d:
        pf, rf = Path(d) / "p.json", Path(d) / "r.json"
        pf.write_text(json.dumps(problem))
        t0 = time.perf_counter()
        subprocess.run([str(binary), str(pf), "-o", str(rf), "--threads", "1"], check=True)
        wall = time.perf_counter() - t0
        return json.loads(rf.read_text()), wall


def hulls(result: dict) -> np.ndarray:
    return np.array([s["hull"] for s in result["steps"]], dtype=float)


def compare(name: str, old_bin: Path, new_bin: Path, problem: dict, reps: int) -> float:
    """Prints the row; returns the new median, in ms."""
    times = {"old": [], "new": []}
    walls = {"old": [], "new": []}
    results = {}
    for _ in range(reps):  # alternate, so both see the same load
        for which, binary in (("old", old_bin), ("new", new_bin)):
            res, wall = run(binary, problem)
            times[which] += [s["time_s"] for s in res["subsets"]]
            walls[which].append(wall)
            results[which] = res
    med = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    run_s = {k: statistics.median(v) for k, v in walls.items()}
    width = {k: float(np.max(h[:, 0, 1] - h[:, 0, 0])) for k, h in ((k, hulls(r)) for k, r in results.items())}
    diff = float(np.max(np.abs(hulls(results["old"]) - hulls(results["new"]))))
    print(f"{name} | {med['old']:.2f} | {med['new']:.2f} | {med['old'] / med['new']:.2f}x | "
          f"{len(times['new'])} | {width['old']:.6f} {width['new']:.6f} | {diff:.1e} | {results['new']['verdict']} | "
          f"{run_s['old']:.3f} {run_s['new']:.3f}")
    return med["new"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--new-bin", default=str(ROOT / "build" / "dev" / "sdcp-verify"))
    ap.add_argument("--old-commit", default="7519fdf")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--bounds", help="a BOUNDS.json (kind region) instead of the calibrated 7 regions above")
    ap.add_argument("--controller", default=str(CONTROLLER), help="the Verisig sig16x16 YAML")
    ap.add_argument("--verisig-subsets", type=int, default=4, help="subsets timed in the verisig/opp row (0: no row)")
    args = ap.parse_args()
    if args.reps < 1:
        ap.error("--reps must be at least 1")
    bench_elementary()
    controller = Path(args.controller).resolve()
    if not controller.exists():
        print(f"engine part skipped: {controller} not found")
        return 0
    old_bin, new_bin = build_old(args.old_commit), Path(args.new_bin)
    bound = CALIBRATED_7
    if args.bounds:
        b = json.loads(Path(args.bounds).read_text())
        bound = {k: b[k] for k in ("kind", "variable", "edges", "eta", "alpha")}
    print(f"\nengine, median ms per subset, 1 thread, {args.reps} alternating runs each (old = {args.old_commit})")
    print("problem | old | new | speed-up | subsets timed | max set size old new | max hull diff | verdict | whole run s old new")
    for name, problem, runs in problems(controller, bound):
        compare(name, old_bin, new_bin, problem, runs * args.reps)
    if args.verisig_subsets > 0:
        vo = json.loads((ROOT / "examples" / "mountain_car.json").read_text())
        vo["networks"]["controller"]["yaml"] = str(controller)
        vo["options"].update(model="verisig", order=3, merge="opp", record_branches=False, threads=1)
        k = args.verisig_subsets
        vo["initial"]["box"]["position"] = [-0.51, -0.51 + k * 1e-4]
        vo["initial"]["split"]["position"] = k
        med = compare(f"Mountain Car, 7-region example, verisig order 3, opp, first {k} of 200 subsets",
                      old_bin, new_bin, vo, args.reps)
        print(f"  -> 200 subsets on 2 threads at that median: {200 * med / 2e3:.0f} s (target 30 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
