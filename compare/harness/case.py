"""One case: one estimator on one scenario-applied log, through the one tick loop, scored. ``run_case``.

Every entry point that runs an estimator (``locbench compare``, ``paper``,
``sweep``, ``run``, ``soak`` and ``bench``) goes through ``run_case``:

1. ``prepare_case(original, robot, scenario, rate_hz)`` applies the robot
   config's source time offsets (``sources.<name>.time_offset_s``; the one
   place they are applied, ``compare.harness.time_offsets``) and the
   scenario once, and builds the tick list once (``compare.harness.runner.tick_schedule``),
   to share between every estimator of a group: they all see the identical
   ticks (``ticks_sha1`` is the list's fingerprint);
2. ``run_case(estimator, case, robot)`` builds the estimator from the
   registry (``compare.estimators``) with the robot config restricted to the
   sources present in the input (a withheld or disabled source must not be
   waited for, e.g. by the initializer, which prefers a configured pose
   source over GNSS) and the requested calibration (default: the config's,
   or off for an estimator that cannot calibrate), drives it through the one
   tick loop (``run_estimator``), and
3. scores it (``score_case``) against the primary reference
   (``primary_reference``: the log's ground truth; else a source the
   scenario withholds, GNSS first, then a pose source, as the paper does on
   real logs; else, with a warning, a fused absolute source, and then
   ``reference_independent`` is false) and against every absolute source of
   the ORIGINAL log (``vs_<source>``: the paper's E1 scores against the map
   pose and against GNSS, Figs. 4 and 5). Scoring uses the unrestricted
   config (a withheld GNSS source keeps its lever arm).
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from compare.estimators import estimator_entry
from compare.harness.runner import ClockNs, Progress, RunResult, Tick, TickObserver, run_estimator, tick_schedule
from compare.harness.time_offsets import apply_time_offsets
from compare.log import Log, SourceSeries, Trajectory
from compare.metrics.accuracy import DEFAULT_WARMUP_S, PoseErrors, estimate_trajectory, gnss_lever_arm, pose_errors
from compare.metrics.result import RunMetrics
from compare.metrics.score import runtime_only, score_against_source, score_run, scoring_start_s
from compare.metrics.smoothed import score_smoothed, smoothed_lag_s
from compare.scenarios.operations import ABSOLUTE_KINDS
from compare.scenarios.scenario import NOMINAL, Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.types import Estimator

logger = logging.getLogger(__name__)

Calibration = bool | Sequence[str] | None


def tick_fingerprint(ticks: Sequence[Tick]) -> str:
    """SHA-1 of the tick times and the (stamp, source[, arrival]) of every measurement: equal lists, equal hashes.

    The arrival enters only for a measurement that arrived after its stamp, so on-time logs keep
    the hashes they had before arrival times existed."""
    h = hashlib.sha1()
    h.update(np.array([tk.t for tk in ticks]).tobytes())
    for tk in ticks:
        h.update(repr([(round(m.t, 9), m.source) if m.arrival == m.t else
                       (round(m.t, 9), m.source, round(m.arrival, 9)) for m in tk.measurements]).encode())
    return h.hexdigest()


@dataclass(frozen=True)
class CaseInputs:
    """A (log, scenario) prepared once for every estimator run on it.

    original: the log as read; inputs: ``scenario.apply(original)``, what the
    estimators are given; ticks: its tick list at rate_hz [Hz]; ticks_sha1
    its fingerprint.
    """

    original: Log
    scenario: Scenario
    inputs: Log
    ticks: Sequence[Tick]
    ticks_sha1: str
    rate_hz: float

    @property
    def fused(self) -> tuple[str, ...]:
        """The input sources that hold samples (what an estimator is given)."""
        return tuple(n for n, s in self.inputs.sources.items() if len(s))

    @property
    def outage_windows(self) -> list[tuple[float, float]]:
        """Absolute windows in which every absolute input source is out."""
        return self.scenario.outage_windows(self.original)

    @property
    def absolute_sources(self) -> dict[str, SourceSeries]:
        """The ORIGINAL log's non-empty absolute sources (the ``vs_<source>`` references)."""
        return {n: s for n, s in self.original.sources.items() if s.kind in ABSOLUTE_KINDS and len(s)}


def prepare_case(original: Log, robot: RobotConfig, scenario: Scenario = NOMINAL,
                 rate_hz: float | None = None) -> CaseInputs:
    """Apply the robot's source time offsets and the scenario once, and build the tick list once
    (see the module docstring). ``original`` of the result is the log with the offsets applied;
    rate_hz: the tick rate [Hz], default the robot's ``estimator.rate_hz``; the tick schedule keeps
    within the robot's bounds on the rate, span and tick count (``tick_schedule``)."""
    original = apply_time_offsets(original, robot)
    rate = robot.estimator.rate_hz if rate_hz is None else float(rate_hz)
    inputs = scenario.apply(original)
    ticks = tick_schedule(inputs, rate, limits=robot.limits)
    return CaseInputs(original, scenario, inputs, ticks, tick_fingerprint(ticks), rate)


@dataclass
class ErrorSeries:
    """Errors against one reference: t (N,) [s, absolute], position_m (N,), yaw_deg (N,) or None."""

    t: np.ndarray
    position_m: np.ndarray
    yaw_deg: np.ndarray | None

    @classmethod
    def of(cls, errors: PoseErrors) -> ErrorSeries:
        """The slim (float32) series of a PoseErrors, for figures."""
        return cls(errors.t, errors.position_m.astype(np.float32),
                   None if errors.yaw_rad is None else np.degrees(np.abs(errors.yaw_rad)).astype(np.float32))


@dataclass
class CaseRun:
    """What ``run_case`` did: the configs, the run, its metrics (None when not scored) and error series.

    calibration: the calibration setting the estimator ran with (the
    config's ``estimator.calibrate`` groups; empty: off); config: the robot
    config with that calibration (what scoring uses); estimator_config: the
    same restricted to the sources present (what the estimator was built
    on); built: the estimator object after the run (e.g. for its graph
    statistics); errors: per reference label ("primary", "vs_gnss", ...).
    """

    estimator: str
    calibration: tuple[str, ...]
    config: RobotConfig
    estimator_config: RobotConfig
    built: Estimator
    run: RunResult
    metrics: RunMetrics | None
    errors: dict[str, ErrorSeries] = field(default_factory=dict)

    @property
    def calibrated(self) -> bool:
        return bool(self.calibration)

    @property
    def scored(self) -> RunMetrics:
        """The metrics of a run made with ``score=True``."""
        if self.metrics is None:
            raise ValueError(f"the {self.estimator} run was not scored (run_case(..., score=False))")
        return self.metrics


def case_config(estimator: str, robot: RobotConfig, inputs: Log, calibration: Calibration = None
                ) -> tuple[RobotConfig, RobotConfig]:
    """(config with the calibration, the same restricted to the sources present in ``inputs``).

    calibration: None, the config's own setting for an estimator that can
    calibrate and off for one that cannot; True/False or groups otherwise
    (``RobotConfig.with_calibration``). Asking an estimator that cannot
    calibrate to calibrate is a ConfigError.
    """
    entry = estimator_entry(estimator)
    if calibration is None:
        config = robot if entry.can_calibrate else robot.with_calibration(False)
    else:
        config = robot.with_calibration(calibration)
        if config.estimator.calibrate and not entry.can_calibrate:
            raise ConfigError(f"{estimator} cannot calibrate (estimator.calibrate "
                              f"{list(config.estimator.calibrate)}): run it with calibration off")
    present = [n for n in config.sources if n in inputs.sources and len(inputs.sources[n])]
    return config, config.with_sources(present)


def primary_reference(original: Log, scenario: Scenario) -> tuple[Trajectory | SourceSeries | None, bool]:
    """(reference, independent): ground truth, else a withheld source, else a fused absolute source."""
    if original.reference is not None:
        return original.reference, True
    withheld = scenario.reference_sources(original)
    for kind in ABSOLUTE_KINDS:
        for s in withheld.values():
            if s.kind == kind and len(s):
                return s, True
    fused = [s for s in original.sources.values() if s.kind in ABSOLUTE_KINDS and len(s)
             and s.name not in scenario.withheld]
    fused.sort(key=lambda s: ABSOLUTE_KINDS.index(s.kind))
    if fused:
        if scenario.source_outage_windows(original).get(fused[0].name):
            # its outages (sliding windows) withhold it: the drift is read against samples never fused
            logger.debug("log %s, scenario %s: scoring against %s, withheld in the outage windows",
                         original.name, scenario.name, fused[0].name)
        else:
            logger.warning("log %s, scenario %s: no ground truth and no withheld source; scoring against the "
                           "FUSED source %s (not an independent reference)", original.name, scenario.name,
                           fused[0].name)
        return fused[0], False
    return None, False


def score_case(run: RunResult, case: CaseInputs, robot_config: RobotConfig, warmup_s: float = DEFAULT_WARMUP_S
               ) -> tuple[RunMetrics, dict[str, ErrorSeries]]:
    """Metrics of one run (``score_run`` against the primary reference plus ``vs_<source>``) and error series."""
    original, inputs, scenario = case.original, case.inputs, case.scenario
    windows = case.outage_windows
    t_origin = original.t_start
    reference, independent = primary_reference(original, scenario)
    # every statistic starts once the estimator knows its pose (never initialized: nothing is scored)
    initialized_at_s = math.inf if run.initialized_at_s is None else run.initialized_at_s
    t_min = scoring_start_s(t_origin, warmup_s, initialized_at_s)
    series: dict[str, ErrorSeries] = {}
    if reference is None:
        metrics = runtime_only(run, inputs)
    else:
        metrics = score_run(run, inputs, reference, windows, robot_config, warmup_s=warmup_s, t_origin=t_origin,
                            initialized_at_s=initialized_at_s)
        lever = gnss_lever_arm(reference, robot_config)
        series["primary"] = ErrorSeries.of(pose_errors(estimate_trajectory(run), reference, lever_arm=lever,
                                                       t_min=t_min))
    vs = {}
    for name, src in case.absolute_sources.items():
        vs[name], errors = score_against_source(run, src, robot_config, t_min, windows, t_origin)
        series[f"vs_{name}"] = ErrorSeries.of(errors)
    # a smoother's smoothed trajectory: the same reference, start and windows as its causal estimate
    smoothed = None
    if run.smoothed is not None and reference is not None and len(run.smoothed):
        smoothed = score_smoothed(run.smoothed, reference, windows, robot_config, t_min=t_min,
                                  t_origin=t_origin, offline=math.isinf(smoothed_lag_s(run.smoothed)))
    return metrics.with_context(reference_independent=independent,
                                outage_windows=[(a - t_origin, b - t_origin) for a, b in windows], vs=vs,
                                smoothed=smoothed), series


def run_case(estimator: str, case: CaseInputs, robot: RobotConfig, *, calibration: Calibration = None,
             options: Mapping[str, Any] | None = None, warmup_s: float = DEFAULT_WARMUP_S, score: bool = True,
             ticks: Sequence[Tick] | None = None, observer: TickObserver | None = None, record: bool = True,
             innovations: bool = True, progress: Progress | None = None,
             clock_ns: ClockNs = time.perf_counter_ns) -> CaseRun:
    """Run one registered estimator on a prepared case and score it (see the module docstring).

    options: constructor options (e.g. the smoother's lag_s); ticks: a
    prefix of ``case.ticks`` to run instead (bench's cropped batch
    smoother); score: False for runs that only time or watch (soak);
    observer, record, innovations, progress, clock_ns: passed to ``run_estimator``.
    """
    # the settings the scenario needs (a start with no heading prior, gates on) reach every estimator
    config, estimator_config = case_config(estimator, case.scenario.configure(robot), case.inputs, calibration)
    built = estimator_entry(estimator).make(estimator_config, **dict(options or {}))
    run = run_estimator(built, case.inputs, case.ticks if ticks is None else ticks, case.rate_hz, progress,
                        observer=observer, record=record, innovations=innovations, clock_ns=clock_ns)
    metrics, series = score_case(run, case, config, warmup_s) if score else (None, {})
    return CaseRun(estimator, tuple(config.estimator.calibrate), config, estimator_config, built, run, metrics,
                   series)


def run_log(log: Log, estimator: str, robot: RobotConfig, scenario: Scenario = NOMINAL, *,
            calibration: Calibration = None, options: Mapping[str, Any] | None = None,
            warmup_s: float = DEFAULT_WARMUP_S, progress: Progress | None = None) -> CaseRun:
    """One estimator on one log and scenario at the robot's tick rate, scored: the library side of ``locbench run``."""
    return run_case(estimator, prepare_case(log, robot, scenario), robot,
                    calibration=calibration,
                    options=options, warmup_s=warmup_s, progress=progress)
