"""The sampling check of the soundness tests: every sampled state lies in its subset's reach set."""

from __future__ import annotations

import numpy as np

from sdcp.verify.reach import ReachResult

TOL = 1e-12  # the float64 replay's own rounding only: the engine encloses the real-valued run


def assert_inside_reach_sets(result: ReachResult, which: np.ndarray, states: np.ndarray, tol: float = TOL) -> None:
    """`states` (N, T+1, n): runs started in subsets `which` (N,). At every step the engine produced a
    set for (NaN states: a run that stopped, skipped), each state must lie in its subset's box and in
    the box of at least one of that subset's branches: the reach set is the union of the branches,
    the subset's box only their hull. The branches need the problem's `record_branches`."""
    # Both outputs a user reads: the subsets' hull arrays (verify_arrays) and the branches of the
    # result JSON; the second is the stronger check, the first catches arrays that disagree with it.
    boxes = result.subset_hulls[which]  # (N, T+1, n, 2); NaN after a subset stopped
    escapes = (states < boxes[..., 0] - tol) | (states > boxes[..., 1] + tol)
    assert not escapes.any(), (f"{int(escapes.any(axis=(1, 2)).sum())} of {len(which)} runs leave their subset's box; "
                               f"first at {np.argwhere(escapes)[0].tolist()}")
    for s, sub in enumerate(result.raw["subsets"]):
        for k, step in enumerate(sub["steps"]):
            if step["hull"] is None:
                continue  # no set at this step: the subset stopped
            assert "branches" in step, "run the problem with record_branches"
            x = states[which == s, k]
            x = x[np.isfinite(x).all(axis=1)][:, None, :]  # (m, 1, n)
            if not len(x):
                continue
            b = np.array([branch["box"] for branch in step["branches"]], dtype=float)  # (B, n, 2)
            inside = ((x >= b[None, :, :, 0] - tol) & (x <= b[None, :, :, 1] + tol)).all(axis=2).any(axis=1)
            assert inside.all(), (f"subset {s}, step {k}: {int((~inside).sum())} of {len(x)} states lie in none of "
                                  f"its {len(b)} branch boxes; first {x[~inside][0, 0].tolist()}")
