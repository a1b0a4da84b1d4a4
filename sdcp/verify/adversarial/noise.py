"""The perception bound at a state, for the adversarial search: one rule in numpy and in torch.

What:   `eta_numpy(bound, x, k, variables, column)` / `eta_torch(...)`: the bound on a perceived
        quantity's error at states x (..., n) over `variables`, at step k - a time bound's eta[k], a
        region bound's eta of the region its variable lies in (edges[i-1] < x <= edges[i], the first
        region also x = edges[0]), a partition's column `column` of the box the state is in (lo < x <= hi
        on every axis, closed at the domain's floor: `sdcp.conformal.boxes.box_index`).
Sound:  where the bound says nothing (outside the edges or domain, a null entry, past a time bound's
        steps) the value is 0: any noise is admissible there, and 0 is one of them.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ...conformal.bounds import Bounds
from ...conformal.boxes import box_index
from ...conformal.regions import region_index


def _finite(values: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(values), values, 0.0)


def eta_numpy(bound: Bounds, x: np.ndarray, k: int, variables: Sequence[str], column: int = 0) -> np.ndarray:
    """The bound at states x (..., n), step k, as float64 (...); 0 where the bound says nothing."""
    x = np.asarray(x, dtype=np.float64)
    if bound.kind == "time":
        return np.full(x.shape[:-1], float(_finite(bound.eta[k:k + 1])[0]) if k < bound.eta.size else 0.0)
    if bound.kind == "region":
        idx = region_index(x[..., list(variables).index(bound.variable)], bound.edges)
        return np.where(idx >= 0, _finite(bound.eta)[np.clip(idx, 0, None)], 0.0)
    idx = box_index(x[..., [list(variables).index(v) for v in bound.variables]], bound.boxes, bound.domain)
    return np.where(idx >= 0, _finite(bound.eta[:, column])[np.clip(idx, 0, None)], 0.0)


def eta_torch(bound: Bounds, x: Any, k: int, variables: Sequence[str], column: int = 0) -> Any:
    """Same as `eta_numpy` on a torch tensor x (..., n); no gradient flows through the piecewise constant e."""
    import torch

    xd = x.detach()
    if bound.kind == "time":
        return torch.full(xd.shape[:-1], float(_finite(bound.eta[k:k + 1])[0]) if k < bound.eta.size else 0.0, dtype=x.dtype)
    if bound.kind == "region":
        p = xd[..., list(variables).index(bound.variable)]
        edges = torch.as_tensor(bound.edges, dtype=x.dtype)
        eta = torch.as_tensor(_finite(bound.eta), dtype=x.dtype)
        idx = torch.clamp(torch.searchsorted(edges, p.contiguous(), right=False), 1, len(bound.eta)) - 1  # edges[i-1] < p <= edges[i]
        return torch.where((p >= edges[0]) & (p <= edges[-1]), eta[idx], torch.zeros_like(p))
    c = xd[..., [list(variables).index(v) for v in bound.variables]].unsqueeze(-2)  # (..., 1, k) against (M, k)
    lo, hi = (torch.as_tensor(bound.boxes[:, :, i], dtype=x.dtype) for i in (0, 1))
    floor = torch.as_tensor(bound.domain[:, 0], dtype=x.dtype)
    values = torch.as_tensor(_finite(bound.eta[:, column]), dtype=x.dtype)
    inside = (((c > lo) | ((c == lo) & (lo == floor))) & (c <= hi)).all(dim=-1)  # box_index's rule, all boxes at once
    last = inside.shape[-1] - 1 - torch.argmax(inside.flip(-1).to(torch.int8), dim=-1)  # a later box wins, as there
    return torch.where(inside.any(dim=-1), values[last], torch.zeros((), dtype=x.dtype))
