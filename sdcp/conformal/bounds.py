"""Perception error bounds and their JSON file (the reachability engine reads it).

BOUNDS.json, region kind:  {"kind": "region", "variable": "position", "edges": [b_0, ..., b_M],
                            "eta": [e_1, ..., e_M], "alpha": 0.05, ...extra keys}
            time kind:     {"kind": "time", "eta": [e_0, ..., e_T], "alpha": 0.05, ...extra keys}
            partition kind: {"kind": "partition", "variables": [x_1, ..., x_k], "domain": [[lo, hi] x k],
                            "boxes": [[[lo, hi] x k] x B], "eta": [e_1, ..., e_B] (one measured
                            quantity) or [[e_b1, ..., e_bm] x B] (m quantities, named in "measured"),
                            "alpha": 0.05, ...extra keys}; the boxes tile the domain (`boxes.py`)
Region i holds b_{i-1} < p <= b_i (region 1 also p = b_0), over `variable` (position by default);
a partition box holds lo < x_a <= hi on every axis (closed at the domain's lower edge); at step t
of a time bound the measurement error is within e_t. Extra keys (method, loss, loss_name, splits,
search settings, seed, region_alpha, coverage ...) are information for people; the engine ignores
them. Every file also says which sdcp wrote it ("sdcp_version").

No bound: an entry is +inf where the data give none (too few scores, or a region or box no
calibration trajectory visited); it is written as null. A bound with no finite entry at all is refused.

What a bound is valid for (written by `sdcp calibrate` for every kind, checked by `check_use`
before any use, on every path that builds a problem: `sdcp.System.problem`): "horizon" T of the
calibration data, its "initial" set ([LO, HI] of the position, as Mountain Car's files record it, or
{variable: [LO, HI], ...}), the "controller_sha256" and "perception_sha256" it was measured with,
where the data came from ("trajectories_file", "trajectories_sha256", "n_trajectories") and per
region or box the number of visiting trajectories ("visits"). A file without some of these keys
(written by hand) is taken as the writer's claim: it is used, with a one-line ClaimWarning.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..errors import ClaimWarning, InputError
from ..io import interval, number, number_list, parse_json, read_bytes, shown, write_json
from ..measured import check_name
from .boxes import box_index, validate_partition
from .regions import region_index, validate_edges

KINDS = ("region", "time", "partition")
# The records check_use reads, and what each one guards (named in the ClaimWarning when absent).
VALIDITY_KEYS = {"horizon": "horizon", "initial": "initial set", "controller_sha256": "controller"}


def initial_set(value: Any, what: str) -> dict[str, tuple[float, float]]:
    """A recorded initial set per state variable: [LO, HI] is the position's (Mountain Car's files),
    {variable: [LO, HI], ...} any system's; each LO <= HI, finite."""
    items = {"position": value} if isinstance(value, list) else value
    if not isinstance(items, dict) or not items:
        raise InputError(f"{what} must be [LO, HI] or {{variable: [LO, HI], ...}}, got {str(value)[:40]}")
    out = {}
    for name, iv in items.items():
        lo_hi = number_list(iv, f"{what} {name}" if items is value else what, exact=True)  # compared with a box as the reals written
        if len(lo_hi) != 2 or not (math.isfinite(lo_hi[0]) and lo_hi[0] <= lo_hi[1] and math.isfinite(lo_hi[1])):
            raise InputError(f"{what}{f' {name}' if items is value else ''} must be [LO, HI] with LO <= HI, finite, got {iv}")
        out[str(name)] = (float(lo_hi[0]), float(lo_hi[1]))
    return out


@dataclass
class Bounds:
    kind: str  # "region", "time" or "partition"
    eta: np.ndarray  # (M,) per region, (T+1,) per step, or (B, m) per box and measured quantity
    alpha: float
    edges: np.ndarray | None = None  # (M+1,) for kind "region"
    variable: str = "position"
    info: dict[str, Any] = field(default_factory=dict)
    variables: tuple[str, ...] = ()  # partition kind: the k state variables of the boxes
    domain: np.ndarray | None = None  # partition kind: (k, 2)
    boxes: np.ndarray | None = None  # partition kind: (B, k, 2)
    measured: tuple[str, ...] = ("y",)  # partition kind: the m quantities (columns of eta)
    source: str = field(default="", compare=False)  # the file it was loaded from ("" when built here)
    sha256: str = field(default="", compare=False)  # of that file's bytes

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"bounds kind must be one of {KINDS}, got {self.kind!r}")
        self.eta = np.asarray(self.eta, dtype=np.float64)
        if self.kind == "partition":
            self._check_partition()
        elif self.eta.ndim != 1 or self.eta.size == 0:
            raise InputError(f"bounds eta must be a non-empty list, got shape {self.eta.shape}")
        if np.isnan(self.eta).any() or (self.eta < 0).any():
            raise InputError(f"bounds eta must be >= 0 (not NaN), got {self.eta.tolist()}")
        if not 0 < float(self.alpha) < 1:
            raise InputError(f"bounds alpha must lie in (0, 1), got {self.alpha}")
        if self.kind == "region":
            if self.edges is None:
                raise InputError("region bounds need edges")
            self.edges = validate_edges(self.edges, "bounds edges")
            if self.edges.size != self.eta.size + 1:
                raise InputError(f"region bounds need len(edges) = len(eta) + 1, got {self.edges.size} and {self.eta.size}")
            check_name(self.variable, "region bounds variable")

    def _check_partition(self) -> None:
        if not isinstance(self.variables, (list, tuple)) or not self.variables:
            raise InputError(f"partition bounds need distinct variables, got {self.variables!r}")
        self.variables = tuple(check_name(v, "partition variable") for v in self.variables)  # names first: set() needs them hashable
        self.measured = tuple(check_name(q, "measured quantity") for q in self.measured)
        if len(set(self.variables)) != len(self.variables) or len(set(self.measured)) != len(self.measured):
            raise InputError(f"partition bounds need distinct variables and measured quantities, got {list(self.variables)} and {list(self.measured)}")
        self.domain, self.boxes = validate_partition(self.domain, self.boxes, len(self.variables))
        b, m = self.boxes.shape[0], len(self.measured)
        if self.eta.ndim == 1 and m == 1:
            self.eta = self.eta[:, None]
        if self.eta.shape != (b, m):
            raise InputError(f"partition bounds need eta for each of the {b} boxes and {m} measured quantities, got shape {self.eta.shape}")

    @property
    def regions(self) -> int:
        """M: regions or boxes (0 for a time bound)."""
        return {"region": int(self.eta.size), "partition": int(self.eta.shape[0])}.get(self.kind, 0)

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.eta).all())

    def at(self, positions: np.ndarray, steps: np.ndarray | None = None) -> np.ndarray:
        """The bound at each (position, step): eta of the region of p, or eta(t).

        Region kind: positions outside the edges get NaN. Time kind: `steps` (same shape) index eta;
        steps beyond the horizon get NaN."""
        if self.kind == "region":
            idx = region_index(positions, self.edges)
            return np.where(idx >= 0, self.eta[np.clip(idx, 0, None)], np.nan)
        if self.kind == "partition":  # positions: states (..., k) of the partition variables -> (..., m)
            idx = box_index(positions, self.boxes, self.domain)
            return np.where((idx >= 0)[..., None], self.eta[np.clip(idx, 0, None)], np.nan)
        s = np.asarray(steps if steps is not None else np.broadcast_to(np.arange(np.shape(positions)[-1]), np.shape(positions)))
        return np.where(s < self.eta.size, self.eta[np.clip(s, 0, self.eta.size - 1)], np.nan)

    def unbounded(self) -> str:
        """Where the bound is infinite (null in the file) and why, in words ("" when it is finite everywhere)."""
        finite = np.isfinite(self.eta) if self.eta.ndim == 1 else np.isfinite(self.eta).all(axis=1)  # a box: every quantity
        bad = np.flatnonzero(~finite)
        if bad.size == 0:
            return ""
        what = {"region": "region(s)", "partition": "box(es)"}.get(self.kind, "step(s)")
        need = self.info.get("trajectories_needed")
        few = f"too few trajectories for the level{f'; a finite bound needs at least {need} scores' if need else ''}"
        visits = self.info.get("visits")
        visits = None if visits is None else np.asarray(visits)
        if self.kind != "time" and visits is not None and visits.shape == (self.regions,):
            nobody = [int(i) + 1 for i in bad if visits[i] == 0]
            some = [int(i) + 1 for i in bad if visits[i] != 0]
            parts = ([f"{what} {nobody} (null: no calibration trajectory visited them, no data seen there)"] if nobody else []) + \
                    ([f"{what} {some} ({few})"] if some else [])
            return "no bound in " + " and in ".join(parts)
        listed = f"{', '.join(str(int(i) + (self.kind != 'time')) for i in bad[:8])}{' ...' if bad.size > 8 else ''}"
        if self.kind == "partition":  # no record of visits (a hand-written file): null is all it says
            return f"no bound in box(es) {listed} (null: no data seen there, or too few for the level)"
        return f"{self.kind} bound is infinite at {what} {listed} ({few})"

    def check_use(self, steps: int, initial: Mapping[str, Any] | tuple[float, float] | None = None,
                  controller_sha256: str | None = None) -> None:
        """Refuse a use beyond the data that made the bound: a longer horizon, an initial set outside
        the data's, another controller (the checks whose record the file holds); warn (ClaimWarning,
        once per use) about each record the file lacks: there its validity is the writer's claim.
        `initial`: the initial box {variable: (lo, hi)}, or (lo, hi) of the position."""
        name = f"bounds file {self.source}" if self.source else "bounds"
        horizon = self.info.get("horizon")
        if horizon is not None and steps > horizon:
            raise InputError(f"{name}: made from data of {horizon} steps, they say nothing about step {steps}: "
                             f"use --steps <= {horizon} or calibrate on longer trajectories")
        box = {"position": initial} if isinstance(initial, (tuple, list)) else dict(initial or {})
        if box and self.info.get("initial") is not None:
            recorded = initial_set(self.info["initial"], f"{name}: initial")
            for v, (dlo, dhi) in recorded.items():
                if v not in box:
                    raise InputError(f"{name}: made from trajectories starting with {v} in [{dlo}, {dhi}]; "
                                     f"the initial box has no {v} ({', '.join(box)}): they say nothing about it")
                lo, hi = (float(x) for x in box[v])
                if not dlo <= lo <= hi <= dhi:
                    raise InputError(f"{name}: made from trajectories starting with {v} in [{dlo}, {dhi}], they say nothing "
                                     f"about the initial set {v} in [{lo}, {hi}]")
        sha = self.info.get("controller_sha256")
        if controller_sha256 and sha and sha != controller_sha256:
            raise InputError(f"{name}: measured with controller sha256 {sha[:12]}..., not this one ({controller_sha256[:12]}...): "
                             "collect and calibrate with this controller")
        missing = [what for key, what in VALIDITY_KEYS.items() if self.info.get(key) is None]
        if missing:
            warnings.warn(f"{name} records no {', '.join(missing)} of its data: that it holds for {steps} steps "
                          "from this initial set with this controller is the writer's claim, not checked", ClaimWarning, stacklevel=2)

    def provenance(self) -> dict[str, Any]:
        """What a result under this bound is conditional on (REACH.json "conditional_on.bounds"): the
        file and its sha256, the kind and alpha, and the data's records (None where the file has none)."""
        keys = ("method", *VALIDITY_KEYS, "perception_sha256", "trajectories_file", "trajectories_sha256", "n_trajectories", "seed")
        return {"file": self.source or None, "sha256": self.sha256 or None, "kind": self.kind, "alpha": float(self.alpha),
                **{k: _jsonable(self.info.get(k)) for k in keys}}

    def to_json(self) -> dict[str, Any]:
        if self.kind == "partition":
            return self._partition_json()
        if not np.isfinite(self.eta).any():
            raise InputError(f"{self.unbounded()}: no entry has a bound, so it is not written")
        out: dict[str, Any] = {"kind": self.kind, "sdcp_version": __version__}
        if self.kind == "region":
            out["variable"] = self.variable
            out["edges"] = [float(b) for b in self.edges]
        out["eta"] = [float(e) if math.isfinite(e) else None for e in self.eta]
        out["alpha"] = float(self.alpha)
        for k, v in self.info.items():
            if k not in out:
                out[k] = _jsonable(v)
        return out

    def _partition_json(self) -> dict[str, Any]:
        eta = [[e if math.isfinite(e) else None for e in map(float, row)] for row in self.eta]
        out: dict[str, Any] = {
            "kind": "partition", "sdcp_version": __version__, "variables": list(self.variables), "domain": self.domain.tolist(),
            "boxes": self.boxes.tolist(), "measured": list(self.measured),
            "eta": [row[0] for row in eta] if len(self.measured) == 1 else eta, "alpha": float(self.alpha),
        }
        for k, v in self.info.items():
            if k not in out:
                out[k] = _jsonable(v)
        return out

    @staticmethod
    def from_json(obj: dict[str, Any], what: str = "bounds") -> "Bounds":
        if not isinstance(obj, dict):
            raise InputError(f"{what}: expected a JSON object")
        for key in ("kind", "eta", "alpha"):
            if key not in obj:
                raise InputError(f"{what}: missing key {key!r}")
        kind = obj["kind"]
        if kind == "region" and "edges" not in obj:
            raise InputError(f"{what}: region bounds need 'edges'")
        if kind == "partition":
            return Bounds._partition_from_json(obj, what)
        if not isinstance(obj.get("variable", "position"), str):
            raise InputError(f"{what}: 'variable' must be a string")
        # null = no bound there (+inf); JSON true/false or "0.1" are not numbers.
        # exact: passed on to the engine; 0.50000000000000001 would reach it as the smaller 0.5
        eta = np.array([np.inf if e is None else e for e in number_list(obj["eta"], f"{what}: eta", null=True, exact=True)], dtype=np.float64)
        # exact: the engine reads an edge as the real written; one Python would change is refused
        edges = np.array(number_list(obj["edges"], f"{what}: edges", exact=True), dtype=np.float64) if kind == "region" else None
        alpha = number(obj["alpha"], f"{what}: alpha")
        _check_records(obj, what)
        # sdcp_version says who wrote the file; a re-saved bound gets the writer's own
        info = {k: v for k, v in obj.items() if k not in ("kind", "sdcp_version", "eta", "alpha", "edges", "variable")}
        try:
            return Bounds(kind, eta, alpha, edges, obj.get("variable", "position"), info)
        except InputError as e:
            raise InputError(f"{what}: {e}") from None

    @staticmethod
    def _partition_from_json(obj: dict[str, Any], what: str) -> "Bounds":
        for key in ("variables", "domain", "boxes"):
            if key not in obj:
                raise InputError(f"{what}: partition bounds need {key!r}")
        measured = obj.get("measured", ["y"])
        if not isinstance(measured, list) or not isinstance(obj["variables"], list):
            raise InputError(f"{what}: partition variables and measured must be lists of names")
        raw = obj["eta"]
        if not isinstance(raw, list):
            raise InputError(f"{what}: partition eta must be one number (or null) per box and measured quantity")
        rows = raw if len(measured) > 1 else [[e] for e in raw]
        # null = no bound there (+inf); JSON true/false or "0.1" are not numbers.
        eta = [[np.inf if e is None else e for e in number_list(row, f"{what}: eta[{b}]", null=True, exact=True)] for b, row in enumerate(rows)]
        if any(len(row) != len(measured) for row in eta):
            b = next(b for b, row in enumerate(eta) if len(row) != len(measured))
            raise InputError(f"{what}: eta[{b}] must have one entry per measured quantity ({len(measured)}), got {len(eta[b])}")
        eta = np.array(eta, dtype=np.float64).reshape(len(eta), len(measured))
        alpha = number(obj["alpha"], f"{what}: alpha")
        _check_records(obj, what)
        # typed and exact (the engine reads the edges as the reals written): "-2" or true are not numbers
        domain = _intervals(obj["domain"], f"{what}: domain")
        if not isinstance(obj["boxes"], list):
            raise InputError(f"{what}: boxes must be a list of boxes (each a list of [lo, hi] per variable)")
        boxes = [_intervals(box, f"{what}: boxes[{b}]") for b, box in enumerate(obj["boxes"])]
        k = len(obj["variables"])
        for name, iv in [("domain", domain), *((f"boxes[{b}]", box) for b, box in enumerate(boxes))]:
            if len(iv) != k:
                raise InputError(f"{what}: {name} must have one [lo, hi] per variable ({k}), got {len(iv)}")
        info = {k: v for k, v in obj.items()
                if k not in ("kind", "sdcp_version", "eta", "alpha", "variables", "domain", "boxes", "measured")}
        try:
            return Bounds("partition", eta, alpha, info=info, variables=tuple(obj["variables"]), domain=domain,
                          boxes=boxes, measured=tuple(measured))
        except InputError as e:
            raise InputError(f"{what}: {e}") from None

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write BOUNDS.json atomically (infinite entries as null; refuses a bound with none finite)."""
        write_json(path, self.to_json())

    @staticmethod
    def load(path: str | os.PathLike[str]) -> "Bounds":
        """Read BOUNDS.json; the Bounds remembers the file and the sha256 of the bytes it read."""
        data = read_bytes(path, "bounds file")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"bounds file {path}: not UTF-8 text") from None
        b = Bounds.from_json(parse_json(text, f"bounds file {path}", exact=True), f"bounds file {path}")
        b.source, b.sha256 = str(path), hashlib.sha256(data).hexdigest()
        return b


def _intervals(value: Any, what: str) -> list[tuple[float, float]]:
    """A partition domain or box: a list of [lo, hi] (lo < hi, finite), each edge exact (see io.number)."""
    if not isinstance(value, list):
        raise InputError(f"{what} must be a list of [lo, hi] per variable, got {str(value)[:40]}")
    return [interval(iv, f"{what}[{a}]", exact=True) for a, iv in enumerate(value)]


def _check_records(obj: dict[str, Any], what: str) -> None:
    """The validity records check_use reads (any kind): typed as calibrate writes them."""
    if "horizon" in obj and not (isinstance(obj["horizon"], int) and not isinstance(obj["horizon"], bool) and obj["horizon"] >= 0):
        raise InputError(f"{what}: horizon must be a non-negative integer, got {shown(obj['horizon'])}")
    if obj.get("initial") is not None:
        initial_set(obj["initial"], f"{what}: initial")
    for key in ("controller_sha256", "perception_sha256", "trajectories_sha256"):
        if obj.get(key) is not None and not isinstance(obj[key], str):
            raise InputError(f"{what}: {key} must be a string, got {str(obj[key])[:40]}")


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None  # inf in information fields (e.g. an inf MILP gap) -> null
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v
