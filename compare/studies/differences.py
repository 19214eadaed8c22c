"""EKF against smoother on what differs: late measurements, multipath at RTK sigma, unknown heading.

Each function runs its few cases through ``run_case`` (the one path of
every command) on one log and returns typed rows; ``compare.report.differences``
turns them into markdown. ``locbench compare --differences`` and
``locbench paper --ekf-vs-smoother`` call them.

- ``late_measurement_rows``: scenario ``late_absolute`` (GNSS and map pose
  arrive 0.5 s late, stamps true): the EKF with each late policy (apply,
  drop, replay) and the smoother (factors at their stamps), each against its
  own on-time run (the same log without the delay).
- ``multipath_rows``: scenario ``multipath_rtk`` (7 m GNSS jumps at RTK
  sigma, map pose present, gates on both sources): maximum error and the
  samples each estimator's gates rejected.
- ``unknown_heading_rows``: scenario ``unknown_heading`` (no heading prior,
  noisy first fixes, no map pose): time to converge (yaw error below 2 deg
  for good) and the errors in the first 30 s, for the EKF, the smoother
  (causal and smoothed) and the offline optimum.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from compare.estimators import estimator_entry
from compare.harness.case import CaseInputs, CaseRun, prepare_case, run_case
from compare.log import Log, Trajectory
from compare.metrics.accuracy import estimate_trajectory, gnss_lever_arm, pose_errors
from compare.metrics.convergence import early_error, yaw_convergence
from compare.metrics.smoothed import smoothed_estimate
from compare.scenarios.scenario import NOMINAL, Scenario, resolve_scenario
from fusion.config import LATE_POLICIES, RobotConfig
from fusion.errors import ConfigError, LocbenchError
from fusion.types import HasDropCounts

logger = logging.getLogger(__name__)

#: the first seconds whose error ``unknown_heading_rows`` reports (where an unknown heading still shows)
EARLY_WINDOW_S = 30.0


def with_late_policy(robot: RobotConfig, policy: str | None) -> RobotConfig:
    """The robot config with ``estimator.late_measurements`` set (None: each estimator's own default)."""
    if policy is not None and policy not in LATE_POLICIES:
        raise ConfigError(f"estimator.late_measurements must be one of {', '.join(LATE_POLICIES)}, got {policy!r}")
    return replace(robot, estimator=replace(robot.estimator, late_measurements=policy))


def _scenario(scenario: str | Scenario) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else resolve_scenario(scenario)


def _run(estimator: str, case: CaseInputs, robot: RobotConfig, calibration) -> tuple[CaseRun | None, str | None]:
    """A scored run, or (None, the error) when the estimator failed on it (a row says so; the table goes on)."""
    try:
        return run_case(estimator, case, robot, calibration=calibration), None
    except LocbenchError as exc:
        logger.error("%s on %s / %s failed: %s", estimator, case.original.name, case.scenario.name, exc)
        return None, f"{type(exc).__name__}: {exc}"


def _dropped(run: CaseRun) -> dict[str, int]:
    dropped = run.built.dropped if isinstance(run.built, HasDropCounts) else {}
    return {k: int(v) for k, v in dropped.items()}


# --------------------------------------------------------------------------- late measurements


@dataclass(frozen=True)
class LateRow:
    """One estimator and late policy on the late scenario against the same estimator on time.

    rmse_late_m, rmse_on_time_m: causal position RMSE [m] against the
    reference; ratio: late / on time; dropped: the estimator's count of
    late samples it did not fuse (policy drop, too old); error: why the run
    failed (the numbers are then None).
    """

    estimator: str
    policy: str
    rmse_late_m: float | None
    rmse_on_time_m: float | None
    dropped: int = 0
    error: str | None = None

    @property
    def ratio(self) -> float | None:
        if self.rmse_late_m is None or not self.rmse_on_time_m:
            return None
        return self.rmse_late_m / self.rmse_on_time_m


def late_measurement_rows(log: Log, robot: RobotConfig, *, scenario: str | Scenario = "late_absolute",
                          estimators: Sequence[str] = ("ekf", "smoother"), calibration=None) -> list[LateRow]:
    """EKF apply / drop / replay and the smoother on the late scenario, each with its on-time RMSE.

    log: the log as read (on time); the late case is ``scenario`` applied to
    it (it must change arrival only). A filter (the EKF) runs once per late
    policy it honours; a smoother (``produces_smoothed``) once, with its own
    default policy (attach at the stamp). Rows in that order.
    """
    rate = robot.estimator.rate_hz
    on_time = prepare_case(log, robot, NOMINAL, rate)
    late = prepare_case(log, robot, _scenario(scenario), rate)
    rows: list[LateRow] = []
    for name in estimators:
        base, base_error = _run(name, on_time, robot, calibration)
        rmse_on = None if base is None else base.scored.position_rmse_m
        caps = estimator_entry(name).capabilities
        # a filter's late policy decides what it does with a late fix; a smoother attaches it at its stamp
        policies = (None,) if caps.produces_smoothed else tuple(p for p in LATE_POLICIES if p in caps.late_policies)
        for policy in policies:
            done, error = _run(name, late, with_late_policy(robot, policy), calibration)
            label = policy or (robot.estimator.late_measurements or "default (at the stamp)")
            if done is None or base is None:
                rows.append(LateRow(name, label, None, rmse_on, 0, error or base_error))
                continue
            d = _dropped(done)
            dropped = sum(v for k, v in d.items() if k == "late" or k.startswith(("late:", "too-old")))
            rows.append(LateRow(name, label, done.scored.position_rmse_m, rmse_on, dropped))
    return rows


# --------------------------------------------------------------------------- multipath at RTK sigma


@dataclass(frozen=True)
class MultipathRow:
    """One estimator on the multipath scenario (gates on): position RMSE and maximum error [m], and the
    samples its gates rejected per source (``gated``)."""

    estimator: str
    rmse_m: float | None
    max_error_m: float | None
    gated: dict[str, int]
    error: str | None = None


def multipath_rows(log: Log, robot: RobotConfig, *, scenario: str | Scenario = "multipath_rtk",
                   estimators: Sequence[str] = ("ekf", "smoother"), calibration=None) -> list[MultipathRow]:
    """Each estimator on the multipath scenario (its ``robot`` settings turn the gates on)."""
    case = prepare_case(log, robot, _scenario(scenario))
    rows = []
    for name in estimators:
        done, error = _run(name, case, robot, calibration)
        if done is None:
            rows.append(MultipathRow(name, None, None, {}, error))
            continue
        m = done.scored
        gated = {k.split(":", 1)[1]: v for k, v in _dropped(done).items() if k.startswith("gated:")}
        rows.append(MultipathRow(name, m.position_rmse_m, None if m.position is None else m.position.max, gated))
    return rows


# --------------------------------------------------------------------------- unknown heading


@dataclass(frozen=True)
class HeadingRow:
    """One estimate from a start without heading prior.

    estimate: "causal" or "smoothed" (a smoother's at its lag; the offline
    optimum's over the whole log); converge_s: seconds from the log start
    until the yaw error is below ``CONVERGED_YAW_DEG`` for good (inf: never);
    yaw_rmse_deg, yaw_max_deg, position_rmse_m: over the first
    ``EARLY_WINDOW_S`` (no warm-up excluded: the start is the point).
    """

    estimator: str
    estimate: str
    converge_s: float | None
    yaw_rmse_deg: float | None
    yaw_max_deg: float | None
    position_rmse_m: float | None
    error: str | None = None


def _heading_row(name: str, kind: str, est: Trajectory, case: CaseInputs, robot: RobotConfig) -> HeadingRow:
    reference = case.original.reference
    if reference is None:
        raise ConfigError(f"log {case.original.name!r}: unknown-heading scoring needs ground truth")
    t0 = case.original.t_start
    errors = pose_errors(est, reference, lever_arm=gnss_lever_arm(reference, robot), t_min=t0)
    if errors.yaw_rad is None:
        raise ConfigError(f"log {case.original.name!r}: unknown-heading scoring needs ground truth with a heading")
    yaw_rmse, yaw_max = early_error(errors.t, errors.yaw_rad * 180.0 / math.pi, t0, EARLY_WINDOW_S)
    pos_rmse, _ = early_error(errors.t, errors.position_m, t0, EARLY_WINDOW_S)
    return HeadingRow(name, kind, yaw_convergence(errors, t0), yaw_rmse, yaw_max, pos_rmse)


def unknown_heading_rows(log: Log, robot: RobotConfig, *, scenario: str | Scenario = "unknown_heading",
                         estimators: Sequence[str] = ("ekf", "smoother", "smoother-offline"),
                         calibration=None) -> list[HeadingRow]:
    """Time to converge and first-30-s errors: every estimator's causal estimate, and the smoothed one of
    those that keep it (the offline optimum only smoothed: its causal estimate is the smoother's)."""
    case = prepare_case(log, robot, _scenario(scenario))
    rows = []
    for name in estimators:
        done, error = _run(name, case, robot, calibration)
        if done is None:
            rows.append(HeadingRow(name, "causal", None, None, None, None, error))
            continue
        smoothed = done.scored.smoothed
        offline = smoothed is not None and smoothed.offline
        if not offline:
            rows.append(_heading_row(name, "causal", estimate_trajectory(done.run), case, done.config))
        if done.run.smoothed is not None and len(done.run.smoothed):
            rows.append(_heading_row(name, "smoothed", smoothed_estimate(done.run.smoothed), case, done.config))
    return rows


# --------------------------------------------------------------------------- all of it, for the paper


#: the paper section's windows and log lengths (short logs keep its cost small; see ``run_differences``)
PAPER_LAGS_S = (0.5, 1.0, 2.0, 5.0, 10.0)
PAPER_LOG_S = 60.0
PAPER_MULTIPATH_LOG_S = 170.0  # multipath_rtk's second jump ends at 165 s


@dataclass
class Differences:
    """What ``run_differences`` produced: the lag runs (``CaseResult``s of one group, the EKF beside the
    smoother at each lag), the three tables' rows, the log and lengths they used, and the seconds it took."""

    log: str
    log_s: float
    multipath_log_s: float
    lag_cases: list
    late: list[LateRow]
    multipath: list[MultipathRow]
    heading: list[HeadingRow]
    elapsed_s: float


def run_differences(log: str | Log, robot: RobotConfig, *, log_s: float = PAPER_LOG_S,
                    multipath_log_s: float = PAPER_MULTIPATH_LOG_S, lags: Sequence[float] = PAPER_LAGS_S,
                    progress=None) -> Differences:
    """The lag trade-off (EKF and the smoother at each lag, calibration on), the late-measurement, multipath
    and unknown-heading tables, on the first log_s [s] of one log (the multipath table on its first
    multipath_log_s, which its jumps need). Cost: about 5 smoother runs of log_s for the lags, 4 EKF and
    2 smoother runs of log_s for the late table, one EKF and one smoother run of multipath_log_s."""
    import time

    from compare.harness.comparison import GroupSpec, comparison_runs, run_groups
    from compare.log import crop_log
    from compare.open_log import open_log

    t0 = time.perf_counter()
    full = open_log(log, robot_config=robot) if isinstance(log, str) else log
    short = crop_log(full, log_s)
    runs = comparison_runs(("ekf", "smoother"), "on", lags)
    group = run_groups([GroupSpec(short, NOMINAL, runs)], robot, rate_hz=robot.estimator.rate_hz,
                       progress=progress)[0]
    late = late_measurement_rows(short, robot)
    multipath = multipath_rows(crop_log(full, multipath_log_s), robot)
    heading = unknown_heading_rows(short, robot)
    return Differences(full.name, float(log_s), float(multipath_log_s), group.cases, late, multipath, heading,
                       time.perf_counter() - t0)


#: the tables ``locbench compare --differences`` can add, by name
TABLES = ("late", "multipath", "heading")


def check_tables(which: Sequence[str]) -> tuple[str, ...]:
    """which as a tuple; ConfigError naming any table not in ``TABLES``."""
    unknown = [w for w in which if w not in TABLES]
    if unknown:
        raise ConfigError(f"--differences: unknown table(s) {', '.join(unknown)}; known: {', '.join(TABLES)}")
    return tuple(which)


def difference_tables(log: Log, robot: RobotConfig, which: Sequence[str] = TABLES) -> dict[str, list]:
    """The requested tables (``TABLES``) on one whole log: {"late": [LateRow], "multipath": [MultipathRow],
    "heading": [HeadingRow]} (only those asked for)."""
    check_tables(which)
    makers: dict[str, Callable[[Log, RobotConfig], list[Any]]] = {
        "late": late_measurement_rows, "multipath": multipath_rows, "heading": unknown_heading_rows}
    return {w: makers[w](log, robot) for w in which}
