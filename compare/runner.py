"""Drive any estimator over a log at its tick rate, identically for all.

Ticks are t_k = t_start + k * Ts for k = 1..K (t_start the log's first stamp);
tick k receives exactly the measurements that *arrived* in (t_{k-1}, t_k],
sorted by stamp (ties by source). A measurement's arrival is its
``t_arrival`` (a bag's record time, a modelled transport delay), or its stamp
when it has none; one that "arrives" before its stamp (a sensor clock ahead
of the recorder's) is delivered at its stamp, since no estimator can use it
earlier. Measurements arriving at or before t_start go to tick 1; the last
tick is the first at or after the last arrival. With every arrival equal to
its stamp this is exactly the stamp schedule. Every estimator sees this same
sequence (``tick_schedule``), and the wall time of every ``step`` is recorded
with ``time.perf_counter_ns``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from compare.log import Log
from fusion.errors import LogError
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
    delivered = delivery_times(measurements)
    t_last = float(delivered.max()) if t_end is None else t_end
    n_ticks = int(np.ceil((t_last - t0) / Ts - 1e-9))
    tick_times = t0 + Ts * np.arange(1, n_ticks + 1)
    # measurement i belongs to the first tick with t_tick >= its delivery; samples at t0 go to tick 1
    idx = np.searchsorted(tick_times, delivered, side="left")
    if log.has_arrival:  # regroup by tick; the stable sort keeps stamp order within a tick
        order = np.argsort(idx, kind="stable")
        measurements = [measurements[i] for i in order]
        idx = idx[order]
    ticks: list[Tick] = []
    bounds = np.searchsorted(idx, np.arange(n_ticks + 1), side="left")
    for k in range(n_ticks):
        ticks.append(Tick(float(tick_times[k]), tuple(measurements[bounds[k] : bounds[k + 1]])))
    return ticks


def delivery_times(measurements: Sequence[Measurement]) -> np.ndarray:
    """(N,) when each measurement can be delivered [s]: its arrival, but never before its stamp."""
    stamps = np.array([m.t for m in measurements])
    arrival = np.array([m.arrival for m in measurements])
    return np.maximum(arrival, stamps)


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
    for k, tick in enumerate(ticks):
        start = time.perf_counter_ns()
        est: Estimate = estimator.step(tick.t, tick.measurements)
        step_ns[k] = time.perf_counter_ns() - start
        t[k], x[k], P[k] = est.t, est.x, est.P
        last = getattr(estimator, "last_innovations", None)
        if last:
            innovations.extend(last)
        if progress is not None and k % 1000 == 0:
            progress(k)
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    smoothed = estimator.smoothed_trajectory() if hasattr(estimator, "smoothed_trajectory") else None
    logger.debug("%s on %s: %d ticks in %.2f s", getattr(estimator, "name", "?"), log.name, K, wall_s)
    return RunResult(getattr(estimator, "name", type(estimator).__name__), log.name, t, x, P, step_ns, cpu_s, wall_s,
                     innovations, smoothed)
