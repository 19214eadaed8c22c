"""Runtime benchmark of every estimator on one log, in one run on one machine (``locbench bench``).

Every configuration is driven through the identical tick sequence
(``compare.runner.tick_schedule``) at the robot's rate (60 Hz by default).
What each timing means:

- ``ekf``: the paper's EKF on its **offline whole-log path**
  (``fusion.ekf.Ekf.run_ticks``: pack the ticks into flat arrays, then one
  compiled loop). There is no per-tick clock inside the compiled loop, so
  only the mean is measured: total wall time (packing included) / ticks;
  p50/p99/max are ``null``. The median of ``repeats`` runs is reported.
- ``ekf-online``: the same filter through its online ``step`` path, timed per
  tick by the runner (``perf_counter_ns`` around ``step``), like every other
  configuration below. ``step`` calls the same compiled per-tick kernel.
- ``ekf-numpy``: the same filter on its reference numpy backend (the
  implementation before the compiled kernels), per tick.
- ``filterpy-ekf``: the same model (the shared f/F/Q/h/H/R, the same tick
  sequence, stacking and initialization) written with
  ``filterpy.kalman.ExtendedKalmanFilter``, per tick. filterpy cannot mask
  gain rows, so on ticks without an absolute source it corrects every state
  (the paper corrects only the wheel speeds): the cost is the same, the
  estimate differs slightly.
- ``smoother`` (iSAM2, a state every tick, 2 s lag), ``smoother-every6`` (a
  state every 6th tick), ``smoother-batch`` (batch LM; by default on a
  cropped log because it is slow, see ``cropped_s``), ``dead-reckoning``,
  ``generic-ekf``: per tick. For the smoothers the time spent inside the
  Python factor callbacks, inside gtsam's update and in estimate queries is
  reported under ``callbacks``.

JIT compilation (numba) is excluded: the EKF is run once on a few ticks
before timing (``warmup`` says so). ``realtime_factor`` is log duration /
total step time. Position RMSE against the reference (after a warm-up of
``accuracy_t_min_s``) is reported when the log has one.

Between two timed steps the runner keeps each estimate (x, P: the RMSE
needs them) but builds no innovation records, which the bench does not
report: building an estimator's records after every step evicts the
step's data from the caches, and the next step paid for it (about 0.8 us
of the EKF's 6.5 us p50 when it was measured). Every per-tick
configuration is timed this way. ``compare`` and ``paper`` keep the
records (their NIS and health need them), so their step times include
that effect.
"""

from __future__ import annotations

import logging
import math
import platform
import statistics
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.filterpy_ekf import load_filterpy
from compare.estimators import make_estimator
from compare.harness.case import CaseInputs, case_config, prepare_case, run_case
from compare.harness.runner import ClockNs, Progress, RunResult, Tick
from compare.io.config import load_robot_config
from compare.log import Log, crop_log
from compare.metrics.accuracy import RunArrays, ape, estimate_trajectory
from compare.metrics.runtime import runtime_stats
from compare.open_log import open_log
from compare.scenarios.scenario import NOMINAL
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LocbenchError
from fusion.types import HasGraphStats

if TYPE_CHECKING:
    from fusion.ekf import Ekf

logger = logging.getLogger(__name__)



@dataclass(frozen=True)
class BenchConfiguration:
    """What one timed configuration runs: a registered estimator with fixed options, and what it means."""

    estimator: str
    what: str
    options: Mapping[str, Any] = field(default_factory=dict)
    offline: bool = False


#: The timed configurations, by name (``--estimators``), in the table's order.
BENCH_CONFIGURATIONS: dict[str, BenchConfiguration] = {
    "ekf": BenchConfiguration("ekf", "offline whole-log path", offline=True),
    "ekf-online": BenchConfiguration("ekf", "online step path ({backend} backend), per tick via the runner"),
    "ekf-numpy": BenchConfiguration("ekf", "online step path ({backend} backend), per tick via the runner",
                                    {"backend": "numpy"}),
    "filterpy-ekf": BenchConfiguration("filterpy-ekf", "the same model with filterpy.kalman.ExtendedKalmanFilter (no "
                                       "gain masking), per tick via the runner"),
    "smoother": BenchConfiguration("smoother", "iSAM2 fixed-lag smoother"),
    "smoother-every6": BenchConfiguration("smoother", "iSAM2 fixed-lag smoother", {"every_n_ticks": 6}),
    "smoother-batch": BenchConfiguration("smoother-batch", "batch fixed-lag smoother"),
    "dead-reckoning": BenchConfiguration("dead-reckoning", "reference estimator, per tick via the runner"),
    "generic-ekf": BenchConfiguration("generic-ekf", "reference estimator, per tick via the runner"),
}
DEFAULT_BATCH_DURATION_S = 10.0
ACCURACY_WARMUP_S = 10.0


# -- the filterpy peer -----------------------------------------------------------------------------------


# -- the benchmark ---------------------------------------------------------------------------------------


@dataclass
class BenchEntry:
    """One configuration's timing: step_time_us {mean, p50, p99, max} (None where not measurable)."""

    name: str
    what: str
    ticks: int
    duration_s: float
    step_time_us: dict[str, float | None]
    realtime_factor: float
    position_rmse_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {"name": self.name, "what": self.what, "ticks": self.ticks, "duration_s": self.duration_s,
               "step_time_us": self.step_time_us, "realtime_factor": self.realtime_factor,
               "position_rmse_m": self.position_rmse_m}
        out.update(self.extra)
        return out


@dataclass
class BenchResult:
    """All configurations of one benchmark run, and the ratios between them."""

    log: str
    rate_hz: float
    duration_s: float
    ticks: int
    entries: dict[str, BenchEntry]
    ratios: dict[str, float | None]
    notes: list[str]
    machine: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "rate_hz": self.rate_hz, "duration_s": self.duration_s, "ticks": self.ticks,
                "machine": self.machine, "notes": self.notes,
                "estimators": {name: e.to_dict() for name, e in self.entries.items()}, "ratios": self.ratios}


def _rmse(run: RunArrays, log: Log) -> float | None:
    if log.reference is None or run.t.size == 0:
        return None
    try:
        rmse = ape(estimate_trajectory(run), log.reference, t_min=log.t_start + ACCURACY_WARMUP_S).position.rmse
    except LocbenchError:
        return None
    return float(rmse) if math.isfinite(rmse) else None


def _entry(name: str, what: str, run: RunResult, log: Log, duration_s: float, **extra) -> BenchEntry:
    st = runtime_stats(run.step_ns, duration_s)
    return BenchEntry(name, what, int(run.step_ns.size), duration_s,
                      {"mean": st.mean_us, "p50": st.p50_us, "p99": st.p99_us, "max": st.max_us},
                      st.realtime_factor, _rmse(run, log), dict(extra))


def _duration(ticks: Sequence[Tick], log: Log) -> float:
    return float(ticks[-1].t - log.t_start) if ticks else 0.0


def _smoother_what(smoother) -> str:
    every = smoother.every_n_ticks
    return (f"{'batch LM' if smoother.batch else 'iSAM2'} fixed-lag smoother, lag {smoother.lag_s:g} s, "
            f"a state every {'tick' if every == 1 else f'{every}th tick'}, per tick via the runner")


def run_bench(log: Log, config: RobotConfig, estimators: Sequence[str] | None = None,
              batch_duration_s: float | None = DEFAULT_BATCH_DURATION_S, repeats: int = 3,
              log_name: str | None = None, progress: Progress | None = None,
              clock_ns: ClockNs = time.perf_counter_ns) -> BenchResult:
    """Time every configuration in ``estimators`` (default all of ``BENCH_CONFIGURATIONS``) on ``log``.

    Every configuration but the offline ``ekf`` path runs through
    ``compare.harness.case.run_case`` on one shared tick list.
    batch_duration_s: run smoother-batch on the first this many seconds only
    (None: the whole log). repeats: runs of every configuration but
    smoother-batch (the median is reported: the offline path's median total,
    a per-tick configuration's run of median mean step time). progress(done, total, label) as configurations finish.
    clock_ns: the clock of every timing [ns] (a test injects a fake one to check the arithmetic).
    """
    names = list(BENCH_CONFIGURATIONS if estimators is None else estimators)
    unknown = [n for n in names if n not in BENCH_CONFIGURATIONS]
    if unknown:
        raise ConfigError(f"bench: unknown configuration(s) {', '.join(unknown)}; known: "
                          f"{', '.join(BENCH_CONFIGURATIONS)}")
    if "filterpy-ekf" in names:
        load_filterpy()  # fail early with a clear message
    case = prepare_case(log, config, NOMINAL, config.estimator.rate_hz)
    runs = _BenchRuns(case, config, log, max(1, int(repeats)), clock_ns)
    entries: dict[str, BenchEntry] = {}
    notes: list[str] = []
    offline_warmup_s = None
    if any(BENCH_CONFIGURATIONS[n].estimator == "ekf" for n in names):
        offline_warmup_s = runs.warm_up_ekf(notes)
    notes.append("between timed steps the runner keeps each estimate (for the RMSE) but builds no innovation records "
                 "(the bench reports none; compare and paper build them, and their step times include the cache cost)")
    for i, name in enumerate(names):
        logger.info("bench: %s", name)
        bc = BENCH_CONFIGURATIONS[name]
        if bc.offline:
            entries[name] = runs.offline_entry(name, bc, offline_warmup_s)
        else:
            entries[name] = runs.per_tick_entry(name, bc, batch_duration_s, notes)
        if progress is not None:
            progress(i + 1, len(names), name)
    ratios = bench_ratios(entries)
    notes.append("ratios: mean per-tick time of the first named configuration / the second "
                 "(ekf_vs_filterpy = filterpy-ekf / ekf, > 1 means ours is faster)")
    machine = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor(),
               "single_thread": True}
    return BenchResult(log_name or log.name, case.rate_hz, runs.duration_s, len(case.ticks), entries, ratios, notes,
                       machine)


@dataclass
class _BenchRuns:
    """The timed runs of one benchmark: one prepared case, its tick list, the repeats and the clock."""

    case: CaseInputs
    config: RobotConfig
    log: Log
    repeats: int
    clock_ns: ClockNs

    @property
    def duration_s(self) -> float:
        return _duration(self.case.ticks, self.log)

    def warm_up_ekf(self, notes: list[str]) -> float:
        """Run the EKF on 200 ticks on both paths (numba's compile or cache load); the offline path's seconds."""
        clock_ns, case = self.clock_ns, self.case
        t0 = clock_ns()
        warm_ticks = case.ticks[: min(len(case.ticks), 200)]
        _offline_ekf(name="ekf", bc=BENCH_CONFIGURATIONS["ekf"], runs=self).run_ticks(warm_ticks)
        offline_warmup_s = (clock_ns() - t0) / 1e9
        run_case("ekf", case, self.config, score=False, ticks=warm_ticks, clock_ns=clock_ns)
        notes.append(f"warm-up: the EKF ran 200 ticks on both paths before timing ({(clock_ns() - t0) / 1e9:.1f} s, "
                     "numba JIT compile or cache load excluded from every timing); every per-tick run also makes "
                     "its own warm-up pass (its warmup_s), never inside step_time_us")
        return offline_warmup_s

    def offline_entry(self, name: str, bc: BenchConfiguration, warmup_s: float | None) -> BenchEntry:
        """The EKF's whole-log path: one compiled loop, no per-tick clock, so the mean of the median total."""
        ticks = self.case.ticks
        ekf = _offline_ekf(name, bc, self)
        totals = []
        for _ in range(self.repeats):
            start = self.clock_ns()
            off = ekf.run_ticks(ticks)
            totals.append(self.clock_ns() - start)
        total_ns = statistics.median(totals)
        duration = self.duration_s
        return BenchEntry(
            name, f"offline whole-log path Ekf.run_ticks ({ekf.backend} backend): total wall time incl. packing "
                  f"/ ticks, median of {len(totals)} runs; no per-tick clock, so no percentiles",
            len(ticks), duration, {"mean": total_ns / 1e3 / len(ticks), "p50": None, "p99": None, "max": None},
            duration / (total_ns / 1e9), _rmse(off, self.log),
            {"runs_total_s": [t / 1e9 for t in totals], "backend": ekf.backend, "warmup_s": warmup_s})

    def per_tick_entry(self, name: str, bc: BenchConfiguration, batch_duration_s: float | None,
                       notes: list[str]) -> BenchEntry:
        """A configuration timed per tick by the runner: the run of median mean step time of its repeats."""
        from baselines.smoother import FixedLagSmoother
        from fusion.ekf import Ekf

        log, use = self.log, self.case.ticks
        extra: dict[str, Any] = {}
        what = bc.what
        if bc.estimator == "smoother-batch" and batch_duration_s is not None and self.duration_s > batch_duration_s:
            use = [tk for tk in use if tk.t <= log.t_start + batch_duration_s]
            what += f" (CROPPED to the first {batch_duration_s:g} s: slow)"
            extra["cropped_s"] = batch_duration_s
            notes.append(f"smoother-batch ran on the first {batch_duration_s:g} s of the log only (slow)")
        # median of N runs (by mean step time); the batch smoother once (slow)
        n_runs = 1 if bc.estimator == "smoother-batch" else self.repeats
        runs = [run_case(bc.estimator, self.case, self.config, options=bc.options, score=False, ticks=use,
                         innovations=False, clock_ns=self.clock_ns)
                for _ in range(n_runs)]
        means = [float(np.mean(r.run.step_ns)) / 1e3 for r in runs]
        done = runs[int(np.argsort(means)[(n_runs - 1) // 2])]
        extra["runs_mean_us"] = means
        extra["warmup_s"] = done.run.warmup_s
        if n_runs > 1:
            what += f", median of {n_runs} runs"
        estimator = done.built
        if isinstance(estimator, Ekf):
            what = what.format(backend=estimator.backend)
            extra["backend"] = estimator.backend
        elif isinstance(estimator, FixedLagSmoother):
            what = _smoother_what(estimator) + what[len(bc.what):]
        if isinstance(estimator, HasGraphStats) and estimator.graph_stats is not None:
            extra["callbacks"] = _callback_shares(estimator.graph_stats.to_dict(), done.run.step_ns)
        return _entry(name, what, done.run, log, _duration(use, log), **extra)


def _offline_ekf(name: str, bc: BenchConfiguration, runs: _BenchRuns) -> Ekf:
    """The EKF of an offline configuration, built for the case's sources."""
    from fusion.ekf import Ekf

    _config, ekf_config = case_config(bc.estimator, runs.config, runs.case.inputs)
    ekf = make_estimator(bc.estimator, ekf_config, **bc.options)
    if not isinstance(ekf, Ekf):
        raise ConfigError(f"bench: configuration {name!r} runs the offline path, which only the EKF has")
    return ekf


def _callback_shares(stats: dict[str, Any], step_ns: np.ndarray) -> dict[str, Any]:
    """A smoother's graph statistics with the shares of its total step time: callbacks, gtsam, the rest."""
    total_s = float(np.sum(step_ns)) / 1e9
    d = dict(stats, step_total_s=total_s)
    d["callback_share"] = d["callback_s"] / total_s if total_s > 0 else None
    d["gtsam_in_update_share"] = d["gtsam_in_update_s"] / total_s if total_s > 0 else None
    d["python_other_share"] = (
        1.0 - (d["callback_s"] + d["gtsam_in_update_s"] + d["query_s"]) / total_s if total_s > 0 else None)
    return d


def _stat_ratio(entries: Mapping[str, BenchEntry], a: str, b: str, stat: str) -> float | None:
    """entries[a]'s step-time statistic / entries[b]'s (None: either missing, zero or not finite)."""
    if a in entries and b in entries:
        sa, sb = entries[a].step_time_us[stat], entries[b].step_time_us[stat]
        if sa and sb and math.isfinite(sa) and math.isfinite(sb):
            return float(sa / sb)
    return None


def bench_ratios(entries: Mapping[str, BenchEntry]) -> dict[str, float | None]:
    """The speed ratios between configurations: the first named one's time / the second's."""
    ratios = {
        "ekf_vs_filterpy": _stat_ratio(entries, "filterpy-ekf", "ekf", "mean"),
        "ekf_online_vs_filterpy": _stat_ratio(entries, "filterpy-ekf", "ekf-online", "mean"),
        # like paths: both per tick, online, at the median tick and at the mean
        "ekf_online_vs_filterpy_p50": _stat_ratio(entries, "filterpy-ekf", "ekf-online", "p50"),
        "ekf_online_vs_filterpy_mean": _stat_ratio(entries, "filterpy-ekf", "ekf-online", "mean"),
        "ekf_vs_ekf_numpy": _stat_ratio(entries, "ekf-numpy", "ekf", "mean"),
    }
    if "filterpy-ekf" in entries and "ekf" in entries:
        # filterpy's mean is dominated by a long tail of slow ticks: also its median tick / our mean
        p50, mean = entries["filterpy-ekf"].step_time_us["p50"], entries["ekf"].step_time_us["mean"]
        ratios["ekf_vs_filterpy_median_tick"] = float(p50 / mean) if p50 and mean else None
    return ratios


def bench(log_spec: str = "sim", duration_s: float | None = None, estimators: Sequence[str] | None = None,
          robot_config: RobotConfig | None = None, batch_duration_s: float | None = DEFAULT_BATCH_DURATION_S,
          repeats: int = 3, progress: Progress | None = None) -> BenchResult:
    """Open the log (default the simulated one), use its first duration_s seconds of log, run the benchmark.

    ``compare.report.runtime.write_bench`` writes bench.json and bench.txt of the result.
    """
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ConfigError(f"bench: --repeats must be a positive integer, got {repeats!r}")
    if batch_duration_s is not None and not (math.isfinite(batch_duration_s) and batch_duration_s > 0):
        raise ConfigError(f"bench: --batch-duration must be a positive number of seconds, got {batch_duration_s!r}")
    config = robot_config if robot_config is not None else load_robot_config()
    log = open_log(log_spec, robot_config=config)
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"bench: --duration must be a positive number of seconds, got {duration_s!r}")
        if duration_s > log.duration_s:
            logger.warning("bench: --duration %g s is longer than log %r (%.1f s); timing the whole log",
                           duration_s, log.name, log.duration_s)
        log = crop_log(log, float(duration_s))
    return run_bench(log, config, estimators, batch_duration_s=batch_duration_s, repeats=repeats,
                     log_name=str(log_spec) + (f" (first {duration_s:g} s)" if duration_s else ""), progress=progress)
