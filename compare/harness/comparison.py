"""Groups of cases: log x scenario x estimator x calibration, each case through ``run_case``.

A *case* is one estimator, with or without model-uncertainty estimation, on one log transformed by
one scenario (``compare.harness.case``). Cases that share a (log, scenario) form a *group*: the
scenario is applied once and the tick list built once for every estimator of the group, so all see
the identical ticks (``ticks_sha1`` is recorded with every case to prove it). ``run_groups`` runs
groups in order, optionally over worker processes (results do not depend on the worker count: a
group is deterministic and runs whole in one process). An estimator that cannot calibrate runs once,
with calibration off (``comparison_runs``). Nothing here prints or writes.
"""

from __future__ import annotations

import logging
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from compare.estimators import estimator_entry
from compare.harness.case import CaseInputs, ErrorSeries, prepare_case, run_case
from compare.harness.executors import run_in_processes
from compare.harness.runner import Progress
from compare.io.csvlog import CsvLogMap
from compare.io.topicmap import TopicMap
from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from compare.metrics.accuracy import DEFAULT_WARMUP_S
from compare.metrics.calibration_health import calibration_health, with_verdict
from compare.metrics.result import RunMetrics
from compare.scenarios.scenario import Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LocbenchError
from fusion.state import ablation, calibration_label

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class RunSpec:
    """One estimator run inside a group: estimator name, calibration, constructor options.

    calibration: True (the robot config's groups, or the paper's radii and bias when it calibrates none),
    False (none), or the groups to calibrate (``RobotConfig.with_calibration``; () is off).
    """

    estimator: str
    calibration: bool | tuple[str, ...]
    options: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class GroupSpec:
    """One (log, scenario) and the runs to do on it.

    log: a log spec for ``compare.open_log.open_log`` ("sim", "sim:3", a
    bag path) or an in-memory Log; experiment: the paper's experiment
    (E1..E4) or None.
    """

    log: str | Log
    scenario: Scenario
    runs: tuple[RunSpec, ...]
    experiment: str | None = None

    @property
    def log_label(self) -> str:
        return self.log.name if isinstance(self.log, Log) else str(self.log)


# --------------------------------------------------------------------------- results


@dataclass
class CaseResult:
    """One run: what it was, its metrics, and slim per-tick data for figures.

    t (K,) tick times [s, absolute]; x (K, n) the causal estimate (n the
    state layout's dimension); sigma (K, n) its standard deviations;
    step_ns (K,) the wall time of every step [ns]. errors: per reference
    label ("primary", "vs_gnss", ...) the error series. error: the message
    when the run failed (metrics is then None). same_run_as: the scenario
    whose identical run this is, reported again under this one's name (its
    times are not a second measurement), else None.
    """

    log: str
    log_name: str
    scenario: str
    estimator: str
    calibration: bool | tuple[str, ...]  # on/off, or the groups of a per-group run
    experiment: str | None
    fused: tuple[str, ...]
    ticks_sha1: str
    metrics: RunMetrics | None
    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    step_ns: np.ndarray
    errors: dict[str, ErrorSeries] = field(default_factory=dict)
    error: str | None = None
    calibrate: tuple[str, ...] = ()
    health: dict[str, Any] | None = None

    @property
    def calibration_text(self) -> str:
        """For tables: yes / no for the on/off runs, the groups ("radii+track") for per-group runs."""
        if isinstance(self.calibration, (bool, np.bool_)):
            return "yes" if self.calibration else "no"
        return calibration_label(self.calibration).replace("off", "no")
    same_run_as: str | None = None
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def lag_s(self) -> float | None:
        """The smoother window [s] this run was given (``--lags``), or None for the estimator's default."""
        lag = self.options.get("lag_s")
        return None if lag is None else float(lag)

    @property
    def measured(self) -> bool:
        """A run of its own (not another scenario's identical run relabelled): its times count."""
        return self.same_run_as is None

    @property
    def label(self) -> str:
        lag = "" if self.lag_s is None else f", lag {self.lag_s:g} s"
        if isinstance(self.calibration, (bool, np.bool_)):
            return f"{self.estimator} ({'cal on' if self.calibration else 'cal off'}{lag})"
        return f"{self.estimator} (cal {calibration_label(self.calibration)}{lag})"

    def entry(self) -> dict[str, Any]:
        """The results.json entry of this run (calibrate: the groups it estimated; calibration_health: see
        ``compare.metrics.calibration_health``, for a run that calibrated)."""
        out = {"log": self.log, "log_name": self.log_name, "scenario": self.scenario,
               "estimator": self.estimator, "calibration": bool(self.calibration), "calibrate": list(self.calibrate),
               "experiment": self.experiment, "fused": list(self.fused), "ticks_sha1": self.ticks_sha1,
               "options": dict(self.options), "error": self.error, "same_run_as": self.same_run_as,
               "metrics": None if self.metrics is None else self.metrics.to_dict()}
        if self.health is not None:
            out["calibration_health"] = self.health
        return out


@dataclass
class GroupResult:
    """The cases of one (log, scenario) and the shared data figures need.

    reference: ground truth (or None); sources: the ORIGINAL log's absolute
    sources; outage_windows: absolute (t0, t1) where all absolute inputs are
    out; t_origin: the original log's start (origin of relative times).
    """

    spec: GroupSpec
    log_name: str
    scenario: Scenario
    reference: Trajectory | None
    calibration_truth: CalibrationTruth | None
    sources: dict[str, SourceSeries]
    outage_windows: list[tuple[float, float]]
    t_origin: float
    duration_s: float
    ticks: int
    ticks_sha1: str
    cases: list[CaseResult]

    @property
    def experiment(self) -> str | None:
        return self.spec.experiment


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class _Job:
    index: int
    spec: GroupSpec
    robot_config: RobotConfig
    topic_map: TopicMap | CsvLogMap | str | Path | None
    rate_hz: float | None
    warmup_s: float


def open_group_log(log: str | Log, robot_config: RobotConfig | None,
                   topic_map: TopicMap | CsvLogMap | str | Path | None) -> Log:
    if isinstance(log, Log):
        return log
    from compare.open_log import open_log

    return open_log(log, robot_config=robot_config, topic_map=topic_map)


def _case_result(spec: GroupSpec, case: CaseInputs, r: RunSpec, robot: RobotConfig, warmup_s: float
                 ) -> tuple[CaseResult, Any]:
    """One run of the group and its innovations (a failing estimator becomes a failed case, not a stopped
    comparison)."""
    label = f"{spec.log_label} / {spec.scenario.name} / {r.estimator} cal={calibration_label(r.calibration)}"
    try:
        done = run_case(r.estimator, case, robot, calibration=_resolved(r.calibration, robot),
                        options=dict(r.options), warmup_s=warmup_s)
        run = done.run
        sigma = np.sqrt(np.clip(np.einsum("kii->ki", run.P), 0.0, None))
        health = None
        if done.calibration:
            health = calibration_health(run.t, run.x, sigma, done.config, run.innovations, case.outage_windows)
        return CaseResult(spec.log_label, case.original.name, spec.scenario.name, r.estimator, r.calibration,
                          spec.experiment, case.fused, case.ticks_sha1, done.metrics, run.t, run.x, sigma,
                          run.step_ns, done.errors, calibrate=done.calibration, health=health,
                          options=dict(r.options)), run.innovations
    except Exception as exc:  # one failing estimator must not stop the comparison
        if not isinstance(exc, LocbenchError):
            logger.exception("%s failed", label)
        else:
            logger.error("%s failed: %s", label, exc)
        n = robot.layout.dim
        return CaseResult(spec.log_label, case.original.name, spec.scenario.name, r.estimator, r.calibration,
                          spec.experiment, case.fused, case.ticks_sha1, None, np.zeros(0), np.zeros((0, n)),
                          np.zeros((0, n)), np.zeros(0, dtype=np.int64), {}, f"{type(exc).__name__}: {exc}",
                          options=dict(r.options)), None


def _resolved(calibration: bool | tuple[str, ...], robot: RobotConfig) -> bool | tuple[str, ...]:
    """True means the robot config's own groups when it names any (e.g. radii, bias, track)."""
    if calibration is True and robot.calibrate:
        return robot.calibrate
    return calibration


def run_group(job: _Job, on_run: Callable[[str], None] | None = None) -> GroupResult:
    """Apply the scenario once, build the tick list once, run every estimator of the group on it."""
    spec = job.spec
    original = open_group_log(spec.log, job.robot_config, job.topic_map)
    case = prepare_case(original, job.robot_config, spec.scenario,
                        float(job.rate_hz or job.robot_config.estimator.rate_hz))
    cases: list[CaseResult] = []
    innovations = []
    for r in spec.runs:
        result, recorded = _case_result(spec, case, r, job.robot_config, job.warmup_s)
        cases.append(result)
        innovations.append(recorded)
        if on_run is not None:
            on_run(f"{spec.log_label} / {spec.scenario.name} / {r.estimator} cal={'on' if r.calibration else 'off'}")
    _judge_against_uncalibrated(cases, innovations, job.robot_config)
    original = case.original  # with the source time offsets applied
    return GroupResult(spec, original.name, spec.scenario, original.reference, original.calibration_truth,
                       case.absolute_sources, case.outage_windows, original.t_start, original.duration_s,
                       len(case.ticks), case.ticks_sha1, cases)


def _judge_against_uncalibrated(cases: list[CaseResult], innovations: list, robot: RobotConfig) -> None:
    """Each calibrated case's verdict decided against the same estimator's uncalibrated case of the group (same
    ticks and options), when the group has one (``compare.metrics.calibration_verdict``)."""
    off = {(c.estimator, repr(sorted(c.options.items()))): inn for c, inn in zip(cases, innovations, strict=True)
           if c.error is None and not c.calibrate and inn is not None}
    for c, inn in zip(cases, innovations, strict=True):
        sibling = off.get((c.estimator, repr(sorted(c.options.items()))))
        if c.health is None or sibling is None:
            continue
        c.health = with_verdict(c.health, robot.with_calibration(c.calibrate), inn, sibling)


def _run_job(job: _Job) -> GroupResult:
    return run_group(job)


def run_groups(groups: Sequence[GroupSpec], robot_config: RobotConfig | None = None,
               topic_map: TopicMap | CsvLogMap | str | Path | None = None, *, rate_hz: float | None = None,
               warmup_s: float = DEFAULT_WARMUP_S, workers: int = 1,
               progress: Progress | None = None) -> list[GroupResult]:
    """Run every group (in the given order in the output, whatever the worker count)."""
    if robot_config is None:
        from compare.io.config import load_robot_config

        robot_config = load_robot_config()
    jobs = [_Job(i, g, robot_config, topic_map, rate_hz, warmup_s) for i, g in enumerate(groups)]
    total = sum(len(g.runs) for g in groups)
    done = 0
    results: list[GroupResult | None] = [None] * len(jobs)
    parallel = runs_in_parallel(groups, workers)
    if not parallel:
        for job in jobs:
            def on_run(label: str) -> None:
                nonlocal done
                done += 1
                if progress is not None:
                    progress(done, total, label)
            results[job.index] = run_group(job, on_run)
    else:
        # heavy groups first so the workers finish together; forked workers share this process's caches
        order = sorted(jobs, key=lambda j: -sum(2 if smooths(r.estimator) else 1 for r in j.spec.runs))
        for i, res in run_in_processes(_run_job, order, workers, start="fork", single_threaded=False):
            results[order[i].index] = res
            done += len(res.cases)
            if progress is not None:
                progress(done, total, f"{res.spec.log_label} / {res.scenario.name}")
    return [r for r in results if r is not None]


def runs_in_parallel(groups: Sequence[GroupSpec], workers: int) -> bool:
    """Whether ``run_groups`` runs these groups in worker processes at the same time (their step times then
    include contention for the cores): more than one worker and group, and no in-memory log."""
    return workers > 1 and len(groups) > 1 and not any(isinstance(g.log, Log) for g in groups)


def parallel_note(metadata: dict[str, Any]) -> str:
    """One sentence for a report's runtime section: how many runs shared the machine's cores."""
    if metadata.get("parallel"):
        return (f"Runs were executed in {metadata.get('workers')} parallel worker processes, so these times "
                "include contention for the cores.")
    return "Runs were executed one at a time in one process."


CALIBRATION_MODES = ("on", "off", "both", "ablation")


def calibration_modes(mode: str | bool | Sequence[bool | Sequence[str]]) -> tuple[bool | tuple[str, ...], ...]:
    """'on' -> (True,), 'off' -> (False,), 'both' -> (True, False), 'ablation' -> every subset of the
    calibration groups (``fusion.state.ablation``: (), ("radii",), ..., all three)."""
    if isinstance(mode, bool):
        return (mode,)
    if isinstance(mode, str):
        if mode == "ablation":
            return ablation()
        try:
            return {"on": (True,), "off": (False,), "both": (True, False)}[mode]
        except KeyError:
            raise ConfigError(f"calibration must be one of {', '.join(CALIBRATION_MODES)}, got {mode!r}") from None
    return tuple(m if isinstance(m, (bool, np.bool_)) else tuple(m) for m in mode)


def smooths(estimator: str) -> bool:
    """Whether a registered estimator returns a smoothed trajectory too (a smoother: the heavier runs)."""
    return estimator_entry(estimator).capabilities.produces_smoothed


def takes_lag(estimator: str) -> bool:
    """Whether a registered estimator has a window to vary (a fixed-lag smoother's ``lag_s``; not the offline
    optimum, whose smoothed estimate has the whole log whatever its window)."""
    return estimator_entry(estimator).capabilities.has_lag


def check_lags(lags: Sequence[float]) -> tuple[float, ...]:
    """lags as sorted unique floats; ConfigError unless each is a positive finite number of seconds."""
    out = []
    for lag in lags:
        if isinstance(lag, bool) or not isinstance(lag, (int, float)) or not (math.isfinite(lag) and lag > 0):
            raise ConfigError(f"--lags: each lag must be a positive number of seconds, got {lag!r}")
        out.append(float(lag))
    if not out:
        raise ConfigError("--lags: give at least one lag")
    return tuple(sorted(set(out)))


def comparison_runs(estimators: Sequence[str], calibration: str | bool | Sequence = "both",
                    lags: Sequence[float] | None = None) -> tuple[RunSpec, ...]:
    """The runs of a group: each estimator with each calibration mode it can honour (see the module docstring);
    with lags, every fixed-lag smoother once per lag (``lag_s``) instead of once at its default window."""
    modes = calibration_modes(calibration)
    lag_values = check_lags(lags) if lags is not None else None
    if lag_values is not None and not any(takes_lag(e) for e in estimators):
        raise ConfigError(f"--lags applies to fixed-lag smoothers, and none is among the estimators "
                          f"({', '.join(estimators)}): add one (e.g. smoother) or drop --lags")
    runs = []
    for e in estimators:
        # an estimator that cannot calibrate would give identical runs with and without: once, off
        for c in (dict.fromkeys(modes) if estimator_entry(e).can_calibrate else (False,)):
            if lag_values is not None and takes_lag(e):
                runs += [RunSpec(e, c, (("lag_s", lag),)) for lag in lag_values]
            else:
                runs.append(RunSpec(e, c))
    return tuple(runs)


# --------------------------------------------------------------------------- metadata


def package_versions() -> dict[str, str | None]:
    """Versions of locbench, numpy, scipy, gtsam, matplotlib, rosbags (None when missing)."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in ("locbench", "numpy", "scipy", "gtsam", "matplotlib", "rosbags"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def run_metadata() -> dict[str, Any]:
    return {"versions": package_versions(), "python": platform.python_version(),
            "platform": platform.platform(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
