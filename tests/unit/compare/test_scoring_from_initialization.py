"""Scoring starts when the estimator knows its pose: ``initialized_at_s`` through the runner, the metrics,
the report and the sliding windows (a window starting earlier is dropped and counted)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compare.estimators import REGISTRY, EstimatorEntry, make_estimator
from compare.harness.case import prepare_case, score_case
from compare.harness.comparison import CaseResult
from compare.harness.runner import run_estimator
from compare.metrics.result import RunMetrics, StepTimes
from compare.metrics.score import score_run
from compare.report.markdown import accuracy_table
from compare.report.windows import window_counts_line
from compare.studies.windows import WindowDrift, WindowSpec, sliding_window_drift, summarize_windows
from fusion.ekf import Ekf
from fusion.types import Estimate, Estimator
from tests.synthetic import synthetic_log

INIT_S = 12.0  # the scripted estimator's initialization [s after the log start]
PRIOR_OFFSET_M = 40.0  # its estimate before then: this far from the truth


class Scripted:
    """The truth from INIT_S on, the truth shifted by PRIOR_OFFSET_M before (a prior far away); init known."""

    name = "scripted"

    def __init__(self, log, init_s: float | None):
        self.log, self.init_s = log, init_s
        self.initialized_at_s: float | None = None

    def reset(self):
        self.initialized_at_s = None

    def step(self, t, measurements):
        ref = self.log.reference
        xy, yaw = ref.interpolate(np.clip([t], ref.t[0], ref.t[-1]))
        x = np.zeros(8)
        x[0], x[1], x[2] = xy[0, 0], xy[0, 1], yaw[0]
        x[5], x[6] = 0.125, 0.125
        if self.init_s is not None and t >= self.log.t_start + self.init_s:
            if self.initialized_at_s is None:
                self.initialized_at_s = float(t)
        else:
            x[0] += PRIOR_OFFSET_M
        return Estimate(t, x, np.eye(8) * 0.01)


@pytest.fixture(scope="module")
def log(robot):
    return synthetic_log(robot, duration_s=30.0, seed=1)


def test_the_runner_records_when_the_estimator_initialized(log, robot):
    case = prepare_case(log, robot)
    run = run_estimator(Scripted(log, INIT_S), case.inputs, case.ticks, case.rate_hz, warmup_ticks=0)
    first = next(tk.t for tk in case.ticks if tk.t >= log.t_start + INIT_S)
    assert run.initialized_at_s == first
    assert isinstance(Scripted(log, INIT_S), Estimator)


def test_metrics_start_at_the_initialization_not_at_the_warm_up(log, robot):
    case = prepare_case(log, robot)
    run = run_estimator(Scripted(log, INIT_S), case.inputs, case.ticks, case.rate_hz, warmup_ticks=0)
    metrics, series = score_case(run, case, robot, warmup_s=5.0)
    assert metrics.initialized_after_s == pytest.approx(INIT_S, abs=1.0 / case.rate_hz)
    assert metrics.scored_from_s == metrics.initialized_after_s
    assert metrics.position_rmse_m < 1e-6  # the truth from there on
    assert series["primary"].t[0] >= log.t_start + INIT_S
    # the same run scored from the warm-up alone (the old rule) sees the prior's 40 m for 7 s of 25
    old = score_run(run, case.inputs, log.reference, [], robot, warmup_s=5.0)
    assert old.position_rmse_m == pytest.approx(PRIOR_OFFSET_M * math.sqrt(7.0 / 25.0), rel=0.02)
    assert old.initialized_after_s is None and old.scored_from_s == 5.0


def test_the_warm_up_still_holds_when_the_initialization_is_earlier(log, robot):
    case = prepare_case(log, robot)
    run = run_estimator(Scripted(log, 2.0), case.inputs, case.ticks, case.rate_hz, warmup_ticks=0)
    metrics, _ = score_case(run, case, robot, warmup_s=5.0)
    assert metrics.initialized_after_s == pytest.approx(2.0, abs=1.0 / case.rate_hz)
    assert metrics.scored_from_s == 5.0


def test_a_run_that_never_initialized_scores_nothing_and_says_never(log, robot):
    case = prepare_case(log, robot)
    run = run_estimator(Scripted(log, None), case.inputs, case.ticks, case.rate_hz, warmup_ticks=0)
    assert run.initialized_at_s is None
    metrics, _ = score_case(run, case, robot)
    assert metrics.initialized_after_s is None and metrics.scored_from_s is None
    assert metrics.position_rmse_m is None
    result = CaseResult("l", "l", "nominal", "scripted", False, None, (), "", metrics, run.t, run.x,
                        np.zeros_like(run.x), run.step_ns, {})
    assert "| never |" in accuracy_table([result])


def test_metrics_round_trip_the_initialization(log, robot):
    m = RunMetrics("ekf", "l", "ground_truth", StepTimes.from_dict({}), None, None, 0, initialized_after_s=23.5,
                   scored_from_s=23.5)
    back = RunMetrics.from_dict(m.to_dict())
    assert (back.initialized_after_s, back.scored_from_s) == (23.5, 23.5)


@pytest.mark.parametrize("name", ["ekf", "smoother", "dead-reckoning", "generic-ekf"])
def test_every_estimator_reports_its_initialization_from_gnss(name, robot, log):
    """GNSS only (no map pose): the pose is known at the first fix 1 m (the initializer's baseline) from the
    first one, so every estimator initializes at the tick that delivers that fix."""
    config = robot.with_sources(["encoders", "gyro", "gnss"])
    inputs = log.with_sources({n: s for n, s in log.sources.items() if n != "map_pose"})
    case = prepare_case(inputs, config)
    gnss = case.inputs.sources["gnss"]
    moved = np.hypot(*(gnss.z - gnss.z[0]).T)
    t_fix = float(gnss.t[int(np.argmax(moved >= 1.0))])
    expected = next(tk.t for tk in case.ticks if tk.t >= t_fix)
    estimator = make_estimator(name, config)
    run = run_estimator(estimator, case.inputs, case.ticks, case.rate_hz, warmup_ticks=0)
    assert run.initialized_at_s == expected
    assert 0.5 < expected - log.t_start < 5.0  # the robot drives ~0.8 m/s: a second or two
    estimator.reset()
    assert estimator.initialized_at_s is None


# ------------------------------------------------------------------ sliding windows from the initialization


def _metrics(init_s: float | None, drift: float | None = 1.0, start_s: float = 0.0) -> RunMetrics:
    from compare.metrics.accuracy import OutageDrift

    outage = () if drift is None else (OutageDrift(start_s, start_s + 10.0, start_s + 10.0, 5.0, drift, 1.0, 0.0,
                                                   None),)
    return RunMetrics("ekf", "l", "ground_truth", StepTimes.from_dict({}), None, None, 0, initialized_after_s=init_s,
                      outage=outage)


def _case(metrics: RunMetrics | None, calibration=False, error=None) -> CaseResult:
    return CaseResult("l", "l", "w", "ekf", calibration, None, (), "", metrics, np.zeros(0), np.zeros((0, 8)),
                      np.zeros((0, 8)), np.zeros(0, dtype=np.int64), {}, error)


def test_a_window_starting_before_the_initialization_is_dropped_and_counted():
    rows = []
    for start in (20.0, 40.0, 60.0):
        for cal in (False, ("radii", "bias")):
            rows.append(WindowDrift.of_case("l", start, _case(_metrics(23.0, 2.0 if cal else 4.0, start), cal)))
    assert [r.status for r in rows[:2]] == ["before_initialization"] * 2
    assert rows[0].drift_m is None and rows[0].initialized_after_s == 23.0
    (summary,) = summarize_windows(rows)
    assert summary.dropped_starts_s == (20.0,)
    assert summary.scored_windows == 2
    assert summary.subsets["all"].drift_m["off"].n == 2
    assert summary.subsets["all"].ratio_to_off["radii+bias"].median == pytest.approx(0.5)
    line = window_counts_line(summary)
    assert line == ("ekf: 2 of 3 windows scored; 1 dropped, starting before the estimator was initialized "
                    "(starts 20 s).")


def test_a_failed_window_is_a_row_with_its_error():
    error = "EstimatorError: estimator ekf failed on log 'l' at tick t=4069.000000 s: Indeterminate linear system"
    rows = [WindowDrift.of_case("l", 30.0, _case(_metrics(0.0, start_s=30.0))),
            WindowDrift.of_case("l", 50.0, _case(None, error=error))]
    assert rows[1].status == "failed" and rows[1].error == error and rows[1].drift_m is None
    (summary,) = summarize_windows(rows)
    assert summary.scored_windows == 1
    line = window_counts_line(summary)
    assert line.startswith("ekf: 1 of 2 windows scored; 1 failed (window at 50 s, calibration off: EstimatorError")
    assert "Indeterminate linear system" in line
    assert summary.to_dict()["failed"][0]["error"] == error


def test_a_window_reads_its_own_outage_not_the_scenarios_other_ones():
    from compare.metrics.accuracy import OutageDrift

    early = OutageDrift(0.0, 6.0, 6.0, 5.0, 3.0, 1.0, 0.0, None)  # a base scenario's outage at the start
    window = OutageDrift(16.0, 26.0, 26.0, 8.0, 0.07, 1.0, 0.0, None)
    metrics = RunMetrics("ekf", "l", "ground_truth", StepTimes.from_dict({}), None, None, 0, initialized_after_s=6.0,
                         outage=(early, window))
    row = WindowDrift.of_metrics("l", 16.0, "ekf", "off", metrics)
    assert (row.status, row.drift_m, row.distance_m) == ("scored", 0.07, 8.0)
    lost = WindowDrift.of_metrics("l", 20.0, "ekf", "off", metrics)
    assert lost.status == "failed" and lost.error == ("no outage starts at the window's start 20 s "
                                                      "(outages start at 0, 16 s)")


def test_a_window_status_must_be_known():
    with pytest.raises(ValueError, match="window status must be one of scored, failed, before_initialization"):
        WindowDrift("l", 1.0, "ekf", "off", None, None, status="lost")


class FailsInSilence(Ekf):
    """The EKF, raising inside its step when no absolute fix has arrived for 2 s around t = 25 s: only the
    sliding window whose outage covers 25 s fails (as gtsam's 'Indeterminate linear system' would)."""

    def reset(self) -> None:
        super().reset()
        self._last_fix_s = -math.inf

    def step(self, t, measurements):
        if any(m.source in ("gnss", "map_pose") for m in measurements):
            self._last_fix_s = t
        if 25.0 <= t < 25.1 and t - self._last_fix_s > 2.0:
            raise RuntimeError("Indeterminate linear system")
        return super().step(t, measurements)


def test_a_window_whose_estimator_raises_is_reported_with_its_error(robot, monkeypatch):
    monkeypatch.setitem(REGISTRY, "fails-in-silence", EstimatorEntry(
        "fails-in-silence", __name__, "FailsInSilence", "failing EKF", "k", "k"))
    log = synthetic_log(robot, duration_s=40.0, seed=2)
    spec = WindowSpec(duration_s=10.0, step_s=10.0, tuning_end_s=1000.0)  # every window inside the tuning data
    rows = sliding_window_drift(log, robot, ["fails-in-silence"], [False], spec)
    assert [(r.start_s, r.status) for r in rows] == [(10.0, "scored"), (20.0, "failed")]
    assert "Indeterminate linear system" in rows[1].error and "t=25.0" in rows[1].error
    (summary,) = summarize_windows(rows)
    assert window_counts_line(summary).startswith("fails-in-silence: 1 of 2 windows scored; 1 failed (window at 20 s")
