"""Benchmark the adversarial lower bound: wall time and max set size, against random noise alone.

Usage: python benchmarks/bench_lower_bound.py [--controller CTRL.yml] [--bounds BOUNDS.json | --eta 0.02]
       [--initial -0.51 -0.49] [--subsets 200] [--steps 90] [--budget 100] [--random 10000] [--seed 0]
Default: the Verisig controller from ../shared/reference (the paper's case), constant bound 0.02.
Prints one markdown line per figure for benchmarks/BENCHMARKS.md (machine, command, figure, date).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from sdcp.mountain_car import dynamics, load_controller
from sdcp.verify.adversarial.noise import eta_numpy
from sdcp.verify.lower_bound import VARIABLES, load_bound, lower_bound

VERISIG = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "verisig" / "sig16x16.yml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default=str(VERISIG))
    ap.add_argument("--bounds", help="BOUNDS.json (default: a constant time bound --eta)")
    ap.add_argument("--eta", type=float, default=0.02)
    ap.add_argument("--initial", type=float, nargs=2, default=(-0.51, -0.49))
    ap.add_argument("--subsets", type=int, default=200)
    ap.add_argument("--steps", type=int, default=90)
    ap.add_argument("--budget", type=int, default=100)
    ap.add_argument("--random", type=int, default=10000, help="random-noise trajectories for comparison (0 = skip)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--semantics", default="simulator")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if not Path(args.controller).exists():
        print(f"controller {args.controller} absent; pass --controller", file=sys.stderr)
        return 2
    bounds = args.bounds or {"kind": "time", "eta": [args.eta] * (args.steps + 1), "alpha": 0.05}
    ctrl = load_controller(args.controller)
    t0 = time.perf_counter()
    lb = lower_bound(ctrl, bounds, initial=tuple(args.initial), subsets=args.subsets, steps=args.steps, seed=args.seed,
                     semantics=args.semantics, budget=args.budget, threads=args.threads)
    wall = time.perf_counter() - t0
    machine = f"{platform.node()} ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})"
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python benchmarks/bench_lower_bound.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    what = args.bounds or f"constant eta {args.eta}"
    print(f"| lower bound, {what}, K={args.subsets}, T={args.steps}, budget {args.budget} | max set size "
          f"{lb.max_set_size:.5f} at step {lb.argmax_step} (patterns {lb.stages['patterns']:.5f}, after gradient "
          f"{lb.stages['gradient']:.5f}); replayed_ok {lb.replayed_ok}; {wall:.1f} s | {machine} | `{cmd}` | {date} |")
    if args.random:
        bound = load_bound(bounds, args.steps)
        rng = np.random.default_rng(args.seed)
        for name, scale in (("random extremes", rng.choice([-1.0, 1.0], (args.random, args.steps))),
                            ("random uniform", rng.uniform(-1.0, 1.0, (args.random, args.steps)))):
            p = rng.uniform(args.initial[0], args.initial[1], args.random)
            v = np.zeros_like(p)
            size = p.max() - p.min()
            for k in range(args.steps):
                e = eta_numpy(bound, np.stack([p, v], axis=-1), k, VARIABLES)
                p, v = dynamics.step(p, v, ctrl(p + scale[:, k] * e, v), args.semantics)
                size = max(size, p.max() - p.min())
            print(f"| {name} noise, {args.random} trajectories, same problem | max set size {size:.5f} | {machine} | "
                  f"`{cmd}` | {date} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
