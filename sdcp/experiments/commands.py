"""`sdcp reproduce`: the paper's Table 1 for this project, with figures."""

from __future__ import annotations

import argparse
import dataclasses

from ..cli import non_negative_float, non_negative_int, positive_int
from ..cluster import add_argument as add_cluster_argument, executor
from ..errors import InputError
from ..io import check_outside
from ..resources import check_memory
from .reproduce import Config, reproduce

# `--draws` alone: enough draws that a 1 % paired difference shows (the ratio's sd over draws is ~1-2 %)
DEFAULT_DRAWS = 20
QUICK_DRAWS = 5


def time_line(t: dict) -> str:
    """What the run cost, each figure saying what it sums."""
    return (f"compute {t['total_compute_s']:.0f} s (the stages' units of work added up, each worker's time counted, "
            f"earlier invocations in this folder included; summary.json's timings per stage); wall time of this invocation "
            f"{t['this_invocation_s']:.0f} s")


def draws(args: argparse.Namespace) -> int:
    """--draws K; --draws alone: the default K (fewer with --quick)."""
    if args.draws == -1:  # argparse passes `const` unconverted
        return QUICK_DRAWS if args.quick else DEFAULT_DRAWS
    return int(args.draws)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reproduce",
        help="run the whole pipeline and print the paper's Table 1 for this project",
        description="Collect trajectories with the shipped models, compute every conformal bound (uniform M = 1..7; "
        "GA/SA/DE/DP x EL/ETDL, M = 2..7; the time-series baseline; the union bound), reach tubes for each, the merge "
        "comparison, the engine-model gap against adversarial lower bounds, and write table.md, table.csv, summary.json "
        "and PNG figures to --out. An interrupted run resumes from what it finished. --system pendulum runs the pendulum study "
        "on the image-based inverted pendulum (time / union / 1-D theta / 2-D (theta, theta_dot) bounds, reach sets at "
        "order 1 with the secant neuron slope, "
        "verdicts on its safe box, merge comparison, gap to adversarial lower bounds; --controller, --perception, --resolution "
        "and --subsets are Mountain Car's).",
    )
    p.add_argument("--system", choices=tuple(STUDIES), default="mountain_car",
                   help="case study (default mountain_car; pendulum: the image-based pendulum study, see sdcp/experiments/pendulum_study.py)")
    p.add_argument("--out", default="reproduce-out", help="output folder (default reproduce-out)")
    p.add_argument("--quick", action="store_true", help="fewer trajectories, subsets and configurations (a few minutes); says what it left out")
    p.add_argument("--controller", help="controller (Verisig YAML; default: the shipped controller.yml, see `sdcp models`)")
    p.add_argument("--perception", help="perception CNN .npz (ours or the authors'; default: the shipped one, see `sdcp models`)")
    p.add_argument("--resolution", nargs=2, type=positive_int, metavar=("H", "W"), help="perception resolution (default: the CNN's)")
    p.add_argument("--jobs", type=non_negative_int, default=0, help="workers on this machine: engine threads, and processes for the Python units (trajectory blocks, bound configurations, lower-bound searches) (0 = all cores; 1 = all in this process)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    p.add_argument("--trajectories", type=positive_int, help="number of trajectories to collect (default 4000; quick 1000; pendulum 2000; quick 600)")
    p.add_argument("--subsets", type=positive_int, help="initial subsets of the verification set (default 200; quick 20)")
    p.add_argument("--motion-blur", type=non_negative_float, default=0.0, metavar="K",
                   help="collect with speed-dependent blur d = 0.005 + K |v| and add a section: best 1-D partitions on position "
                   "against 2-D (position, velocity) partitions with the same M, and the figure partition_pv.png (default 0: none)")
    p.add_argument("--draws", type=positive_int, nargs="?", const=-1, default=0, metavar="K",
                   help="then re-draw the calibration/test split K times (the trajectories stay; split seeds SEED..SEED+K-1, "
                   "the first is the table's), recompute every bound and reach set on each, and add a section: per method "
                   "the mean and sd of the max set size and of the test coverage, and paired with the time-based baseline "
                   f"the mean ratio, its 95 %% interval and in how many draws it was smaller (ties where the interval holds 1); "
                   f"each draw is one unit of work (--jobs, --cluster); K defaults to {DEFAULT_DRAWS} (--quick: {QUICK_DRAWS})")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_cluster_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The study of --system (sdcp.experiments.study: one pipeline, a configuration per world)."""
    summary = STUDIES[args.system](args)
    with open(f"{args.out}/table.md", encoding="utf-8") as f:
        print(f.read())
    print(time_line(summary["timings"]) + f"; outputs in {args.out}/ (table.md, table.csv, summary.json, {', '.join(summary['figures'].values())})")
    return 0


def run_mountain_car(args: argparse.Namespace) -> dict:
    from ..mountain_car import default_controller_path
    from ..world.collect import collect_bytes
    from ..mountain_car.perception import default_perception_path
    from ..verify.commands import REACH_BYTES_PER_SUBSET_STEP

    check_outside(args.out, [("--controller", args.controller or default_controller_path()),
                             ("the perception CNN", default_perception_path(tuple(args.resolution) if args.resolution else None))])
    overrides = {"seed": args.seed}
    if args.controller:
        overrides["controller"] = args.controller
    if args.perception:
        overrides["perception"] = args.perception
    if args.resolution:
        if min(args.resolution) < 8:
            raise InputError(f"--resolution {args.resolution}: height and width must be at least 8 pixels")
        overrides["resolution"] = tuple(args.resolution)
    if args.trajectories is not None:
        if args.trajectories < 20:
            raise InputError("--trajectories must be at least 20")
        overrides["n_trajectories"] = args.trajectories
    if args.subsets is not None:
        if args.subsets < 1:
            raise InputError("--subsets must be positive")
        overrides["subsets"] = args.subsets
    if args.motion_blur:
        overrides["motion_blur"] = args.motion_blur
    config = Config.quick_config(**overrides) if args.quick else dataclasses.replace(Config(), **overrides)
    check_memory(collect_bytes(config.n_trajectories, config.steps), f"--trajectories {config.n_trajectories} of {config.steps} steps")
    subsets = max(config.subsets, config.tube_subsets)
    check_memory(REACH_BYTES_PER_SUBSET_STEP * subsets * (config.steps + 1), f"{subsets} subsets x {config.steps + 1} steps")
    ex = executor(args.cluster, progress=not args.no_progress, jobs=args.jobs)
    return reproduce(config, args.out, jobs=args.jobs, progress=not args.no_progress, executor=ex, draws=draws(args))


def run_pendulum(args: argparse.Namespace) -> dict:
    from ..world import shipped
    from .pendulum_study import Config, run_study

    given = [f"--{k}" for k in ("controller", "perception", "resolution", "subsets") if getattr(args, k) is not None]
    if args.motion_blur:  # Mountain Car's speed-dependent blur; the pendulum study has its own exposure
        given.append("--motion-blur")
    if given:
        raise InputError(f"{', '.join(given)}: not available with --system pendulum (Mountain Car's options: the study uses the shipped pendulum models and its own blur)")
    check_outside(args.out, [("the pendulum system", shipped.system_path("pendulum"))])
    overrides: dict = {"seed": args.seed}
    if args.trajectories is not None:
        if args.trajectories < 100:
            raise InputError("--trajectories must be at least 100 for --system pendulum")
        overrides["n_trajectories"] = args.trajectories
    config = Config.quick_config(**overrides) if args.quick else dataclasses.replace(Config(), **overrides)
    ex = executor(args.cluster, progress=not args.no_progress, jobs=args.jobs)
    return run_study(config, args.out, jobs=args.jobs, progress=not args.no_progress, executor=ex, draws=draws(args))


# --system NAME -> its study (runs it and returns summary.json's content)
STUDIES = {"mountain_car": run_mountain_car, "pendulum": run_pendulum}
