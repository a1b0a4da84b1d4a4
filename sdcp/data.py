"""Trajectories of perception errors: the file format between the world and the statistics.

A `.npz` file holds, for N trajectories of at most T steps, n state variables and m measured
quantities:
  states     float64 (N, T+1, n)  true state; NaN past the trajectory's end
  estimates  float64 (N, T+1, m)  perceived quantities; NaN past the end ((N, T+1) when m = 1)
  controls   float64 (N, T[, c])  controls applied at step t; NaN past the end ((N, T) when c = 1)
  lengths    int64   (N,)         L_j: steps taken; states/estimates valid for t <= L_j, controls t < L_j
  meta       JSON string          "variables": n state names; "measured": m entries {"name", "expr"}
                                  (what each estimate measures, `sdcp.measured`); optional "domains":
                                  {variable: [lo, hi]}; seed, blur, controller/CNN identity, step semantics ...
Files without "variables"/"measured" (Mountain Car: states (N, T+1, 2), estimates (N, T+1)) read as
variables [position, velocity] and measured [{"name": "y", "expr": "position"}].
The error of quantity q of trajectory j at step t is |estimates[j, t, q] - expr_q(states[j, t])| (t <= L_j).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .io import parse_json, read_npz, write_npz
from .measured import Linear, check_name, parse

MOUNTAIN_CAR_VARIABLES = ("position", "velocity")
MOUNTAIN_CAR_MEASURED = ({"name": "y", "expr": "position"},)
MOUNTAIN_CAR_DOMAINS = {"position": (-1.2, 0.6), "velocity": (-0.07, 0.07)}


@dataclass(frozen=True)
class TrajectorySet:
    states: np.ndarray
    estimates: np.ndarray
    controls: np.ndarray
    lengths: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self.states, self.estimates, self.controls, self.lengths)
        if not isinstance(self.meta, dict):
            raise InputError(f"meta must be a JSON object, got {type(self.meta).__name__}")
        self.expressions  # checks variables and measured against the arrays
        for v in self.domains:  # each entry now, not where a command first asks for it
            self.domain(v)

    @property
    def variables(self) -> tuple[str, ...]:
        """The n state variable names (meta "variables"; Mountain Car's when absent)."""
        names = self.meta.get("variables")
        if names is None:
            if self.states.shape[2] != 2:
                raise InputError(f"meta must name the {self.states.shape[2]} state variables (\"variables\")")
            return MOUNTAIN_CAR_VARIABLES
        if not isinstance(names, list) or len(names) != self.states.shape[2]:
            raise InputError(f"meta variables must be a list of {self.states.shape[2]} names (one per state), got {names!r}")
        if len(set(names)) != len(names):
            raise InputError(f"meta variables must be distinct, got {names}")
        return tuple(check_name(v, "state variable name") for v in names)

    @property
    def measured(self) -> tuple[dict[str, str], ...]:
        """The m measured quantities {"name", "expr"} (meta "measured"; y = position when absent)."""
        items = self.meta.get("measured")
        m = 1 if self.estimates.ndim == 2 else self.estimates.shape[2]
        if items is None:
            if m != 1 or "position" not in self.variables:
                raise InputError(f"meta must say what the {m} estimates measure (\"measured\")")
            return MOUNTAIN_CAR_MEASURED
        if not isinstance(items, list) or len(items) != m or not all(isinstance(q, dict) and set(q) == {"name", "expr"} for q in items):
            raise InputError(f"meta measured must be a list of {m} objects {{\"name\", \"expr\"}}, got {items!r}")
        names = [check_name(q["name"], "measured quantity name") for q in items]
        if len(set(names)) != len(names):
            raise InputError(f"measured quantity names must be distinct, got {names}")
        return tuple(items)

    @property
    def expressions(self) -> tuple[Linear, ...]:
        return tuple(parse(q["expr"], self.variables) for q in self.measured)

    @property
    def domains(self) -> dict[str, Any]:
        """meta "domains" as written ({variable: [lo, hi]}; {} when absent)."""
        given = self.meta.get("domains", {})
        if not isinstance(given, dict):
            raise InputError(f"meta domains must be an object {{variable: [lo, hi]}}, got {json.dumps(given)[:40]}")
        return given

    def domain(self, variable: str) -> tuple[float, float] | None:
        """[lo, hi] of a state variable: meta "domains", Mountain Car's for its files, else None."""
        given = self.domains.get(variable)
        if given is None and "variables" not in self.meta:
            given = MOUNTAIN_CAR_DOMAINS.get(variable)
        if given is None:
            return None
        if not (isinstance(given, (list, tuple)) and len(given) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in given)  # json reads true as 1
                and math.isfinite(given[0]) and math.isfinite(given[1]) and given[0] < given[1]):
            raise InputError(f"domain of {variable} must be two increasing finite numbers, got {given!r}")
        return float(given[0]), float(given[1])

    def state(self, variable: str) -> np.ndarray:
        """(N, T+1) values of one state variable; an unknown name raises InputError."""
        if variable not in self.variables:
            raise InputError(f"the trajectories have no state variable {variable!r} (variables: {', '.join(self.variables)})")
        return self.states[:, :, self.variables.index(variable)]

    @property
    def quantity_errors(self) -> np.ndarray:
        """(N, T+1, m) errors |estimate_q - expr_q(state)|, NaN past each trajectory's end."""
        est = self.estimates if self.estimates.ndim == 3 else self.estimates[:, :, None]
        return np.stack([np.abs(est[:, :, q] - f(self.states)) for q, f in enumerate(self.expressions)], axis=2)

    @property
    def n(self) -> int:
        return int(self.states.shape[0])

    @property
    def horizon(self) -> int:
        """T: the most steps a trajectory can have."""
        return int(self.controls.shape[1])

    @property
    def valid(self) -> np.ndarray:
        """(N, T+1) bool: step t of trajectory j exists (t <= L_j)."""
        return np.arange(self.horizon + 1)[None, :] <= self.lengths[:, None]

    @property
    def positions(self) -> np.ndarray:
        return self.state("position")

    @property
    def errors(self) -> np.ndarray:
        """(N, T+1) perception errors of the one measured quantity (|p_hat - p| for Mountain Car)."""
        if len(self.measured) != 1:
            raise InputError(f"the trajectories measure {len(self.measured)} quantities; use quantity_errors")
        return self.quantity_errors[:, :, 0]

    def subset(self, index: np.ndarray) -> "TrajectorySet":
        """The trajectories at `index` (an integer or boolean array), same meta."""
        return TrajectorySet(self.states[index], self.estimates[index], self.controls[index], self.lengths[index], dict(self.meta))

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write atomically (a crash leaves either the old file or the complete new one)."""
        write_npz(
            path,
            states=self.states,
            estimates=self.estimates,
            controls=self.controls,
            lengths=self.lengths,
            meta=np.array(json.dumps(self.meta, sort_keys=True)),
        )


def validate(states: np.ndarray, estimates: np.ndarray, controls: np.ndarray, lengths: np.ndarray) -> None:
    """Check shapes, dtypes and the NaN layout; raise InputError naming the first problem."""
    if states.ndim != 3 or states.shape[2] < 1:
        raise InputError(f"states must have shape (N, T+1, n) with n >= 1, got {states.shape}")
    n, t1, _ = states.shape
    if t1 < 1:
        raise InputError("states must hold at least the initial step (T+1 >= 1)")
    if estimates.shape[:2] != (n, t1) or estimates.ndim not in (2, 3) or (estimates.ndim == 3 and estimates.shape[2] < 1):
        raise InputError(f"estimates must have shape {(n, t1)} or {(n, t1)} + (m,), got {estimates.shape}")
    if controls.shape[:2] != (n, t1 - 1) or controls.ndim not in (2, 3):
        raise InputError(f"controls must have shape {(n, t1 - 1)} or {(n, t1 - 1)} + (c,), got {controls.shape}")
    if lengths.shape != (n,) or not np.issubdtype(lengths.dtype, np.integer):
        raise InputError(f"lengths must be an integer array of shape {(n,)}, got {lengths.dtype} {lengths.shape}")
    if n and (lengths.min() < 0 or lengths.max() > t1 - 1):
        raise InputError(f"lengths must lie in [0, {t1 - 1}], got [{lengths.min()}, {lengths.max()}]")
    steps = np.arange(t1)[None, :]
    valid = steps <= lengths[:, None]
    def per_entry(mask: np.ndarray, arr: np.ndarray) -> np.ndarray:
        return mask if arr.ndim == 2 else np.repeat(mask[:, :, None], arr.shape[2], axis=2)

    for name, arr, mask in (
        ("states", states, per_entry(valid, states)),
        ("estimates", estimates, per_entry(valid, estimates)),
        ("controls", controls, per_entry(steps[:, :-1] < lengths[:, None], controls)),
    ):
        bad = ~np.isfinite(arr[mask])
        if bad.any():
            j = int(np.argwhere(mask & ~np.isfinite(arr))[0][0])
            raise InputError(f"{name}: non-finite value inside trajectory {j} (within its length {int(lengths[j])})")
        if not (np.isnan(arr) | mask).all():  # not arr[~mask]: a copy of the padding (most of a ragged file)
            j = int(np.argwhere(~mask & ~np.isnan(arr))[0][0])
            raise InputError(f"{name}: trajectory {j} has values past its length {int(lengths[j])} (must be NaN)")


def load(path: str | os.PathLike[str]) -> TrajectorySet:
    """Read and validate a trajectory file; bad files raise InputError naming the problem."""
    what = f"trajectory file {path}"
    arrays = read_npz(path, "trajectory file")
    missing = [k for k in ("states", "estimates", "controls", "lengths") if k not in arrays]
    if missing:
        raise InputError(f"{what}: not a trajectory file (missing {', '.join(missing)})")
    for k in ("states", "estimates", "controls"):  # complex or text would be coerced silently
        if arrays[k].dtype.kind not in "fiu":
            raise InputError(f"{what}: {k} must be a real number array, got dtype {arrays[k].dtype}")
    meta = parse_json(str(arrays["meta"]), f"{what}: meta") if "meta" in arrays else {}
    if not isinstance(meta, dict):
        raise InputError(f"{what}: meta must be a JSON object")
    try:
        return TrajectorySet(
            np.asarray(arrays["states"], dtype=np.float64),
            np.asarray(arrays["estimates"], dtype=np.float64),
            np.asarray(arrays["controls"], dtype=np.float64),
            np.asarray(arrays["lengths"]),
            meta,
        )
    except InputError as e:
        raise InputError(f"{what}: {e}") from None
