"""Drive any estimator over a log at its tick rate, identically for all.

Ticks are t_k = t_start + k * Ts for k = 1..K (t_start the log's first stamp);
tick k receives exactly the measurements with t_{k-1} < t <= t_k, sorted by
stamp. Every estimator sees this same sequence (``tick_schedule``), and the
wall time of every ``step`` is recorded with ``time.perf_counter_ns``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from compare.log import Log
from fusion.errors import EstimatorError, LocbenchError, LogError
from fusion.types import Estimate, Estimator, Measurement

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Tick:
    """One tick: its time [s] and the measurements that arrived since the previous tick."""

    t: float
    measurements: tuple[Measurement, ...]


def tick_schedule(log: Log, rate_hz: float, t_end: float | None = None) -> list[Tick]:
    """The tick sequence for a log at rate_hz (see the module docstring)."""
    if not rate_hz > 0:
        raise LogError(f"tick rate must be positive, got {rate_hz!r}")
    measurements = log.measurements()
    if not measurements:
        raise LogError(f"log {log.name!r}: no measurements to run on")
    Ts = 1.0 / rate_hz
    t0 = log.t_start
    t_last = log.t_end if t_end is None else t_end
    n_ticks = int(np.ceil((t_last - t0) / Ts - 1e-9))
    stamps = np.array([m.t for m in measurements])
    tick_times = t0 + Ts * np.arange(1, n_ticks + 1)
    # measurement i belongs to the first tick with t_tick >= t_i; samples at t0 go to tick 1
    idx = np.searchsorted(tick_times, stamps, side="left")
    ticks: list[Tick] = []
    bounds = np.searchsorted(idx, np.arange(n_ticks + 1), side="left")
    for k in range(n_ticks):
        ticks.append(Tick(float(tick_times[k]), tuple(measurements[bounds[k] : bounds[k + 1]])))
    return ticks


@dataclass
class RunResult:
    """What one estimator did on one log.

    t (K,), x (K, 8), P (K, 8, 8) per tick; step_ns (K,) wall time of each
    step; cpu_s total process CPU time of the run; innovations: optional
    per-tick innovation records when the estimator exposes them.
    """

    estimator: str
    log: str
    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    step_ns: np.ndarray
    cpu_s: float
    wall_s: float
    innovations: list = field(default_factory=list)
    smoothed: object | None = None

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0


def run_estimator(
    estimator: Estimator,
    log: Log,
    ticks: Sequence[Tick] | None = None,
    rate_hz: float = 60.0,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """Reset the estimator and step it over every tick of the log."""
    if ticks is None:
        ticks = tick_schedule(log, rate_hz)
    if not ticks:
        raise LogError(f"log {log.name!r}: too short for one tick at {rate_hz} Hz")
    estimator.reset()
    K = len(ticks)
    t = np.empty(K)
    x = np.empty((K, 8))
    P = np.empty((K, 8, 8))
    step_ns = np.empty(K, dtype=np.int64)
    innovations: list = []
    cpu0, wall0 = time.process_time(), time.perf_counter()
    name = getattr(estimator, "name", type(estimator).__name__)
    for k, tick in enumerate(ticks):
        start = time.perf_counter_ns()
        try:
            est: Estimate = estimator.step(tick.t, tick.measurements)
        except LocbenchError:
            raise
        except Exception as exc:  # a numerical failure inside an estimator: fail this case with a clear error
            logger.debug("%s failed at t=%.6f", name, tick.t, exc_info=True)
            raise EstimatorError(f"estimator {name} failed on log {log.name!r} at tick t={tick.t:.6f} s "
                                 f"({k + 1} of {K}): {type(exc).__name__}: {exc}") from exc
        step_ns[k] = time.perf_counter_ns() - start
        t[k], x[k], P[k] = est.t, est.x, est.P
        last = getattr(estimator, "last_innovations", None)
        if last:
            innovations.extend(last)
        if progress is not None and k % 1000 == 0:
            progress(k)
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    smoothed = estimator.smoothed_trajectory() if hasattr(estimator, "smoothed_trajectory") else None
    logger.debug("%s on %s: %d ticks in %.2f s", name, log.name, K, wall_s)
    run = RunResult(name, log.name, t, x, P, step_ns, cpu_s, wall_s, innovations, smoothed)
    check_finite_run(run)
    return run


def check_finite_run(run: RunResult) -> None:
    """EstimatorError naming the first tick whose estimate (state or covariance) is NaN or infinite.

    An estimator must never return a non-finite estimate silently; the runner and the metrics call
    this so such a run fails its case instead of being written or scored.
    """
    x = np.asarray(run.x, dtype=float).reshape(len(run.t), -1)
    P = np.asarray(run.P, dtype=float).reshape(len(run.t), -1)
    bad = ~(np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(P), axis=1) & np.isfinite(run.t))
    if np.any(bad):
        k = int(np.argmax(bad))
        from fusion.state import STATE_NAMES

        states = [n for n, v in zip(STATE_NAMES, x[k]) if not np.isfinite(v)]
        what = f"state {', '.join(states)}" if states else "covariance"
        raise EstimatorError(f"estimator {run.estimator} returned a non-finite estimate on log {run.log!r}: "
                             f"{what} at tick t={run.t[k]:.6f} s ({k + 1} of {len(run.t)}; "
                             f"{int(np.count_nonzero(bad))} such ticks)")
