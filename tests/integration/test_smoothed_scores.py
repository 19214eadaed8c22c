"""metrics.smoothed: a smoother's smoothed trajectory scored like its causal estimate; null for the others;
the offline optimum in the registry and marked in the report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.smoother import FixedLagTrajectory
from compare.log import Trajectory, crop_log
from compare.metrics.result import RunMetrics
from compare.metrics.smoothed import score_smoothed
from compare.open_log import open_log
from compare.report.comparison import comparison_markdown
from compare.studies.compare_logs import run_comparison

SHORT_S = 20.0


def _states(reference: Trajectory, dx_m: float, dyaw_rad: float, lag_s: float) -> FixedLagTrajectory:
    x = np.zeros((reference.t.size, 8))
    x[:, 0] = reference.xy[:, 0] + dx_m
    x[:, 1] = reference.xy[:, 1]
    x[:, 2] = reference.yaw + dyaw_rad
    return FixedLagTrajectory(reference.t.copy(), x, lag_s=lag_s)


def test_a_smoothed_trajectory_is_scored_with_the_causal_metric_functions():
    t = np.linspace(0.0, 10.0, 101)
    reference = Trajectory(t, np.c_[t, 0.5 * t], np.full(t.size, 0.3))
    scores = score_smoothed(_states(reference, 0.3, math.radians(1.0), 2.0), reference, [(4.0, 6.0)], t_min=1.0)
    assert scores.position_rmse_m == pytest.approx(0.3, abs=1e-9)
    assert scores.yaw_rmse_deg == pytest.approx(1.0, abs=1e-9)
    assert scores.position_final_m == pytest.approx(0.3, abs=1e-9)
    assert scores.lag_s == 2.0 and not scores.offline and scores.states == t.size
    assert len(scores.outage) == 1 and scores.outage[0].drift_m == pytest.approx(0.3, abs=1e-9)
    assert scores.position.count == 91  # the warm-up (t < 1 s) is left out, as for the causal estimate
    d = scores.to_dict()
    assert set(d) >= {"position_rmse_m", "yaw_rmse_deg", "position_final_m", "outage", "lag_s"}
    offline = score_smoothed(_states(reference, 0.0, 0.0, math.inf), reference, offline=True)
    assert offline.position_rmse_m == pytest.approx(0.0, abs=1e-12)
    assert offline.to_dict()["lag_s"] is None and offline.to_dict()["offline"] is True


@pytest.fixture(scope="module")
def comparison():
    log = crop_log(open_log("sim:9"), SHORT_S)
    return run_comparison([log], ["ekf", "smoother", "smoother-offline"], calibration="on")


def test_smoother_runs_have_metrics_smoothed_and_the_others_null(comparison):
    by = {c.estimator: c for c in comparison.cases}
    assert all(c.error is None for c in comparison.cases)
    assert by["ekf"].metrics.smoothed is None and by["ekf"].entry()["metrics"]["smoothed"] is None
    sm = by["smoother"].entry()["metrics"]["smoothed"]
    assert sm["lag_s"] == 2.0 and sm["offline"] is False
    # one smoothed state per tick (a state every tick) from the first pose fix on
    ticks = by["smoother"].metrics.ticks
    assert ticks - 10 <= sm["states"] <= ticks
    assert 0.0 < sm["position_rmse_m"] < 0.05 and 0.0 < sm["yaw_rmse_deg"] < 1.0
    off = by["smoother-offline"].entry()["metrics"]["smoothed"]
    assert off["offline"] is True and off["lag_s"] is None
    assert 0.0 < off["position_rmse_m"] < 0.05
    # the smoothed estimate is not the causal one (it saw later data)
    assert sm["position_rmse_m"] != by["smoother"].metrics.position_rmse_m
    back = RunMetrics.from_dict(by["smoother"].metrics.to_dict())
    assert back.smoothed == by["smoother"].metrics.smoothed


def test_the_report_shows_causal_and_smoothed_and_marks_the_offline_optimum(comparison):
    text = comparison_markdown(comparison)
    assert "smoothed pos RMSE [m]" in text
    assert "smoother-offline (offline optimum, not causal)" in text
    row = next(line for line in text.splitlines() if line.startswith("| smoother | yes | 0."))
    assert row.rstrip().endswith("| 2.0 |")
