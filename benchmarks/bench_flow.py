"""Validated flowpipes (the `flow` item) side by side with Flow* on Flow*'s continuous benchmarks.

For each benchmark (Van der Pol, Brusselator, Lorenz: the settings of Flow*'s own programs in its
repository's benchmarks/continuous/<name>/<name>.cpp; Lotka-Volterra, which that folder lacks: the
ODE and box of tests/test_flow_soundness.py) and each setting (horizon T, step, Taylor order):
sdcp runs a flow-only problem (one mode, one flow item of duration T, one sample, one thread, best
CPU time of --reps), and reports the box of the set at T (the last step's `hull`) and the flowpipe
hull over [0, T]. With --flowstar DIR (a built Flow* checkout: DIR/flowstar-toolbox/libflowstar.a),
a small driver on Flow*'s C++ API (written here, compiled once into a cache folder) runs the same
setting as the example program does (symbolic remainders, its cutoff and remainder estimation;
without the example's time variable and safety check, which only serve its plots) and prints the
box at T (its fp_end_of_time) and the hull of its flowpipe segments, and the CPU time of its
reach() call (as the examples time it) next to sdcp's: speed-up = Flow* CPU / sdcp CPU, width
ratio = sdcp width / Flow* width per variable (< 1: sdcp tighter).
Both tools' boxes are checked against scipy's DOP853 (rtol = atol = 1e-13) from the corners and
--points seeded random points of the initial box: escapes = (point, variable) pairs outside the box
at T, and outside the flowpipe hull at 400 times in [0, T]; `sim` is the simulated spread at T.

usage: python benchmarks/bench_flow.py [--flowstar /tmp/peers/flowstar] [--reps 3] [--points 20]
       [--seed 0] [--only vdp brusselator lorenz lotka-volterra] [--limit 120] [--both-extra] [--core SO]
"""
from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from _machine import machine


@dataclass
class Setting:
    T: float
    step: float | str  # a number, or "adaptive" (both: steps in [0.002, 0.1]; Flow*: remainder estimate 1e-4; sdcp: tolerance 1e-4)
    order: int
    note: str = ""
    flowstar: bool = True  # False: an extra sdcp-only row (Flow* runs the same only with --both-extra)


@dataclass
class Bench:
    name: str
    variables: list[str]
    odes: list[str]  # the same text for both tools
    f: object  # numpy right-hand side for the simulation
    box: list[list[float]]
    source: str  # where the setting comes from
    queue: int = 1000  # Flow*'s symbolic-remainder queue size in its example
    cutoff: float = 1e-10  # Flow*'s cutoff threshold (its default 1e-10)
    expect: list[str] = field(default_factory=list)  # strings the example file must hold
    settings: list[Setting] = field(default_factory=list)


BENCHES = [
    Bench("vdp", ["x", "y"], ["y", "(1 - x^2) * y - x"], lambda t, z: [z[1], (1 - z[0] ** 2) * z[1] - z[0]],
          [[1.1, 1.4], [2.35, 2.45]], "benchmarks/continuous/vanderpol/vanderpol.cpp", queue=100,
          expect=["Interval init_x(1.1, 1.4), init_y(2.35, 2.45)", "double T = 10", "Symbolic_Remainder sr(initialSet, 100)"],
          settings=[Setting(10, "adaptive", 4, "Flow*'s example: default adaptive steps, order 4"),
                    Setting(10, 0.02, 5, "the example's commented fixed setting"),
                    Setting(4, 0.02, 5, "shorter horizon"),
                    Setting(4, 0.01, 6, "shorter horizon, smaller step, higher order"),
                    Setting(10, 0.005, 8, "smaller step, higher order", flowstar=False)]),
    Bench("brusselator", ["x", "y"], ["1 + x*(x*y - 4)", "x*(3 - x*y)"],
          lambda t, z: [1 + z[0] * (z[0] * z[1] - 4), z[0] * (3 - z[0] * z[1])],
          [[1.48, 1.52], [2.98, 3.02]], "benchmarks/continuous/brusselator/brusselator.cpp",
          expect=["setFixedStepsize(0.02, 6)", "init_x(1.48, 1.52), init_y(2.98, 3.02)", "double T = 20"],
          settings=[Setting(20, 0.02, 6, "Flow*'s example"),
                    Setting(2, 0.02, 6, "shorter horizon"),
                    Setting(2, 0.01, 8, "shorter horizon, smaller step, higher order"),
                    Setting(20, 0.005, 8, "smaller step, higher order", flowstar=False)]),
    Bench("lorenz", ["x", "y", "z"], ["10*(y - x)", "x*(28 - z) - y", "x*y - 2.67*z"],
          lambda t, z: [10 * (z[1] - z[0]), z[0] * (28 - z[2]) - z[1], z[0] * z[1] - 2.67 * z[2]],
          [[14.999, 15.001], [14.999, 15.001], [35.999, 36.001]], "benchmarks/continuous/lorenz/lorenz.cpp", cutoff=1e-12,
          expect=["setFixedStepsize(0.007, 8)", "setCutoffThreshold(1e-12)", "double w = 0.001", "double T = 7"],
          settings=[Setting(7, 0.007, 8, "Flow*'s example"),
                    Setting(1, 0.007, 8, "short horizon"),
                    Setting(1.5, 0.0035, 8, "short horizon, half the step")]),
    Bench("lotka-volterra", ["x", "y"], ["1.5*x - x*y", "-3*y + x*y"],
          lambda t, z: [1.5 * z[0] - z[0] * z[1], -3 * z[1] + z[0] * z[1]],
          [[4.8, 5.2], [1.8, 2.2]], "no Flow* file: tests/test_flow_soundness.py's ODE and box", queue=1000,
          settings=[Setting(2, 0.01, 5, "soundness-test step and order"),
                    Setting(2, 0.005, 7, "smaller step, higher order"),
                    Setting(3.64, 0.005, 7, "about one period")]),
]

DRIVER = r"""#include "Continuous.h"
using namespace flowstar;
using namespace std;
static void put(const char *what, const vector<Interval> &b, int n) {
  printf("%s", what);
  for (int i = 0; i < n; ++i) printf(" %.17g %.17g", b[i].inf(), b[i].sup());
  printf("\n");
}
int main() {
  Variables vars;
  @DECLARE@
  ODE<Real> ode({@ODES@}, vars);
  Computational_Setting setting(vars);
  @STEP@
  setting.setCutoffThreshold(@CUTOFF@);
  setting.printOff();
  vector<Interval> box(vars.size());
  @BOX@
  Flowpipe initialSet(box);
  vector<Constraint> none;
  Result_of_Reachability result;
  clock_t begin = clock();
  Symbolic_Remainder sr(initialSet, @QUEUE@);
  ode.reach(result, initialSet, @T@, setting, none, sr);
  clock_t end = clock();
  printf("cpu %.6f\ncompleted %d\nsegments %zu\n", (double)(end - begin) / CLOCKS_PER_SEC, (int)result.isCompleted(), result.flowpipes.size());
  int n = vars.size();
  if (result.flowpipes.empty()) return 0;
  vector<Interval> b;
  result.fp_end_of_time.intEval(b, setting.tm_setting.order, setting.tm_setting.cutoff_threshold);
  put("final", b, n);
  vector<Interval> pipe;
  for (const Flowpipe &fp : result.flowpipes) {
    fp.intEval(b, setting.tm_setting.order, setting.tm_setting.cutoff_threshold);
    if (pipe.empty()) pipe = b; else for (int i = 0; i < n; ++i) pipe[i].hull_assign(b[i]);
  }
  put("pipe", pipe, n);
  double t = 0; for (const Flowpipe &fp : result.flowpipes) t += fp.domain[0].sup();
  printf("reached %.9g\n", t);
  return 0;
}
"""


def sdcp_problem(b: Bench, s: Setting) -> str:
    flow = {"odes": dict(zip(b.variables, b.odes)), "duration": s.T, "order": s.order,
            **({"step": "adaptive", "tolerance": 1e-4, "min_step": 0.002, "max_step": 0.1} if s.step == "adaptive" else {"step": s.step})}
    return json.dumps({"format": "sdcp-problem/1", "variables": b.variables,
                       "initial": {"mode": "m", "box": dict(zip(b.variables, b.box))}, "steps": 1,
                       "modes": {"m": {"update": [{"flow": flow}]}}, "options": {"model": "tight", "threads": 1}})


SDCP_CHILD = """import json, os, sys, time
if os.environ.get("SDCP_BENCH_CORE"):  # --core: an extension module built elsewhere (a worktree's build)
    import importlib.util
    spec = importlib.util.spec_from_file_location("sdcp._core", os.environ["SDCP_BENCH_CORE"])
    _core = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(_core)
else:
    from sdcp import _core
text = sys.stdin.read()
t0 = time.process_time()
res = json.loads(_core.verify(text, ".", 1))
print(json.dumps({"cpu": time.process_time() - t0, "res": res}))"""


def run_sdcp(b: Bench, s: Setting, reps: int, limit: float) -> dict:
    """sdcp in a child process (one thread), so that a run past `limit` seconds can be stopped."""
    text, best = sdcp_problem(b, s), None
    for _ in range(reps):
        try:
            got = subprocess.run([sys.executable, "-c", SDCP_CHILD], input=text, capture_output=True, text=True,
                                 check=True, timeout=limit)
        except subprocess.TimeoutExpired:
            return {"cpu": limit, "status": f"over {limit:g} s"}
        got = json.loads(got.stdout)
        best = got if best is None or got["cpu"] < best["cpu"] else best
        if got["cpu"] > 5:  # long runs once
            break
    res = best["res"]
    out = {"cpu": best["cpu"], "status": res["status"]}
    if res["status"] == "ok":
        out["final"], out["pipe"] = res["steps"][-1]["hull"], res["steps"][-1]["flowpipe"]
    else:
        out["error"] = res["subsets"][0]["error"]
        m = re.search(r"at t = ([0-9.e+-]+)", out["error"] or "")
        out["reached"] = float(m.group(1)) if m else None
    return out


def flowstar_binary(b: Bench, s: Setting, toolbox: Path) -> Path:
    step = ("setting.setAdaptiveStepsize(0.002, 0.1, %d);" % s.order if s.step == "adaptive"
            else "setting.setFixedStepsize(%r, %d);" % (s.step, s.order))
    src = (DRIVER.replace("@DECLARE@", " ".join(f'vars.declareVar("{v}");' for v in b.variables))
           .replace("@ODES@", ", ".join(f'"{e}"' for e in b.odes)).replace("@STEP@", step)
           .replace("@CUTOFF@", repr(b.cutoff)).replace("@QUEUE@", str(b.queue)).replace("@T@", repr(float(s.T)))
           .replace("@BOX@", " ".join(f"box[{i}] = Interval({lo!r}, {hi!r});" for i, (lo, hi) in enumerate(b.box))))
    cache = Path(tempfile.gettempdir()) / "sdcp_bench_flow"
    cache.mkdir(exist_ok=True)
    key = hashlib.sha256((src + str(toolbox.resolve())).encode()).hexdigest()[:16]
    exe = cache / f"{b.name}_{key}"
    if not exe.exists():
        (cache / f"{exe.name}.cpp").write_text(src)
        subprocess.run(["g++", "-O3", "-std=c++11", "-w", "-I", str(toolbox), "-o", str(exe), str(cache / f"{exe.name}.cpp"),
                        "-L", str(toolbox), "-lflowstar", "-lmpfr", "-lgmp", "-lgsl", "-lgslcblas", "-lm", "-lglpk"], check=True)
    return exe


def run_flowstar(b: Bench, s: Setting, toolbox: Path, reps: int) -> dict:
    exe, best = flowstar_binary(b, s, toolbox), None
    for _ in range(reps):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        text = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        lines = {l.split()[0]: l.split()[1:] for l in text.splitlines() if l.strip()}
        out = {"cpu": float(lines["cpu"][0]), "process_cpu": proc, "completed": lines["completed"][0] == "1",
               "segments": int(lines["segments"][0])}
        for k in ("final", "pipe"):
            if k in lines:
                v = [float(x) for x in lines[k]]
                out[k] = [v[i:i + 2] for i in range(0, len(v), 2)]
        if "reached" in lines:
            out["reached"] = float(lines["reached"][0])
        best = out if best is None or out["cpu"] < best["cpu"] else best
        if out["cpu"] > 5:
            break
    best["status"] = "ok" if best["completed"] else f"stopped at t = {best.get('reached', 0):.4g}"
    return best


def simulate(b: Bench, T: float, points: int, seed: int):
    lo, hi = np.array(b.box, float).T
    starts = [np.array(c) for c in itertools.product(*b.box)]
    starts += list(np.random.default_rng(seed).uniform(lo, hi, size=(points, len(b.box))))
    ts = np.linspace(0.0, T, 400)
    finals, paths = [], []
    for z0 in starts:
        sol = solve_ivp(b.f, (0.0, T), z0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=ts)
        finals.append(sol.y[:, -1])
        paths.append(sol.y.T)
    return np.array(finals), np.concatenate(paths)


def escapes(box, pts) -> int:
    if box is None:
        return None
    lo, hi = np.array(box, float).T
    return int(((pts < lo) | (pts > hi)).sum())


def widths(box) -> list[float] | None:
    return None if box is None else [h - l for l, h in box]


def fmt(w) -> str:
    return "-" if w is None else ", ".join(f"{x:.3g}" for x in w)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flowstar", type=Path, help="a built Flow* checkout (holding flowstar-toolbox/libflowstar.a)")
    ap.add_argument("--reps", type=int, default=3, help="best CPU time of this many runs (runs over 5 s once)")
    ap.add_argument("--points", type=int, default=20, help="random starts for the simulation (besides the corners)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="+", choices=[b.name for b in BENCHES])
    ap.add_argument("--limit", type=float, default=120, help="stop an sdcp run after this many seconds")
    ap.add_argument("--core", type=Path, help="sdcp's extension module to time instead of the installed one (e.g. build/ci/_core*.so)")
    ap.add_argument("--both-extra", action="store_true", help="run Flow* on the sdcp-only extra rows too")
    args = ap.parse_args()
    if args.core:
        if not args.core.is_file():
            sys.exit(f"bench_flow: --core {args.core}: no such file")
        os.environ["SDCP_BENCH_CORE"] = str(args.core.resolve())
    toolbox = None
    if args.flowstar:
        toolbox = args.flowstar / "flowstar-toolbox" if (args.flowstar / "flowstar-toolbox").is_dir() else args.flowstar
        if not (toolbox / "libflowstar.a").exists():
            sys.exit(f"bench_flow: no libflowstar.a in {toolbox} (build it: make -j2 there)")
    print(machine(), flush=True)
    print("| benchmark | setting | Flow* CPU s | sdcp CPU s | speed-up | Flow* widths at T | sdcp widths at T | width ratio | "
          "Flow* pipe widths | sdcp pipe widths | sim spread at T | escapes Flow* (T / pipe) | escapes sdcp (T / pipe) |")
    print("|---" * 13 + "|")
    records = []
    for b in BENCHES:
        if args.only and b.name not in args.only:
            continue
        if toolbox and b.expect:
            text = (toolbox.parent / b.source).read_text() if (toolbox.parent / b.source).exists() else ""
            missing = [e for e in b.expect if e not in text]
            if missing:
                print(f"note: {b.source} does not hold {missing}: the setting here may differ from Flow*'s file", file=sys.stderr)
        for s in b.settings:
            ours = run_sdcp(b, s, args.reps, args.limit)
            theirs = run_flowstar(b, s, toolbox, args.reps) if toolbox and (s.flowstar or args.both_extra) else None
            finals, path = simulate(b, s.T, args.points, args.seed)
            sim = [float(x) for x in finals.max(0) - finals.min(0)]
            rec = {"benchmark": b.name, "T": s.T, "step": s.step, "order": s.order, "note": s.note, "sdcp": ours,
                   "flowstar": theirs, "sim_spread": sim,
                   "escapes_sdcp": [escapes(ours.get("final"), finals), escapes(ours.get("pipe"), path)]}
            if theirs:
                rec["escapes_flowstar"] = [escapes(theirs.get("final"), finals), escapes(theirs.get("pipe"), path)]
            records.append(rec)
            ws, wf = widths(ours.get("final")), widths(theirs.get("final")) if theirs else None
            ratio = [a / c for a, c in zip(ws, wf)] if ws and wf else None
            sdcp_cpu = f"{ours['cpu']:.3g}" + ("" if ours["status"] == "ok" else f" ({ours['status']}"
                                               + (f" at t = {ours['reached']:.4g})" if ours.get("reached") else ")"))
            fs_cpu = "-" if not theirs else f"{theirs['cpu']:.3g}" + ("" if theirs["status"] == "ok" else f" ({theirs['status']})")
            speed = f"{theirs['cpu'] / ours['cpu']:.3g}x" if theirs and ours["status"] == "ok" and theirs["status"] == "ok" else "-"
            step = "adaptive" if s.step == "adaptive" else f"h = {s.step}"
            esc_f = "-" if not theirs else f"{rec['escapes_flowstar'][0]} / {rec['escapes_flowstar'][1]}"
            esc_s = "-" if ours["status"] != "ok" else f"{rec['escapes_sdcp'][0]} / {rec['escapes_sdcp'][1]}"
            print(f"| {b.name} | T = {s.T:g}, {step}, order {s.order} ({s.note}) | {fs_cpu} | {sdcp_cpu} | {speed} | "
                  f"{fmt(wf)} | {fmt(ws)} | {fmt(ratio)} | {fmt(widths(theirs.get('pipe')) if theirs else None)} | "
                  f"{fmt(widths(ours.get('pipe')))} | {fmt(sim)} | {esc_f} | {esc_s} |", flush=True)
    print(json.dumps({"machine": machine(), "points": args.points, "seed": args.seed, "records": records}))


if __name__ == "__main__":
    main()
