"""Perception error bounds and their JSON file (the reachability engine reads it).

BOUNDS.json, region kind:  {"kind": "region", "variable": "position", "edges": [b_0, ..., b_M],
                            "eta": [e_1, ..., e_M], "alpha": 0.05, ...extra keys}
            time kind:     {"kind": "time", "eta": [e_0, ..., e_T], "alpha": 0.05, ...extra keys}
Region i holds b_{i-1} < p <= b_i (region 1 also p = b_0); at step t of a time bound the
measurement error is within e_t. Extra keys (method, loss, loss_name, splits, search settings,
seed, region_alpha, coverage ...) are information for people; the engine ignores them. Every file
also says which sdcp wrote it ("sdcp_version").

Infinite bounds: JSON has no infinity and the engine cannot verify with one, so `to_json` (and the
CLI) refuse to write a bound with an infinite entry and say how many trajectories it needs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..errors import InputError
from ..io import read_json, write_json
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

    def to_json(self) -> dict[str, Any]:
        if not self.finite:
            bad = np.flatnonzero(~np.isfinite(self.eta))
            what = "region" if self.kind == "region" else "step"
            need = self.info.get("trajectories_needed")
            more = f"; a finite bound needs at least {need} scores" if need else ""
            raise InputError(
                f"{self.kind} bound is infinite at {what}(s) {', '.join(str(int(i) + (self.kind == 'region')) for i in bad[:8])}"
                f"{' ...' if bad.size > 8 else ''} (too few trajectories for the level{more}); "
                "the engine cannot verify with an infinite bound, so it is not written"
            )
        out: dict[str, Any] = {"kind": self.kind, "sdcp_version": __version__}
        if self.kind == "region":
            out["variable"] = self.variable
            out["edges"] = [float(b) for b in self.edges]
        out["eta"] = [float(e) for e in self.eta]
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
        try:
            eta = np.asarray(obj["eta"], dtype=np.float64)
            edges = np.asarray(obj["edges"], dtype=np.float64) if kind == "region" else None
            alpha = float(obj["alpha"])
        except (TypeError, ValueError) as e:
            raise InputError(f"{what}: eta, edges and alpha must be numbers ({e})") from None
        # sdcp_version says who wrote the file; a re-saved bound gets the writer's own
        info = {k: v for k, v in obj.items() if k not in ("kind", "sdcp_version", "eta", "alpha", "edges", "variable")}
        try:
            return Bounds(kind, eta, alpha, edges, obj.get("variable", "position"), info)
        except InputError as e:
            raise InputError(f"{what}: {e}") from None

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write BOUNDS.json atomically (refuses infinite bounds, see module doc)."""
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
