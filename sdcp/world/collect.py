"""The lockstep collection loop every world runs: render -> perceive -> control -> step, all
trajectories at once.

What: `lockstep(x0, steps, perceive, control, step, done=None)` -> states (N, T+1, k), estimates
  (N, T+1), controls (N, T), lengths (N,). At each time t, for every trajectory still running:
  estimate = perceive(states) (the world renders its frames and runs its CNN, in chunks of `batch`);
  a trajectory whose state is `done` (Mountain Car: the goal) ends there (length t, its estimate
  recorded); the others get u = control(estimate, state) and state <- step(state, u). Without `done`
  every trajectory runs all T steps. Entries after a trajectory's end are NaN.
  `controller_arg` (a Controller or a file, default the world's shipped one), `torch_threads` (the
  CNN's threads while collecting, restored after) and `collect_bytes` (the memory checked first).
Soundness of the data: the stored controls are exactly `control` of the stored estimates and
  states, the states follow `step` exactly (each world's tests check both on collected files).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .controller import Controller, load_controller


def collect_bytes(n: int, steps: int) -> int:
    """Memory the arrays of `n` trajectories of `steps` steps take, about twice over (save, validate)."""
    return 2 * 8 * 4 * int(n) * (int(steps) + 1)


def controller_arg(controller: Controller | str | Path | None, default: Callable[[], Path]) -> tuple[Controller, str]:
    """The controller to run and its path for the metadata: `controller` itself ("<in memory>"), or the
    file it names, or the world's shipped one (`default()`)."""
    if isinstance(controller, Controller):
        return controller, "<in memory>"
    path = str(controller or default())
    return load_controller(path), path


@contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """torch's thread count set to `threads` inside the block and restored after (None: left alone)."""
    if threads is None:
        yield
        return
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def lockstep(x0: np.ndarray, steps: int, perceive: Callable[[np.ndarray], np.ndarray],
             control: Callable[[np.ndarray, np.ndarray], np.ndarray], step: Callable[[np.ndarray, np.ndarray], np.ndarray],
             done: Callable[[np.ndarray], np.ndarray] | None = None, batch: int = 1024, progress: bool = False,
             desc: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Run the closed loop from the states `x0` (N, k) for at most `steps` steps; see the module docstring."""
    x = np.array(x0, dtype=np.float64)
    n, steps = x.shape[0], int(steps)
    states = np.full((n, steps + 1, x.shape[1]), np.nan)
    estimates = np.full((n, steps + 1), np.nan)
    controls = np.full((n, steps), np.nan)
    lengths = np.full(n, steps, dtype=np.int64)
    states[:, 0] = x
    alive = np.ones(n, dtype=bool)  # state t exists (t <= length)
    bar = tqdm(total=steps + 1, desc=desc, unit="step", disable=not progress)
    for t in range(steps + 1):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        est = np.empty(idx.size)
        for s in range(0, idx.size, batch):
            est[s : s + batch] = perceive(x[idx[s : s + batch]])
        estimates[idx, t] = est
        stop = done(x[idx]) if done is not None else np.zeros(idx.size, dtype=bool)
        lengths[idx[stop]] = t
        alive[idx[stop]] = False
        if t == steps:
            break
        go = idx[~stop]
        u = control(est[~stop], x[go])
        controls[go, t] = u
        x[go] = step(x[go], u)
        states[go, t + 1] = x[go]
        bar.update(1)
        bar.set_postfix(running=int(go.size), refresh=False)
    bar.close()
    return states, estimates, controls, lengths
