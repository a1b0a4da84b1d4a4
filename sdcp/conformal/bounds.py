"""Perception error bounds and their JSON file (the reachability engine reads it).

BOUNDS.json, region kind:  {"kind": "region", "variable": "position", "edges": [b_0, ..., b_M],
                            "eta": [e_1, ..., e_M], "alpha": 0.05, ...extra keys}
            time kind:     {"kind": "time", "eta": [e_0, ..., e_T], "alpha": 0.05, ...extra keys}
Region i holds b_{i-1} < p <= b_i (region 1 also p = b_0); at step t of a time bound the
measurement error is within e_t. Extra keys (method, loss, loss_name, splits, search settings,
seed, region_alpha, coverage ...) are information for people; the engine ignores them. Every file
also says which sdcp wrote it ("sdcp_version").

No bound: an entry is +inf where the data give none (too few scores, or a region no calibration
trajectory visited); it is written as null. A bound with no finite entry at all is refused.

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
from .regions import region_index, validate_edges

KINDS = ("region", "time")


@dataclass
class Bounds:
    kind: str  # "region" or "time"
    eta: np.ndarray  # (M,) per region or (T+1,) per step
    alpha: float
    edges: np.ndarray | None = None  # (M+1,) for kind "region"
    variable: str = "position"
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"bounds kind must be one of {KINDS}, got {self.kind!r}")
        self.eta = np.asarray(self.eta, dtype=np.float64)
        if self.eta.ndim != 1 or self.eta.size == 0:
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
            if self.variable != "position":
                raise InputError(f"region bounds variable must be 'position', got {self.variable!r}")

    @property
    def regions(self) -> int:
        return int(self.eta.size) if self.kind == "region" else 0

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
