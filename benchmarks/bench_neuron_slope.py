"""Neuron slope (issue 14): the pendulum loop under one bound everywhere, min-range against secant.

For each controller (the shipped one, gain ~16 / rad, and u = 2 tanh(-4 y - theta_dot)) and each
eta: the tight model at order 1 from theta, theta_dot in [-0.05, 0.05] (one subset, 60 steps,
models/pendulum.system.json with its torque clip), the theta hull at the last step or the step the
set was lost, and the largest |theta| of 20,000 sampled runs under sign noise (seeded).

usage: python benchmarks/bench_neuron_slope.py [--steps 60] [--eta 0.02 0.03 0.04 0.05]
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from _machine import machine
from sdcp import _core
from sdcp.world import shipped
from sdcp.system import System

LINEAR = """activations:\n  1: Tanh\n  2: Linear\noffsets:\n  1: [0.0]\n  2: [0.0]\nweights:\n  1: [[-4.0, -1.0]]\n  2: [[2.0]]\n"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--eta", type=float, nargs="+", default=[0.02, 0.03, 0.04, 0.05])
    args = ap.parse_args()
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        linear = Path(tmp) / "linear.yml"
        linear.write_text(LINEAR)
        print("| controller | eta | min-range | secant | sampled max abs theta |\n|---|---|---|---|---|")
        for name, ctrl in (("shipped", None), ("2 tanh(-4 y - theta_dot)", str(linear))):
            system = System.load(shipped.system_path("pendulum"), controller=ctrl)
            for eta in args.eta:
                bound = {"kind": "region", "variable": "theta", "edges": [-3.2, 3.2], "eta": [eta], "alpha": 0.05}
                box = {"theta": [-0.05, 0.05], "theta_dot": [-0.05, 0.05]}
                cells = []
                for slope in ("min-range", "secant"):
                    p = system.problem(bound, box, 1, args.steps, options={"order": 1, "neuron_slope": slope, "record_branches": False}, check=False)
                    hull = _core.verify_arrays(json.dumps(p), threads=1)["hull"][:, 0]
                    lost = ~np.isfinite(hull).all(axis=1)
                    cells.append(f"lost at step {int(np.argmax(lost))}" if lost.any() else f"+-{np.abs(hull[-1]).max():.4f}")
                rng = np.random.default_rng(0)
                x0 = rng.uniform(-0.05, 0.05, (20000, 2))
                sim = system.simulate(x0, args.steps, bounds=bound, scale=rng.choice([-1.0, 1.0], (20000, args.steps + 1, 1)))
                print(f"| {name} | {eta} | {cells[0]} | {cells[1]} | {np.abs(sim.states[:, :, 0]).max():.3f} |", flush=True)


if __name__ == "__main__":
    main()
