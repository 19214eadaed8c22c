"""Soak: a long simulated log through every estimator, checking health, memory and runtime drift.

``soak_estimator(name, duration_s=3600)`` steps one estimator over the
simulated "long" run (laps of exactly one window, 10 min by default: the
main route, then standing until the lap ends; same sensors;
``compare.sim.route.long_route``), so the first and the last window hold the same
manoeuvres and sensor mix, at the robot's tick rate, and checks

- **finite**: every estimate's x (n,) and P (n, n) are finite (every tick);
- **SPD**: P is symmetric (|P - P^T| <= 1e-9 max|P|) and has a Cholesky
  factor, checked every ``check_every`` ticks (default 60, once a second);
- **memory**: resident set size (RSS, /proc/self/statm) sampled every
  minute of log; the growth from the end of the first window to the end of
  the log, less what the estimator deliberately keeps per state (the
  smoother's smoothed trajectory, ``retained_output_bytes``), must stay under
  ``memory_tolerance_bytes`` (default 16 MiB); for a graph estimator
  (``fusion.types.HasGraphStats``, the smoothers) the number of live states
  in its window must also stay at its lag-window size;
  peak RSS (``resource.getrusage`` ru_maxrss) is reported;
- **runtime**: the median per-tick step time of the last window (default 10
  min) must lie within ``time_tolerance`` (20 %) of the first window's.
  The median, not the mean, is compared: it is what the estimator costs per
  tick, while the mean also carries the scheduler's and the garbage
  collector's hiccups; both are reported.

``soak(estimators, duration_s)`` runs several estimators, each in its own
spawned process by default (so peak RSS is per estimator). The batch
smoother re-solves its whole window each tick (~60 ms per tick on a laptop,
about 4x slower than real time at 60 Hz: an hour of log would take ~4 h), so
``soak`` runs it on a cropped log (``BATCH_DURATION_S``, windows of 60 s)
unless told otherwise.

The command ``locbench soak`` wraps ``soak`` and prints the figures.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import resource
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, TypedDict

import numpy as np

from compare.estimators import ESTIMATOR_NAMES, check_estimator_names
from compare.harness.case import CaseInputs, prepare_case, run_case
from compare.harness.executors import run_in_processes
from compare.harness.runner import Progress
from compare.io.config import load_robot_config
from compare.io.files import read_text
from compare.log import crop_log
from compare.scenarios.scenario import NOMINAL
from compare.sim.route import MIN_LAP_S
from fusion.config import RobotConfig
from fusion.errors import ConfigError, EstimatorError, LogError
from fusion.types import Estimator, HasGraphStats, Smooths

logger = logging.getLogger(__name__)

#: Every compared estimator of the registry.
SOAK_ESTIMATORS = ESTIMATOR_NAMES
#: Log length [s] and window [s] for the batch smoother in ``soak`` (see the module docstring).
BATCH_DURATION_S = 240.0
BATCH_WINDOW_S = 60.0
DEFAULT_MEMORY_TOLERANCE = 16 * 2**20


def current_rss_bytes() -> int:
    """Resident set size of this process now [bytes] (Linux /proc; else the peak)."""
    try:
        return int(read_text("/proc/self/statm").split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (LogError, ValueError, IndexError):  # pragma: no cover - not Linux
        return peak_rss_bytes()


def peak_rss_bytes() -> int:
    """Peak resident set size of this process [bytes]."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def _record_bytes(dim: int, samples: int = 256) -> float:
    """Bytes of one kept state as a Python record (index -> (t, x (dim,))) in a dict, measured."""
    store = {i: (float(i), np.zeros(dim)) for i in range(samples)}
    key, (t, x) = next(iter(store.items()))
    per_entry = sys.getsizeof(key) + sys.getsizeof((t, x)) + sys.getsizeof(t) + sys.getsizeof(x)
    return sys.getsizeof(store) / samples + per_entry


def retained_output_bytes(estimator: Estimator) -> int:
    """Bytes the estimator keeps on purpose per past state (a smoother's smoothed trajectory), estimated.

    Read through ``fusion.types.Smooths``: the number of smoothed states times
    the size of one state kept as a Python record (what a smoother that
    stores them by index costs); 0 for an estimator that keeps none.
    """
    if not isinstance(estimator, Smooths):
        return 0
    smoothed = estimator.smoothed_trajectory()
    if not len(smoothed):
        return 0
    return int(len(smoothed) * _record_bytes(smoothed.x.shape[1]))


def live_states(estimator: Estimator) -> int | None:
    """States in a fixed-lag smoother's window (``fusion.types.HasGraphStats``), None for filters."""
    return estimator.window_states if isinstance(estimator, HasGraphStats) else None


@dataclass
class SoakResult:
    """Figures of one estimator's soak (times relative to the log start, sizes in bytes, times in µs)."""

    estimator: str
    duration_s: float
    window_s: float
    ticks: int
    wall_s: float
    nonfinite_ticks: int
    first_nonfinite_t: float | None
    spd_checks: int
    spd_failures: int
    first_spd_failure_t: float | None
    max_asymmetry: float
    step_us_first: dict[str, float]
    step_us_last: dict[str, float]
    time_ratio_median: float
    time_ratio_mean: float
    rss_baseline_bytes: int
    rss_first_window_bytes: int
    rss_end_bytes: int
    rss_growth_bytes: int
    retained_output_growth_bytes: int
    peak_rss_bytes: int
    live_states_first_window: int | None
    live_states_end: int | None
    rss_samples: list[tuple[float, int]] = field(default_factory=list)
    time_tolerance: float = 0.2
    memory_tolerance_bytes: int = DEFAULT_MEMORY_TOLERANCE

    @property
    def unexplained_growth_bytes(self) -> int:
        return self.rss_growth_bytes - self.retained_output_growth_bytes

    @property
    def checks(self) -> dict[str, bool]:
        states_ok = (self.live_states_end is None or self.live_states_first_window is None
                     or self.live_states_end <= self.live_states_first_window + 2)
        return {
            "finite": self.nonfinite_ticks == 0,
            "spd": self.spd_failures == 0 and self.spd_checks > 0,
            "memory_bounded": self.unexplained_growth_bytes <= self.memory_tolerance_bytes and states_ok,
            "time_stable": abs(self.time_ratio_median - 1.0) <= self.time_tolerance,
        }

    @property
    def ok(self) -> bool:
        return all(self.checks.values())

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["checks"] = self.checks
        d["ok"] = self.ok
        d["unexplained_growth_bytes"] = self.unexplained_growth_bytes
        return d


def _window_stats(step_ns: np.ndarray) -> dict[str, float]:
    us = step_ns.astype(float) / 1e3
    return {"mean": float(np.mean(us)), "p50": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(np.max(us)), "ticks": int(us.size)}


def soak_log(seed: int = 0, duration_s: float = 3600.0, lap_s: float = 600.0, robot_config=None):
    """The simulated "long" run of a seed: duration_s long, in laps of lap_s (the main route, then standing)."""
    from compare.sim.simulator import simulated_log

    return simulated_log(seed, "long", robot_config=robot_config, duration_s=duration_s, lap_s=lap_s)


class SoakMonitor:
    """The soak's checks, tick by tick, as a ``compare.harness.runner.TickObserver`` (outside the timed step)."""

    def __init__(self, t0_log: float, rate_hz: float, window_ticks: int, check_every: int) -> None:
        self.t0_log = t0_log
        self.window_ticks = window_ticks
        self.check_every = check_every
        self.sample_every = int(round(60.0 * rate_hz))
        self.nonfinite = self.spd_checks = self.spd_failures = 0
        self.first_nonfinite: float | None = None
        self.first_spd: float | None = None
        self.max_asym = 0.0
        self.samples: list[tuple[float, int]] = []
        self.rss_first: int | None = None
        self.live_first: int | None = None
        self.retained_first: int | None = None
        self.rss_baseline = 0
        self.estimator: Estimator | None = None
        self.ticks = 0

    def start(self, estimator: Estimator, ticks: int) -> None:
        self.estimator, self.ticks = estimator, ticks
        gc.collect()
        self.rss_baseline = current_rss_bytes()

    def tick(self, k: int, tick, estimate, step_ns: int) -> None:
        x, P = estimate.x, estimate.P
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            self.nonfinite += 1
            if self.first_nonfinite is None:
                self.first_nonfinite = tick.t - self.t0_log
        elif k % self.check_every == 0:
            self.spd_checks += 1
            scale = float(np.max(np.abs(P))) or 1.0
            asym = float(np.max(np.abs(P - P.T))) / scale
            self.max_asym = max(self.max_asym, asym)
            try:
                np.linalg.cholesky(P)
                ok = asym <= 1e-9
            except np.linalg.LinAlgError:
                ok = False
            if not ok:
                self.spd_failures += 1
                if self.first_spd is None:
                    self.first_spd = tick.t - self.t0_log
        end_of_window, end_of_log = k + 1 == self.window_ticks, k + 1 == self.ticks
        if (k + 1) % self.sample_every == 0 or end_of_window or end_of_log:
            if end_of_window or end_of_log:
                gc.collect()
            rss = current_rss_bytes()
            self.samples.append((round(tick.t - self.t0_log, 3), rss))
            if end_of_window:
                estimator = self.estimator
                if estimator is None:
                    raise EstimatorError("soak: a tick observed before the run started")
                self.rss_first = rss
                self.live_first = live_states(estimator)
                self.retained_first = retained_output_bytes(estimator)


def check_soak_span(duration_s: float, window_s: float, robot: RobotConfig) -> None:
    """ConfigError naming the option unless the soak log fits the robot's limits (before the simulator
    allocates it: memory grows with the duration) and the edge window is at most half of it."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"soak: --duration must be a positive number of seconds, got {duration_s!r}")
    limits, rate_hz = robot.limits, robot.estimator.rate_hz
    if duration_s > limits.max_span_s or duration_s * rate_hz > limits.max_ticks:
        raise ConfigError(f"soak: --duration {duration_s:g} s is longer than a run may be: at most "
                          f"limits.max_span_s = {limits.max_span_s:g} s and limits.max_ticks = {limits.max_ticks:g} "
                          f"ticks ({limits.max_ticks / rate_hz:g} s at {rate_hz:g} Hz) of robot {robot.name!r}")
    if not (math.isfinite(window_s) and MIN_LAP_S <= window_s <= duration_s / 2):
        raise ConfigError(f"soak: --edge-window ({window_s:g} s, the lap of the long run) must be at least "
                          f"{MIN_LAP_S:g} s and at most half the log ({duration_s:g} s)")


def soak_estimator(name: str, duration_s: float = 3600.0, window_s: float = 600.0, *, seed: int = 0,
                   robot_config=None, options: Mapping[str, Any] | None = None, case: CaseInputs | None = None,
                   check_every: int = 60, time_tolerance: float = 0.2,
                   memory_tolerance_bytes: int = DEFAULT_MEMORY_TOLERANCE,
                   progress: Progress | None = None) -> SoakResult:
    """Soak one estimator (see the module docstring) through ``run_case`` with a ``SoakMonitor``.

    duration_s: log length [s] (a given case's log is cropped to it);
    window_s: length of the first and last windows compared [s] (at most
    half the log); case: a prepared soak log (``prepare_case(soak_log(...))``)
    to share between calls; progress(done, total, label) every 1000 ticks.
    """
    robot = robot_config or load_robot_config()
    check_soak_span(duration_s, window_s, robot)
    rate = robot.estimator.rate_hz
    if case is None:
        case = prepare_case(soak_log(seed, duration_s, window_s, robot), robot, NOMINAL, rate)
    elif case.original.duration_s > duration_s + 1.0 / rate:
        case = prepare_case(crop_log(case.original, duration_s), robot, case.scenario, rate)
    n_ticks = min(len(case.ticks), int(round(duration_s * rate)))
    window_ticks = int(round(window_s * rate))
    monitor = SoakMonitor(case.inputs.t_start, rate, window_ticks, check_every)
    wall0 = time.perf_counter()
    done = run_case(name, case, robot, options=options, score=False, ticks=case.ticks[:n_ticks], observer=monitor,
                    record=False, progress=progress)
    wall = time.perf_counter() - wall0
    estimator = done.built  # the one the monitor watched
    step_ns = done.run.step_ns
    rss_end = current_rss_bytes()
    first = _window_stats(step_ns[:window_ticks])
    last = _window_stats(step_ns[n_ticks - window_ticks:])
    m = monitor
    return SoakResult(
        estimator=name, duration_s=n_ticks / rate, window_s=window_s, ticks=n_ticks, wall_s=wall,
        nonfinite_ticks=m.nonfinite, first_nonfinite_t=m.first_nonfinite, spd_checks=m.spd_checks,
        spd_failures=m.spd_failures, first_spd_failure_t=m.first_spd, max_asymmetry=m.max_asym,
        step_us_first=first, step_us_last=last,
        time_ratio_median=last["p50"] / first["p50"], time_ratio_mean=last["mean"] / first["mean"],
        rss_baseline_bytes=m.rss_baseline, rss_first_window_bytes=int(m.rss_first or m.rss_baseline),
        rss_end_bytes=rss_end, rss_growth_bytes=rss_end - int(m.rss_first or m.rss_baseline),
        retained_output_growth_bytes=retained_output_bytes(estimator) - int(m.retained_first or 0),
        peak_rss_bytes=max([peak_rss_bytes(), rss_end] + [v for _, v in m.samples]),
        live_states_first_window=m.live_first, live_states_end=live_states(estimator),
        rss_samples=m.samples, time_tolerance=time_tolerance, memory_tolerance_bytes=memory_tolerance_bytes)


class SoakJob(TypedDict):
    """The arguments of one ``soak_estimator`` call of ``soak``."""

    name: str
    duration_s: float
    window_s: float
    seed: int
    options: dict[str, Any]


def _soak_in_process(kwargs: SoakJob) -> dict[str, Any]:
    return soak_estimator(**kwargs).to_dict()


def soak_status(result: Mapping[str, Any]) -> str:
    """One line of a finished soak: ``ekf: ok (12 s)`` or ``smoother: FAIL memory_bounded (30 s)``."""
    status = "ok" if result["ok"] else "FAIL " + ",".join(k for k, v in result["checks"].items() if not v)
    return f"{result['estimator']}: {status} ({result['wall_s']:.0f} s)"


def soak(estimators: Sequence[str] = SOAK_ESTIMATORS, duration_s: float = 3600.0, window_s: float = 600.0, *,
         seed: int = 0, isolate: bool = True, workers: int = 1,
         batch_duration_s: float | None = BATCH_DURATION_S, batch_window_s: float = BATCH_WINDOW_S,
         options: Mapping[str, Mapping[str, Any]] | None = None,
         progress: Progress | None = None) -> list[dict[str, Any]]:
    """Soak several estimators; one ``SoakResult.to_dict()`` per estimator, in the given order.

    isolate: each estimator in its own spawned process (peak RSS per
    estimator; ``workers`` of them at a time). batch_duration_s: log length
    for smoother-batch (None: the full duration_s and window_s).
    progress(done, total, label) as estimators finish (label: ``soak_status``).
    """
    check_estimator_names(estimators, SOAK_ESTIMATORS)
    check_soak_span(duration_s, window_s, load_robot_config())
    jobs: list[SoakJob] = []
    for name in estimators:
        d, w = duration_s, window_s
        if name == "smoother-batch" and batch_duration_s is not None and batch_duration_s < duration_s:
            d, w = batch_duration_s, min(batch_window_s, batch_duration_s / 2)
        jobs.append({"name": name, "duration_s": d, "window_s": w, "seed": seed,
                     "options": dict((options or {}).get(name, {}))})
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    done = 0

    def finished(i: int, result: dict[str, Any]) -> None:
        nonlocal done
        results[i] = result
        done += 1
        if progress is not None:
            progress(done, len(jobs), soak_status(result))

    if not isolate:
        shared: dict[tuple[float, float], CaseInputs] = {}
        robot = load_robot_config()
        for i, job in enumerate(jobs):
            key = (job["duration_s"], job["window_s"])
            if key not in shared:
                shared[key] = prepare_case(soak_log(seed, job["duration_s"], job["window_s"], robot), robot)
            finished(i, soak_estimator(**job, case=shared[key]).to_dict())
        return results  # type: ignore[return-value]
    # one process per estimator: a fresh peak RSS for each
    for i, result in run_in_processes(_soak_in_process, jobs, max(1, workers), fresh_process_per_task=True):
        finished(i, result)
    return results  # type: ignore[return-value]
