"""The ``locbench compare`` study: logs x scenarios x estimators x calibration through the harness's groups,
with the sliding outage windows and the EKF-against-smoother tables a user may ask for beside them."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from compare.estimators import check_estimator_names, estimator_entry
from compare.harness.comparison import (
    CaseResult,
    GroupResult,
    GroupSpec,
    RunSpec,
    calibration_modes,
    check_lags,
    comparison_runs,
    open_group_log,
    run_groups,
    run_metadata,
    runs_in_parallel,
)
from compare.harness.runner import Progress
from compare.io.csvlog import CsvLogMap
from compare.io.topicmap import TopicMap, resolve_topic_map
from compare.log import Log
from compare.metrics.accuracy import DEFAULT_WARMUP_S
from compare.scenarios.scenario import Scenario, resolve_scenario
from compare.studies.windows import (
    SlidingWindows,
    WindowSpec,
    sliding_window_drift,
    summarize_windows,
    window_plan,
)
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.state import DEFAULT_CALIBRATION, calibration_label


@dataclass
class Comparison:
    """Everything a comparison produced: groups of cases, the resolved inputs, and metadata."""

    groups: list[GroupResult]
    robot_config: RobotConfig
    topic_map: TopicMap | CsvLogMap | None
    metadata: dict[str, Any]
    #: the sliding outage windows when asked for
    sliding_windows: SlidingWindows | None = None
    #: per log label, the EKF-against-smoother tables asked for (``compare.studies.differences``)
    differences: dict[str, dict[str, list]] = field(default_factory=dict)

    @property
    def cases(self) -> list[CaseResult]:
        return [c for g in self.groups for c in g.cases]

    @property
    def failures(self) -> list[CaseResult]:
        return [c for c in self.cases if c.error is not None]



def check_calibration_applies(estimators: Sequence[str], calibration: str | bool, calibrate: Sequence[str] | None
                              ) -> None:
    """ConfigError when calibration options are given but no estimator can calibrate (they would do nothing)."""
    if any(estimator_entry(e).can_calibrate for e in estimators):
        return
    asked = [flag for flag, given in ((f"--calibrate {','.join(calibrate or ())}", bool(calibrate)),
                                      ("--calibrated-only", calibration in ("on", True)),
                                      ("--calibrate ablation", calibration == "ablation")) if given]
    if asked:
        raise ConfigError(f"{' and '.join(asked)}: none of the estimators ({', '.join(estimators)}) can calibrate, "
                          f"so each runs once, uncalibrated; add one that can (e.g. ekf) or drop the option")


def run_comparison(logs: Sequence[str | Log], estimators: Sequence[str] = ("ekf", "smoother"),
                   scenarios: Sequence[str | Path | Scenario] = ("nominal",), calibration: str = "both", *,
                   robot_config: RobotConfig | str | Path | None = None,
                   topic_map: TopicMap | str | Path | None = None, rate_hz: float | None = None,
                   warmup_s: float = DEFAULT_WARMUP_S, workers: int = 1, experiment: str | None = None,
                   progress: Progress | None = None, calibrate: Sequence[str] | None = None,
                   sliding_windows: WindowSpec | None = None, lags: Sequence[float] | None = None,
                   differences: Sequence[str] = ()) -> Comparison:
    """Run every (log, scenario, estimator, calibration) case; the library side of ``locbench compare``.

    calibrate: the groups the calibrated runs estimate (default: the robot config's); sliding_windows:
    also run every estimator with and without calibration on outage windows sliding over each log
    (``compare.studies.windows``), into ``Comparison.sliding_windows``.
    lags: run every fixed-lag smoother once per window [s] (``locbench compare --lags``; the lag trade-off).
    differences: EKF-against-smoother tables to add per log (``compare.studies.differences.TABLES``: late,
    multipath, heading; ``locbench compare --differences``), each on the whole log with its own scenario.
    """
    from compare.io.config import load_robot_config

    if not logs:
        raise ConfigError("give at least one log")
    estimators = check_estimator_names(estimators)
    check_calibration_applies(estimators, calibration, calibrate)
    if differences:
        from compare.studies.differences import check_tables

        check_tables(differences)
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate must be a positive number of Hz, got {rate_hz!r}")
    robot = robot_config if isinstance(robot_config, RobotConfig) else load_robot_config(robot_config)
    if rate_hz is not None:
        robot = robot.with_rate(rate_hz)
    if calibrate is not None:
        robot = robot.with_calibration(calibrate)
    tmap = resolve_topic_map(topic_map)
    scen = [resolve_scenario(s) for s in scenarios]
    runs = recording_innovations(comparison_runs(estimators, calibration, lags))
    if sliding_windows is not None:  # a window that cannot fit is an error now, not after the main runs
        for lg in logs:
            window_plan(lg, robot, sliding_windows, tmap)
    groups = [GroupSpec(log, s, runs, experiment or s.experiment) for log in logs for s in scen]
    t0 = time.perf_counter()
    results = run_groups(groups, robot, tmap, rate_hz=robot.estimator.rate_hz,
                         warmup_s=warmup_s, workers=workers, progress=progress)
    tables: dict[str, dict[str, list]] = {}
    if differences:
        from compare.studies.differences import difference_tables

        for lg in logs:
            label = GroupSpec(lg, scen[0], ()).log_label
            tables[label] = difference_tables(open_group_log(lg, robot, tmap), robot, differences)
    meta = run_metadata()
    meta.update(elapsed_s=time.perf_counter() - t0, workers=workers, parallel=runs_in_parallel(groups, workers),
                warmup_s=warmup_s,
                rate_hz=robot.estimator.rate_hz, logs=[GroupSpec(lg, scen[0], ()).log_label for lg in logs],
                scenarios=[s.name for s in scen], estimators=list(estimators),
                calibration=[bool(c) for c in calibration_modes(calibration)],
                calibrate=[calibration_label(c) for c in calibration_modes(calibration)],
                lags=None if lags is None else list(check_lags(lags)))
    sliding = None
    if sliding_windows is not None:
        sliding = sliding_window_report(logs, robot, estimators, sliding_windows, topic_map=tmap, workers=workers,
                                        progress=progress)
        meta["elapsed_s"] = time.perf_counter() - t0
    return Comparison(results, robot, tmap, meta, sliding_windows=sliding, differences=tables)


#: the constructor option of estimators that record their innovations only when asked (the smoothers)
RECORD_INNOVATIONS = "record_innovations"


def recording_innovations(runs: Sequence[RunSpec]) -> tuple[RunSpec, ...]:
    """The runs, those of estimators that record innovations only when asked told to, so the report's NIS
    table covers every estimator that has innovations (an option the run sets itself is kept)."""
    out = []
    for r in runs:
        caps = estimator_entry(r.estimator).capabilities
        if caps is not None and RECORD_INNOVATIONS in caps.options and RECORD_INNOVATIONS not in dict(r.options):
            r = replace(r, options=(*r.options, (RECORD_INNOVATIONS, True)))
        out.append(r)
    return tuple(out)


def sliding_window_report(logs: Sequence[str | Log], robot: RobotConfig, estimators: Sequence[str],
                          spec: WindowSpec, *, topic_map=None, workers: int = 1,
                          progress: Progress | None = None) -> SlidingWindows:
    """Sliding outage windows on every log that has an absolute source, each calibrating estimator with
    and without calibration (``compare.studies.windows``)."""
    calibrating = [e for e in estimators if estimator_entry(e).can_calibrate]
    drifts = []
    for log in logs:
        drifts += sliding_window_drift(log, robot, calibrating, (True, False), spec, topic_map=topic_map,
                                       workers=workers, progress=progress)
    return SlidingWindows(spec, tuple(robot.calibrate or DEFAULT_CALIBRATION), tuple(drifts),
                          tuple(summarize_windows(drifts, spec.tuning_end_s)), tuple(robot.calibrate))
