"""Soak: a long simulated log through every estimator, checking health, memory and runtime drift.

``soak_estimator(name, duration_s=3600)`` steps one estimator over the
simulated "long" run (laps of exactly one window, 10 min by default: the
main route, then standing until the lap ends; same sensors;
``compare.sim.route.long_route``), so the first and the last window hold the same
manoeuvres and sensor mix, at the robot's tick rate, and checks

- **finite**: every estimate's x (8,) and P (8, 8) are finite (every tick);
- **SPD**: P is symmetric (|P - P^T| <= 1e-9 max|P|) and has a Cholesky
  factor, checked every ``check_every`` ticks (default 60, once a second);
- **memory**: resident set size (RSS, /proc/self/statm) sampled every
  minute of log; the growth from the end of the first window to the end of
  the log, less what the estimator deliberately keeps per state (the
  smoother's smoothed trajectory, ``retained_output_bytes``), must stay under
  ``memory_tolerance_bytes`` (default 16 MiB); for the smoothers the number of
  live states in the fixed-lag graph must also stay at its lag-window size;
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fusion.errors import ConfigError

logger = logging.getLogger(__name__)

SOAK_ESTIMATORS = ("ekf", "smoother", "smoother-batch", "dead-reckoning", "generic-ekf")
#: Log length [s] and window [s] for the batch smoother in ``soak`` (see the module docstring).
BATCH_DURATION_S = 240.0
BATCH_WINDOW_S = 60.0
DEFAULT_MEMORY_TOLERANCE = 16 * 2**20


def current_rss_bytes() -> int:
    """Resident set size of this process now [bytes] (Linux /proc; else the peak)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return peak_rss_bytes()


def peak_rss_bytes() -> int:
    """Peak resident set size of this process [bytes]."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def retained_output_bytes(estimator: Any) -> int:
    """Bytes the estimator keeps on purpose per past state (the smoother's smoothed trajectory), estimated."""
    store = getattr(estimator, "_smoothed", None)
    if not store:
        return 0
    key, (t, x) = next(iter(store.items()))
    per_entry = sys.getsizeof(key) + sys.getsizeof((t, x)) + sys.getsizeof(t) + sys.getsizeof(x)
    return sys.getsizeof(store) + len(store) * per_entry


def live_states(estimator: Any) -> int | None:
    """States in a fixed-lag smoother's window (None for filters)."""
    graph = getattr(estimator, "_graph", None)
    if graph is None:
        return None
    try:
        return len(graph.live_indices)
    except Exception:  # pragma: no cover - graph not started
        return None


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


def soak_estimator(name: str, duration_s: float = 3600.0, window_s: float = 600.0, *, seed: int = 0,
                   robot_config=None, options: Mapping[str, Any] | None = None, log=None, ticks=None,
                   check_every: int = 60, time_tolerance: float = 0.2,
                   memory_tolerance_bytes: int = DEFAULT_MEMORY_TOLERANCE,
                   progress: Callable[[int, int], None] | None = None) -> SoakResult:
    """Soak one estimator (see the module docstring); log/ticks may be given to share them between calls.

    duration_s: log length [s] (the log is cropped to it when given); window_s:
    length of the first and last windows compared [s] (at most half the log).
    """
    from compare.estimators import make_estimator
    from compare.io.config import load_robot_config
    from compare.pipeline import crop_log
    from compare.runner import tick_schedule

    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"soak: duration must be a positive number of seconds, got {duration_s!r}")
    if not (0 < window_s <= duration_s / 2):
        raise ConfigError(f"soak: window ({window_s} s) must be positive and at most half the log ({duration_s} s)")
    robot = robot_config or load_robot_config()
    rate = robot.estimator.rate_hz
    if log is None:
        log = soak_log(seed, duration_s, window_s, robot)
    elif log.duration_s > duration_s + 1.0 / rate:
        log = crop_log(log, duration_s)
        ticks = None
    if ticks is None:
        ticks = tick_schedule(log, rate)
    n_ticks = min(len(ticks), int(round(duration_s * rate)))
    window_ticks = int(round(window_s * rate))
    estimator = make_estimator(name, robot, **dict(options or {}))
    estimator.reset()
    gc.collect()
    rss_baseline = current_rss_bytes()
    step_ns = np.empty(n_ticks, dtype=np.int64)
    nonfinite = spd_checks = spd_failures = 0
    first_nonfinite = first_spd = None
    max_asym = 0.0
    sample_every = int(round(60.0 * rate))
    samples: list[tuple[float, int]] = []
    rss_first = live_first = retained_first = None
    t0_log = log.t_start
    wall0 = time.perf_counter()
    for k in range(n_ticks):
        tick = ticks[k]
        start = time.perf_counter_ns()
        est = estimator.step(tick.t, tick.measurements)
        step_ns[k] = time.perf_counter_ns() - start
        x, P = est.x, est.P
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            nonfinite += 1
            if first_nonfinite is None:
                first_nonfinite = tick.t - t0_log
        elif k % check_every == 0:
            spd_checks += 1
            scale = float(np.max(np.abs(P))) or 1.0
            asym = float(np.max(np.abs(P - P.T))) / scale
            max_asym = max(max_asym, asym)
            try:
                np.linalg.cholesky(P)
                ok = asym <= 1e-9
            except np.linalg.LinAlgError:
                ok = False
            if not ok:
                spd_failures += 1
                if first_spd is None:
                    first_spd = tick.t - t0_log
        if (k + 1) % sample_every == 0 or k + 1 == window_ticks or k + 1 == n_ticks:
            if k + 1 == window_ticks or k + 1 == n_ticks:
                gc.collect()
            rss = current_rss_bytes()
            samples.append((round(tick.t - t0_log, 3), rss))
            if k + 1 == window_ticks:
                rss_first, live_first, retained_first = rss, live_states(estimator), retained_output_bytes(estimator)
        if progress is not None and k % 6000 == 0:
            progress(k, n_ticks)
    wall = time.perf_counter() - wall0
    rss_end = current_rss_bytes()
    first = _window_stats(step_ns[:window_ticks])
    last = _window_stats(step_ns[n_ticks - window_ticks:])
    return SoakResult(
        estimator=name, duration_s=n_ticks / rate, window_s=window_s, ticks=n_ticks, wall_s=wall,
        nonfinite_ticks=nonfinite, first_nonfinite_t=first_nonfinite, spd_checks=spd_checks,
        spd_failures=spd_failures, first_spd_failure_t=first_spd, max_asymmetry=max_asym,
        step_us_first=first, step_us_last=last,
        time_ratio_median=last["p50"] / first["p50"], time_ratio_mean=last["mean"] / first["mean"],
        rss_baseline_bytes=rss_baseline, rss_first_window_bytes=int(rss_first or rss_baseline),
        rss_end_bytes=rss_end, rss_growth_bytes=rss_end - int(rss_first or rss_baseline),
        retained_output_growth_bytes=retained_output_bytes(estimator) - int(retained_first or 0),
        peak_rss_bytes=max([peak_rss_bytes(), rss_end] + [v for _, v in samples]),
        live_states_first_window=live_first, live_states_end=live_states(estimator),
        rss_samples=samples, time_tolerance=time_tolerance, memory_tolerance_bytes=memory_tolerance_bytes)


def _soak_in_process(kwargs: dict[str, Any]) -> dict[str, Any]:
    return soak_estimator(**kwargs).to_dict()


def soak(estimators: Sequence[str] = SOAK_ESTIMATORS, duration_s: float = 3600.0, window_s: float = 600.0, *,
         seed: int = 0, isolate: bool = True, workers: int = 1,
         batch_duration_s: float | None = BATCH_DURATION_S, batch_window_s: float = BATCH_WINDOW_S,
         options: Mapping[str, Mapping[str, Any]] | None = None,
         on_result: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Soak several estimators; one ``SoakResult.to_dict()`` per estimator, in the given order.

    isolate: each estimator in its own spawned process (peak RSS per
    estimator; ``workers`` of them at a time). batch_duration_s: log length
    for smoother-batch (None: the full duration_s and window_s).
    """
    unknown = [e for e in estimators if e not in SOAK_ESTIMATORS]
    if unknown:
        raise ConfigError(f"soak: unknown estimator(s) {', '.join(unknown)}; known: {', '.join(SOAK_ESTIMATORS)}")
    jobs = []
    for name in estimators:
        d, w = duration_s, window_s
        if name == "smoother-batch" and batch_duration_s is not None and batch_duration_s < duration_s:
            d, w = batch_duration_s, min(batch_window_s, batch_duration_s / 2)
        jobs.append({"name": name, "duration_s": d, "window_s": w, "seed": seed,
                     "options": dict((options or {}).get(name, {}))})
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    if not isolate:
        shared_log = {}
        for i, job in enumerate(jobs):
            key = (job["duration_s"], job["window_s"])
            log = shared_log.get(key)
            if log is None:
                log = shared_log[key] = soak_log(seed, job["duration_s"], job["window_s"])
            results[i] = soak_estimator(**job, log=log).to_dict()
            if on_result:
                on_result(results[i])
        return results  # type: ignore[return-value]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from compare.sweep import WORKER_ENV, _environment

    ctx = multiprocessing.get_context("spawn")
    # one process per estimator (max_tasks_per_child=1): a fresh peak RSS for each
    with _environment(WORKER_ENV), ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx,
                                                       max_tasks_per_child=1) as pool:
        futures = {pool.submit(_soak_in_process, job): i for i, job in enumerate(jobs)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            if on_result:
                on_result(results[futures[fut]])
    return results  # type: ignore[return-value]


def soak_table(results: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of soak results."""
    from compare.report import markdown_table

    mib = 2.0**20
    rows = []
    for r in results:
        first, last = r["step_us_first"], r["step_us_last"]
        rows.append([
            r["estimator"], f"{r['duration_s']:.0f}", f"{r['window_s']:.0f}", str(r["nonfinite_ticks"]),
            f"{r['spd_failures']}/{r['spd_checks']}", f"{r['peak_rss_bytes'] / mib:.0f}",
            f"{r['rss_first_window_bytes'] / mib:.1f} -> {r['rss_end_bytes'] / mib:.1f}",
            f"{r['retained_output_growth_bytes'] / mib:.1f}",
            "-" if r["live_states_end"] is None else f"{r['live_states_first_window']} -> {r['live_states_end']}",
            f"{first['p50']:.0f} / {first['mean']:.0f}", f"{last['p50']:.0f} / {last['mean']:.0f}",
            f"{r['time_ratio_median']:.3f} / {r['time_ratio_mean']:.3f}",
            "ok" if r["ok"] else "FAIL: " + ", ".join(k for k, v in r["checks"].items() if not v)])
    return markdown_table(["estimator", "log [s]", "window [s]", "non-finite ticks", "SPD fail/checks",
                           "peak RSS [MiB]", "RSS window end -> log end [MiB]", "kept output growth [MiB]",
                           "live graph states", "first window step p50/mean [us]", "last window p50/mean [us]",
                           "last/first p50 / mean", "result"], rows)
