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

``LocalExecutor`` (local processes) and ``DaskExecutor`` (a Dask cluster)
share one interface, ``map_unordered(fn, jobs)``, for ``compare.studies.sweep``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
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
    with env, ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                                  max_tasks_per_child=1 if fresh_process_per_task else None) as pool:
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


class DaskExecutor:
    """Jobs as tasks on a Dask cluster: ``distributed.Client(address)``, or a LocalCluster.

    address: a scheduler address ("tcp://host:8786"), or None for a
    ``LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)``
    closed again at the end. Its workers need locbench installed; jobs
    carry everything they need, and only the driver writes files.
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int = 2) -> None:
        self.address = address
        self.workers = check_workers(workers)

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
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env=dict(WORKER_ENV))
            client = Client(cluster)
        else:
            client = Client(self.address)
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
