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
with ``time.perf_counter_ns`` (or an injected clock) around the call alone:
not the loop's lookups, nor the freeing of the previous tick's estimate (the
loop drops it after the tick, outside the next interval).

Warm-up: a first call pays for compiling (numba JIT or loading its cache) and
for first-use allocations, which is not the cost of a tick. So before the
clock starts, an estimator with compiled code (``fusion.types.WarmsUp``)
compiles every kernel its step can reach on a drive of its own (the first
ticks of a log may not reach them all: an estimator waiting for its first
absolute fix calls none), then the loop steps it over the first
``WARMUP_TICKS`` ticks, untimed per tick, and records both as ``warmup_s``;
then it resets the estimator and runs every tick, timed. ``reset`` returns an estimator to its
initial state (the conformance suite checks it), so the estimates are the
same as without the pass.
"""

from __future__ import annotations

import gc
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from compare.log import Log
from fusion.config import DEFAULT_LOG_LIMITS, LogLimits
from fusion.errors import EstimatorError, LocbenchError, LogError
from fusion.state import StateLayout
from fusion.types import (
    Estimate,
    Estimator,
    HasInnovations,
    HasRunInfo,
    Innovation,
    Measurement,
    SmoothedTrajectory,
    Smooths,
    WarmsUp,
)

logger = logging.getLogger(__name__)

#: Ticks of the warm-up pass (one second at 60 Hz: every source has spoken, every kernel has been called).
WARMUP_TICKS = 60


@dataclass(frozen=True)
class Tick:
    """One tick: its time [s] and the measurements that arrived since the previous tick."""

    t: float
    measurements: tuple[Measurement, ...]


def schedule_size(log: Log, rate_hz: float, t_end: float | None = None,
                  limits: LogLimits = DEFAULT_LOG_LIMITS) -> int:
    """The number of ticks of a log at rate_hz, after checking that the work is sane.

    The rate must lie in [limits.min_rate_hz, limits.max_rate_hz] (ConfigError), the
    span from the first stamp to t_end (default the last stamp; the tick loop passes the last
    delivery) within limits.max_span_s
    and the tick count within limits.max_ticks (LogError): memory grows with the
    ticks (an estimate and its covariance each), so a far-off stamp or an absurd
    rate must be a clear error, never an allocation of the whole machine.
    """
    limits.check_rate(float(rate_hz), "tick rate")
    t0 = log.t_start
    t_last = log.t_end if t_end is None else t_end
    span_s = t_last - t0
    if not (np.isfinite(span_s) and span_s <= limits.max_span_s):
        raise LogError(f"log {log.name!r}: its stamps span {span_s:.6g} s ({t0:.6f} to {t_last:.6f}), more than "
                       f"limits.max_span_s = {limits.max_span_s:g} s; a far-off stamp, or several logs in one? "
                       f"(`locbench inspect` shows each topic's first and last stamp)")
    n_ticks = int(np.ceil(span_s / (1.0 / rate_hz) - 1e-9))  # the tick loop's own arithmetic, bit for bit
    if n_ticks > limits.max_ticks:
        raise LogError(f"log {log.name!r}: {span_s:.6g} s at {rate_hz:g} Hz is {n_ticks} ticks, more than "
                       f"limits.max_ticks = {limits.max_ticks:g} (each holds an estimate and its covariance); "
                       f"lower the rate or split the log")
    return max(n_ticks, 0)


def tick_schedule(log: Log, rate_hz: float, t_end: float | None = None,
                  limits: LogLimits = DEFAULT_LOG_LIMITS) -> list[Tick]:
    """The tick sequence for a log at rate_hz (see the module docstring; bounds: ``schedule_size``)."""
    if not rate_hz > 0:
        raise LogError(f"tick rate must be positive, got {rate_hz!r}")
    measurements = log.measurements()
    if not measurements:
        raise LogError(f"log {log.name!r}: no measurements to run on")
    Ts = 1.0 / rate_hz
    t0 = log.t_start
    delivered = delivery_times(measurements)
    n_ticks = schedule_size(log, rate_hz, float(delivered.max()) if t_end is None else t_end, limits)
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


#: The one progress-callback signature of the harness: progress(done, total, label).
Progress = Callable[[int, int, str], None]
#: A monotonic clock in integer nanoseconds (``time.perf_counter_ns``; a test injects a fake one).
ClockNs = Callable[[], int]


class TickObserver(Protocol):
    """Watches a run tick by tick (e.g. the soak's health checks), outside the timed ``step``."""

    def start(self, estimator: Estimator, ticks: int) -> None:
        """Called once after ``reset``, before the first tick."""

    def tick(self, k: int, tick: Tick, estimate: Estimate, step_ns: int) -> None:
        """Called after tick k's ``step`` (which took step_ns [ns]) with its estimate."""


@dataclass
class RunResult:
    """What one estimator did on one log.

    t (K,) tick times [s]; x (K, n), P (K, n, n) the estimate per tick (n
    the state layout's dimension, ``layout``; K = 0 rows when the run was
    not recorded); step_ns (K,) wall time of each step [ns]; cpu_s total
    process CPU time of the run [s]; innovations: every tick's records when
    the estimator reports them (``fusion.types.HasInnovations``); smoothed:
    its smoothed trajectory when it keeps one (``fusion.types.Smooths``);
    warmup_s: wall time of the warm-up pass before the timed run [s] (None:
    no pass), never part of step_ns (a compile pass, unrelated to scoring);
    initialized_at_s: the tick time [s] at which the estimator's pose became
    known (``Estimator.initialized_at_s``; None: never), where scoring starts.
    info: what the estimator says about how it ran (``fusion.types.HasRunInfo``,
    e.g. the smoother's start prior).
    """

    estimator: str
    log: str
    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    step_ns: np.ndarray
    cpu_s: float
    wall_s: float
    innovations: list[Innovation] = field(default_factory=list)
    smoothed: SmoothedTrajectory | None = None
    warmup_s: float | None = None
    initialized_at_s: float | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0

    @property
    def layout(self) -> StateLayout:
        """The state layout of x (8 or 9 states)."""
        return StateLayout.of_dim(self.x.shape[1])


def run_estimator(
    estimator: Estimator,
    log: Log,
    ticks: Sequence[Tick] | None = None,
    rate_hz: float = 60.0,
    progress: Progress | None = None,
    *,
    observer: TickObserver | None = None,
    record: bool = True,
    innovations: bool = True,
    warmup_ticks: int = WARMUP_TICKS,
    clock_ns: ClockNs = time.perf_counter_ns,
) -> RunResult:
    """Reset the estimator and step it over every tick of the log: the one tick loop.

    ticks: the shared tick list (default ``tick_schedule(log, rate_hz)``);
    progress(done, total, label) every 1000 ticks and at the end; observer:
    sees every tick outside the timed call; record: keep every estimate
    (x, P) and innovation; off, only times are kept (a long soak must not
    hold an hour of covariances and innovation records); innovations: with
    record, also keep the innovation records (off for a run that needs only
    the trajectory: building them between steps evicts the step's data from
    the caches, which the next step pays for); warmup_ticks: length of the warm-up pass (0: none; see
    the module docstring); clock_ns: the clock of step_ns, warmup_s and wall_s.
    """
    if ticks is None:
        ticks = tick_schedule(log, rate_hz)
    if not ticks:
        raise LogError(f"log {log.name!r}: too short for one tick at {rate_hz} Hz")
    warmup_s = None
    if warmup_ticks > 0 or isinstance(estimator, WarmsUp):
        w0 = clock_ns()
        if isinstance(estimator, WarmsUp):  # every compiled kernel, even those the first ticks do not reach
            estimator.warm_up()
        estimator.reset()
        for tick in ticks[:warmup_ticks]:
            try:
                estimator.step(tick.t, tick.measurements)
            except Exception:  # the timed run below meets the same failure and reports it with its tick
                break
        warmup_s = (clock_ns() - w0) / 1e9
    estimator.reset()
    if observer is not None:
        observer.start(estimator, len(ticks))
    # the harness's own objects (logs, earlier runs' results) out of the collector's sight while timing: a
    # full collection of a big process is a pause of seconds that would land in some estimator's step
    gc.collect()
    gc.freeze()
    try:
        return _timed_loop(estimator, log, ticks, progress, observer, record, warmup_s, innovations, clock_ns)
    finally:
        gc.unfreeze()


def _timed_loop(estimator: Estimator, log: Log, ticks: Sequence[Tick], progress: Progress | None,
                observer: TickObserver | None, record: bool, warmup_s: float | None,
                keep_innovations: bool, clock_ns: ClockNs) -> RunResult:
    """The timed pass of ``run_estimator`` (the estimator reset, the observer not started)."""
    name = estimator.name
    K = len(ticks)
    t = np.empty(K)
    x: np.ndarray | None = None
    P: np.ndarray | None = None
    step_ns = np.empty(K, dtype=np.int64)
    innovations: list[Innovation] = []
    reporter = estimator if record and keep_innovations and isinstance(estimator, HasInnovations) else None
    # the clock brackets the call alone: the method and the tick's fields are looked up before it, and the
    # previous estimate is freed after the tick (rebinding est would free it inside the next tick's interval)
    step = estimator.step
    cpu0, wall0 = time.process_time(), clock_ns()
    for k, tick in enumerate(ticks):
        t_tick, measurements = tick.t, tick.measurements
        start = clock_ns()
        try:
            est: Estimate = step(t_tick, measurements)
        except LocbenchError:
            raise
        except Exception as exc:  # a numerical failure inside an estimator: fail this case with a clear error
            logger.debug("%s failed at t=%.6f", name, tick.t, exc_info=True)
            raise EstimatorError(f"estimator {name} failed on log {log.name!r} at tick t={tick.t:.6f} s "
                                 f"({k + 1} of {K}): {type(exc).__name__}: {exc}") from exc
        elapsed = clock_ns() - start
        step_ns[k] = elapsed
        t[k] = est.t
        if x is None or P is None:  # the layout's dimension is the first estimate's
            n = est.x.shape[0]
            x, P = np.empty((K if record else 0, n)), np.empty((K if record else 0, n, n))
        if record:
            x[k], P[k] = est.x, est.P
        if reporter is not None:
            last = reporter.last_innovations
            if last:
                innovations.extend(last)
        if observer is not None:
            observer.tick(k, tick, est, elapsed)
        if progress is not None and k % 1000 == 0:
            progress(k, K, name)
        del est
    cpu_s, wall_s = time.process_time() - cpu0, (clock_ns() - wall0) / 1e9
    if progress is not None:
        progress(K, K, name)
    smoothed = estimator.smoothed_trajectory() if isinstance(estimator, Smooths) else None
    logger.debug("%s on %s: %d ticks in %.2f s", name, log.name, K, wall_s)
    if x is None or P is None:  # no tick: no estimate to take the dimension from
        x, P = np.empty((0, 0)), np.empty((0, 0, 0))
    info = estimator.run_info if isinstance(estimator, HasRunInfo) else {}
    run = RunResult(name, log.name, t, x, P, step_ns, cpu_s, wall_s, innovations, smoothed, warmup_s,
                    estimator.initialized_at_s, info)
    check_finite_run(run)
    return run


def check_finite_run(run: RunResult) -> None:
    """EstimatorError naming the first tick whose estimate (state or covariance) is NaN or infinite.

    An estimator must never return a non-finite estimate silently; the runner and the metrics call
    this so such a run fails its case instead of being written or scored. (A run that did not
    record its estimates, ``record=False``, is checked on its times only; its observer checks the rest.)
    """
    K = len(run.t)
    ok = np.isfinite(np.asarray(run.t, dtype=float))
    x = np.asarray(run.x, dtype=float)
    if x.shape[0] == K:
        P = np.asarray(run.P, dtype=float)
        ok &= np.all(np.isfinite(x.reshape(K, -1)), axis=1) & np.all(np.isfinite(P.reshape(K, -1)), axis=1)
    if not np.all(ok):
        k = int(np.argmax(~ok))
        names = run.layout.names if x.shape[0] == K else ()
        states = [n for n, v in zip(names, x[k]) if not np.isfinite(v)] if x.shape[0] == K else []
        what = f"state {', '.join(states)}" if states else "covariance" if x.shape[0] == K else "time"
        raise EstimatorError(f"estimator {run.estimator} returned a non-finite estimate on log {run.log!r}: "
                             f"{what} at tick t={run.t[k]:.6f} s ({k + 1} of {K}; "
                             f"{int(np.count_nonzero(~ok))} such ticks)")
