"""Where a step's wall time goes (issue 13): the network's share of the engine, measured by the clock.

Callgrind counts instructions; this counts time. A copy of the engine at --commit (default HEAD)
is built in build/bench-share-<commit> with time-stamp-counter probes (x86 `rdtsc`, read around
three calls and summed over the run; the probes are text edits of that copy, never of the tree):
- the whole subset (`SubsetEngine::run` in reach.cpp),
- the network (`propagate_order1`, network.cpp: the tight model's controller call),
- inside it, the layers' products (`affine_rows`) and the neurons' enclosures (the range `radius`
  and `activate_row`: linearise, the proven sigmoid at both ends, the row's scaling), which is the
  per-neuron scalar code that SIMD across subsets (batching) would put in lanes.
It runs sdcp-verify --threads 1 on bench_fast's problems (Mountain Car, tight, calibrated 7 regions,
90 steps, max and opp over 200 subsets of [-0.51, -0.49]; POLAR's problem, one subset, 10 runs a rep)
and prints each part's share of the subsets' time and, from the median time_s a subset, what the
engine would cost with the network free, and the ceiling of a perfect k-lane batching of the neuron
enclosures (their share divided by k, nothing else changed). Each probe costs a few tens of cycles
(~36 a step), so the inner shares are slightly high.

usage: python benchmarks/bench_step_share.py [--commit HEAD] [--reps 3] [--controller PATH]
Skips when the controller (../shared/reference/verisig/sig16x16.yml) is absent, or on a CPU
without `rdtsc` (not x86-64).
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402
from bench_fast import CALIBRATED_7, CONTROLLER, ROOT, build_old, problems  # noqa: E402

PROBE_HPP = r"""// Time-stamp-counter probes (benchmarks/bench_step_share.py; this copy only).
#pragma once
#include <cstdio>
#include <x86intrin.h>
namespace sdcp::probe {
enum Part { run, network, products, neurons, kParts };
inline unsigned long long cycles[kParts] = {};
struct Scope {
  Part p; unsigned long long t0 = __rdtsc();
  ~Scope() { cycles[p] += __rdtsc() - t0; }
};
struct Report {
  ~Report() { std::fprintf(stderr, "PROBE %llu %llu %llu %llu\n", cycles[0], cycles[1], cycles[2], cycles[3]); }
};
inline Report report;
}  // namespace sdcp::probe
"""

# (file, anchor, replacement): each anchor must occur exactly once.
EDITS = [
    ("cpp/src/reach.cpp", "    SubsetEngine(problem, out, cancel).run(initial);",
     "    { sdcp::probe::Scope s{sdcp::probe::run}; SubsetEngine(problem, out, cancel).run(initial); }"),
    ("cpp/src/network.cpp", "    if (auto out = propagate_order1(layers_, weights_, in, ctx)) return std::move(*out);",
     "    { std::optional<std::vector<TaylorModel>> out;"
     " { sdcp::probe::Scope s{sdcp::probe::network}; out = propagate_order1(layers_, weights_, in, ctx); }"
     " if (out) return std::move(*out); }"),
    ("cpp/src/network_order1.cpp", "    affine_rows(weights[l],", "    { sdcp::probe::Scope s{sdcp::probe::products}; affine_rows(weights[l],"),
    ("cpp/src/network_order1.cpp", "z.x().leftCols(z.dense), z.rho.data());", "z.x().leftCols(z.dense), z.rho.data()); }"),
    ("cpp/src/network_order1.cpp", "      double sum_a = 0.0, sum_nu = 0.0;",
     "      double sum_a = 0.0, sum_nu = 0.0; double d;\n      { sdcp::probe::Scope s{sdcp::probe::neurons};"),
    ("cpp/src/network_order1.cpp", "      const double d = activate_row(", "      d = activate_row("),
    ("cpp/src/network_order1.cpp", "sum_a, sum_nu, rem);\n      if (d > 0.0 && symbolize)", "sum_a, sum_nu, rem); }\n      if (d > 0.0 && symbolize)"),
]


def add_probes(src: Path) -> None:
    (src / "cpp/src/probe.hpp").write_text(PROBE_HPP)
    for name, anchor, new in EDITS:
        path = src / name
        text = path.read_text()
        if text.count(anchor) != 1:
            raise SystemExit(f"bench_step_share: {name} has {text.count(anchor)} copies of {anchor!r}: update EDITS")
        text = text.replace(anchor, new)
        if '#include "probe.hpp"' not in text:
            text = re.sub(r"^(#include [<\"])", '#include "probe.hpp"\n\\1', text, count=1, flags=re.M)
        path.write_text(text)


def probed_run(binary: Path, problem: dict) -> tuple[list[int], list[float]]:
    """The four cycle counts (run, network, products, neurons) and the subsets' time_s."""
    with tempfile.TemporaryDirectory() as d:
        pf, rf = Path(d) / "p.json", Path(d) / "r.json"
        pf.write_text(json.dumps(problem))
        done = subprocess.run([str(binary), str(pf), "-o", str(rf), "--threads", "1"], check=True,
                              capture_output=True, text=True)
        line = next(x for x in done.stderr.splitlines() if x.startswith("PROBE "))
        return [int(v) for v in line.split()[1:]], [s["time_s"] for s in json.loads(rf.read_text())["subsets"]]


def row(name: str, binary: Path, problem: dict, reps: int) -> None:
    shares: list[list[float]] = [[], [], []]
    times: list[float] = []
    for _ in range(reps):
        c, t = probed_run(binary, problem)
        for k in range(3):
            shares[k].append(c[k + 1] / c[0])
        times += t
    net, prod, neur = (statistics.median(s) for s in shares)
    ms = 1e3 * statistics.median(times)
    print(f"{name} | {ms:.2f} | {100 * net:.1f} % | {100 * prod:.1f} % | {100 * neur:.1f} % | "
          f"{ms * (1 - net):.2f} | {1 / (1 - neur / 2):.2f}x / {1 / (1 - 3 * neur / 4):.2f}x")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--commit", default="HEAD")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--controller", default=str(CONTROLLER), help="the Verisig sig16x16 YAML")
    args = ap.parse_args()
    if args.reps < 1:
        ap.error("--reps must be at least 1")
    controller = Path(args.controller).resolve()
    if not controller.exists():
        print(f"skipped: {controller} not found")
        return 0
    if platform.machine() not in ("x86_64", "AMD64"):
        print("skipped: the probes read x86's time-stamp counter")
        return 0
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "--verify", "--quiet", args.commit + "^{commit}"],
                         capture_output=True, text=True)
    if rev.returncode != 0:
        ap.error(f"--commit {args.commit!r} is not a commit of this repository")
    commit = rev.stdout.strip()
    binary = build_old(commit, "share", add_probes)
    print(f"machine: {machine()}; commit {commit}; sdcp-verify --threads 1, {args.reps} runs each")
    print("problem | median ms a subset | network | its products | its neuron enclosures | "
          "ms a subset with the network free | ceiling of batching the enclosures, 2 / 4 lanes")
    for name, problem, runs in problems(controller, CALIBRATED_7):
        row(name, binary, problem, runs * args.reps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
