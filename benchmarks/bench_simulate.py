"""System.simulate on a sampled-data loop: wall time of 10^4 runs by batch size, and accuracy.

The ARCH-COMP TORA loop (scenario 2, sigmoid network from ../shared/reference/arch-comp, 10
periods of 0.5 s, states recorded at the 0.05 s integration steps). For each batch size (state
components per solve_ivp system, `sdcp.system.simulate._BATCH`) the wall time of 10^4 runs; the largest
difference of the final states from (a) the run at the default batch and (b) 50 runs each solved
alone by solve_ivp at rtol 1e-13, atol 1e-14.

    python benchmarks/bench_simulate.py [--runs 10000]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).parent))
from _machine import machine  # noqa: E402

import sdcp.system.simulate as S  # noqa: E402

NET = Path(__file__).resolve().parents[2] / "shared" / "reference" / "arch-comp" / "TORA" / "TORA_sigmoid_controller.polar"
INIT = {"x1": [-0.77, -0.75], "x2": [-0.45, -0.43], "x3": [0.51, 0.54], "x4": [-0.3, -0.28]}


def tora() -> S.System:
    obj = {"format": "sdcp-system/1", "name": "tora",
           "variables": [{"name": f"x{i}", "domain": [-2, 2]} for i in range(1, 5)],
           "controller": {"network": str(NET), "inputs": ["x1", "x2", "x3", "x4"], "outputs": [{"name": "u", "scale": 11}]},
           "flow": {"odes": {"x1": "x2", "x2": "-x1 + 0.1*sin(x3)", "x3": "x4", "x4": "u"}, "period": 0.5, "step": 0.05, "order": 5},
           "property": {"kind": "reach", "box": {"x1": [-0.1, 0.2], "x2": [-0.9, -0.6]}, "at": 5.0}}
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "tora.json").write_text(json.dumps(obj))
        return S.System.load(Path(d) / "tora.json")


def alone(system: S.System, x: np.ndarray, steps: int) -> np.ndarray:
    for _ in range(steps):
        u = 11 * system.controller.forward_all(x[None])[0, 0]
        x = solve_ivp(lambda t, y: [y[1], -y[0] + 0.1 * np.sin(y[2]), y[3], u], (0, 0.5), x, method="DOP853",
                      rtol=1e-13, atol=1e-14).y[:, -1]
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=10_000)
    args = ap.parse_args()
    if not NET.exists():
        sys.exit(f"needs {NET}")
    system = tora()
    x0 = system.sample_initial(INIT, args.runs, seed=1)
    default = S._BATCH
    print(f"# {machine()}; {args.runs} TORA runs, 10 periods, substeps at the 0.05 s steps")
    ref = None
    rows = []
    for batch in (1024, default, 16384):
        S._BATCH = batch
        start = time.perf_counter()
        sim = system.simulate(x0, 10, substeps=True)
        rows.append((batch, time.perf_counter() - start, sim.states[:, -1]))
        if batch == default:
            ref = sim.states[:, -1]
    S._BATCH = default
    solo = np.array([alone(system, x0[i].copy(), 10) for i in range(0, args.runs, args.runs // 50)])
    print("| batch (components) | wall s | max diff to default batch | max diff to runs solved alone (50) |")
    print("|---|---|---|---|")
    for batch, wall, end in rows:
        print(f"| {batch} | {wall:.2f} | {np.abs(end - ref).max():.1e} | {np.abs(end[::args.runs // 50] - solo).max():.1e} |")


if __name__ == "__main__":
    main()
