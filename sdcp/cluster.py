"""Where fanned-out work runs: on this machine (the default) or as Ray tasks (`--cluster ADDRESS`).

What: `executor(address)` -> `Local()` or `RayCluster(address)`; both have
  `map(fn, items, desc=, gpu=, done=)` -> [fn(*item) for item in items], in the items' order
  whatever order the tasks finish in (so outputs do not depend on the number of workers);
  `done(i, result)` runs on the driver as each finishes (stage files are written there);
  `put(obj)`: a large argument shipped once (Ray's object store; locally the object itself);
  `blocks(n, min_size)`: (first, count) blocks of n units (locally one block: the engine's own
  threads do the work); `describe()`: where it ran, for summary.json.
Ray schedules, retries a task whose worker died (`max_retries`) and ships the data; a task that
raises (bad input) is not retried: its exception is raised here, once, as it would be locally.
Ray is optional: only `RayCluster` imports it.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable, Sequence
from typing import Any

from .errors import InputError

# A task whose worker process died is run again up to this many times (Ray's system failures only).
WORKER_RETRIES = 3
# Seconds to wait for a head's port before refusing the address.
CONNECT_TIMEOUT_S = 5.0
# Blocks per worker: enough to even out unequal blocks, few enough that each task is long
# against Ray's few milliseconds of scheduling (benchmarks/BENCHMARKS.md, "cluster overhead").
BLOCKS_PER_WORKER = 4


def _bar(total: int, desc: str, progress: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False, disable=not progress or not desc)


class Local:
    """This machine, in this process: the same units of work, one after the other."""

    workers = 1
    gpus = 0  # a local GPU is the caller's choice (`sdcp collect --device`)

    def __init__(self, progress: bool = True) -> None:
        self.progress = progress

    def describe(self) -> dict[str, Any]:
        return {"where": "this machine"}

    def put(self, obj: Any) -> Any:
        return obj

    def blocks(self, n: int, min_size: int = 1) -> list[tuple[int, int]]:
        return [(0, n)]

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]], *, desc: str = "", gpu: bool = False,
            done: Callable[[int, Any], None] | None = None) -> list[Any]:
        out = []
        with _bar(len(items), desc, self.progress) as bar:
            for i, item in enumerate(items):
                out.append(fn(*item))
                if done is not None:
                    done(i, out[-1])
                bar.update(1)
        return out


class RayCluster:
    """A Ray cluster: `auto` (the one `ray start` made here), `ray://host:port`, or `local`
    (a private Ray on this machine for this run)."""

    def __init__(self, address: str, progress: bool = True, **init: Any) -> None:
        try:
            import ray
        except ImportError:
            raise InputError(f"--cluster {address}: Ray is not installed (pip install 'sdcp[ray]')") from None
        self.ray, self.address, self.progress = ray, address, progress
        if not ray.is_initialized():
            _check_reachable(address)
            try:
                if address == "local":
                    ray.init(include_dashboard=False, logging_level="ERROR", log_to_driver=False, **init)
                else:
                    ray.init(address=address, logging_level="ERROR", log_to_driver=False, **init)
            except ConnectionError as e:
                raise InputError(f"--cluster {address}: cannot connect to Ray: {e}") from None
        self._remote: dict[Any, Any] = {}

    @property
    def workers(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    @property
    def gpus(self) -> int:
        return int(self.ray.cluster_resources().get("GPU", 0))

    def describe(self) -> dict[str, Any]:
        return {"where": "ray", "address": self.address, "workers": self.workers, "gpus": self.gpus}

    def put(self, obj: Any) -> Any:
        return self.ray.put(obj)

    def blocks(self, n: int, min_size: int = 1) -> list[tuple[int, int]]:
        size = max(min_size, math.ceil(n / (BLOCKS_PER_WORKER * self.workers)))
        return [(first, min(size, n - first)) for first in range(0, n, size)]

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]], *, desc: str = "", gpu: bool = False,
            done: Callable[[int, Any], None] | None = None) -> list[Any]:
        ray = self.ray
        gpus = 1 if gpu and self.gpus >= 1 else 0
        key = (fn, gpus)
        if key not in self._remote:
            self._remote[key] = ray.remote(fn).options(num_cpus=1, num_gpus=gpus, max_retries=WORKER_RETRIES,
                                                       retry_exceptions=False)
        refs = [self._remote[key].remote(*item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            with _bar(len(refs), desc, self.progress) as bar:
                while pending:
                    ready, pending = ray.wait(pending, num_returns=1)
                    i = index[ready[0]]
                    try:
                        out[i] = ray.get(ready[0])
                    except ray.exceptions.RayTaskError as e:  # the task's own exception, raised once, as locally
                        raise e.cause from None
                    if done is not None:
                        done(i, out[i])
                    bar.update(1)
        except BaseException:  # Ctrl-C or a failed task: the rest is not wanted
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return out


def _check_reachable(address: str) -> None:
    """A HOST:PORT (or ray://HOST:PORT) that does not answer is refused in seconds, with one line:
    Ray itself retries an unreachable head for minutes."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # auto, local: Ray finds (or starts) the cluster and says when there is none
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise InputError(f"--cluster {address}: no Ray head answers there ({e})") from None


def executor(address: str | None, progress: bool = True) -> Local | RayCluster:
    """`--cluster ADDRESS` -> where the work runs (None: this machine)."""
    return Local(progress) if address is None else RayCluster(address, progress)


def add_argument(parser: Any) -> None:
    """The `--cluster ADDRESS` option of every command that fans out."""
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run the work as Ray tasks: auto (the cluster `ray start` made), ray://HOST:PORT, or local "
                             "(a private Ray on this machine); needs pip install 'sdcp[ray]' (docs/cluster.md)")
