"""Score one run: every metric of this package against one reference, as a typed ``RunMetrics``.

``score_run`` is what the harness calls for a run with a reference;
``runtime_only`` the result of a run with nothing to score against;
``score_against_source`` the accuracy against one absolute source of the
original log (the ``vs_<source>`` scores: the paper's E1 scores against the
map pose and against GNSS, Figs. 4 and 5).

Adding a metric: compute it in the module of its kind (accuracy,
consistency, runtime, calibration), add a field to ``RunMetrics``
(``compare.metrics.result``, with its ``to_dict``/``from_dict``) and fill it
in ``score_run`` here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Protocol

import numpy as np

from compare.log import Log, SourceSeries
from compare.metrics.accuracy import (
    DEFAULT_WARMUP_S,
    PoseErrors,
    ReferenceLike,
    RunArrays,
    as_reference,
    estimate_trajectory,
    gnss_lever_arm,
    outage_drift,
    pose_errors,
    rpe,
)
from compare.metrics.calibration import calibration_errors
from compare.metrics.consistency import coherency_check, nis_by_source, pose_nees
from compare.metrics.result import RunMetrics, SourceScores, StepTimes, relative_outage
from compare.metrics.runtime import runtime_stats
from compare.metrics.stats import json_float
from fusion.config import RobotConfig
from fusion.errors import EstimatorError, LogError
from fusion.types import Innovation


class ScoredRun(RunArrays, Protocol):
    """What scoring reads of a run (``compare.harness.runner.RunResult``): its arrays, step times [ns],
    CPU time [s], names, innovation records and warm-up time [s] (None: no warm-up pass)."""

    @property
    def estimator(self) -> str: ...

    @property
    def log(self) -> str: ...

    @property
    def step_ns(self) -> np.ndarray: ...

    @property
    def cpu_s(self) -> float: ...

    @property
    def innovations(self) -> Sequence[Innovation]: ...

    @property
    def warmup_s(self) -> float | None: ...


def runtime_only(run: ScoredRun, log: Log) -> RunMetrics:
    """The metrics of a run with no reference: runtime only (every accuracy figure None)."""
    rt = runtime_stats(run.step_ns, log.duration_s, run.cpu_s)
    return RunMetrics(run.estimator, run.log, None, StepTimes.from_runtime(rt), json_float(rt.realtime_factor),
                      json_float(rt.cpu_time_s), rt.ticks, warmup_s=json_float(run.warmup_s))


def require_finite(run: RunArrays, log_name: str) -> None:
    """EstimatorError naming the log and the first tick with a non-finite estimate: the metrics never skip such rows.

    (The harness's runner refuses such runs already; this guards runs built elsewhere.)
    """
    t = np.asarray(run.t, dtype=float)
    K = t.size
    ok = np.isfinite(t) & np.all(np.isfinite(np.asarray(run.x, dtype=float).reshape(K, -1)), axis=1) \
        & np.all(np.isfinite(np.asarray(run.P, dtype=float).reshape(K, -1)), axis=1)
    if not np.all(ok):
        k = int(np.argmax(~ok))
        raise EstimatorError(f"a non-finite estimate on log {log_name!r} at tick t={t[k]:.6f} s ({k + 1} of {K}; "
                             f"{int(np.count_nonzero(~ok))} such ticks); it cannot be scored")


def score_run(run: ScoredRun, log: Log, reference: ReferenceLike | None = None,
              outage_windows: Iterable[tuple[float, float]] = (), robot_config: RobotConfig | None = None, *,
              warmup_s: float = DEFAULT_WARMUP_S, align: bool = False, rpe_delta_m: float = 10.0,
              confidence: float = 0.95, t_origin: float | None = None,
              initialized_at_s: float | None = None) -> RunMetrics:
    """Score one run against one reference (see ``RunMetrics`` for what each field holds).

    run: the estimator's run on ``log`` (the scenario-applied input log; a
    ``compare.harness.runner.RunResult``). reference: ground truth
    (Trajectory) or a withheld source (SourceSeries); None: ``log.reference``.
    outage_windows: absolute (t0, t1), e.g. ``Scenario.outage_windows(original_log)``.
    robot_config: gives the GNSS lever arm (``gnss_lever_arm``, for a GNSS
    reference) and the geometry for the coherency check (omitted without it).
    warmup_s: seconds after the time origin excluded from the accuracy,
    RPE, NEES, NIS and coherency statistics (outage drift is not affected).
    t_origin: origin of relative times; default ``log.metadata['t_origin']``
    (set by ``Scenario.apply``: the original log's start) or ``log.t_start``.
    initialized_at_s: when the estimator's pose became known (absolute [s],
    ``RunResult.initialized_at_s``; math.inf: never): those statistics start
    at the later of it and the warm-up's end (before it the estimate is the
    prior's, not the estimator's); None: the warm-up alone.
    """
    if not (math.isfinite(warmup_s) and warmup_s >= 0):
        raise LogError(f"warm-up must be a non-negative number of seconds, got {warmup_s!r}")
    if reference is None:
        reference = log.reference
    if reference is None:
        raise LogError(f"log {log.name!r} has no ground truth; give a reference (e.g. a withheld source)")
    require_finite(run, log.name)  # non-finite estimates fail the case; they are never skipped in the statistics
    if t_origin is None:
        t_origin = float(log.metadata.get("t_origin", log.t_start)) if log.metadata else log.t_start
    t_min = scoring_start_s(t_origin, warmup_s, initialized_at_s)
    est = estimate_trajectory(run)
    lever = gnss_lever_arm(reference, robot_config)

    errors = pose_errors(est, reference, lever_arm=lever, align=align, t_min=t_min)
    yaw_stats = errors.yaw_deg
    ref = as_reference(reference)
    s = ref.path_length()
    t_lo = max(t_min, float(ref.t[0]))
    t_hi = min(float(est.t[-1]), float(ref.t[-1]))
    distance = json_float(np.interp(t_hi, ref.t, s) - np.interp(t_lo, ref.t, s)) if t_hi > t_lo else 0.0
    nees_mean = nees_fraction = None
    if log.reference is not None and log.reference.yaw_known:  # a pose NEES needs the true heading
        nees = pose_nees(run, log.reference, t_min=t_min, confidence=confidence)
        nees_mean, nees_fraction = json_float(nees.mean), json_float(nees.fraction_in_band)
    coherency = None
    if robot_config is not None:
        coh = coherency_check(run, robot_config, t_from=t_min)
        coherency = {"distance_final_m": json_float(coh.final_distance_error_m),
                     "yaw_final_deg": json_float(coh.final_yaw_error_deg)}
    rt = runtime_stats(run.step_ns, log.duration_s, run.cpu_s)
    return RunMetrics(
        estimator=run.estimator, log=run.log, reference=ref.label, score_warmup_s=float(warmup_s),
        initialized_after_s=_relative(initialized_at_s, t_origin), scored_from_s=_relative(t_min, t_origin),
        position_rmse_m=json_float(errors.position.rmse), position_final_m=json_float(errors.final_position_m),
        yaw_rmse_deg=None if yaw_stats is None else json_float(yaw_stats.rmse),
        yaw_final_deg=json_float(errors.final_yaw_deg), position=errors.position, yaw_deg=yaw_stats,
        alignment=None if errors.alignment is None else {
            "x_m": errors.alignment.x_m, "y_m": errors.alignment.y_m,
            "yaw_deg": math.degrees(errors.alignment.yaw_rad)},
        distance_m=distance,
        rpe=rpe(est, reference, rpe_delta_m, t_min=t_min).to_dict() if ref.yaw is not None else None,
        outage=tuple(relative_outage(d, t_origin) for d in outage_drift(est, reference, outage_windows, lever_arm=lever)),
        nees_mean=nees_mean, nees_fraction_in_band=nees_fraction,
        nis=nis_by_source(run.innovations or [], t_min=t_min, confidence=confidence),
        coherency=coherency,
        calibration=(calibration_errors(run, log.calibration_truth).to_dict()
                     if log.calibration_truth is not None else None),
        step_time_us=StepTimes.from_runtime(rt), realtime_factor=json_float(rt.realtime_factor),
        cpu_time_s=json_float(rt.cpu_time_s), ticks=rt.ticks, warmup_s=json_float(run.warmup_s),
    )


def scoring_start_s(t_origin: float, warmup_s: float, initialized_at_s: float | None) -> float:
    """Absolute time [s] from which a run is scored: the warm-up's end, or the estimator's initialization
    when that is later (math.inf when it never initialized; None: not known, the warm-up alone)."""
    t_min = t_origin + warmup_s
    return t_min if initialized_at_s is None else max(t_min, float(initialized_at_s))


def _relative(t_s: float | None, t_origin: float) -> float | None:
    """t_s [s, absolute] relative to the origin; None when not given or infinite (never)."""
    return None if t_s is None or not math.isfinite(t_s) else float(t_s - t_origin)


def score_against_source(run: ScoredRun, reference: SourceSeries, robot_config: RobotConfig | None, t_min: float,
                         windows: Iterable[tuple[float, float]], t_origin: float) -> tuple[SourceScores, PoseErrors]:
    """Accuracy against one absolute source (from t_min [s]) and the error series it comes from."""
    lever = gnss_lever_arm(reference, robot_config)
    est = estimate_trajectory(run)
    errors = pose_errors(est, reference, lever_arm=lever, t_min=t_min)
    yaw = errors.yaw_deg
    scores = SourceScores(
        reference=f"source:{reference.name}", position_rmse_m=json_float(errors.position.rmse),
        position_final_m=json_float(errors.final_position_m),
        yaw_rmse_deg=None if yaw is None else json_float(yaw.rmse), yaw_final_deg=json_float(errors.final_yaw_deg),
        position=errors.position, yaw_deg=yaw,
        outage=tuple(relative_outage(o, t_origin) for o in outage_drift(est, reference, windows, lever_arm=lever)))
    return scores, errors
