"""Compare two output folders file by file, timings aside (they differ between any two runs)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

# Keys that hold wall-clock times (`*_s`, `*seconds`), thread counts or where a stage ran:
# everything else must match.
OTHER_TIMING_KEYS = {"threads", "timings", "ran_on"}


def _timing(key: str) -> bool:
    return key.endswith(("_s", "seconds")) or key in OTHER_TIMING_KEYS


def _strip(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if not _timing(k)}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def comparable(path: Path) -> Any:
    """The file's content without timings: JSON objects, .npz arrays and meta, CSV rows; other files as bytes."""
    if path.suffix == ".json":
        return _strip(json.loads(path.read_text()))
    if path.suffix == ".npz":
        with np.load(path) as z:
            return {k: _strip(json.loads(str(z[k]))) if k == "meta" else z[k].tobytes() for k in z.files}
    if path.suffix == ".csv":
        return [_strip(row) for row in csv.DictReader(io.StringIO(path.read_text()))]
    if path.name == "table.md":  # its ms-per-subset columns are timings; table.csv holds the same figures
        return None
    return path.read_bytes()


def differences(a: Path, b: Path) -> list[str]:
    """Files that exist in only one folder or differ (timings aside)."""
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    out = [f"only in one: {f}" for f in sorted(files_a ^ files_b)]
    out += [f"differs: {f}" for f in sorted(files_a & files_b) if comparable(a / f) != comparable(b / f)]
    return out
