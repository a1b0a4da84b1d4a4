"""Reachability-engine benchmark: speed, tightness against sampled trajectories, a soundness check.

Runs `sdcp-verify` (built binary, --bin) on Mountain Car problems derived from
examples/mountain_car.json with the Verisig controller (../shared/reference/verisig/sig16x16.yml,
skipped when absent), then samples closed-loop trajectories (numpy, float64, simulator step
order) with noise at the extremes (same sign every step, one sign switch, random signs) and
uniformly inside the bound, and reports per model/merge: time per subset, position width at the
last step, max width over the steps, the sampled spread and their ratio, and escapes (sampled
states outside the computed per-step boxes; must be 0).

usage: python benchmarks/bench_engine.py [--bin build/h4/sdcp-verify] [--samples 2000] [--seed 0]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT.parent / "shared" / "reference" / "verisig" / "sig16x16.yml"


def load_net(path: Path):
    y = yaml.safe_load(path.read_text())
    layers = []
    for l in sorted(y["weights"]):
        layers.append((np.array(y["weights"][l], float), np.array(y["offsets"][l], float), y["activations"][l].lower()))
    return layers


def net_eval(layers, x):  # x: (N, in)
    a = x
    for W, b, act in layers:
        z = a @ W.T + b
        a = {"sigmoid": lambda t: 1 / (1 + np.exp(-t)), "tanh": np.tanh, "relu": lambda t: np.maximum(t, 0), "linear": lambda t: t}[act](z)
    return a[:, 0]


def eta_of(bound, p, k):
    if bound["kind"] == "time":
        return np.full_like(p, bound["eta"][k])
    if bound["kind"] == "constant":
        return np.full_like(p, bound["eta"])
    edges, eta = np.asarray(bound["edges"]), np.asarray(bound["eta"])
    i = np.clip(np.searchsorted(edges, p, side="left") - 1, 0, len(eta) - 1)  # edges[i] < p <= edges[i+1]
    return eta[i]


def simulate(layers, bound, p0, steps, signs):
    """signs: (N, steps) in [-1, 1]: noise = sign * eta(p). Returns positions (N, steps+1)."""
    p, v = p0.copy(), np.zeros_like(p0)
    goal = np.zeros(p0.shape, bool)
    out = [p.copy()]
    for k in range(steps):
        y = p + signs[:, k] * eta_of(bound, p, k)
        u = np.clip(net_eval(layers, np.stack([y, v], 1)), -1, 1)
        vn = np.clip(v + 0.0015 * u - 0.0025 * np.cos(3 * p), -0.07, 0.07)
        pn = p + vn
        wall = pn <= -1.2
        pn = np.where(wall, -1.2, np.minimum(pn, 0.6))
        vn = np.where(wall, 0.0, vn)
        p, v = np.where(goal, p, pn), np.where(goal, v, vn)
        goal |= p >= 0.45
        out.append(p.copy())
    return np.stack(out, 1)


def noise_patterns(rng, n, steps):
    kinds = rng.integers(0, 4, n)
    s = np.empty((n, steps))
    for i, kind in enumerate(kinds):
        if kind == 0:
            s[i] = rng.choice([-1.0, 1.0])
        elif kind == 1:
            t = rng.integers(0, steps)
            a = rng.choice([-1.0, 1.0])
            s[i, :t], s[i, t:] = a, -a
        elif kind == 2:
            s[i] = rng.choice([-1.0, 1.0], steps)
        else:
            s[i] = rng.uniform(-1, 1, steps)
    return s


def run(binary, problem, threads):
    with tempfile.TemporaryDirectory() as d:
        pf, rf = Path(d) / "p.json", Path(d) / "r.json"
        pf.write_text(json.dumps(problem))
        t0 = time.perf_counter()
        subprocess.run([str(binary), str(pf), "-o", str(rf), "--threads", str(threads)], check=True)
        wall = time.perf_counter() - t0
        return json.loads(rf.read_text()), wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=str(ROOT / "build" / "h4" / "sdcp-verify"))
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--subsets", type=int, default=200, help="subsets for the full-set timing run")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--verisig-full", action="store_true", help="also run the verisig model on the full set (minutes)")
    args = ap.parse_args()
    if not CONTROLLER.exists():
        print(f"skipped: {CONTROLLER} not found")
        return 0
    layers = load_net(CONTROLLER)
    base = json.loads((ROOT / "examples" / "mountain_car.json").read_text())
    base["networks"]["controller"]["yaml"] = str(CONTROLLER)
    base["options"]["record_branches"] = False
    steps = base["steps"]
    region_bound = base["modes"]["run"]["update"][0]["bound"]
    bounds = {"region7": region_bound, "constant0.02": {"kind": "constant", "eta": 0.02}}
    rng = np.random.default_rng(args.seed)
    configs = [("tight", "max", 1), ("tight", "join", 1), ("tight", "opp", 1), ("verisig", "opp", 3), ("verisig", "greedy", 3)]
    print("bound model merge order | ms/subset | width@90 maxwidth | sampled@90 maxsampled | ratio@90 ratio_max | max_branches | escapes")
    for bname, bound in bounds.items():
        lo = -0.5
        p0 = rng.uniform(lo, lo + 1e-4, args.samples)
        traj = simulate(layers, bound, p0, steps, noise_patterns(rng, args.samples, steps))
        spread = traj.max(0) - traj.min(0)
        for model, merge, order in configs:
            prob = json.loads(json.dumps(base))
            prob["modes"]["run"]["update"][0]["bound"] = bound
            prob["initial"]["box"]["position"] = [lo, lo + 1e-4]
            prob["initial"]["split"] = {"position": 1}
            prob["options"].update(model=model, merge=merge, order=order)
            res, wall = run(args.bin, prob, 1)
            hull = np.array([s["hull"][0] if s["hull"] else [np.nan, np.nan] for s in res["steps"]])
            width = hull[:, 1] - hull[:, 0]
            esc = int(((traj < hull[None, :, 0]) | (traj > hull[None, :, 1])).any(1).sum())
            print(f"{bname} {model} {merge} {order} | {1000 * res['time_s']:.1f} | {width[-1]:.4f} {np.nanmax(width):.4f} | "
                  f"{spread[-1]:.4f} {spread.max():.4f} | {width[-1] / spread[-1]:.3f} {np.nanmax(width) / spread.max():.3f} | "
                  f"{res['max_branches']} | {esc} {res['status']}")
    # Full initial set [-0.51, -0.49] in `subsets` subsets (paper metric), region bound and constant 0.02.
    for model, merge in [("tight", "max"), ("tight", "join")]:
        prob = json.loads(json.dumps(base))
        prob["modes"]["run"]["update"][0]["bound"] = bounds["constant0.02"]
        prob["initial"]["split"] = {"position": args.subsets}
        prob["options"].update(model=model, merge=merge, order=1)
        res, wall = run(args.bin, prob, args.threads)
        hull = np.array([s["hull"][0] for s in res["steps"]])
        print(f"full {args.subsets} subsets constant 0.02 {model} {merge}: {res['time_s']:.2f} s on {res['threads']} threads, "
              f"max set size {np.max(hull[:, 1] - hull[:, 0]):.4f} (adversarial lower bound 0.085, DESIGN.md)")
    for model, merge, order in configs[:3] + (configs[3:4] if args.verisig_full else []):
        prob = json.loads(json.dumps(base))
        prob["initial"]["split"] = {"position": args.subsets}
        prob["options"].update(model=model, merge=merge, order=order)
        res, wall = run(args.bin, prob, args.threads)
        hull = np.array([s["hull"][0] for s in res["steps"]])
        print(f"full {args.subsets} subsets {model} {merge}: {res['time_s']:.2f} s on {res['threads']} threads "
              f"(wall {wall:.2f} s), max set size {np.max(hull[:, 1] - hull[:, 0]):.4f}, max_branches {res['max_branches']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
