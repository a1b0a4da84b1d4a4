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

What a bound is valid for (written by `sdcp calibrate`, checked by `check_use` before any use):
"horizon" T of the calibration data, its "initial" position interval, the "controller_sha256" and
"perception_sha256" it was measured with, and per region the number of visiting trajectories
("visits"). A file without these keys (written by hand) is taken as the writer's claim.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..errors import InputError
from ..io import number, number_list, read_json, write_json
from ..measured import check_name
from .boxes import box_index, validate_partition
from .regions import region_index, validate_edges

KINDS = ("region", "time", "partition")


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
        if not isinstance(self.variables, (list, tuple)) or not self.variables or len(set(self.variables)) != len(self.variables):
            raise InputError(f"partition bounds need distinct variables, got {self.variables!r}")
        self.variables = tuple(check_name(v, "partition variable") for v in self.variables)
        self.measured = tuple(check_name(q, "measured quantity") for q in self.measured)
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
        """Where the bound is infinite and why, in words ("" when it is finite everywhere)."""
        bad = np.flatnonzero(~np.isfinite(self.eta))
        if bad.size == 0:
            return ""
        what = "region" if self.kind == "region" else "step"
        need = self.info.get("trajectories_needed")
        few = f"too few trajectories for the level{f'; a finite bound needs at least {need} scores' if need else ''}"
        visits = self.info.get("visits")
        if self.kind == "region" and isinstance(visits, list) and len(visits) == self.eta.size:
            nobody = [int(i) + 1 for i in bad if visits[i] == 0]
            some = [int(i) + 1 for i in bad if visits[i] != 0]
            parts = ([f"region(s) {nobody} (no calibration trajectory visited them)"] if nobody else []) + \
                    ([f"region(s) {some} ({few})"] if some else [])
            return "no bound in " + " and in ".join(parts)
        return (f"{self.kind} bound is infinite at {what}(s) {', '.join(str(int(i) + (self.kind == 'region')) for i in bad[:8])}"
                f"{' ...' if bad.size > 8 else ''} ({few})")

    def check_use(self, steps: int, initial: tuple[float, float] | None = None, controller_sha256: str | None = None) -> None:
        """Refuse a use beyond the data that made the bound: a longer horizon, an initial set outside
        the data's, another controller (the checks whose record the file holds)."""
        horizon = self.info.get("horizon")
        if horizon is not None and steps > horizon:
            raise InputError(f"bounds: made from data of {horizon} steps, they say nothing about step {steps}: "
                             f"use --steps <= {horizon} or calibrate on longer trajectories")
        data_initial = self.info.get("initial")
        if initial is not None and data_initial is not None and not data_initial[0] <= initial[0] <= initial[1] <= data_initial[1]:
            raise InputError(f"bounds: made from trajectories starting in {list(data_initial)}, they say nothing about "
                             f"the initial set {list(initial)}")
        sha = self.info.get("controller_sha256")
        if controller_sha256 and sha and sha != controller_sha256:
            raise InputError(f"bounds: measured with controller sha256 {sha[:12]}..., not this one ({controller_sha256[:12]}...): "
                             "collect and calibrate with this controller")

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
        eta = np.array([np.inf if e is None else e for e in number_list(obj["eta"], f"{what}: eta", null=True)], dtype=np.float64)
        edges = np.array(number_list(obj["edges"], f"{what}: edges"), dtype=np.float64) if kind == "region" else None
        alpha = number(obj["alpha"], f"{what}: alpha")
        for key in ("horizon",):
            if key in obj and not (isinstance(obj[key], int) and not isinstance(obj[key], bool) and obj[key] >= 0):
                raise InputError(f"{what}: {key} must be a non-negative integer, got {obj[key]!r}")
        if "initial" in obj:
            number_list(obj["initial"], f"{what}: initial")
            if len(obj["initial"]) != 2:
                raise InputError(f"{what}: initial must be [LO, HI]")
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
        eta = np.array([[np.inf if e is None else e for e in number_list(row, f"{what}: eta[{b}]", null=True)]
                        for b, row in enumerate(rows)], dtype=np.float64)
        alpha = number(obj["alpha"], f"{what}: alpha")
        info = {k: v for k, v in obj.items()
                if k not in ("kind", "sdcp_version", "eta", "alpha", "variables", "domain", "boxes", "measured")}
        try:
            return Bounds("partition", eta, alpha, info=info, variables=tuple(obj["variables"]), domain=obj["domain"],
                          boxes=obj["boxes"], measured=tuple(measured))
        except InputError as e:
            raise InputError(f"{what}: {e}") from None

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write BOUNDS.json atomically (infinite entries as null; refuses a bound with none finite)."""
        write_json(path, self.to_json())

    @staticmethod
    def load(path: str | os.PathLike[str]) -> "Bounds":
        return Bounds.from_json(read_json(path, "bounds file"), f"bounds file {path}")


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
