"""Perception-error samples: what the statistics need from a trajectory set, validated once.

`ErrorSamples` holds, for N trajectories of at most T steps, positions (N, T+1), errors (N, T+1)
and the mask of existing steps (N, T+1). Steps past a trajectory's end are not data: they can
never violate a bound and carry no weight in a loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import TrajectorySet
from ..errors import InputError


@dataclass(frozen=True)
class ErrorSamples:
    positions: np.ndarray  # (N, T+1) true positions, 0 past each end (masked by `valid`)
    errors: np.ndarray  # (N, T+1) |p_hat - p|, 0 past each end
    valid: np.ndarray  # (N, T+1) bool: step t of trajectory j exists

    @property
    def n(self) -> int:
        return int(self.errors.shape[0])

    @property
    def horizon(self) -> int:
        """T: steps 0..T exist at most."""
        return int(self.errors.shape[1]) - 1

    def subset(self, index: np.ndarray) -> "ErrorSamples":
        return ErrorSamples(self.positions[index], self.errors[index], self.valid[index])


def from_arrays(positions: np.ndarray, errors: np.ndarray, lengths: np.ndarray | None = None) -> ErrorSamples:
    """Build samples from NumPy arrays: positions and errors (N, T+1); steps t <= lengths[j] exist.

    Without `lengths`, a trajectory ends at its last non-NaN error (NaN only past the end).
    Bad input raises InputError: NaN errors inside a trajectory, negative errors, trajectories of
    length 0, non-finite positions, mismatched shapes.
    """
    p = np.asarray(positions, dtype=np.float64)
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2:
        raise InputError(f"errors must have shape (N, T+1), got {e.shape}")
    if p.shape != e.shape:
        raise InputError(f"positions must have the shape of errors {e.shape}, got {p.shape}")
    n, t1 = e.shape
    if n == 0:
        raise InputError("no trajectories (N = 0)")
    if lengths is None:
        present = ~np.isnan(e)
        lengths = np.where(present.any(axis=1), t1 - 1 - np.argmax(present[:, ::-1], axis=1), -1)
    lengths = np.asarray(lengths)
    if lengths.shape != (n,) or not np.issubdtype(lengths.dtype, np.integer):
        raise InputError(f"lengths must be an integer array of shape {(n,)}, got {lengths.dtype} {lengths.shape}")
    if (lengths > t1 - 1).any():
        raise InputError(f"lengths must be at most T = {t1 - 1}, got {int(lengths.max())}")
    short = np.flatnonzero(lengths < 1)
    if short.size:
        raise InputError(
            f"trajectory {int(short[0])} has length {max(int(lengths[short[0]]), 0)} (no steps); "
            f"{short.size} trajectories of length 0: remove them"
        )
    valid = np.arange(t1)[None, :] <= lengths[:, None]
    bad = valid & ~np.isfinite(e)
    if bad.any():
        j, t = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(f"errors: NaN or infinite error at trajectory {j}, step {t} (inside its length {int(lengths[j])})")
    if (e[valid] < 0).any():
        j, t = (int(v) for v in np.argwhere(valid & (e < 0))[0])
        raise InputError(f"errors: negative error {e[j, t]} at trajectory {j}, step {t} (errors are |p_hat - p|)")
    badp = valid & ~np.isfinite(p)
    if badp.any():
        j, t = (int(v) for v in np.argwhere(badp)[0])
        raise InputError(f"positions: non-finite position at trajectory {j}, step {t}")
    return ErrorSamples(np.where(valid, p, 0.0), np.where(valid, e, 0.0), valid)


def as_samples(data: TrajectorySet | ErrorSamples, variable: str | None = "position") -> ErrorSamples:
    """Accept a TrajectorySet (sdcp.data; its state `variable` plays the position) or ready ErrorSamples.
    variable None: the errors alone (positions 0), for bounds indexed by step, which need no state."""
    if isinstance(data, ErrorSamples):
        return data
    if isinstance(data, TrajectorySet):
        errors = data.errors
        return from_arrays(np.zeros_like(errors) if variable is None else data.state(variable), errors, data.lengths)
    raise InputError(f"trajectories must be a TrajectorySet or ErrorSamples, got {type(data).__name__}")
