"""Where fanned-out work runs: on this machine (the default) or as Ray tasks (`--cluster ADDRESS`).

What: `executor(address, jobs=)` -> `Local(jobs)` or `RayCluster(address)`; both have
  `map(fn, items, desc=, gpu=, done=)` -> [fn(*item) for item in items], in the items' order
  whatever order the tasks finish in (so outputs do not depend on the number of workers);
  `done(i, result)` runs on the driver as each finishes (stage files are written there);
  `put(obj)`: a large argument shipped once (Ray's object store; locally the object itself);
  `blocks(n, min_size)`: (first, count) blocks of n units (locally one block: the engine's own
  threads do the work); `describe()`: where it ran, for summary.json.
Locally the units run one after the other in this process (jobs 1), or in a pool of `jobs` worker
processes (jobs > 1; one pool per `Local`, started at its first map of two or more units).
Ray schedules, retries a task whose worker died (`max_retries`) and ships the data; a task that
raises (bad input) is not retried: its exception is raised here, once, as it would be locally.
Ray is optional: only `RayCluster` imports it.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import weakref
from collections.abc import Callable, Sequence
from typing import Any

from .errors import InputError

# A task whose worker process died is run again up to this many times (Ray's system failures only).
WORKER_RETRIES = 3
# Seconds to wait for a head's port, and then for its first reply, before refusing the address.
CONNECT_TIMEOUT_S = 5.0
# HTTP/2's client connection preface and an empty SETTINGS frame (RFC 9113, 3.4): a gRPC server's
# first reply to it is its own SETTINGS frame.
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
# Blocks per worker: enough to even out unequal blocks, few enough that each task is long
# against Ray's few milliseconds of scheduling (benchmarks/BENCHMARKS.md, "cluster overhead").
BLOCKS_PER_WORKER = 4


def _bar(total: int, desc: str, progress: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False, disable=not progress or not desc)


def cores() -> int:
    """The cores this process may run on (`--jobs 0`)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def task_gpus(gpu: bool, cluster_gpus: int) -> int:
    """GPUs a task asks Ray for: one for a GPU task (collection, CNN training) when the cluster has
    one, else none (the task then runs on a CPU; asking for a GPU that no node has would hang)."""
    return 1 if gpu and cluster_gpus >= 1 else 0


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the driver, which stops them (a terminal sends SIGINT to all)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: Any) -> None:
    """Stop a process pool now, running units included (Ctrl-C or a failed unit: the rest is not wanted)."""
    stop = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if stop is not None:
        stop()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


class Local:
    """This machine: the units one after the other in this process (jobs 1), or in a pool of
    `jobs` worker processes (`--jobs`; 0 = all cores), results in the items' order either way."""

    gpus = 0  # a local GPU is the caller's choice (`sdcp collect --device`)

    def __init__(self, progress: bool = True, jobs: int = 1) -> None:
        self.progress = progress
        self.workers = cores() if jobs == 0 else max(1, int(jobs))
        self._pool: Any = None

    def describe(self) -> dict[str, Any]:
        return {"where": "this machine", "workers": self.workers}

    def put(self, obj: Any) -> Any:
        return obj

    def blocks(self, n: int, min_size: int = 1) -> list[tuple[int, int]]:
        return [(0, n)]

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]], *, desc: str = "", gpu: bool = False,
            done: Callable[[int, Any], None] | None = None) -> list[Any]:
        if self.workers > 1 and len(items) > 1:
            return self._map_pool(fn, items, desc, done)
        out = []
        with _bar(len(items), desc, self.progress) as bar:
            for i, item in enumerate(items):
                out.append(fn(*item))
                if done is not None:
                    done(i, out[-1])
                bar.update(1)
        return out

    def _map_pool(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]], desc: str,
                  done: Callable[[int, Any], None] | None) -> list[Any]:
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        import multiprocessing

        if self._pool is None:
            # spawn: a fresh interpreter per worker (fork would copy torch's and the engine's threads' state)
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_ignore_sigint)
            weakref.finalize(self, self._pool.shutdown)
        futures = [self._pool.submit(fn, *item) for item in items]
        index = {f: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(futures)
        pending = set(futures)
        try:
            with _bar(len(futures), desc, self.progress) as bar:
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in sorted(finished, key=index.__getitem__):
                        i = index[f]
                        out[i] = f.result()  # a unit's own exception, raised here once, as in this process
                        if done is not None:
                            done(i, out[i])
                        bar.update(1)
        except BaseException:
            _stop_pool(self._pool)
            self._pool = None
            raise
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
            except Exception as e:  # Ray raises a bare Exception when its start times out under load
                what = "start a private Ray" if address == "local" else "connect to Ray"
                reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
                try:
                    ray.shutdown()  # the processes a half-done start left behind
                except Exception:
                    pass
                raise InputError(f"--cluster {address}: could not {what}: {reason}") from None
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
        gpus = task_gpus(gpu, self.gpus)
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
        except KeyboardInterrupt:
            # Not cancelled: Ray 2.61 can abort the driver (a check in its task manager fails when a
            # reply arrives for a task cancelled mid-reply), and the driver is on its way out
            # (sdcp.cli exits at once), which ends its tasks.
            raise
        except BaseException:  # a failed task: the rest is not wanted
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
        conn = socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S)
    except OSError as e:
        raise InputError(f"--cluster {address}: no Ray head answers there ({e})") from None
    with conn:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return  # a TLS head answers a TLS hello only; Ray's own handshake says the rest
        # Something accepts the connection; a Ray head (GCS or Ray Client server) is a gRPC server,
        # which answers HTTP/2's client preface with its SETTINGS frame at once. Anything else (a web
        # server, a silent listener) would keep ray.init waiting for minutes.
        try:
            conn.sendall(_HTTP2_PREFACE)
            reply = b""
            while len(reply) < 9:
                part = conn.recv(9 - len(reply))
                if not part:
                    break
                reply += part
        except OSError as e:  # socket.timeout included
            reply = b""
            why = f"no gRPC reply in {CONNECT_TIMEOUT_S:g} s" if isinstance(e, TimeoutError) else str(e)
        else:
            why = "the connection was closed" if len(reply) < 9 else f"its reply {reply[:9]!r} is not gRPC's"
        if len(reply) < 9 or reply[3] != 0x04:  # byte 3 of a frame header: its type, 4 = SETTINGS
            raise InputError(f"--cluster {address}: something accepts connections there but is not a Ray head ({why})")


def executor(address: str | None, progress: bool = True, jobs: int = 1) -> Local | RayCluster:
    """`--cluster ADDRESS` -> where the work runs (None: this machine, in `jobs` processes)."""
    return Local(progress, jobs) if address is None else RayCluster(address, progress)


def add_argument(parser: Any) -> None:
    """The `--cluster ADDRESS` option of every command that fans out."""
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run the work as Ray tasks: auto (the cluster `ray start` made), ray://HOST:PORT, or local "
                             "(a private Ray on this machine); needs pip install 'sdcp[ray]' (docs/cluster.md)")
