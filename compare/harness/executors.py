"""Running jobs in worker processes: the one process-pool helper, and the sweep's executors.

``run_in_processes(fn, jobs, workers)`` runs ``fn(job)`` for every job in
worker processes and yields ``(index, result)`` as they finish (results are
put back in job order by the caller). How the workers start:

- ``start="spawn"`` (default): fresh interpreters; with ``single_threaded``
  (default) they run with ``WORKER_ENV`` (one BLAS/OpenMP thread each: speed
  on a shared machine, and bit-for-bit results whatever the worker count);
- ``start="fork"``: copies of this process (fast to start, the caches of
  this process come along; POSIX only, spawn elsewhere);
- ``fresh_process_per_task``: one process per job (a job's peak RSS is its own).

No worker outlives the run: an interrupt (Ctrl-C, SIGTERM through the CLI),
a job's exception or a caller that stops iterating terminates the workers at
once (pending jobs are cancelled), and each worker dies with its parent, a
kill -9 of the parent included (Linux's parent-death signal, and a thread
polling the parent's pid elsewhere). Workers ignore SIGINT: Ctrl-C reaches
the whole process group, and the parent stops them.

``LocalExecutor`` (local processes) and ``DaskExecutor`` (a Dask cluster)
share one interface, ``map_unordered(fn, jobs)``, for ``compare.studies.sweep``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from fusion.errors import ConfigError

#: Environment of spawned single-threaded workers (one thread each: speed and bit-for-bit results).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1"}


def default_workers() -> int:
    """Worker processes to use: the CPUs this process may run on, at most 2 by default."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        n = os.cpu_count() or 1
    return max(1, min(2, n))


def check_workers(workers: Any) -> int:
    """workers as an int (ConfigError unless it is a positive integer)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    return workers


@contextlib.contextmanager
def environment(values: Mapping[str, str]):
    """Set environment variables for the duration of the block (spawned children inherit them)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def limit_threads() -> None:
    """One thread for numerical libraries in this process (a worker that may have loaded numpy already)."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass


#: How often a worker checks that its parent still lives [s] (the portable fallback to the parent-death signal).
PARENT_POLL_S = 0.5
#: How long stopped workers get to exit on SIGTERM before they are killed [s].
STOP_GRACE_S = 5.0


def _die_with_parent() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG); False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        pr_set_pdeathsig = 1
        return ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, poll_s: float) -> None:
    """Exit this process as soon as its parent is gone (it was re-parented: getppid changed)."""
    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(1)


def worker_init(parent_pid: int) -> None:
    """Set up a worker process: it dies with its parent and leaves interrupts to it (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the parent stops the workers
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker inherits the CLI's handler: terminate() must kill
    _die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, PARENT_POLL_S), name="locbench-parent-watch",
                     daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor, before: set) -> None:
    """Cancel the pending jobs and terminate the pool's processes (those started after ``before``), now."""
    pool.shutdown(wait=False, cancel_futures=True)
    ours = [p for p in multiprocessing.active_children() if p not in before]
    for p in ours:
        p.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for p in ours:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


def run_in_processes(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int, *, start: str = "spawn",
                     single_threaded: bool = True, fresh_process_per_task: bool = False,
                     return_exceptions: bool = False) -> Iterator[tuple[int, Any]]:
    """Yield (index into jobs, fn(job)) as the workers finish (see the module docstring).

    fn must be importable by name (a module-level function) and jobs
    picklable. return_exceptions: yield a job's exception as its result
    instead of raising it.
    """
    if not jobs:
        return
    check_workers(workers)
    method = start if start in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    env = environment(WORKER_ENV) if single_threaded else contextlib.nullcontext()
    before = set(multiprocessing.active_children())
    with env:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                                   max_tasks_per_child=1 if fresh_process_per_task else None,
                                   initializer=worker_init, initargs=(os.getpid(),))
        try:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            for fut in as_completed(futures):
                if return_exceptions:
                    try:
                        result = fut.result()
                    except Exception as exc:  # the worker died or the job raised
                        result = exc
                else:
                    result = fut.result()
                yield futures[fut], result
        except BaseException:  # an interrupt, a job's exception, or the caller stopped iterating
            _stop_workers(pool, before)
            raise
        pool.shutdown(wait=True)


class LocalExecutor:
    """Jobs in local worker processes (spawned, one thread each); ``workers`` processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = check_workers(workers)

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """(index, result or the exception it raised) per job, as they finish."""
        yield from run_in_processes(fn, jobs, self.workers, return_exceptions=True)

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "workers": self.workers}


#: How long to wait for a Dask scheduler to answer [s] (Dask's own default is 30 s).
DASK_CONNECT_TIMEOUT_S = 10.0
_SCHEDULER_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")


def check_scheduler_address(address: Any) -> str:
    """A Dask scheduler address [PROTOCOL://]HOST:PORT (ConfigError naming --scheduler otherwise)."""
    match = _SCHEDULER_ADDRESS.fullmatch(address) if isinstance(address, str) else None
    if match is None or not 1 <= int(match.group(1)) <= 65535:
        raise ConfigError(f"--scheduler {address!r}: not a Dask scheduler address; give tcp://HOST:PORT "
                          f"(e.g. tcp://127.0.0.1:8786)")
    return address


class DaskExecutor:
    """Jobs as tasks on a Dask cluster: ``distributed.Client(address)``, or a LocalCluster.

    address: a scheduler address ("tcp://host:8786"), or None for a
    ``LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)``
    closed again at the end. Its workers need locbench installed; jobs
    carry everything they need, and only the driver writes files.
    connect_timeout_s: how long a scheduler at ``address`` has to answer
    (then a ConfigError naming --scheduler).
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int = 2,
                 connect_timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
        self.address = None if address is None else check_scheduler_address(address)
        self.workers = check_workers(workers)
        self.connect_timeout_s = connect_timeout_s

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
                      keys: Sequence[str] | None = None) -> Iterator[tuple[int, Any]]:
        """(index, result or the exception it raised) per job, as they finish; keys: Dask task keys."""
        try:
            from distributed import Client, LocalCluster
            from distributed import as_completed as dask_completed
        except ImportError:
            raise ConfigError("the dask executor needs dask[distributed]: pip install 'locbench[dask]'") from None
        if not jobs:
            return
        cluster = None
        if self.address is None:
            # no dashboard, and the scheduler's HTTP server on a free local port: a second cluster on a shared
            # machine would otherwise find 8787 taken and warn about it on every run
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env=dict(WORKER_ENV),
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            client = Client(cluster)
        else:
            client = self._connect(Client)
        try:
            futures = {}
            for i, job in enumerate(jobs):
                key = None if keys is None else keys[i]
                futures[client.submit(fn, job, key=key, pure=False)] = i
            for fut in dask_completed(list(futures)):
                try:
                    result = fut.result()
                except Exception as exc:  # the worker died or the task could not run
                    result = exc
                yield futures[fut], result
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def _connect(self, client_type: Any) -> Any:
        """A Client of the scheduler at ``address``; ConfigError naming --scheduler when none answers in time.

        A plain TCP address is probed first, so a refused connection fails at once instead of after
        Dask's retries for the whole timeout.
        """
        address = str(self.address)
        try:
            if address.startswith("tcp://") or "://" not in address:
                host, _, port = address.removeprefix("tcp://").rpartition(":")
                socket.create_connection((host.strip("[]"), int(port)), timeout=self.connect_timeout_s).close()
            return client_type(address, timeout=self.connect_timeout_s)
        except (OSError, ValueError) as exc:  # OSError includes TimeoutError and a refused connection
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise ConfigError(f"--scheduler {address}: no Dask scheduler answered within "
                              f"{self.connect_timeout_s:g} s ({reason})") from None

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "scheduler": self.address or "LocalCluster", "workers": self.workers}


def make_executor(kind: str = "local", workers: int = 1, scheduler: str | None = None) -> LocalExecutor | DaskExecutor:
    """``LocalExecutor(workers)`` for "local", ``DaskExecutor(scheduler, workers)`` for "dask"."""
    if kind == "local":
        if scheduler is not None:
            raise ConfigError("--scheduler is for the dask executor")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ConfigError(f"unknown executor {kind!r}; use local or dask")
