"""EKF against smoother on what differs: the late-measurement table on late_absolute, locbench run --late,
time to converge, the multipath and unknown-heading tables."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compare.cli.main import main
from compare.io.config import load_robot_config
from compare.log import crop_log
from compare.metrics.convergence import early_error, time_to_converge
from compare.open_log import open_log
from compare.report.differences import heading_table, late_table, multipath_table
from compare.studies.differences import HeadingRow, late_measurement_rows, multipath_rows, with_late_policy
from fusion.errors import ConfigError


def test_time_to_converge_is_the_start_of_the_final_run_below_the_bound():
    t = np.arange(10.0)
    e = np.array([30.0, 1.0, 1.0, 5.0, 1.9, 1.0, 0.5, 0.5, 0.1, 0.1])
    assert time_to_converge(t, e, 2.0) == 4.0  # dipped below at 1 s, but not for good
    assert time_to_converge(t, e, 2.0, t_origin=-1.0) == 5.0
    assert time_to_converge(t, np.append(e[:-1], 3.0), 2.0) == math.inf
    assert time_to_converge(t, np.full(10, 0.1), 2.0) == 0.0
    assert time_to_converge(t, np.append(e[:-1], np.nan), 2.0) == math.inf
    rmse, peak = early_error(t, e, 0.0, 2.0)
    assert rmse == pytest.approx(math.sqrt((900 + 1 + 1) / 3)) and peak == 30.0


def test_with_late_policy_sets_the_config_and_refuses_an_unknown_policy():
    robot = load_robot_config()
    assert with_late_policy(robot, "apply").estimator.late_measurements == "apply"
    with pytest.raises(ConfigError, match="late_measurements"):
        with_late_policy(robot, "later")


@pytest.fixture(scope="module")
def late_rows():
    return late_measurement_rows(crop_log(open_log("sim:9"), 40.0), load_robot_config())


def test_late_absolute_replay_and_the_smoother_stay_near_on_time_and_apply_does_not(late_rows):
    by = {(r.estimator, r.policy): r for r in late_rows}
    assert [k for k in by] == [("ekf", "apply"), ("ekf", "drop"), ("ekf", "replay"),
                               ("smoother", "default (at the stamp)")]
    assert all(r.error is None for r in late_rows)
    replay, apply, drop = by["ekf", "replay"], by["ekf", "apply"], by["ekf", "drop"]
    smoother = by["smoother", "default (at the stamp)"]
    # issue 12's checks: replay and the smoother within 1.3x of on time; apply at least 1.5x worse than replay
    assert replay.ratio <= 1.3 and smoother.ratio <= 1.3
    assert apply.rmse_late_m >= 1.5 * replay.rmse_late_m
    # drop discards every late absolute sample (all of them are late): counted, and the EKF never learns its
    # pose, so there is no RMSE from initialization to report
    assert drop.dropped > 1000 and drop.rmse_late_m is None and drop.error is None
    assert replay.rmse_on_time_m == apply.rmse_on_time_m == drop.rmse_on_time_m
    text = late_table(late_rows)
    assert "| ekf | apply |" in text and "late / on time" in text


def test_run_late_sets_the_policy(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "sim:9", "--scenario", "late_absolute", "--late", "drop", "-o", str(out), "-q"])
    assert code == 0
    text = capsys.readouterr().out
    assert "not fused: " in text and "late " in text
    with pytest.raises(SystemExit):
        main(["run", "sim:9", "--late", "sometimes", "-o", str(out)])


def test_the_multipath_and_heading_tables_show_failures_and_never_as_such():
    text = heading_table([HeadingRow("ekf", "causal", math.inf, 3.0, 20.0, 0.2),
                          HeadingRow("smoother", "causal", None, None, None, None, "EstimatorError: x")])
    assert "| ekf | causal | never | 3.00 | 20.0 | 0.200 |" in text and "FAILED: EstimatorError: x" in text


@pytest.mark.slow
def test_multipath_at_rtk_sigma_is_rejected_by_both_estimators():
    rows = multipath_rows(crop_log(open_log("sim:9"), 170.0), load_robot_config())
    assert [r.estimator for r in rows] == ["ekf", "smoother"]
    for r in rows:
        assert r.error is None and r.max_error_m <= 0.2 and r.gated.get("gnss", 0) >= 2 * 5 * 9
    assert "samples rejected by the gates" in multipath_table(rows)


def test_compare_adds_the_tables_it_is_asked_for(tmp_path):
    import json

    from compare.report.comparison import write_comparison
    from compare.studies.compare_logs import run_comparison

    with pytest.raises(ConfigError, match="unknown table"):
        run_comparison(["sim"], ["ekf"], differences=("late", "lateness"))
    log = crop_log(open_log("sim:9"), 10.0)
    comparison = run_comparison([log], ["ekf"], calibration="on", differences=("late",))
    rows = comparison.differences[log.name]["late"]
    assert [r.policy for r in rows] == ["apply", "drop", "replay", "default (at the stamp)"]  # both estimators
    written = write_comparison(comparison, tmp_path / "out", figures=False)
    assert f"## EKF against smoother on {log.name}: Late measurements" in written.report.read_text()
    doc = json.loads(written.results.read_text())
    assert [r["policy"] for r in doc["ekf_vs_smoother"][log.name]["late"]][:3] == ["apply", "drop", "replay"]
