"""`sdcp example NAME DIR`: write a worked example's files into a folder (they ship in the wheel).

`byo` is docs/bring-your-own.md's closed loop (a double integrator: its SYSTEM.json). The files
are the checkout's `examples/`, which pyproject.toml maps to the package data folder
`sdcp/examples/` (as `models/`); from a source tree that no install maps, the checkout's folder.
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

from .errors import InputError
from .io import atomic_write

# name -> (folder under examples/, what it is)
EXAMPLES = {"byo": ("byo", "docs/bring-your-own.md's double integrator: double_integrator.system.json")}


def examples_dir() -> Path:
    """The shipped examples: package data `sdcp/examples`, else the checkout's `examples/`."""
    shipped = Path(str(resources.files("sdcp") / "examples"))
    return shipped if shipped.is_dir() else Path(__file__).resolve().parent.parent / "examples"


def files(name: str) -> list[Path]:
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r} (known: {', '.join(EXAMPLES)})")
    folder = examples_dir() / EXAMPLES[name][0]
    found = sorted(p for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
    if not found:
        raise InputError(f"example {name!r}: its files are not in {folder} (a broken install?)")
    return found


def write(name: str, out: str | Path) -> list[Path]:
    """Copy the example's files into `out` (made if missing); an existing file there is never written over."""
    src = files(name)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    clash = [out / p.name for p in src if (out / p.name).exists()]
    if clash:
        raise InputError(f"{clash[0]} exists: nothing written (remove it or choose another folder)")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for p in src:
        data = p.read_bytes()
        written.append(atomic_write(out / p.name, lambda f, data=data: f.write(data)))
    return written


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("example", help="write a worked example's files into a folder (byo: docs/bring-your-own.md)",
                       description="Write the files of a worked example into DIR (made if missing; an existing file is "
                       "never written over). " + "; ".join(f"{k}: {v[1]}" for k, v in EXAMPLES.items()) + ".")
    p.add_argument("name", choices=sorted(EXAMPLES), help="the example")
    p.add_argument("dir", metavar="DIR", help="the folder to write into")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for path in write(args.name, args.dir):
        print(f"wrote {path}")
    return 0
