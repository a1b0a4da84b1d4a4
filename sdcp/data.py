"""Trajectories of perception errors: the file format between the world and the statistics.

A `.npz` file holds, for N trajectories of at most T steps:
  states     float64 (N, T+1, 2)  true [position, velocity]; NaN past the trajectory's end
  estimates  float64 (N, T+1)     perceived position; NaN past the end
  controls   float64 (N, T)       control applied at step t; NaN past the end
  lengths    int64   (N,)         L_j: steps taken; states/estimates valid for t <= L_j, controls t < L_j
  meta       JSON string          seed, blur, contrast, resolution, controller/CNN identity and hashes,
                                  step semantics ...
The perception error of trajectory j at step t is |estimates[j, t] - states[j, t, 0]| (t <= L_j).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .io import parse_json, read_npz, write_npz


@dataclass(frozen=True)
class TrajectorySet:
    states: np.ndarray
    estimates: np.ndarray
    controls: np.ndarray
    lengths: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self.states, self.estimates, self.controls, self.lengths)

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
        return self.states[:, :, 0]

    @property
    def errors(self) -> np.ndarray:
        """(N, T+1) perception errors |p_hat - p|, NaN past each trajectory's end."""
        return np.abs(self.estimates - self.states[:, :, 0])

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
    if states.ndim != 3 or states.shape[2] != 2:
        raise InputError(f"states must have shape (N, T+1, 2), got {states.shape}")
    n, t1, _ = states.shape
    if t1 < 1:
        raise InputError("states must hold at least the initial step (T+1 >= 1)")
    if estimates.shape != (n, t1):
        raise InputError(f"estimates must have shape {(n, t1)}, got {estimates.shape}")
    if controls.shape != (n, t1 - 1):
        raise InputError(f"controls must have shape {(n, t1 - 1)}, got {controls.shape}")
    if lengths.shape != (n,) or not np.issubdtype(lengths.dtype, np.integer):
        raise InputError(f"lengths must be an integer array of shape {(n,)}, got {lengths.dtype} {lengths.shape}")
    if n and (lengths.min() < 0 or lengths.max() > t1 - 1):
        raise InputError(f"lengths must lie in [0, {t1 - 1}], got [{lengths.min()}, {lengths.max()}]")
    steps = np.arange(t1)[None, :]
    valid = steps <= lengths[:, None]
    for name, arr, mask in (
        ("states", states, np.repeat(valid[:, :, None], 2, axis=2)),
        ("estimates", estimates, valid),
        ("controls", controls, steps[:, :-1] < lengths[:, None]),
    ):
        bad = ~np.isfinite(arr[mask])
        if bad.any():
            j = int(np.argwhere(mask & ~np.isfinite(arr))[0][0])
            raise InputError(f"{name}: non-finite value inside trajectory {j} (within its length {int(lengths[j])})")
        if not np.isnan(arr[~mask]).all():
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
