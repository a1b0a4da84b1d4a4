"""`sdcp perception-figure`: Mountain Car's own subcommand. The commands every world shares (collect,
train-controller, train-perception, models, systems) are sdcp.world.commands; Mountain Car's side of
them is sdcp.mountain_car.world."""

from __future__ import annotations

import argparse

from ..cli import positive_int
from ..io import check_paths


def _figure(args: argparse.Namespace) -> int:
    from ..data import load
    from .figures import plot_perception_errors, region_error_table

    check_paths([("trajectories", args.trajectories)], [("--out", args.out)])
    trajs = load(args.trajectories)
    plot_perception_errors(trajs, args.out, max_trajectories=args.max_trajectories)
    print(f"wrote {args.out}")
    for row in region_error_table(trajs):
        print(row)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perception-figure", help="plot perception error against position and time (paper fig. 2a) and print per-region quantiles")
    p.add_argument("trajectories", help="trajectory file (.npz) from sdcp collect")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--max-trajectories", type=positive_int, default=500, help="trajectories whose steps make the quantile bands (default 500)")
    p.set_defaults(func=_figure)
