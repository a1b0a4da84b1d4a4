"""`sdcp verify`: reach tubes of a closed loop (Mountain Car by default, or any SYSTEM.json) under perception bounds."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..cli import finite_float, named_interval, non_negative_int, positive_int
from ..cluster import add_argument as add_cluster_argument, executor
from ..io import check_paths, write_json
from ..resources import check_memory
from .problem import MERGES, MODELS, mountain_car_problem
from .reach import reach

# Memory of a result per subset and step (engine JSON text, its parse, the arrays, REACH.json's
# text): ~2.1 KiB measured in benchmarks/BENCHMARKS.md ("verify memory"), with room to spare.
REACH_BYTES_PER_SUBSET_STEP = 4096


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "verify",
        help="compute reachable sets under perception bounds (C++ Taylor-model engine)",
        description="Reach tubes of the Mountain Car closed loop: the initial set [LO, HI] x {0} split into K "
        "equal position subsets, perception noise within BOUNDS.json (by region, by (position, velocity) box or by time), the controller "
        "from a Verisig YAML file. Writes REACH.json (per-step hulls, per-subset results, branch counts, timings). "
        "Exit status: 0 every subset finished (status ok); 2 bad input (nothing written); 3 the engine finished "
        "but some subset did not (left_regions, domain_error, no_bound: the set left the bounded regions or an "
        "operation's domain): REACH.json is still written with each subset's status, and one line names the "
        "first failing subset and why.",
    )
    p.add_argument("--controller", help="controller network: Verisig DNN YAML, or ONNX (.onnx) (default: the shipped controller.yml, see `sdcp models`)")
    p.add_argument("--bounds", required=True, help="BOUNDS.json from `sdcp calibrate` (region or time kind, or a partition over position and velocity)")
    p.add_argument("--initial", nargs=2, type=finite_float, metavar=("LO", "HI"), default=(-0.51, -0.49), help="initial position interval, inside [-1.2, 0.6] with LO <= HI (default -0.51 -0.49)")
    p.add_argument("--subsets", type=positive_int, default=200, help="number of equal initial subsets K (default 200)")
    p.add_argument("--steps", type=non_negative_int, default=90, help="horizon T, at most the calibration data's (default 90)")
    p.add_argument("--out", required=True, help="REACH.json to write")
    p.add_argument("--merge", choices=MERGES, help="branch merge policy (default: max for the tight model, greedy for verisig; opp there is tighter and keeps ~30x the branches)")
    p.add_argument("--model", choices=MODELS, default="tight", help="engine model (default tight; verisig = the paper's setting)")
    p.add_argument("--order", type=positive_int, help="Taylor order (default 1 for tight, 3 for verisig; docs/problem-format.md)")
    p.add_argument("--neuron-slope", choices=("min-range", "secant"), help="order-1 sigmoid/tanh enclosures (default min-range; secant for "
                   "neurons the perception error swings over wide ranges, e.g. high-gain controllers: docs/problem-format.md)")
    p.add_argument("--semantics", choices=("simulator", "paper"), default="simulator", help="plant step order (default simulator)")
    p.add_argument("--threads", type=non_negative_int, default=0, help="workers on this machine: engine threads, and with --lower-bound "
                   "processes for the search's units (0 = all cores; the output is the same)")
    p.add_argument("--lower-bound", action="store_true", help="also search adversarial trajectories (an under-approximation) and report the gap")
    p.add_argument("--seed", type=int, default=0, help="seed of the lower-bound search (default 0)")
    p.add_argument("--problem-out", help="also write the generated problem JSON (input of sdcp-verify)")
    add_cluster_argument(p)
    g = p.add_argument_group("any closed loop (docs/system-format.md)")
    g.add_argument("--system", help="SYSTEM.json of the closed loop (default: the shipped Mountain Car); its controller "
                   "unless --controller is given; the initial set comes from --box and --split")
    g.add_argument("--box", action="append", type=named_interval, default=[], metavar="NAME=LO,HI",
                   help="with --system: the initial interval of a state variable (one per variable)")
    g.add_argument("--split", action="append", type=_named_count, default=[], metavar="NAME=K",
                   help="with --system: K equal subsets along a state variable (repeatable; default none)")
    p.set_defaults(func=run)


def _named_count(text: str) -> tuple[str, int]:
    try:
        name, k = text.split("=", 1)
        return name.strip(), positive_int(k)
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(f"expected NAME=K with K a positive integer, got {text!r}") from None


def _system_problem(args: argparse.Namespace) -> dict:
    from ..conformal.bounds import Bounds
    from ..errors import InputError
    from ..system import System

    if args.lower_bound:
        raise InputError("--lower-bound is implemented for the Mountain Car closed loop only (no --system)")
    system = System.load(args.system, controller=args.controller)
    check_paths([("the system's controller", system.controller.source if os.path.isfile(system.controller.source) else None)],
                [("--out", args.out), ("--problem-out", args.problem_out)])
    box = dict(args.box)
    if len(box) != len(args.box):
        raise InputError("--box names a variable twice")
    split = dict(args.split)
    subsets = 1
    for k in split.values():
        subsets *= k
    check_memory(REACH_BYTES_PER_SUBSET_STEP * subsets * (args.steps + 1), f"{subsets} subsets x {args.steps + 1} steps")
    return system.problem(Bounds.load(args.bounds), box, split or {system.variables[0]: 1}, args.steps,
                          model=args.model, merge=args.merge, options=_engine_options(args))


def _engine_options(args: argparse.Namespace) -> dict:
    return {k: v for k, v in (("order", args.order), ("neuron_slope", args.neuron_slope)) if v is not None}


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..mountain_car import default_controller_path

    if args.system:
        check_paths([("--system", args.system), ("--controller", args.controller), ("--bounds", args.bounds)],
                    [("--out", args.out), ("--problem-out", args.problem_out)])
        problem = _system_problem(args)
        return _run_problem(args, problem, None)
    if args.box or args.split:
        raise InputError("--box and --split go with --system (Mountain Car takes --initial and --subsets)")
    controller = args.controller or str(default_controller_path())
    check_paths([("--controller", controller), ("--bounds", args.bounds)], [("--out", args.out), ("--problem-out", args.problem_out)])
    check_memory(REACH_BYTES_PER_SUBSET_STEP * args.subsets * (args.steps + 1), f"--subsets {args.subsets} x {args.steps + 1} steps")
    if args.lower_bound:  # before the engine runs: the search needs a bound everywhere
        from .lower_bound import load_bound

        load_bound(args.bounds, steps=args.steps)
    problem = mountain_car_problem(
        controller, args.bounds, tuple(args.initial), args.subsets, args.steps,
        semantics=args.semantics, model=args.model, merge=args.merge, options=_engine_options(args),
    )
    return _run_problem(args, problem, controller)


def _run_problem(args: argparse.Namespace, problem: dict, controller: str | None) -> int:
    # Here: the engine's threads, and processes for the lower-bound units; progress bars for a cluster's tasks only, as before.
    ex = executor(args.cluster, progress=args.cluster is not None, jobs=args.threads)
    result = reach(problem, threads=args.threads, executor=ex)
    first = problem["variables"][0]  # the set size is reported on the first state variable
    if args.problem_out:  # after the engine accepted it: a refused problem leaves no file behind
        write_json(args.problem_out, problem)
    if args.lower_bound:
        from .lower_bound import lower_bound

        lb = lower_bound(controller, args.bounds, initial=tuple(args.initial), subsets=args.subsets,
                         steps=args.steps, seed=args.seed, semantics=args.semantics, executor=ex)
        for step, (lo, hi) in zip(result.raw["steps"], zip(lb.lo, lb.hi)):
            step["lower"] = [float(lo), float(hi)]
        result.extra["lower_max_set_size"] = lb.max_set_size
        result.extra["gap"] = result.max_set_size(first) / lb.max_set_size if lb.max_set_size > 0 else None
    result.extra["max_set_size"] = result.max_set_size(first)
    write_json(Path(args.out), result.to_json(), indent=None)  # megabytes, read by programs
    msg = (f"{result.raw.get('subset_count')} subsets x {args.steps} steps ({result.raw.get('model', args.model)} model): "
           f"max set size {result.max_set_size(first):.4g}, max branches {result.max_branches}, {result.time_s:.2f} s, "
           f"verdict {result.verdict}")
    if args.lower_bound:
        gap = result.extra["gap"]
        msg += f", lower bound {result.extra['lower_max_set_size']:.4g} (gap {'undefined' if gap is None else f'{gap:.3f}'})"
    print(msg)
    if result.status == "ok":
        return 0
    failed = next((s for s in result.raw.get("subsets", []) if s.get("status") != "ok"), None)
    where = f"subset {failed['index']}: {failed['status']}: {failed.get('error') or 'no reason given'}" if failed else f"status {result.status}"
    print("sdcp: " + " ".join(where.split()), file=sys.stderr)
    return 3
