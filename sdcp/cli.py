"""The `sdcp` command line. Each area of the package registers its own subcommands.

Exit status: 0 done; 1 a check failed (e.g. `sdcp coverage` below target); 2 bad input
(sdcp.errors.InputError, missing files, bad values: one line `sdcp: error: ...`, no traceback, nothing
written); 3 the engine finished but some subset did not (`sdcp verify`: status != ok); 130 interrupted;
141 the reader of the output went away (`sdcp models | head -1`: quietly, as other tools).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from . import __version__

# Each area registers its own subcommands with `register(subparsers)` (handlers set `func=`).
_COMMAND_MODULES = (
    "sdcp.world.commands",
    "sdcp.mountain_car.commands",
    "sdcp.csv_import",
    "sdcp.conformal.commands",
    "sdcp.verify.commands",
    "sdcp.experiments.commands",
    "sdcp.plot",
    "sdcp.example",
    "sdcp.arch.commands",
)


def _number(kind: type, test: Callable[[float], bool], rule: str) -> Callable[[str], Any]:
    """An argparse type: `kind(text)` that passes `test` (and is finite), else a one-line usage error."""
    def parse(text: str) -> Any:
        try:
            v = kind(text)
            ok = math.isfinite(v) and test(v)
        except (ValueError, OverflowError):  # OverflowError: an integer beyond the doubles (isfinite converts it)
            ok = False
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text[:40]!r}")
        return v
    parse.__name__ = rule  # argparse names the type in its messages
    return parse


positive_int = _number(int, lambda v: v >= 1, "a positive integer")
non_negative_int = _number(int, lambda v: v >= 0, "a non-negative integer")
def _written_float(text: str) -> float:
    """float(text), refusing a decimal that its double would change (an initial box or a domain is
    passed on, and proved, as the double: 0.09999999999999999167 would become 0.1; see io.number)."""
    from .io import Inexact, decimal_float

    v = decimal_float(text.strip())
    if isinstance(v, Inexact):
        raise argparse.ArgumentTypeError(f"{text[:40]!r} has more digits than a double holds (it would be taken as {float(v)!r}, "
                                         "another number): write it with at most 15 significant digits")
    return float(v)


finite_float = _number(_written_float, lambda v: True, "a finite number")
positive_float = _number(float, lambda v: v > 0, "a positive number")
non_negative_float = _number(float, lambda v: v >= 0, "a non-negative number")
level = _number(float, lambda v: 0 < v < 1, "a number in (0, 1)")
# a learning rate: above 1 Adam's steps leave float32 (1e300 fails inside torch)
learning_rate = _number(float, lambda v: 0 < v <= 1, "a number in (0, 1]")


def named_interval(text: str) -> tuple[str, tuple[float, float]]:
    """An argparse type for NAME=LO,HI (a variable's domain or initial interval), LO <= HI finite."""
    try:
        name, rest = text.split("=", 1)
        lo, hi = (finite_float(v) for v in rest.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=LO,HI (e.g. velocity=-0.07,0.07), got {text!r}") from None
    except argparse.ArgumentTypeError as e:  # a number that is not one, or one a double would change
        raise argparse.ArgumentTypeError(f"expected NAME=LO,HI (e.g. velocity=-0.07,0.07), got {text!r}: {e}") from None
    if not (name.strip() and lo <= hi):
        raise argparse.ArgumentTypeError(f"expected NAME=LO,HI with LO <= HI, got {text!r}")
    if not math.isfinite(hi - lo):  # grids divide the width: it overflows to infinity here
        raise argparse.ArgumentTypeError(f"the width HI - LO of {text!r} is not finite (beyond 1.8e308)")
    return name.strip(), (lo, hi)
def system_options(args: argparse.Namespace, command: str) -> None:
    """Options of `command` whose default depends on `--system` default to None: fill them from the
    world's table (sdcp.world.registry.World.defaults[command]); one that another world has, given but
    absent from this world's table, does not apply to it and is refused (InputError)."""
    from .errors import InputError
    from .world.registry import get_world, worlds

    mine = get_world(args.system).defaults.get(command, {})
    for name in sorted(set(mine).union(*(w.defaults.get(command, {}) for w in worlds()))):
        value = getattr(args, name, None)
        if name not in mine:
            if value is not None:
                raise InputError(f"--{name.replace('_', '-')} does not apply to --system {args.system}")
        elif value is None:
            setattr(args, name, mine[name])


class _Parser(argparse.ArgumentParser):
    """A usage error is bad input like any other: one line `sdcp: error: ...`, exit 2 (see `main`)."""

    def error(self, message: str) -> NoReturn:
        from .errors import InputError

        command = self.prog.removeprefix("sdcp").strip()
        raise InputError(f"{command + ': ' if command else ''}{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sdcp",
        description="State-dependent conformal perception bounds and reachability for neural closed loops.",
    )
    parser.add_argument("--version", action="version", version=f"sdcp {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _warning_line(previous: Callable[..., None]) -> Callable[..., None]:
    """showwarning that prints sdcp's ClaimWarning as one line `sdcp: warning: ...` on stderr and
    hands every other warning to `previous` (what was installed before)."""
    from .errors import ClaimWarning

    def show(message: Any, category: type, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
        if issubclass(category, ClaimWarning):
            print("sdcp: warning: " + " ".join(str(message).split()), file=sys.stderr)
        else:
            previous(message, category, filename, lineno, file, line)
    show.sdcp = True  # type: ignore[attr-defined]
    return show


def _stdout_gone() -> None:
    """Stdout's reader has gone: end quietly, as command-line tools do on EPIPE. Stdout is pointed at
    /dev/null so that the interpreter's last flush has nowhere to fail ("Exception ignored ...")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass  # stdout is not a file (captured in-process): nothing to redirect


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    if not getattr(warnings.showwarning, "sdcp", False):
        warnings.showwarning = _warning_line(warnings.showwarning)
    try:
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):
            parser.print_help()
            return 0
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that left (`sdcp models | head -1`) is met here, not at exit
        return code
    except BrokenPipeError:
        _stdout_gone()
        return 141  # 128 + SIGPIPE: what a shell reports for a tool the closed pipe stopped
    except (ValueError, OSError) as e:  # InputError is a ValueError; bad files are OSErrors
        print("sdcp: error: " + " ".join(str(e).split()), file=sys.stderr)  # one line, whatever the message holds
        return 2
    except KeyboardInterrupt:
        print("sdcp: interrupted", file=sys.stderr)
        if "ray" in sys.modules:
            # Every file sdcp wrote is complete (atomic writes), so nothing is lost by skipping the
            # interpreter's shutdown, where Ray 2.61 can abort on a task cancelled mid-reply and turn
            # the exit status into 1. Ray's own processes share the driver's fate.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        return 130


if __name__ == "__main__":
    sys.exit(main())
