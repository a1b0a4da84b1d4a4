"""`sdcp import-trajectories`: a CSV log (one row per step) into a TRAJ.npz trajectory file.

The CSV has a header naming its columns; each row is one step of one trajectory: a trajectory id,
a step number, the true state, the estimates and optionally the controls. Rows may come in any
order; a trajectory's steps must be exactly 0..L (contiguous, no repeats), every used cell a finite
number. Trajectories shorter than the longest are padded with NaN and recorded in `lengths`.
The control at a trajectory's last step is not part of it (controls hold steps 0..L-1), so it may
be left empty there.
"""

from __future__ import annotations

import argparse
import csv
import math
from typing import Any

import numpy as np

from .cli import named_interval
from .data import TrajectorySet
from .errors import InputError
from .io import check_paths, input_file
from .measured import check_name, parse
from .resources import check_memory


def _number(text: str, where: str) -> float:
    try:
        # float() also reads other scripts' digits ('\u0661' is 1) and '1_000': a log holds ASCII numbers
        if not text.isascii() or "_" in text:
            raise ValueError
        x = float(text)
    except ValueError:
        raise InputError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{where}: not a finite number: {text!r}")
    return x


def read_csv(
    path: str,
    states: list[str],
    estimates: list[tuple[str, str]],
    *,
    controls: list[str] = (),
    id_column: str = "trajectory",
    step_column: str = "step",
    domains: dict[str, tuple[float, float]] | None = None,
) -> TrajectorySet:
    """Read the CSV at `path`: state columns `states`, estimate columns with what they measure
    (name, expression over the states), control columns; InputError names the first problem."""
    for v in states:
        check_name(v, "state variable name")
    if not states:
        raise InputError("give at least one state column (--states)")
    if not estimates:
        raise InputError("give at least one estimate column (--estimates NAME=EXPR)")
    for name, expr in estimates:
        check_name(name, "estimate name")
        parse(expr, states)
    for v, (lo, hi) in (domains or {}).items():
        if v not in states:
            raise InputError(f"--domain names {v!r}, which is not a state column ({', '.join(states)})")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"domain of {v} must be two increasing finite numbers, got {lo}, {hi}")
    wanted = [id_column, step_column, *states, *(e for e, _ in estimates), *controls]
    if len(set(wanted)) != len(wanted):
        raise InputError(f"a column is named twice among {wanted}")
    input_file(path, "CSV file")  # a FIFO would block forever, a device never end
    try:
        # utf-8-sig: a byte order mark (spreadsheets write one) is not part of the first column's name
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise InputError(f"{path}: empty file (no header)")
            header = [h.strip() for h in header]
            missing = [c for c in wanted if c not in header]
            if missing:
                raise InputError(f"{path}: unknown column {missing[0]!r} (header: {', '.join(header)})")
            twice = [c for c in wanted if header.count(c) > 1]
            if twice:  # which of the two columns is meant? (index() would take the first silently)
                raise InputError(f"{path}: column {twice[0]!r} appears {header.count(twice[0])} times in the header")
            col = {c: header.index(c) for c in wanted}
            rows: dict[str, dict[int, list[str]]] = {}
            for row in reader:
                line = reader.line_num  # the line the row ends on (a quoted cell may hold line breaks)
                if not row:
                    continue
                if len(row) != len(header):
                    raise InputError(f"{path} line {line}: {len(row)} fields, the header has {len(header)}")
                step_text = row[col[step_column]].strip()
                if not (step_text.isascii() and step_text.isdigit()):  # '\u00b2'.isdigit() is True, int() refuses it
                    raise InputError(f"{path} line {line}: step must be a non-negative integer, got {step_text!r}")
                steps = rows.setdefault(row[col[id_column]].strip(), {})
                if int(step_text) in steps:
                    raise InputError(f"{path} line {line}: trajectory {row[col[id_column]].strip()!r} repeats step {int(step_text)}")
                steps[int(step_text)] = [row[col[c]].strip() for c in wanted[2:]] + [str(line)]
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file ({e.reason})") from None
    except csv.Error as e:  # a cell beyond csv's field size limit, a NUL byte ...
        raise InputError(f"{path} line {reader.line_num}: not readable as CSV ({e})") from None
    if not rows:
        raise InputError(f"{path}: no data rows")
    ids = list(rows)
    for tid in ids:
        steps = rows[tid]
        if max(steps) != len(steps) - 1:  # distinct steps >= 0 are 0..L exactly when the largest is count - 1
            gap = next(t for t in range(len(steps) + 1) if t not in steps)
            raise InputError(f"{path}: trajectory {tid!r} misses step {gap} (steps must run 0, 1, 2, ... without gaps)")
    lengths = np.array([len(rows[i]) - 1 for i in ids], dtype=np.int64)
    t1 = int(lengths.max()) + 1
    n, nx, ne, nc = len(ids), len(states), len(estimates), len(controls)
    # Every trajectory is padded to the longest (the file format is dense): a log of one long and
    # many short trajectories is small as text and huge as arrays. 8 bytes a cell, and the check's
    # few temporary masks (data.validate).
    check_memory(12 * n * t1 * (nx + ne + nc),
                 f"{path}: {n} trajectories, each padded to the longest ({t1 - 1} steps; {int(lengths.sum()) + n} rows given),")
    x, y, u = np.full((n, t1, nx), np.nan), np.full((n, t1, ne), np.nan), np.full((n, t1 - 1, nc), np.nan)
    for j, tid in enumerate(ids):
        steps = rows[tid]
        for t, cells in steps.items():
            # the control at the last step is not part of the trajectory (controls hold steps 0..L-1)
            used = nx + ne + (nc if t < lengths[j] else 0)
            values = [_number(cells[c], f"{path} line {cells[-1]} column {wanted[2 + c]}") for c in range(used)]
            x[j, t], y[j, t] = values[:nx], values[nx:nx + ne]
            if t < lengths[j]:
                u[j, t] = values[nx + ne:]
    meta: dict[str, Any] = {
        "source": f"sdcp import-trajectories {path}",
        "variables": list(states),
        "measured": [{"name": e, "expr": expr} for e, expr in estimates],
        "controls": list(controls),
        "trajectory_ids": ids,
    }
    if domains:
        meta["domains"] = {k: list(v) for k, v in domains.items()}
    return TrajectorySet(x, y, u, lengths, meta)


def _estimate(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=EXPR (e.g. y=position), got {text!r}")
    name, expr = text.split("=", 1)
    return name.strip(), expr.strip()


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "import-trajectories",
        help="read a CSV log (one row per step) into a trajectory file (.npz)",
        description="Each CSV row is one step: trajectory id, step, state columns, estimate columns "
        "(and control columns). Column names come from the header. Steps must run 0, 1, 2, ... per "
        "trajectory; shorter trajectories are padded and recorded in lengths. Each estimate says "
        "which linear expression of the state it measures (NAME=EXPR: y=position, d=x-y, z=0.5*x+0.5*y).",
    )
    p.add_argument("--csv", required=True, help="CSV file with a header row")
    p.add_argument("--states", nargs="+", required=True, metavar="COLUMN", help="true state columns (the state variables)")
    p.add_argument("--estimates", nargs="+", required=True, type=_estimate, metavar="NAME=EXPR",
                   help="estimate columns and what each measures (a linear expression of the state variables)")
    p.add_argument("--controls", nargs="*", default=[], metavar="COLUMN", help="control columns (optional)")
    p.add_argument("--id-column", default="trajectory", help="trajectory id column (default trajectory)")
    p.add_argument("--step-column", default="step", help="step number column (default step)")
    p.add_argument("--domain", action="append", type=named_interval, default=[], metavar="NAME=LO,HI",
                   help="domain of a state variable, recorded for calibration (repeatable)")
    p.add_argument("--out", required=True, help="TRAJ.npz to write (atomically)")
    p.set_defaults(func=run_import)


def run_import(args: argparse.Namespace) -> int:
    check_paths([("--csv", args.csv)], [("--out", args.out)])  # by file, not by spelling: a link to the CSV is the CSV
    domains = dict(args.domain)
    if len(domains) != len(args.domain):
        raise InputError("a --domain variable is given twice")
    traj = read_csv(args.csv, args.states, args.estimates, controls=args.controls, id_column=args.id_column,
                    step_column=args.step_column, domains=domains)
    traj.save(args.out)
    print(f"{traj.n} trajectories of at most {traj.horizon} steps, states {', '.join(traj.variables)}, "
          f"estimates {', '.join(q['name'] + '=' + q['expr'] for q in traj.measured)}")
    print(f"wrote {args.out}")
    return 0
