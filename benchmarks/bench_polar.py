"""Against POLAR (issue 34): high order on its Mountain Car setting and one continuous-time example.

1. Mountain Car, discrete (POLAR_Tool examples/Mountain_Car, run.sh `./mountain_car 0.015 150 3 4 1
   sig16x16`: Bernstein order 3, TM order 4, symbolic remainder on; position [-0.53, -0.5] x {0},
   150 steps; p' = p + v, v' = v + 0.0015 u - 0.0025 cos(3 p), both from the old state, u = the
   network, output offset 0 scale 1). POLAR's network file nn_sig16x16 is checked to be the same
   weights as ../shared/reference/verisig/sig16x16.yml. sdcp: examples/mc_polar.json's problem with
   that box and step count, tight model, orders --orders, one set and --subsets subsets.
2. ReachNN benchmark 1 with the sigmoid network, continuous time (POLAR_Tool examples/benchmark1,
   run.sh `./reachnn_benchmark_1 0.05 35 3 3 1 sigmoid`: x0' = x1, x1' = u x1^2 - x0, u held for
   the period 0.2, integration step 0.1, TM order 3, u = 8 (N(x) - 0.5); [0.8, 0.9] x [0.5, 0.6],
   35 periods). sdcp: the same as an update list [assign u, flow {odes, duration 0.2, step 0.1,
   order}], the network converted from POLAR's text format to inline layers (here, in memory).
   POLAR's mountain_car_continuous.cpp is not used: its ODE is the discrete map written as a
   derivative (x0' = x0 + x1, ...) with no run.sh line, not a model of the car.

Widths: the final position (x0) and velocity (x1) interval. For (1) the set at step 150; for (2)
the flowpipe over the last period [6.8, 7] (POLAR's two integration segments of it joined, sdcp's
steps[35].flowpipe). POLAR's boxes are read from the MATLAB octagon plot it writes (outputs/*.m,
7 significant digits; entry 0 = step 0, entries 2k-1 and 2k = step k for the discrete map; one
entry per integration step in continuous time); a point counts as outside a POLAR box only when
it is beyond the printed bound by more than the print's rounding (5e-7 relative).

Escapes: a simulation at --digits decimal digits (mpmath; the network in mpmath from the exact
decimal weights) from the initial set's corners and --sims random points (--seed) - for (1) every
step; for (2) every 0.01 time units (a Taylor series of order 16 per 0.01, error < 1e-30): a state
outside a tool's box at a step (flowpipe segment, sample) is one escape; the column counts
(trajectory, time) pairs and gives the largest distance outside.

CPU s: user + system of the whole process (getrusage of the child: parsing, the run, writing its
output; POLAR's plot file included), sdcp best of --reps, POLAR once. POLAR's benchmark1 runs its
network with 12 threads (set_num_threads(12) in the example), its Mountain Car with -1 (all cores);
sdcp with --threads 1.

usage: python benchmarks/bench_polar.py [--polar /tmp/polar] [--bin build/ci/sdcp-verify]
       [--orders 1 2 3 4 5] [--subsets 30] [--sims 50] [--seed 0] [--digits 50] [--reps 3]
--polar is the POLAR_Tool root with POLAR/ and the two examples built (see DESIGN.md section 8;
benchmark1's Makefile names g++-8: `make CXX=g++ reachnn_benchmark_1`). Without it only sdcp
runs (part 1; part 2 needs POLAR's network file) and the escapes are checked for sdcp alone.
"""
from __future__ import annotations

import argparse
import json
import random
import re
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import mpmath
import yaml

from _machine import machine

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = ROOT.parent / "shared" / "reference" / "verisig" / "sig16x16.yml"
PRINT_TOL = 5e-7  # POLAR's plot file: %e with 6 decimals


# ---------------------------------------------------------------- running and timing

def cpu_run(cmd: list[str], cwd: Path, allowed: tuple = (0,)) -> float:
    """CPU seconds (user + system) of the child process `cmd` run in `cwd`; exit status in `allowed`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in allowed:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout.decode(errors='replace')[-2000:]}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def sdcp_run(binary: str, problem: dict, tmp: Path, reps: int) -> tuple[float, dict]:
    path, out = tmp / "problem.json", tmp / "result.json"
    path.write_text(json.dumps(problem))
    # exit status 3: a subset stopped (e.g. flow_not_validated); the result file says which
    best = min(cpu_run([binary, str(path), "-o", str(out), "--threads", "1"], tmp, (0, 3)) for _ in range(reps))
    return best, json.loads(out.read_text())


def polar_boxes(mfile: Path) -> list[list[tuple[float, float]]]:
    """[[x-range, y-range]] of each octagon in POLAR's MATLAB plot file, in order."""
    boxes = []
    for xs, ys in re.findall(r"plot\( \[([^\]]*)\] , \[([^\]]*)\]", mfile.read_text()):
        x = [float(a) for a in xs.split(",")]
        y = [float(a) for a in ys.split(",")]
        boxes.append([(min(x), max(x)), (min(y), max(y))])
    return boxes


def polar_run(example: Path, binary: str, args: list[str], files: list[str], tmp: Path) -> tuple[float, Path]:
    """Run a POLAR example binary in a fresh folder holding its network file(s); CPU s and the .m file."""
    work = tmp / ("polar_" + binary)
    work.mkdir()
    for f in files:
        shutil.copy(example / f, work / f)
    cpu = cpu_run([str(example / binary), *args], work)
    (mfile,) = (work / "outputs").glob("*.m")
    return cpu, mfile


# ---------------------------------------------------------------- networks

def polar_network(path: Path) -> tuple[list[dict], float, float]:
    """POLAR's text network format -> sdcp inline layers (weights out x in), offset, scale.

    Format (POLAR/NeuralNetwork.cpp): inputs, outputs, hidden-layer count, each hidden size, one
    activation per layer, then per layer per neuron its weights and its bias, then the output
    offset and scale (u = (y - offset) * scale)."""
    lines = [ln.strip() for ln in path.read_text().split("\n") if ln.strip()]
    it = iter(lines)
    n_in, n_out, n_hidden = int(next(it)), int(next(it)), int(next(it))
    sizes = [n_in] + [int(next(it)) for _ in range(n_hidden)] + [n_out]
    acts = {"sigmoid": "sigmoid", "tanh": "tanh", "ReLU": "relu", "relu": "relu", "Affine": "linear"}
    act = [acts[next(it)] for _ in range(n_hidden + 1)]
    layers = []
    for li in range(n_hidden + 1):
        w, b = [], []
        for _ in range(sizes[li + 1]):
            w.append([next(it) for _ in range(sizes[li])])
            b.append(next(it))
        layers.append({"weights": w, "biases": b, "activation": act[li]})
    offset, scale = float(next(it)), float(next(it))
    return layers, offset, scale


def yaml_layers(path: Path) -> list[dict]:
    """A Verisig YAML as layers of decimal strings (the exact text of the file's numbers)."""
    d = yaml.load(path.read_text(), Loader=yaml.BaseLoader)  # BaseLoader: every scalar a string
    names = {"Sigmoid": "sigmoid", "Tanh": "tanh", "Relu": "relu", "Linear": "linear"}
    return [{"weights": d["weights"][k], "biases": d["offsets"][k], "activation": names[d["activations"][k]]}
            for k in sorted(d["weights"], key=int)]


def inline(layers: list[dict]) -> list[dict]:
    return [{"weights": [[float(v) for v in row] for row in L["weights"]],
             "biases": [float(v) for v in L["biases"]], "activation": L["activation"]} for L in layers]


def mp_net(layers: list[dict]):
    """The network in mpmath at the working precision, from the decimal strings."""
    mats = [([[mpmath.mpf(v) for v in row] for row in L["weights"]], [mpmath.mpf(v) for v in L["biases"]],
             L["activation"]) for L in layers]
    f = {"sigmoid": lambda z: 1 / (1 + mpmath.exp(-z)), "tanh": mpmath.tanh,
         "relu": lambda z: z if z > 0 else mpmath.mpf(0), "linear": lambda z: z}

    def net(x: list) -> mpmath.mpf:
        a = x
        for w, b, act in mats:
            a = [f[act](mpmath.fsum(wi * ai for wi, ai in zip(row, a)) + bi) for row, bi in zip(w, b)]
        return a[0]
    return net


# ---------------------------------------------------------------- simulations and escapes

def starts(box: list[tuple[float, float]], n: int, rng: random.Random) -> list[list[mpmath.mpf]]:
    """The corners of the box (degenerate sides once) and n uniform points, as exact decimals."""
    corners = [[]]
    for lo, hi in box:
        corners = [c + [v] for c in corners for v in sorted({lo, hi})]
    pts = [[mpmath.mpf(repr(v)) for v in c] for c in corners]
    for _ in range(n):
        pts.append([mpmath.mpf(repr(rng.uniform(lo, hi))) if hi > lo else mpmath.mpf(repr(lo)) for lo, hi in box])
    return pts


def outside(x: list, box, tol: float) -> float:
    """How far (max over coordinates) x is outside box by more than tol * |bound|; 0 if inside."""
    d = 0.0
    for xi, (lo, hi) in zip(x, box):
        xi = float(xi)
        d = max(d, (lo - abs(lo) * tol) - xi, xi - (hi + abs(hi) * tol))
    return max(d, 0.0)


class Escapes:
    def __init__(self) -> None:
        self.pairs, self.worst, self.first = 0, 0.0, None

    def check(self, x, boxes, tol: float, where) -> None:
        d = min(outside(x, b, tol) for b in boxes)  # in any of the boxes that cover this time
        if d > 0:
            self.pairs += 1
            self.worst = max(self.worst, d)
            self.first = where if self.first is None else min(self.first, where)

    def __str__(self) -> str:
        return "0" if self.pairs == 0 else f"{self.pairs} (max {self.worst:.1e}, from {self.first})"


def mc_simulate(net, p0s: list, steps: int) -> list[list[tuple]]:
    """POLAR's Mountain Car map from each start: [[(p, v) at k = 0..steps]]."""
    c15, c25 = mpmath.mpf("0.0015"), mpmath.mpf("0.0025")
    out = []
    for p, v in p0s:
        traj = [(p, v)]
        for _ in range(steps):
            u = net([p, v])
            p, v = p + v, v + c15 * u - c25 * mpmath.cos(3 * p)
            traj.append((p, v))
        out.append(traj)
    return out


def b1_simulate(net, x0s: list, periods: int, offset: float, scale: float, sub: int = 20, order: int = 16):
    """Benchmark 1 from each start: [[(x0, x1) at t = j * 0.2 / sub, j = 0..periods * sub]]."""
    h = mpmath.mpf("0.2") / sub
    off, sc = mpmath.mpf(repr(offset)), mpmath.mpf(repr(scale))
    out = []
    for a0, b0 in x0s:
        a, b, traj = a0, b0, [(a0, b0)]
        for _ in range(periods):
            u = (net([a, b]) - off) * sc
            for _ in range(sub):  # Taylor series of x0' = x1, x1' = u x1^2 - x0 about the current point
                A, B = [a], [b]
                for k in range(order):
                    bb = mpmath.fsum(B[i] * B[k - i] for i in range(k + 1))
                    A.append(B[k] / (k + 1))
                    B.append((u * bb - A[k]) / (k + 1))
                a = mpmath.fsum(c * h ** i for i, c in enumerate(A))
                b = mpmath.fsum(c * h ** i for i, c in enumerate(B))
                traj.append((a, b))
        out.append(traj)
    return out


def spread(setting: str, points: list) -> tuple:
    """A row with the simulated points' spread: an inner bound, no sound box can be narrower."""
    w = [float(max(x[i] for x in points) - min(x[i] for x in points)) for i in range(2)]
    return (setting, "simulations (inner bound)", "-", float("nan"), w[0], w[1], "-")


# ---------------------------------------------------------------- the two settings

def mountain_car(args, tmp: Path, rows: list) -> None:
    box = [(-0.53, -0.5), (0.0, 0.0)]
    steps = 150
    ylayers = yaml_layers(Path(args.controller))
    if args.polar:
        example = Path(args.polar) / "examples" / "Mountain_Car"
        players, off, sc = polar_network(example / "nn_sig16x16")
        same = (off, sc) == (0.0, 1.0) and inline(players) == inline(ylayers)
        print(f"POLAR nn_sig16x16 == {args.controller} (weights, biases, activations; offset 0, scale 1): {same}")
        if not same:
            sys.exit("POLAR's Mountain Car network differs from the controller")
    rng = random.Random(args.seed)
    trajs = mc_simulate(mp_net(ylayers), starts(box, args.sims, rng), steps)

    def escapes(step_boxes: list, tol: float) -> Escapes:
        e = Escapes()
        for traj in trajs:
            for k, x in enumerate(traj):
                e.check(x, [step_boxes[k]], tol, k)
        return e

    setting = "Mountain Car, [-0.53, -0.5] x {0}, 150 steps"
    rows.append(spread(setting, [t[-1] for t in trajs]))
    base = json.loads((ROOT / "examples" / "mc_polar.json").read_text())
    base["initial"]["box"] = {"position": list(box[0]), "velocity": list(box[1])}
    base["steps"] = steps
    base["networks"]["controller"] = {"yaml": str(Path(args.controller).resolve())}
    for order in args.orders:
        for n in (1, args.subsets):
            p = json.loads(json.dumps(base))
            p["initial"]["split"] = {"position": n}
            p["options"].update(order=order, threads=1)
            cpu, res = sdcp_run(args.bin, p, tmp, args.reps)
            if res["status"] != "ok":
                sys.exit(f"sdcp status {res['status']}")
            hulls = [s["hull"] for s in res["steps"]]
            rows.append((setting, f"sdcp tight, {n} set{'s' if n > 1 else ''}", order, cpu,
                         hulls[-1][0][1] - hulls[-1][0][0], hulls[-1][1][1] - hulls[-1][1][0],
                         str(escapes(hulls, 0.0))))
    if args.polar:
        cpu, mfile = polar_run(example, "mountain_car", ["0.015", "150", "3", "4", "1", "sig16x16"],
                               ["nn_sig16x16"], tmp)
        b = polar_boxes(mfile)
        if len(b) != 2 * steps:
            sys.exit(f"{mfile}: {len(b)} boxes, expected {2 * steps}")
        per_step = [b[0]] + [b[2 * k - 1] for k in range(1, steps + 1)]
        rows.append((setting, "POLAR (Bernstein 3, symbolic remainder)", 4, cpu,
                     per_step[-1][0][1] - per_step[-1][0][0], per_step[-1][1][1] - per_step[-1][1][0],
                     str(escapes(per_step, PRINT_TOL))))


def benchmark1(args, tmp: Path, rows: list) -> None:
    example = Path(args.polar) / "examples" / "benchmark1"
    layers, off, sc = polar_network(example / "nn_1_sigmoid")
    box = [(0.8, 0.9), (0.5, 0.6)]
    periods, T, h, sub = 35, 0.2, 0.1, 20
    rng = random.Random(args.seed + 1)
    trajs = b1_simulate(mp_net(layers), starts(box, args.sims, rng), periods, off, sc, sub)
    setting = "ReachNN B1 sigmoid, [0.8, 0.9] x [0.5, 0.6], 35 x 0.2"

    def escapes(samples: list | None, segments: list, seg_len: int, tol: float) -> Escapes:
        """samples[k]: box at t = k T (None: not checked); segments[i]: box over [i, i+1] * seg_len * dt."""
        e = Escapes()
        for traj in trajs:
            for j, x in enumerate(traj):
                t = round(j * T / sub, 10)
                cover = [segments[i] for i in {(j - 1) // seg_len, j // seg_len} if 0 <= i < len(segments)
                         and i * seg_len <= j <= (i + 1) * seg_len]
                if cover:
                    e.check(x, cover, tol, t)
                if samples is not None and j % sub == 0 and samples[j // sub] is not None:
                    e.check(x, [samples[j // sub]], tol, t)
        return e

    rows.append(spread(setting, [x for t in trajs for x in t[-sub - 1:]]))
    u_expr = "controller(x0, x1)"
    if off != 0.0:
        u_expr = f"({u_expr} - {off!r})"
    if sc != 1.0:
        u_expr = f"{u_expr} * {sc!r}"
    for order in [o for o in args.orders if o >= 2]:  # a flow item needs order >= 2 (state x time)
        for n in (1, args.subsets_2d):
            p = {"format": "sdcp-problem/1", "variables": ["x0", "x1"], "locals": ["u"],
                 "initial": {"mode": "run", "box": {"x0": list(box[0]), "x1": list(box[1])},
                             "split": {"x0": n, "x1": n}},
                 "steps": periods, "networks": {"controller": {"layers": inline(layers)}},
                 "modes": {"run": {"update": [{"assign": "u", "expr": u_expr},
                                              {"flow": {"odes": {"x0": "x1", "x1": "u*x1^2 - x0"},
                                                        "duration": T, "step": h, "order": order}}]}},
                 "options": {"model": "tight", "order": order, "threads": 1}}
            cpu, res = sdcp_run(args.bin, p, tmp, args.reps)
            if res["status"] != "ok":
                rows.append((setting, f"sdcp tight, {n * n} set{'s' if n > 1 else ''}", order, cpu,
                             float("nan"), float("nan"), f"status {res['status']}"))
                continue
            hulls = [s["hull"] for s in res["steps"]]
            pipes = [s["flowpipe"] for s in res["steps"][1:]]
            last = pipes[-1]
            rows.append((setting, f"sdcp tight, {n * n} set{'s' if n > 1 else ''}", order, cpu,
                         last[0][1] - last[0][0], last[1][1] - last[1][0],
                         str(escapes(hulls, pipes, sub, 0.0))))
    cpu, mfile = polar_run(example, "reachnn_benchmark_1", ["0.05", "35", "3", "3", "1", "sigmoid"],
                           ["nn_1_sigmoid"], tmp)
    segs = polar_boxes(mfile)
    per = round(T / h)
    if len(segs) != periods * per:
        sys.exit(f"{mfile}: {len(segs)} boxes, expected {periods * per}")
    lastp = segs[-per:]
    w = [max(b[i][1] for b in lastp) - min(b[i][0] for b in lastp) for i in range(2)]
    rows.append((setting, "POLAR (Bernstein 3, symbolic remainder)", 3, cpu, w[0], w[1],
                 str(escapes(None, segs, sub // per, PRINT_TOL))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--polar", help="POLAR_Tool root, built (POLAR/ and the two examples); absent: sdcp alone")
    ap.add_argument("--bin", default=str(ROOT / "build" / "ci" / "sdcp-verify"))
    ap.add_argument("--controller", default=str(CONTROLLER))
    ap.add_argument("--orders", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--subsets", type=int, default=30, help="Mountain Car: position subsets of the split run")
    ap.add_argument("--subsets-2d", type=int, default=3, help="benchmark 1: subsets per side of the split run")
    ap.add_argument("--sims", type=int, default=50, help="random starts besides the corners")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--digits", type=int, default=50)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--skip-continuous", action="store_true")
    args = ap.parse_args()
    mpmath.mp.dps = args.digits
    if not Path(args.controller).exists():
        sys.exit(f"{args.controller} is absent (the Verisig controller sig16x16.yml)")
    print(machine())
    rows: list = []
    with tempfile.TemporaryDirectory(prefix="bench_polar_") as t:
        tmp = Path(t)
        mountain_car(args, tmp, rows)
        if args.polar and not args.skip_continuous:
            benchmark1(args, tmp, rows)
        elif not args.polar:
            print("no --polar: benchmark 1 skipped (its network is POLAR's file)")
    print("setting | tool | order | CPU s | final width x0/position | final width x1/velocity | escapes")
    print("---|---|---|---|---|---|---")
    for s, tool, order, cpu, w0, w1, esc in rows:
        c = "-" if cpu != cpu else f"{cpu:.2f}"
        print(f"{s} | {tool} | {order} | {c} | {w0:.4g} | {w1:.3g} | {esc}")


if __name__ == "__main__":
    main()
