"""`sdcp verify`: reach tubes of a closed loop (Mountain Car by default, or any SYSTEM.json) under perception bounds."""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .. import __version__

from ..cli import finite_float, named_interval, non_negative_int, positive_int
from ..cluster import add_argument as add_cluster_argument, executor
from ..io import check_paths, json_text, read_bytes, write_json
from ..resources import check_memory
from ..system import _num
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
        "from a Verisig YAML file. Prints what was proved (the property, and that it holds with probability >= 1 - alpha "
        "under exchangeability of calibration and deployment trajectories) and writes REACH.json (per-step hulls, per-subset "
        "results, branch counts, timings, and conditional_on: what the verdict rests on). A bound is refused beyond its data "
        "(more steps, an initial set outside its data's, another controller). "
        "Exit status: 0 every subset finished (status ok); 2 bad input (nothing written); 3 the engine finished "
        "but some subset did not (left_regions, domain_error, no_bound: the set left the bounded regions or an "
        "operation's domain): REACH.json is still written with each subset's status, and one line names the "
        "first failing subset and why.",
    )
    p.add_argument("--controller", help="controller network: Verisig DNN YAML, or ONNX (.onnx) (default: the shipped controller.yml, see `sdcp models`)")
    p.add_argument("--bounds", help="BOUNDS.json from `sdcp calibrate` (region or time kind, or a partition over position and velocity); "
                   "required unless --system names a system without measured quantities (its controller reads the true state)")
    p.add_argument("--initial", nargs=2, type=finite_float, metavar=("LO", "HI"), help="Mountain Car: initial position interval, inside [-1.2, 0.6] with LO <= HI (default -0.51 -0.49; with --system give --box)")
    p.add_argument("--subsets", type=positive_int, help="number of equal initial subsets K (default 200; with --system: K equal parts of "
                   "the first state variable, default 1, or --split)")
    p.add_argument("--steps", type=non_negative_int, help="horizon T, at most the calibration data's (default 90; with --system "
                   "the property's last time over the control period where it names one)")
    p.add_argument("--out", required=True, help="REACH.json to write")
    p.add_argument("--merge", choices=MERGES, help="branch merge policy (default: max for the tight model, greedy for verisig; opp there is tighter and keeps ~30x the branches)")
    p.add_argument("--model", choices=MODELS, default="tight", help="engine model (default tight; verisig = the paper's setting)")
    p.add_argument("--order", type=positive_int, help="Taylor order (default 1 for tight, 3 for verisig; docs/problem-format.md)")
    p.add_argument("--neuron-slope", choices=("min-range", "secant"), help="order-1 sigmoid/tanh enclosures (default min-range; secant for "
                   "neurons the perception error swings over wide ranges, e.g. high-gain controllers: docs/problem-format.md)")
    p.add_argument("--semantics", choices=("simulator", "paper"), help="Mountain Car: plant step order (default simulator; a SYSTEM.json "
                   "states its own)")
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


def _system_problem(args: argparse.Namespace, bounds: Any) -> tuple[dict, str]:
    """The problem of a SYSTEM.json closed loop and its controller's sha256."""
    from ..errors import InputError
    from ..system import System

    if args.lower_bound:
        raise InputError("--lower-bound is implemented for the Mountain Car closed loop only (no --system)")
    # Mountain Car's own options say nothing here: refused rather than ignored
    given = [f"--{k}" for k in ("initial", "semantics") if getattr(args, k) is not None]
    if given:
        raise InputError(f"{' and '.join(given)} {'go' if len(given) > 1 else 'goes'} with Mountain Car (no --system): with --system "
                         "the initial set is --box NAME=LO,HI per state variable and SYSTEM.json states the step order")
    if args.subsets is not None and args.split:
        raise InputError("--subsets K (equal parts of the first state variable) or --split NAME=K, not both")
    system = System.load(args.system, controller=args.controller)
    check_paths([("the system's controller", system.controller.source if os.path.isfile(system.controller.source) else None)],
                [("--out", args.out), ("--problem-out", args.problem_out)])
    box = dict(args.box)
    if len(box) != len(args.box):
        raise InputError("--box names a variable twice")
    names = [name for name, _ in args.split]
    if len(set(names)) != len(names):  # dict() would keep the last without a word
        raise InputError(f"--split names {next(n for n in names if names.count(n) > 1)} twice")
    if args.steps is None:  # a sampled-data property names its horizon in time (reach at, stay to)
        args.steps = system.steps_for() if {"at", "to"} & set(system.property or {}) else 90
    split = dict(args.split) or {system.variables[0]: args.subsets or 1}
    subsets = 1
    for k in split.values():
        subsets *= k
    check_memory(REACH_BYTES_PER_SUBSET_STEP * subsets * (args.steps + 1), f"{subsets} subsets x {args.steps + 1} steps")
    problem = system.problem(bounds, box, split, args.steps, model=args.model, merge=args.merge, options=_engine_options(args))
    return problem, system.controller.sha256


def _engine_options(args: argparse.Namespace) -> dict:
    return {k: v for k, v in (("order", args.order), ("neuron_slope", args.neuron_slope)) if v is not None}


def run(args: argparse.Namespace) -> int:
    from ..conformal.bounds import Bounds
    from ..errors import InputError
    from ..mountain_car import default_controller_path
    from ..world.shipped import system_path
    from .onnx import load_any_controller

    if args.system:
        check_paths([("--system", args.system), ("--controller", args.controller), ("--bounds", args.bounds)],
                    [("--out", args.out), ("--problem-out", args.problem_out)])
        bounds = Bounds.load(args.bounds) if args.bounds else None
        if bounds is None:
            from ..system import System

            if System.load(args.system, controller=args.controller).measured:
                raise InputError("--bounds is required: the system perceives its state (it has measured quantities)")
        with _claims() as claims:
            problem, controller_sha = _system_problem(args, bounds)
        return _run_problem(args, problem, None, bounds, args.system, controller_sha, claims)
    if args.box or args.split:
        raise InputError("--box and --split go with --system (Mountain Car takes --initial and --subsets)")
    args.initial = args.initial or (-0.51, -0.49)
    args.subsets = args.subsets or 200
    args.semantics = args.semantics or "simulator"
    args.steps = 90 if args.steps is None else args.steps
    if not args.bounds:
        raise InputError("--bounds is required for Mountain Car (its controller reads the perceived position)")
    controller = args.controller or str(default_controller_path())
    check_paths([("--controller", controller), ("--bounds", args.bounds)], [("--out", args.out), ("--problem-out", args.problem_out)])
    check_memory(REACH_BYTES_PER_SUBSET_STEP * args.subsets * (args.steps + 1), f"--subsets {args.subsets} x {args.steps + 1} steps")
    bounds = Bounds.load(args.bounds)
    if args.lower_bound:  # before the engine runs: the search needs a bound everywhere
        from .lower_bound import load_bound

        load_bound(bounds, steps=args.steps)
    ctrl = load_any_controller(controller)
    with _claims() as claims:
        problem = mountain_car_problem(
            ctrl, bounds, tuple(args.initial), args.subsets, args.steps,
            semantics=args.semantics, model=args.model, merge=args.merge, options=_engine_options(args),
        )
    system = system_path("mountain_car" if args.semantics == "simulator" else "mountain_car_paper")
    return _run_problem(args, problem, controller, bounds, str(system), ctrl.sha256, claims)


@contextmanager
def _claims() -> Iterator[list[str]]:
    """The ClaimWarnings raised inside (distinct texts), kept to be printed with the result they
    qualify: a run refused later prints its one error line alone. Other warnings pass on."""
    from ..errors import ClaimWarning

    out: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ClaimWarning)
        yield out
    for w in caught:
        if not issubclass(w.category, ClaimWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        elif str(w.message) not in out:
            out.append(str(w.message))


def conditional_on(problem: dict, bounds: Any, system_file: str, controller_sha256: str,
                   claims: Sequence[str] = ()) -> dict[str, Any]:
    """What a verdict rests on (REACH.json "conditional_on"): the guarantee and its alpha, the bound
    (kind, file, sha256 and its data's records), the system file's and the problem's sha256 (of the
    bytes --problem-out writes), the controller's sha256, the property, sdcp's version, and what
    rests on the user's word alone (`claims`: the bound's missing records)."""
    return {
        "guarantee": guarantee_text(_alpha(bounds)), "alpha": None if bounds is None else float(bounds.alpha),
        "probability": 1.0 if bounds is None else 1 - float(bounds.alpha),
        "bounds": None if bounds is None else bounds.provenance(),
        "system": {"file": str(system_file), "sha256": hashlib.sha256(read_bytes(system_file, "system file")).hexdigest()},
        "problem_sha256": hashlib.sha256((json_text(problem) + "\n").encode("utf-8")).hexdigest(),
        "controller_sha256": controller_sha256,
        "initial": problem["initial"]["box"], "steps": problem["steps"],
        "property": None if "property" not in problem else {**problem["property"], "text": property_text(problem)},
        "sdcp_version": __version__,
        "claims": list(claims),
    }


def guarantee_text(alpha: float | None) -> str:
    """The paper's guarantee, in words: what a proof under conformal bounds at level alpha means
    (None, no bounds: the controller reads the true state, and the proof holds for every initial state)."""
    if alpha is None:
        return "for every initial state in the box (no perception bounds: the controller reads the true state)"
    alpha = float(alpha)
    return (f"with probability >= {1 - alpha:g} (1 - alpha, alpha = {alpha:g}) over the calibration data, "
            "under exchangeability of calibration and deployment trajectories")


def _alpha(bounds: Any) -> float | None:
    return None if bounds is None else float(bounds.alpha)


def property_text(problem: dict) -> str | None:
    """The problem's property in words ("stays in x in [-1.5, 1.5] for 90 steps"); None without one."""
    prop, steps = problem.get("property"), problem["steps"]
    if not prop:
        return None
    kind = prop.get("kind")
    where = " and ".join(filter(None, [_box_text(prop["box"]) if prop.get("box") else "",
                                       _halfspace_text(prop["halfspace"]) if prop.get("halfspace") else ""]))
    window = (f" from t = {_num(prop.get('from', 0))} to t = {_num(prop['to']) if 'to' in prop else 'the end'}"
              if "from" in prop or "to" in prop else f" for {steps} steps")
    if kind == "stay":
        return f"stays in {where}{window}"
    if kind == "avoid":
        return f"never meets {where}{window}"
    if kind == "reach" and "at" in prop:
        return f"is in {where} at t = {_num(prop['at'])}"
    mode = prop.get("mode", "goal")
    guards = [j["jump"]["guard"] for m in problem.get("modes", {}).values() for j in m.get("update", [])
              if isinstance(j, dict) and isinstance(j.get("jump"), dict) and j["jump"].get("target") == mode]
    return f"reaches the {mode}{f' ({guards[0]})' if len(guards) == 1 else ''} within {steps} steps and stays there"


def _box_text(box: dict) -> str:
    return " and ".join(f"{v} in [{_num(lo)}, {_num(hi)}]" for v, (lo, hi) in box.items())


def _halfspace_text(h: dict) -> str:
    return " + ".join(f"{_num(c)} {v}" for v, c in h["coeffs"].items()) + f" <= {_num(h['rhs'])}"


def _verdict_text(result: Any, problem: dict, bounds: Any) -> str:
    """What was shown, for whom, and with which probability (the line after the numbers)."""
    start = f"from {_box_text(problem['initial']['box'])}"
    prop = property_text(problem)
    if prop is None:
        return (f"no property to prove (no safe box or goal): {start}, the reach sets hold the closed loop for "
                f"{problem['steps']} steps {guarantee_text(_alpha(bounds))}")
    if result.verdict == "proved":
        return f"proved: {start}, the closed loop {prop}, {guarantee_text(_alpha(bounds))}"
    return f"not proved: {start}, the reach sets do not show that the closed loop {prop}"


def _run_problem(args: argparse.Namespace, problem: dict, controller: str | None, bounds: Any, system_file: str,
                 controller_sha256: str, claims: list[str]) -> int:
    # Here: the engine's threads, and processes for the lower-bound units; progress bars for a cluster's tasks only, as before.
    ex = executor(args.cluster, progress=args.cluster is not None, jobs=args.threads)
    result = reach(problem, threads=args.threads, executor=ex)
    first = problem["variables"][0]  # the set size is reported on the first state variable
    if args.problem_out:  # after the engine accepted it: a refused problem leaves no file behind
        write_json(args.problem_out, problem)
    if args.lower_bound:
        from .lower_bound import lower_bound

        lb = lower_bound(controller, bounds, initial=tuple(args.initial), subsets=args.subsets,
                         steps=args.steps, seed=args.seed, semantics=args.semantics, executor=ex)
        for step, (lo, hi) in zip(result.raw["steps"], zip(lb.lo, lb.hi)):
            step["lower"] = [float(lo), float(hi)]
        result.extra["lower_max_set_size"] = lb.max_set_size
        result.extra["gap"] = result.max_set_size(first) / lb.max_set_size if lb.max_set_size > 0 else None
    result.extra["max_set_size"] = result.max_set_size(first)
    result.extra["max_set_size_variable"] = first
    result.extra["conditional_on"] = conditional_on(problem, bounds, system_file, controller_sha256, claims)
    write_json(Path(args.out), result.to_json(), indent=None)  # megabytes, read by programs
    msg = (f"{result.raw.get('subset_count')} subsets x {args.steps} steps ({result.raw.get('model', args.model)} model): "
           f"max set size of {first} {result.max_set_size(first):.4g}, max branches {result.max_branches}, {result.time_s:.2f} s, "
           f"verdict {result.verdict}")
    if args.lower_bound:
        gap = result.extra["gap"]
        msg += f", lower bound {result.extra['lower_max_set_size']:.4g} (gap {'undefined' if gap is None else f'{gap:.3f}'})"
    print(msg)
    print(_verdict_text(result, problem, bounds))
    for text in claims:
        print("sdcp: warning: " + " ".join(text.split()), file=sys.stderr)
    if result.status == "ok":
        return 0
    failed = next((s for s in result.raw.get("subsets", []) if s.get("status") != "ok"), None)
    where = f"subset {failed['index']}: {failed['status']}: {failed.get('error') or 'no reason given'}" if failed else f"status {result.status}"
    print("sdcp: " + " ".join(where.split()), file=sys.stderr)
    return 3
