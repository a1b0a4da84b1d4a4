"""The `sdcp` command line. Each area of the package registers its own subcommands.

Errors in user input (sdcp.errors.InputError, missing files, bad values) print one line and exit 2;
no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from . import __version__
from .errors import InputError

# Modules that define `register(subparsers)`; each adds its subcommands with `func=handler`.
_COMMAND_MODULES = (
    "sdcp.mountain_car.commands",
    "sdcp.conformal.commands",
    "sdcp.verify.commands",
    "sdcp.experiments.commands",
)


def _available(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # its parent package is not there
        return False


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sdcp",
        description="State-dependent conformal perception bounds and reachability for neural closed loops.",
    )
    parser.add_argument("--version", action="version", version=f"sdcp {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        if _available(name):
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
    except (InputError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        print(f"sdcp: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sdcp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
