"""Memory of `sdcp verify` per subset and step: the figure behind REACH_BYTES_PER_SUBSET_STEP
(sdcp/verify/commands.py), which refuses a --subsets that cannot fit before the engine starts.

Peak RSS growth of one process over: the engine run (its JSON text, the parsed result, the NumPy
hulls) and REACH.json's text as `sdcp verify` writes it (one line), divided by K x (T+1).
Usage: python benchmarks/bench_verify_memory.py [K]   (a fresh process per K: peak RSS only grows)
"""

from __future__ import annotations

import resource
import sys
from pathlib import Path

from sdcp.io import json_text
from sdcp.verify.problem import mountain_car_problem
from sdcp.verify.reach import reach

ROOT = Path(__file__).resolve().parents[1]
BOUNDS = {"kind": "region", "variable": "position", "edges": [-1.2, -0.5, 0.6], "eta": [0.01, 0.02], "alpha": 0.05}


def main(k: int, steps: int = 90) -> None:
    problem = mountain_car_problem(ROOT / "models" / "controller.yml", BOUNDS, (-0.51, -0.49), k, steps)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result = reach(problem, threads=1)
    text = json_text(result.to_json(), indent=None)  # as sdcp verify writes it
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    cells = k * (steps + 1)
    print(f"K={k} T={steps}: peak RSS growth {(peak - before) * 1024 / cells:.0f} bytes per subset-step, "
          f"REACH.json {len(text) / cells:.0f} bytes per subset-step, engine {result.time_s:.1f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2000)
