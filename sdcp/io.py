"""Files in and out, safely: every reader and writer of sdcp goes through here.

Reading: `input_file` refuses what is not a regular file (a FIFO would block forever, a device
never ends); `read_json` is strict (duplicate keys, NaN/Infinity refused); `read_npz` opens a
.npz whatever damage it has and turns every failure into one InputError.
Writing: `atomic_write` puts a result on disk complete or not at all (temp file + rename), with
the mode the umask gives; a special file (/dev/null, a FIFO) is written directly, never replaced.
`check_paths` refuses, before any work, an output that is one of the inputs (or another output).
`side_output`: where a file written beside an output (a model's card) may go, by the output's rules.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import tempfile
import zipfile
import zlib
from collections.abc import Iterable
from decimal import Decimal
from pathlib import Path
from typing import Any, Callable, IO

import numpy as np

from .errors import InputError


def input_file(path: str | os.PathLike[str], what: str = "file") -> Path:
    """`path` if it names an existing regular file (after symlinks), else InputError naming it."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{what} {path}: no such file") from None
    except OSError as e:
        raise InputError(f"{what} {path}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise InputError(f"{what} {path}: {kind}")
    return Path(path)


def read_bytes(path: str | os.PathLike[str], what: str = "file") -> bytes:
    """The bytes of a regular file (see `input_file`), read once (so a sha256 of them names what was read)."""
    try:
        return input_file(path, what).read_bytes()
    except OSError as e:
        raise InputError(f"{what} {path}: cannot be read ({e.strerror})") from None


def _same(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Same file: by inode when both exist, else by their resolved paths (an output may not exist yet)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_paths(inputs: Iterable[tuple[str, Any]], outputs: Iterable[tuple[str, Any]]) -> None:
    """Refuse an output that names an input or another output (same file, not same spelling), or a directory.

    `inputs`, `outputs`: (label, path) pairs, e.g. ("--bounds", args.bounds); None paths are skipped."""
    ins = [(k, p) for k, p in inputs if p is not None]
    outs = [(k, p) for k, p in outputs if p is not None]
    for i, (k, p) in enumerate(outs):
        if os.path.isdir(p):
            raise InputError(f"{k} {p}: is a directory")
        for k2, p2 in ins + outs[:i]:
            if _same(p, p2):
                raise InputError(f"{k} {p} is the same file as {k2} {p2}: nothing is written over {'an input' if (k2, p2) in ins else 'another output'}")


def side_output(out: str | os.PathLike[str], side: str | os.PathLike[str], made_by: str) -> Path | None:
    """Where to write a file that goes beside the output `out` without being named (a model's JSON
    card), or None: not written. The user named `out`, not `side`, so:
    - `out` a device or FIFO (/dev/null): None, the side file goes where the output goes (a card
      /dev/null.json would be a new regular file in /dev);
    - an existing `side` is replaced only when it is a card `made_by` wrote (a JSON object whose
      "command" starts with it), never another file that happens to have that name (a BOUNDS.json
      beside `--out bounds.npz`); else InputError."""
    real = os.path.realpath(out)
    if os.path.exists(real) and not os.path.isfile(real) and not os.path.isdir(real):
        return None
    side = Path(side)
    if not os.path.lexists(side):
        return side
    try:
        doc = read_json(side, "card")
    except InputError:
        doc = None
    if not (isinstance(doc, dict) and isinstance(doc.get("command"), str) and doc["command"].startswith(made_by)):
        raise InputError(f"{side} exists and is not a card written by `{made_by}`: writing {out} would replace it "
                         f"with its card; move it or choose another --out")
    return side


def check_outside(folder: str | os.PathLike[str], inputs: Iterable[tuple[str, Any]]) -> None:
    """Refuse inputs inside an output folder (a run there could write over them), and a folder
    path that names something else (a file, a device, a FIFO, a dangling link)."""
    if os.path.lexists(folder) and not os.path.isdir(folder):
        raise InputError(f"output folder {folder}: exists and is not a folder")
    root = os.path.realpath(folder)
    for k, p in inputs:
        if p is not None and os.path.realpath(p).startswith(root + os.sep):
            raise InputError(f"{k} {p} lies inside the output folder {folder}: keep inputs out of it")


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> Path:
    """Call `write(f)` on a temporary file beside `path`, fsync it, then rename it over `path`.

    The file gets mode 0666 & ~umask, like any file a program creates. A symlink is followed (the
    link stays); an existing non-regular target (a device, a FIFO) is written directly."""
    path = Path(path)
    real = Path(os.path.realpath(path))
    if real.exists() and not real.is_file():
        if real.is_dir():
            raise InputError(f"output {path}: is a directory")
        # Written in memory first: a writer that seeks back (zipfile, for .npz) fails on a device or
        # FIFO, whose tell() means nothing (struct.error on /dev/null).
        buf = io.BytesIO()
        write(buf)
        with open(real, "wb") as f:
            f.write(buf.getbuffer())
        return path
    real.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=".tmp", dir=real.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, real)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    return atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def json_safe(obj: Any) -> Any:
    """JSON has no NaN or infinity: non-finite floats become null (an unbounded or undefined value)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def json_text(obj: Any, indent: int | None = 2) -> str:
    """`obj` as JSON text, NaN and infinities as null (see `json_safe`)."""
    try:  # most objects hold no NaN or infinity: the encoder alone (json_safe's walk costs 5x it)
        return json.dumps(obj, indent=indent, allow_nan=False)
    except ValueError:  # allow_nan=False refuses a non-finite float: the same text with nulls there
        return json.dumps(json_safe(obj), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 2) -> Path:
    """Write `obj` as JSON atomically; NaN and infinities are written as null (see `json_text`).
    `indent=None` writes one line through json's C encoder (an indent takes the pure-Python one:
    2.1x slower on a 12 MB REACH.json, and 2.5x the bytes); for large machine-read results."""
    return write_text(path, json_text(obj, indent) + "\n")


def write_npz(path: str | os.PathLike[str], **arrays: Any) -> Path:
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_json(text: str, what: str = "JSON", exact: bool = False) -> Any:
    """Strict JSON: a duplicate key (which would silently win) and NaN/Infinity are refused.
    exact: a decimal that its double would change comes back as an `Inexact` (see `number`)."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constant,
                          parse_float=decimal_float if exact else None)
    except json.JSONDecodeError as e:
        raise InputError(f"{what}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except ValueError as e:
        raise InputError(f"{what}: not valid JSON ({e})") from None
    except RecursionError:
        raise InputError(f"{what}: not valid JSON (nested too deeply)") from None


class Inexact(float):
    """A number read from text that is another real than its double's shortest decimal (e.g.
    0.50000000000000001, read as 0.5): `text` is what was written. Python writes the double back
    as "0.5", so where the written real matters (edges: `number(..., exact=True)`) it is refused."""

    text: str

    def __new__(cls, text: str) -> "Inexact":
        self = super().__new__(cls, text)
        self.text = text
        return self


def decimal_float(text: str) -> float:
    """`float(text)`, or an `Inexact` when the shortest decimal of that double is another real
    (what the engine would read after Python writes it: the written real would silently change)."""
    v = float(text)
    if not math.isfinite(v) or repr(v) == text:  # the common case: a number Python (or any shortest writer) wrote
        return v
    try:
        same = Decimal(text) == Decimal(repr(v))
    except ArithmeticError:
        return v
    return v if same else Inexact(text)


def shown(value: Any) -> str:
    try:
        return json.dumps(value)[:40]
    except (TypeError, ValueError):
        return repr(value)[:40]


def number(value: Any, what: str, exact: bool = False) -> float:
    """A JSON number as a float; a bool, a string or null is refused (json reads true as 1).

    exact: the number must be the same real as the shortest decimal of its double (any number of
    at most 15 significant digits is), as Python passes it on: for edges, which the engine reads
    as the real written. Only numbers read with `parse_json(exact=True)` carry their text."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{what} must be a number, got {shown(value)}")
    try:
        v = float(value)
    except OverflowError:  # a JSON integer beyond the doubles
        raise InputError(f"{what} must be a number below 1.8e308 in size, got {str(value)[:40]}") from None
    if exact and (isinstance(value, Inexact) or (isinstance(value, int) and abs(value) > 2**53 and Decimal(repr(v)) != value)):
        written = value.text if isinstance(value, Inexact) else str(value)
        raise InputError(f"{what}: {written[:40]} has more digits than a double holds and would be passed on as {v!r}, "
                         f"another number: write it with at most 15 significant digits, or as {v!r}")
    return v


def number_list(value: Any, what: str, null: bool = False, exact: bool = False) -> list[float | None]:
    """A JSON list of numbers (and nulls, if `null`), as floats; anything else raises InputError."""
    if not isinstance(value, list):
        raise InputError(f"{what} must be a list of numbers, got {shown(value)}")
    return [None if (null and v is None) else number(v, f"{what}[{i}]", exact) for i, v in enumerate(value)]


def interval(value: Any, what: str, exact: bool = False, point: bool = False) -> tuple[float, float]:
    """A JSON [lo, hi]: exactly two finite numbers, lo < hi (lo <= hi with `point`); else InputError naming `what`."""
    if not isinstance(value, list) or len(value) != 2:
        raise InputError(f"{what} must be [lo, hi] (two numbers), got {shown(value)}")
    lo, hi = number_list(value, what, exact=exact)
    assert lo is not None and hi is not None
    if not (math.isfinite(lo) and math.isfinite(hi) and (lo <= hi if point else lo < hi)):
        raise InputError(f"{what} must be [lo, hi] with lo {'<=' if point else '<'} hi, both finite, got [{lo:g}, {hi:g}]")
    return lo, hi


def read_json(path: str | os.PathLike[str], what: str = "file", exact: bool = False) -> Any:
    """Parse a JSON file strictly (see `parse_json`); a missing, special or malformed file raises InputError naming it."""
    try:
        text = input_file(path, what).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what} {path}: not UTF-8 text") from None
    except OSError as e:
        raise InputError(f"{what} {path}: cannot be read ({e.strerror})") from None
    return parse_json(text, f"{what} {path}", exact)


def _check_member_size(z: zipfile.ZipFile, info: zipfile.ZipInfo, where: str) -> None:
    """Refuse a .npy member whose header's shape does not match the bytes it holds: numpy allocates
    the header's shape first (a lie of 10^13 elements is a MemoryError) and reads a smaller one
    silently (the rest of the data is dropped)."""
    if not info.filename.endswith(".npy"):
        return
    with z.open(info) as m:
        version = np.lib.format.read_magic(m)
        read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read is None:
            return  # other versions: numpy's own reader checks them
        shape, _, dtype = read(m)
        if dtype.hasobject:
            return  # refused by allow_pickle=False
        header = m.tell()
    expected = math.prod(shape) * dtype.itemsize
    held = info.file_size - header
    if expected != held:
        raise InputError(f"{where}: array {info.filename[:-4]!r} says shape {tuple(shape)} of {dtype} "
                         f"({expected} bytes) but holds {held} bytes")


def read_npz(path: str | os.PathLike[str], what: str = "file") -> dict[str, np.ndarray]:
    """All arrays of a .npz file, read now; any damage (empty, truncated, corrupt member, a .npy
    or pickle instead) raises InputError naming the file."""
    input_file(path, what)
    try:
        f = np.load(path, allow_pickle=False)
        if not isinstance(f, np.lib.npyio.NpzFile):
            raise InputError(f"{what} {path}: a single .npy array, not a .npz archive")
        with f:
            for info in f.zip.infolist():
                _check_member_size(f.zip, info, f"{what} {path}")
            return {k: f[k] for k in f.files}
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"{what} {path}: an array is larger than this machine's memory") from None
    except (OSError, ValueError, EOFError, TypeError, KeyError, zipfile.BadZipFile, zlib.error, NotImplementedError) as e:
        raise InputError(f"{what} {path}: cannot be read as .npz ({type(e).__name__}: {e})") from None
