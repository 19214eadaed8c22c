"""The paper's claims (Section V) for the EKF on the simulated robot, as tests.

Each claim is asserted on the median over seeds; the figures measured when
these tests were written are in the comments and in the issue notes.
"""

import logging

import numpy as np
import pytest

from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import load_robot_config
from compare.metrics.consistency import averaged_nees, pose_nees
from compare.open_log import open_log
from compare.scenarios.scenario import builtin_scenario
from fusion import CALIBRATION
from fusion.angles import wrap_angle
from fusion.ekf import Ekf

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("paper_claims")]  # one worker: the runs are made once
CONFIG = load_robot_config()
OUTAGE_S = (220.0, 350.0)


@pytest.fixture(scope="module", autouse=True)
def quiet_no_fix_warnings():
    logging.disable(logging.WARNING)
    yield
    logging.disable(logging.NOTSET)


def drift_at(run, log, t_rel):
    k = int(np.searchsorted(run.t, log.t_start + t_rel, side="right")) - 1
    xy, yaw = log.reference.interpolate(run.t[k : k + 1])
    return float(np.linalg.norm(run.x[k, :2] - xy[0])), float(np.degrees(abs(wrap_angle(run.x[k, 2] - yaw[0]))))


@pytest.fixture(scope="module")
def total_outage_drifts():
    scenario = builtin_scenario("e3_total_outage")
    out = {}
    for seed in (0, 1, 2):
        log = open_log(f"sim:{seed}")
        inputs = scenario.apply(log)
        ticks = tick_schedule(inputs, CONFIG.estimator.rate_hz)
        for calibration in (True, False):
            run = run_estimator(Ekf(CONFIG.with_calibration(calibration)), inputs, ticks)
            out[seed, calibration] = drift_at(run, log, OUTAGE_S[1])
    return out


def test_total_outage_drift_reduction_at_least_90_percent(total_outage_drifts):
    # measured: with 0.31/0.18/0.23 m, without 4.58/5.21/4.74 m (paper: 0.35 m against 5.3 m)
    ratios = [total_outage_drifts[s, True][0] / total_outage_drifts[s, False][0] for s in (0, 1, 2)]
    assert np.median(ratios) <= 0.10, ratios
    without = [total_outage_drifts[s, False][0] for s in (0, 1, 2)]
    assert np.median(without) > 2.0, "the ablation must drift for the comparison to mean anything"


def test_total_outage_final_yaw_error_under_2_degrees(total_outage_drifts):
    # measured: 0.60/0.31/0.29 deg with calibration, 12-13 deg without (paper: <2 deg against 7 deg)
    yaw = [total_outage_drifts[s, True][1] for s in (0, 1, 2)]
    assert np.median(yaw) < 2.0, yaw


@pytest.fixture(scope="module")
def full_runs():
    runs = []
    for seed in range(10):
        log = open_log(f"sim:{seed}")
        runs.append((log, run_estimator(Ekf(CONFIG), log, rate_hz=CONFIG.estimator.rate_hz)))
    return runs


def test_gnss_only_median_yaw_error_at_most_1_degree():
    # measured: 0.075 deg median over ticks for seeds 0-2 (paper: 1 deg median)
    config = CONFIG.with_sources(["encoders", "gyro", "gnss"])
    scenario = builtin_scenario("e1_gnss_only")
    medians = []
    for seed in (0, 1, 2):
        log = open_log(f"sim:{seed}")
        run = run_estimator(Ekf(config), scenario.apply(log), rate_hz=config.estimator.rate_hz)
        _, yaw = log.reference.interpolate(run.t)
        keep = (run.t - log.t_start > 5.0) & np.isfinite(yaw)
        medians.append(np.median(np.degrees(np.abs(wrap_angle(run.x[keep, 2] - yaw[keep])))))
    assert np.median(medians) <= 1.0, medians


def test_calibration_converges_to_true_values(full_runs):
    # measured at t = 220 s over 10 seeds: |radius error| <= 3.1e-5 m, |bias error| <= 1.3e-4 rad/s
    radius_errors, bias_errors = [], []
    for log, run in full_runs:
        k = int(np.searchsorted(run.t, log.t_start + OUTAGE_S[0]))
        error = run.x[k, CALIBRATION] - log.calibration_truth.at(run.t[k])[0]
        radius_errors.append(np.max(np.abs(error[:2])))
        bias_errors.append(abs(error[2]))
    # tolerances: 1e-4 m is 0.08 % of the radius (the true errors are +0.75 % and -0.5 %)
    assert np.median(radius_errors) < 5e-5 and np.max(radius_errors) < 1e-4, radius_errors
    assert np.median(bias_errors) < 1.5e-4 and np.max(bias_errors) < 3e-4, bias_errors


def test_pose_nees_consistent_over_10_seeds(full_runs):
    # measured: 86.4 % of ticks inside the band, mean averaged NEES 3.22 (3 dof); seeds 10-19: 86.6 %, 3.20
    nees = [pose_nees(run, log.reference, t_min=log.t_start + 5.0).nees for log, run in full_runs]
    ticks = min(len(n) for n in nees)
    result = averaged_nees([n[:ticks] for n in nees])
    assert result.n_runs == 10
    assert result.fraction_in_band >= 0.80, result.fraction_in_band
    assert 2.0 < float(np.mean(result.average)) < 4.5
