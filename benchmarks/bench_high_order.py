"""High order in the tight model: the per-step symbols linear (LinearSymbols) against all at full order.

POLAR's Mountain Car setting (examples/mc_polar.json's problem: the Verisig controller sig16x16, no
noise, position [-0.53, -0.5] x {0}, one set, 150 steps; issue 34's high-order row): engine CPU time
(one thread, best of --reps) and the final position width, per order, with "linear_step_symbols"
true (the default) and false (every symbol at full order; only up to --full-up-to, it grows fast).

usage: python benchmarks/bench_high_order.py [--orders 1 2 3 4 5] [--full-up-to 2] [--reps 3]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _machine import machine
from sdcp import _core

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT.parent / "shared" / "reference" / "verisig" / "sig16x16.yml"


def problem(order: int, linear: bool, steps: int) -> str:
    p = json.loads((ROOT / "examples" / "mc_polar.json").read_text())
    p["initial"]["box"]["position"] = [-0.53, -0.5]
    p["steps"] = steps
    p["networks"]["controller"]["yaml"] = str(CONTROLLER)
    p["options"].update(order=order, linear_step_symbols=linear, threads=1)
    return json.dumps(p)


def run(text: str, reps: int) -> tuple[float, float]:
    best, width = float("inf"), float("nan")
    for _ in range(reps):
        t0 = time.process_time()
        res = json.loads(_core.verify(text, str(ROOT), 1))
        best = min(best, time.process_time() - t0)
        hull = res["steps"][-1]["hull"]
        width = hull[0][1] - hull[0][0] if hull else float("nan")
    return best, width


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orders", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--full-up-to", type=int, default=2, help="run linear_step_symbols=false up to this order")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    if not CONTROLLER.exists():
        raise SystemExit(f"bench_high_order: needs {CONTROLLER} (../shared/reference)")
    print(machine())
    print("| order | linear step symbols: CPU s | final width | all at full order: CPU s | final width |\n|---|---|---|---|---|")
    for order in args.orders:
        t, w = run(problem(order, True, args.steps), args.reps)
        full = run(problem(order, False, args.steps), 1) if order <= args.full_up_to else None
        cells = f"{full[0]:.3f} | {full[1]:.4f}" if full else "- | -"
        print(f"| {order} | {t:.3f} | {w:.4f} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
