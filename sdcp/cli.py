"""The `sdcp` command line. Each area of the package registers its own subcommands.

Errors in user input (sdcp.errors.InputError, missing files, bad values) print one line and exit 2;
no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from . import __version__

# Each area registers its own subcommands with `register(subparsers)` (handlers set `func=`).
_COMMAND_MODULES = (
    "sdcp.mountain_car.commands",
    "sdcp.csv_import",
    "sdcp.conformal.commands",
    "sdcp.verify.commands",
    "sdcp.experiments.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sdcp",
        description="State-dependent conformal perception bounds and reachability for neural closed loops.",
    )
    parser.add_argument("--version", action="version", version=f"sdcp {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as e:  # InputError is a ValueError; bad files are OSErrors
        print(f"sdcp: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sdcp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
