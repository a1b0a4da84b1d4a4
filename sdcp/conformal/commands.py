"""`sdcp calibrate`, `sdcp coverage`, `sdcp plot-bounds`: perception bounds from trajectory files."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import warnings
from typing import Any

import numpy as np

from ..cli import _number, finite_float, level, named_interval, non_negative_float, non_negative_int, positive_float, positive_int
from ..cluster import add_argument as add_cluster_argument, executor
from ..data import load
from ..errors import InputError
from ..io import check_paths, read_bytes, write_json
from .bounds import Bounds
from .calibrate import METHODS, calibrate
from .coverage import coverage
from .partition import PartitionCalibration
from .samples import as_samples
from .problem import LOSSES
from .regions import UNVISITED_MODES
from .search import SEARCHES
from .select import ENGINE_SEARCHES, METRICS
from ..system import MERGES


def _option(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "calibrate",
        help="conformal perception bounds from trajectories (state regions, time baseline, union bound)",
        description="Split the trajectories (seeded; paper proportions unless sizes are given), compute "
        "perception error bounds by METHOD and write BOUNDS.json (region or time kind) with the loss, split "
        "sizes, search settings, seed and the coverage on the test split. state: regions searched on the "
        "region split, bounds on the bound split; uniform: M equal regions, bounds on the whole calibration "
        "split; time: Cleaveland et al. weights (greedy, optionally the exact MILP) and bound; union: union "
        "bound over steps 0..T. BOUNDS.json records what it is valid for (horizon, initial set, controller and "
        "perception sha256, visits per region); sdcp verify refuses other uses. A region with no bound (too few "
        "scores, or no trajectory visited it) is written as null; a bound with none finite, or an infinite time "
        "bound, is an error: nothing is written.",
    )
    p.add_argument("--trajectories", required=True, help="trajectory file (.npz, sdcp.data format)")
    p.add_argument("--method", choices=METHODS, default="state", help="bound method (default state)")
    p.add_argument("--search", choices=SEARCHES, default=None, nargs="+",
                   help="region search for --method state (default dp: exact on the grid; boxes: dp over guillotine "
                   "partitions, ga, sa over cut trees, uniform product grids); with --select reach one or more (default all)")
    p.add_argument("--loss", choices=LOSSES, default=None, nargs="+",
                   help="region loss: el = the paper's EL, el-code = the authors' code variant of EL, etdl = ETDL (default); "
                   "with --select reach one or more (default el etdl)")
    p.add_argument("--regions", type=positive_int, default=None, help="number of regions (boxes) M, for --method state and uniform (default 3)")
    p.add_argument("--over", nargs="+", metavar="VARIABLE",
                   help="state variables the regions partition (default position); two or more give boxes "
                   "(BOUNDS.json kind partition, guillotine search), as do several measured quantities")
    p.add_argument("--domain", action="append", type=named_interval, default=[], metavar="NAME=LO,HI",
                   help="domain of a partition variable (default: the file's meta domains; Mountain Car's ranges for its files)")
    p.add_argument("--alpha", type=level, default=0.05, help="miscoverage level alpha in (0, 1) (default 0.05)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the splits and the search (default 0)")
    p.add_argument("--out", required=True, help="BOUNDS.json to write (atomically)")
    g = p.add_argument_group("splits (defaults: the paper's proportions, e.g. 500/1500/2000 and 100/1900 of 4000)")
    g.add_argument("--n-test", type=non_negative_int, help="test trajectories (default half)")
    g.add_argument("--n-region", type=non_negative_int, help="region-search trajectories (default 1/4 of the calibration split)")
    g.add_argument("--n-bound", type=non_negative_int, help="bound trajectories (default the rest of the calibration split)")
    g.add_argument("--n-weights", type=non_negative_int, help="time baseline: weight trajectories (default 1/20 of the calibration split)")
    g.add_argument("--n-time-bound", type=non_negative_int, help="time baseline: bound trajectories (default the rest)")
    s = p.add_argument_group("state method")
    s.add_argument("--grid-cells", type=positive_int,
                   help="candidate edges: this many equal cells per variable over its domain (default 180 for one "
                   "variable: 0.01 apart on [-1.2, 0.6]; 24 per variable for boxes)")
    s.add_argument("--unvisited", choices=UNVISITED_MODES, default="zero",
                   help="a trajectory that never visits a region: scores 0 there (zero, default) or is left out (omit); "
                   "either way a region NO trajectory visited has no bound (null: a reach set entering it ends its subset). "
                   "assume-zero: the old rule, eta 0 there (assumes no perception error where nothing was observed; warns)")
    s.add_argument("--decay", type=positive_float, default=0.9, help="ETDL weight lambda_t = decay^t (default 0.9)")
    s.add_argument("--alpha-split", choices=("bonferroni", "optimized"), default="bonferroni",
                   help="per-region levels: alpha/M each, or a split summing to alpha optimised with the regions")
    s.add_argument("--split-units", type=positive_int, default=4, help="optimized split: alpha in units of alpha/(units*M) (default 4)")
    s.add_argument("--search-option", type=_option, action="append", default=[], metavar="KEY=VALUE",
                   help="search setting, e.g. generations=300 (GA), cooling=0.9 (SA), maxiter=500 (DE); repeatable")
    r = p.add_argument_group(
        "selection by reach (--select reach; docs/bounds-format.md)",
        "Choose the partition by the reach set it gives in the verification it is for: every candidate (the axes of --over "
        "together and each alone, the searches and losses given or all, M in --regions-range) gets its boxes and eta from the "
        "region-search split alone and a reach run on --select-subsets subsets; the best by --metric is then calibrated on the "
        "bound split as without selection (the choice never sees the bound or test split: Proposition 2 holds unchanged).")
    r.add_argument("--select", choices=("loss", "reach"), default="loss",
                   help="how the partition is chosen: loss (default: the one configuration given) or reach")
    r.add_argument("--regions-range", nargs=2, type=positive_int, metavar=("LO", "HI"), help="candidates M = LO..HI (default 2 8)")
    r.add_argument("--initial", nargs=2, type=finite_float, metavar=("LO", "HI"),
                   help="Mountain Car: the verification's initial position interval, velocity 0 (default -0.51 -0.49)")
    r.add_argument("--steps", type=positive_int, help="the verification's horizon T (default: the data's)")
    r.add_argument("--controller", help="Mountain Car: the controller the bound is for (default: the shipped one; with --system its own)")
    r.add_argument("--system", help="SYSTEM.json of the closed loop (any system); its initial set from --box")
    r.add_argument("--box", action="append", type=named_interval, default=[], metavar="NAME=LO,HI",
                   help="with --system: the verification's initial interval of each state variable")
    r.add_argument("--metric", choices=METRICS, default="max-set-size",
                   help="what the reach set is judged by: max-set-size (default: the widest hull of --metric-variable over the "
                   "steps), final-width (its width at the last step), margin (least distance to the system's safe box, larger is "
                   "better); a run that loses its set earlier is worse whatever its metric")
    r.add_argument("--metric-variable", metavar="VARIABLE", help="state variable of the metric (default: the first, e.g. position)")
    r.add_argument("--select-subsets", type=positive_int, default=4,
                   help="equal parts of the initial set (along its first variable) each candidate's reach run takes (default 4)")
    r.add_argument("--select-budget", type=non_negative_float, default=0.0, metavar="SECONDS",
                   help="also search cut trees with the engine in the loop (GA or SA, fitness = the metric, seeded with the "
                   "loss-based optima) for this many seconds (default 0: the candidates only)")
    r.add_argument("--select-search", choices=ENGINE_SEARCHES, default="ga", help="the engine-in-the-loop search (default ga)")
    r.add_argument("--select-partitions-only", action="store_true",
                   help="leave out the time-series baseline, which is otherwise a candidate too (one measured quantity): "
                   "chosen when it proves more, and then calibrated on the bound split alone")
    r.add_argument("--merge", choices=MERGES, help="engine merge policy of the reach runs (default: the engine's)")
    r.add_argument("--order", type=positive_int, help="Taylor order of the reach runs (default: the engine's)")
    r.add_argument("--neuron-slope", choices=("min-range", "secant"), help="order-1 neuron enclosures of the reach runs")
    r.add_argument("--jobs", type=non_negative_int, default=1, help="processes for the reach runs on this machine "
                   "(default 1: in this process, the engine on all cores; 0 = all cores; the output is the same)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_cluster_argument(p)
    t = p.add_argument_group("time method")
    t.add_argument("--weights", choices=("greedy", "milp"), default="greedy", help="weights that make the bound (default greedy)")
    t.add_argument("--milp-time-limit", type=non_negative_float, default=30.0,
                   help="also solve the exact MILP (HiGHS) within this many seconds and report both (0: skip; default 30)")
    p.set_defaults(func=run_calibrate)

    v = sub.add_parser("validity", help="coverage validity: mean test coverage over re-drawn splits, per method",
                       description="Re-draw the splits of TRAJ.npz REDRAWS times (seeds FIRST, FIRST + 1, ...), compute every "
                       "METHOD's bound on each draw and its coverage on that draw's test split. Split conformal promises "
                       "mean coverage >= 1 - alpha over the draws; prints and writes per method the mean, its standard "
                       "error and Monte Carlo 95 % interval, and whether the interval reaches 1 - alpha. Exit 1 when a "
                       "method's interval lies below it.")
    v.add_argument("--trajectories", required=True, help="trajectory file (.npz, sdcp.data format)")
    v.add_argument("--method", nargs="+", default=["dp-etdl-M3", "uniform-M3", "time", "union"], metavar="NAME",
                   help="bounds by `sdcp reproduce`'s names: SEARCH-LOSS-MM (e.g. dp-etdl-M3), uniform-MM, time, union "
                   "(default dp-etdl-M3 uniform-M3 time union)")
    v.add_argument("--redraws", type=_number(int, lambda n: n >= 2, "an integer >= 2"), default=500,
                   help="re-drawn splits, at least 2: a mean needs a spread to be compared with 1 - alpha (default 500)")
    v.add_argument("--over", metavar="VARIABLE", help="state variable of the regions of SEARCH-LOSS-MM and uniform-MM (default position; "
                   "time and union need none, so they run on any trajectory file)")
    v.add_argument("--alpha", type=level, default=0.05, help="miscoverage level alpha in (0, 1) (default 0.05)")
    v.add_argument("--first-seed", type=non_negative_int, default=1, help="seed of the first re-draw (default 1)")
    v.add_argument("--out", required=True, help="VALIDITY.json to write (atomically)")
    v.add_argument("--no-progress", action="store_true", help="no progress bar")
    v.add_argument("--jobs", type=non_negative_int, default=1, help="processes for the blocks of re-draws on this machine "
                   "(default 1: in this process; 0 = all cores; the output is the same)")
    add_cluster_argument(v)
    v.set_defaults(func=run_validity)

    c = sub.add_parser("coverage", help="coverage of BOUNDS.json on a trajectory file",
                       description="Fraction of the trajectories within the bound at every step, with its "
                       "Clopper-Pearson interval, and violation rates per region (or per step). A step where the bound "
                       "is null (no bound: no data seen there) is not covered. Exit status 1 when the covered fraction "
                       "is below 1 - alpha.")
    c.add_argument("--bounds", required=True, help="BOUNDS.json")
    c.add_argument("--trajectories", required=True, help="trajectory file (.npz); all of it is used")
    c.add_argument("--confidence", type=level, default=0.95, help="confidence of the interval (default 0.95)")
    c.add_argument("--out", help="also write the report as JSON")
    c.set_defaults(func=run_coverage)

    f = sub.add_parser("plot-bounds", help="figure: bounds along one trajectory (like the paper's figure 2(b))",
                       description="PNG of one trajectory's perception error with each bound along it "
                       "(regional bounds vs time-based bounds) and its position with the region edges.")
    f.add_argument("--trajectories", required=True, help="trajectory file (.npz)")
    f.add_argument("--bounds", required=True, action="append", help="BOUNDS.json (repeat for several)")
    f.add_argument("--label", action="append", help="legend label per --bounds (default: the method in the file)")
    f.add_argument("--index", type=non_negative_int, default=0, help="trajectory index in the file (default 0)")
    f.add_argument("--out", required=True, help="PNG to write")
    f.set_defaults(func=run_plot)


SELECT_ONLY = ("regions_range", "initial", "steps", "controller", "system", "box", "metric_variable", "merge", "order",
               "neuron_slope", "cluster")


def _method_options(args: argparse.Namespace) -> None:
    """Refuse the options the method does not use (they would be ignored without a word), then
    fill in their defaults: --search and --search-option go with state, --regions with state and uniform."""
    if args.select == "reach":
        return _select_options(args)
    given = [f"--{k.replace('_', '-')}" for k in SELECT_ONLY if getattr(args, k) not in (None, [])]
    given += [f"--{k.replace('_', '-')}" for k, default in (("metric", "max-set-size"), ("select_subsets", 4), ("select_budget", 0.0),
                                                              ("select_search", "ga"), ("jobs", 1), ("select_partitions_only", False))
              if getattr(args, k) != default]
    if given:
        raise InputError(f"{given[0]} goes with --select reach (the partition chosen by its reach set)")
    for flag in ("search", "loss"):
        if getattr(args, flag) is not None and len(getattr(args, flag)) > 1:
            raise InputError(f"--{flag} takes one value (several go with --select reach)")
        setattr(args, flag, getattr(args, flag)[0] if getattr(args, flag) else None)
    args.loss = args.loss or "etdl"
    uses = {"--search": ("state",), "--search-option": ("state",), "--regions": ("state", "uniform")}
    given = {"--search": args.search is not None, "--search-option": bool(args.search_option), "--regions": args.regions is not None}
    for flag, methods in uses.items():
        if given[flag] and args.method not in methods:
            raise InputError(f"{flag} does not apply to --method {args.method} (only to --method {' or '.join(methods)})")
    keys = [k for k, _ in args.search_option]
    if len(set(keys)) != len(keys):
        raise InputError(f"--search-option sets {next(k for k in keys if keys.count(k) > 1)} twice")
    args.search = args.search or "dp"
    args.regions = args.regions or 3


def _select_options(args: argparse.Namespace) -> None:
    if args.method != "state":
        raise InputError(f"--select reach chooses among state partitions: it goes with --method state, not {args.method}")
    if args.regions is not None:
        raise InputError("--select reach takes its candidates' M from --regions-range LO HI, not --regions")
    if args.alpha_split != "bonferroni":
        raise InputError("--select reach: only --alpha-split bonferroni (alpha/M per region or box)")
    lo, hi = args.regions_range or (2, 8)
    if lo > hi:
        raise InputError(f"--regions-range {lo} {hi}: LO must be at most HI")
    args.regions_range = (lo, hi)
    if args.system is None and args.box:
        raise InputError("--box goes with --system (Mountain Car takes --initial)")
    if args.system is not None and args.initial is not None:
        raise InputError("--initial goes with Mountain Car (no --system): with --system give --box NAME=LO,HI per state variable")
    for k in ("n_weights", "n_time_bound"):
        if getattr(args, k) is not None:
            raise InputError(f"--{k.replace('_', '-')} sizes the time baseline's splits: --select reach uses the region, bound and test splits")
    if args.search_option and (args.search is None or len(args.search) > 1):
        raise InputError("--search-option applies to one search: give one --search with it")


def run_calibrate(args: argparse.Namespace) -> int:
    _method_options(args)
    if args.select == "reach":
        return _calibrate_by_reach(args)
    check_paths([("--trajectories", args.trajectories)], [("--out", args.out)])
    traj = load(args.trajectories)
    sizes = {k: getattr(args, k) for k in ("n_test", "n_region", "n_bound", "n_weights", "n_time_bound") if getattr(args, k) is not None}
    by_step = args.method in ("time", "union")  # indexed by step: no state variable, any trajectory file
    if by_step and (args.over is not None or len(traj.measured) > 1):
        raise InputError(f"--method {args.method} takes one measured quantity and no --over: its bound is indexed by step, "
                         f"not by state (the file measures {', '.join(q['name'] for q in traj.measured)})")
    if not by_step and args.over is None and "position" not in traj.variables:
        raise InputError(f"the trajectories have no position: name the state variables to partition with --over "
                         f"(variables: {', '.join(traj.variables)})")
    over = [] if by_step else args.over or ["position"]
    for v in over:
        traj.state(v)  # an unknown variable is an error before any work
    domains = dict(args.domain)
    if set(domains) - set(over):
        raise InputError(f"--domain names {sorted(set(domains) - set(over))[0]!r}, which is not among --over {over}")
    if args.method in ("state", "uniform") and (len(over) > 1 or len(traj.measured) > 1):
        return _calibrate_partition(args, traj, over, domains, sizes)
    options: dict[str, Any] = dict(sizes)
    if args.method in ("state", "uniform"):
        domain = domains.get(over[0]) or traj.domain(over[0])
        if domain is None:
            raise InputError(f"no domain for state variable {over[0]!r}: give --domain {over[0]}=LO,HI")
        options.update(grid_cells=args.grid_cells or 180, unvisited=args.unvisited, decay=args.decay, domain=domain)
    if args.method == "state":
        options.update(alpha_split=args.alpha_split, split_units=args.split_units, search_options=dict(args.search_option))
    if args.method == "time":
        options.update(weights=args.weights, milp_time_limit=args.milp_time_limit)
    options["variable"] = None if by_step else over[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        bounds = calibrate(traj, args.method, alpha=args.alpha, seed=args.seed, search=args.search, loss=args.loss,
                           regions=args.regions, **options)
    for text in dict.fromkeys(str(w.message) for w in caught if "assume-zero" in str(w.message)):
        print(f"sdcp: warning: {text}", file=sys.stderr)
    if not bounds.finite:
        print(f"sdcp: warning: {bounds.unbounded()}: a reach set that enters such a region ends its subset (status no_bound)",
              file=sys.stderr)
    if not by_step:
        bounds.variable = over[0]
    _record_file(bounds, args.trajectories)
    bounds.save(args.out)
    info = bounds.info
    msg = f"{args.method}"
    if bounds.kind == "region":
        msg += f" M={bounds.regions}" + (f" {info['search']}+{info['loss_name']}" if args.method == "state" else "")
        msg += f": edges {[round(float(b), 4) for b in bounds.edges]}, eta {[round(float(e), 5) if math.isfinite(e) else None for e in bounds.eta]}"
        if "loss" in info:
            msg += f", loss {info['loss']:.6g}"
    else:
        msg += f": eta(t) in [{bounds.eta.min():.5g}, {bounds.eta.max():.5g}] over {bounds.eta.size} steps"
        if "milp" in info:
            msg += f", weights objective greedy {info['greedy']['quantile']:.6g} vs MILP {info['milp']['quantile']:.6g} ({'optimal' if info['milp'].get('optimal') else info['milp'].get('status')})"
    print(msg + _coverage_text(info))
    print(f"wrote {args.out}")
    return 0


def _record_file(bounds: Bounds, path: str) -> None:
    """Where the bound's data came from (REACH.json carries it on): the file and the sha256 of its bytes."""
    bounds.info["trajectories_file"] = str(path)
    bounds.info["trajectories_sha256"] = hashlib.sha256(read_bytes(path, "trajectory file")).hexdigest()


def _coverage_text(info: dict) -> str:
    if "coverage" not in info:
        return ""
    cov = info["coverage"]
    return f"; test coverage {cov['fraction']:.4f} [{cov['interval'][0]:.4f}, {cov['interval'][1]:.4f}] (n={cov['n_test']})"


def _calibrate_partition(args: argparse.Namespace, traj: Any, over: list[str], domains: dict, sizes: dict) -> int:
    if args.method == "uniform":
        raise InputError("boxes: use --method state --search uniform for the uniform product grid baseline")
    if args.alpha_split != "bonferroni":
        raise InputError("boxes: only --alpha-split bonferroni (alpha/M per box) is implemented")
    cal = PartitionCalibration(traj, over, regions=(args.regions,), alpha=args.alpha, seed=args.seed,
                               grid_cells=args.grid_cells or 24, domains=domains, unvisited=args.unvisited,
                               decay=args.decay, **sizes)
    bounds = cal.state(args.search, args.loss, args.regions, search_options=dict(args.search_option))
    _record_file(bounds, args.trajectories)
    bounds.save(args.out)
    info = bounds.info
    msg = (f"state M={bounds.regions} boxes over {', '.join(over)} {info['search']}+{info['loss_name']}: loss {info['loss']:.6g}, "
           f"eta in [{np.nanmin(np.where(np.isinf(bounds.eta), np.nan, bounds.eta)):.5g}, "
           f"{np.nanmax(np.where(np.isinf(bounds.eta), np.nan, bounds.eta)):.5g}], {info['unbounded_boxes']} boxes without a bound")
    print(msg + _coverage_text(info))
    print(f"wrote {args.out}")
    return 0


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.6g}"


def _calibrate_by_reach(args: argparse.Namespace) -> int:
    """--select reach: the verification setting, the candidates, the selection, then the calibration."""
    from ..mountain_car import default_controller_path
    from ..system import System
    from .select import Selection, Setting

    check_paths([("--trajectories", args.trajectories), ("--system", args.system), ("--controller", args.controller)],
                [("--out", args.out)])
    traj = load(args.trajectories)
    over = args.over or (["position"] if "position" in traj.variables else None)
    if over is None:
        raise InputError(f"the trajectories have no position: name the state variables to partition with --over "
                         f"(variables: {', '.join(traj.variables)})")
    for v in over:
        traj.state(v)
    if len(set(over)) != len(over):
        raise InputError(f"--over names {next(v for v in over if over.count(v) > 1)} twice")
    domains = dict(args.domain)
    if set(domains) - set(over):
        raise InputError(f"--domain names {sorted(set(domains) - set(over))[0]!r}, which is not among --over {over}")
    steps = args.steps if args.steps is not None else traj.horizon
    options = {k: v for k, v in (("order", args.order), ("neuron_slope", args.neuron_slope)) if v is not None}
    engine = dict(metric=args.metric, variable=args.metric_variable or "", merge=args.merge, options=options)
    if args.system is None:
        setting = Setting.mountain_car(args.controller or str(default_controller_path()), tuple(args.initial or (-0.51, -0.49)),
                                       steps, args.select_subsets, **engine)
    else:
        box = dict(args.box)
        if len(box) != len(args.box):
            raise InputError("--box names a variable twice")
        system = System.load(args.system, controller=args.controller)
        setting = Setting(system, box, {system.variables[0]: args.select_subsets}, steps, system_file=args.system, **engine)
    sizes = {k: getattr(args, k) for k in ("n_test", "n_region", "n_bound") if getattr(args, k) is not None}
    ex = executor(args.cluster, progress=not args.no_progress, jobs=args.jobs)
    lo, hi = args.regions_range
    sel = Selection(traj, setting, over, regions=range(lo, hi + 1), searches=args.search, losses=args.loss or ("el", "etdl"),
                    alpha=args.alpha, seed=args.seed, grid_cells=args.grid_cells, domains=domains, unvisited=args.unvisited,
                    decay=args.decay, search_options=dict(args.search_option), executor=ex, progress=not args.no_progress,
                    baseline=not args.select_partitions_only, **sizes)
    choice = sel.select(args.select_budget, args.select_search)
    bounds = sel.calibrate(choice)
    bounds.info["selection"]["ran_on"] = ex.describe()
    if not bounds.finite:
        print(f"sdcp: warning: {bounds.unbounded()}: a reach set that enters such a region ends its subset (status no_bound)",
              file=sys.stderr)
    _record_file(bounds, args.trajectories)
    bounds.save(args.out)
    s = bounds.info["selection"]
    ranked = sorted((c for c in s["candidates"] if c["value"] is not None), key=lambda c: (-c["steps_reached"], c["value"] * (-1 if args.metric == "margin" else 1)))
    print(f"selected by reach ({args.metric} of {setting.variable}, {setting.steps} steps, {args.select_subsets} subsets, eta of the "
          f"region split): {s['chosen']} {_fmt(s['chosen_value'])} ({s['chosen_steps_reached']} steps reached) among "
          f"{len(s['candidates'])} candidates in {s['seconds']:.1f} s; next: "
          + ", ".join(f"{c['name']} {c['value']:.6g}" for c in ranked[1:4] if c["name"] != s["chosen"]))
    print(f"calibrated on the bound split: {bounds.kind} M={bounds.regions}" + _coverage_text(bounds.info))
    print(f"wrote {args.out}")
    return 0


def run_validity(args: argparse.Namespace) -> int:
    from .validity import method_bound, redraw_validity

    check_paths([("--trajectories", args.trajectories)], [("--out", args.out)])
    trajs = load(args.trajectories)
    methods = list(dict.fromkeys(args.method))
    calibration = _validity_regions(args, trajs, [n for n in methods if n not in ("time", "union")])
    with warnings.catch_warnings():  # every name parses and calibrates before any task starts
        warnings.simplefilter("ignore")
        from .calibrate import Calibration

        cal = Calibration(trajs, alpha=args.alpha, seed=args.first_seed, **calibration)
        for name in methods:
            method_bound(cal, name)
    ex = executor(args.cluster, progress=not args.no_progress, jobs=args.jobs)
    result = redraw_validity(trajs, methods, args.redraws, alpha=args.alpha, first_seed=args.first_seed, executor=ex,
                             calibration=calibration)
    summary = result.summary()
    write_json(args.out, {"what": "test coverage over re-drawn splits", "trajectories": str(args.trajectories),
                          "alpha": args.alpha, "target": 1 - args.alpha, "redraws": args.redraws, "first_seed": args.first_seed,
                          "methods": summary, "coverage": {k: c.tolist() for k, c in result.coverage.items()},
                          "ran_on": ex.describe()})
    for name, m in summary.items():
        lo, hi = m["interval"]
        interval = "-" if lo is None else f"[{lo:.4f}, {hi:.4f}]"
        if m["no_bound_redraws"] == args.redraws and m["mean"] == 0:  # no bound is no coverage, never a success
            print(f"{name}: no bound on any of the {args.redraws} re-draws (too few trajectories for its level): "
                  f"no coverage, BELOW {1 - args.alpha:g}")
            continue
        print(f"{name}: mean coverage {m['mean']:.4f} (95% Monte Carlo interval {interval}, min {m['min']:.4f}) "
              f"{'>=' if m['holds'] else 'BELOW'} {1 - args.alpha:g}"
              + (f"; no bound somewhere on {m['no_bound_redraws']} of {args.redraws} re-draws (not covered there)"
                 if m["no_bound_redraws"] else ""))
    return 0 if all(m["holds"] for m in summary.values()) else 1


def _validity_regions(args: argparse.Namespace, trajs: Any, regional: list[str]) -> dict[str, Any]:
    """Calibration's options for the methods with regions: their state variable and its domain.
    Time and union bounds are indexed by step: with those alone any trajectory file will do."""
    if not regional:
        if args.over is not None:
            raise InputError("--over names the state variable of regions: --method time and union have none")
        return {"variable": None}
    variable = args.over or ("position" if "position" in trajs.variables else None)
    if variable is None:
        raise InputError(f"--method {regional[0]}: the trajectories have no position: name the state variable of the regions "
                         f"with --over (variables: {', '.join(trajs.variables)})")
    trajs.state(variable)  # an unknown name is one line
    domain = trajs.domain(variable)
    if domain is None:
        raise InputError(f"--method {regional[0]}: no domain for state variable {variable!r}: record meta \"domains\" in the file")
    return {"variable": variable, "domain": domain}


def run_coverage(args: argparse.Namespace) -> int:
    check_paths([("--bounds", args.bounds), ("--trajectories", args.trajectories)], [("--out", args.out)])
    bounds = Bounds.load(args.bounds)
    report = coverage(bounds, load(args.trajectories), confidence=args.confidence)
    d = report.to_dict()
    what = {"region": "region", "partition": "box"}.get(bounds.kind, "step")
    worst = int(report.violation_rate.argmax())
    if not np.isfinite(bounds.eta).any():  # no bound is no coverage, never a success
        print(f"no bound: {bounds.unbounded()}; no trajectory is covered (coverage 0/{d['n_test']}), target {d['target']:.4f}")
    else:
        print(f"coverage {d['fraction']:.4f} ({d['covered']}/{d['n_test']}), {100 * args.confidence:g}% interval "
              f"[{d['interval'][0]:.4f}, {d['interval'][1]:.4f}], target {d['target']:.4f}; "
              f"highest violation rate {report.violation_rate[worst]:.4f} at {what} {worst + (bounds.kind != 'time')}"
              + (f"; {report.no_bound} trajectories meet a {what} without a bound (null: no data seen there), "
                 "counted as not covered" if report.no_bound else ""))
    if args.out:
        write_json(args.out, d)
    return 0 if d["fraction"] >= d["target"] else 1


def run_plot(args: argparse.Namespace) -> int:
    from .figure import plot_bounds_along_trajectory

    check_paths([("--trajectories", args.trajectories)] + [("--bounds", b) for b in args.bounds], [("--out", args.out)])
    bounds = [Bounds.load(b) for b in args.bounds]
    for b in bounds:
        if b.kind == "partition" or b.variable != "position":
            raise InputError(f"plot-bounds draws region bounds over position and time bounds, not a {b.kind} bound over "
                             f"{', '.join(b.variables) or b.variable}")
    labels = args.label or [
        (f"{b.info.get('method', b.kind)}" + (f" M={b.regions}" if b.kind == "region" else "")) for b in bounds
    ]
    if len(labels) != len(bounds):
        raise InputError(f"give one --label per --bounds ({len(bounds)}), got {len(labels)}")
    plot_bounds_along_trajectory(load(args.trajectories), args.index, bounds, labels, args.out)
    print(f"wrote {args.out}")
    return 0
