"""The reference estimators: dead reckoning and the robot_localization-style generic EKF."""

from __future__ import annotations

import math

import numpy as np
import pytest
from synthetic import TRUE_BIAS, synthetic_log

from baselines.dead_reckoning import DeadReckoning
from baselines.generic_ekf import GENERIC_DIM, GenericEkf, cv_transition
from compare.config import load_robot_config
from compare.estimators import make_estimator
from compare.runner import run_estimator
from fusion import STATE_DIM, S
from fusion.angles import wrap_angle
from fusion.types import Estimate

CONFIG = load_robot_config()


@pytest.fixture(scope="module")
def log():
    return synthetic_log(CONFIG, duration_s=20.0, seed=5)


@pytest.fixture(scope="module", params=["dead-reckoning", "generic-ekf"])
def run(request, log):
    return request.param, run_estimator(make_estimator(request.param, CONFIG), log, rate_hz=60.0)


def test_names():
    assert DeadReckoning(CONFIG).name == "dead-reckoning"
    assert GenericEkf(CONFIG).name == "generic-ekf"


def test_estimates_are_8_states_with_spd_covariance(run):
    _, result = run
    assert result.x.shape[1] == STATE_DIM and result.P.shape[1:] == (STATE_DIM, STATE_DIM)
    np.testing.assert_allclose(result.P, np.transpose(result.P, (0, 2, 1)), atol=0.0)
    assert np.all(np.linalg.eigvalsh(result.P)[:, 0] > 0)
    assert np.all(np.abs(result.x[:, S.PSI]) <= math.pi)


def test_calibration_stays_nominal(run):
    _, result = run
    np.testing.assert_array_equal(result.x[:, 5:], np.tile(CONFIG.geometry.nominal_calibration(), (len(result.t), 1)))


def test_deterministic(run, log):
    name, result = run
    again = run_estimator(make_estimator(name, CONFIG), log, rate_hz=60.0)
    np.testing.assert_array_equal(again.x, result.x)


def test_dead_reckoning_heading_drifts_with_the_uncorrected_bias(log):
    result = run_estimator(DeadReckoning(CONFIG), log, rate_hz=60.0)
    t_init = log.source("map_pose").t[0]
    i0 = int(np.argmax(result.t >= t_init))
    assert np.all(result.x[:i0, :3] == 0.0)
    _, yaw = log.reference.interpolate(result.t)
    err0 = wrap_angle(result.x[i0, S.PSI] - yaw[i0])
    err_end = wrap_angle(result.x[-2, S.PSI] - yaw[-2])
    elapsed = result.t[-2] - result.t[i0]
    # heading from the gyro minus the nominal (zero) bias: drifts at the true bias
    assert float(err_end - err0) == pytest.approx(TRUE_BIAS * elapsed, rel=0.15)
    # covariance grows
    assert np.trace(result.P[-1][:2, :2]) > np.trace(result.P[i0][:2, :2])


def test_generic_ekf_tracks_with_absolute_sources(log):
    result = run_estimator(GenericEkf(CONFIG), log, rate_hz=60.0)
    xy, _ = log.reference.interpolate(result.t)
    err = np.linalg.norm(result.x[:, :2] - xy, axis=1)
    ok = (result.t > log.t_start + 5.0) & np.isfinite(err)
    assert np.sqrt(np.mean(err[ok] ** 2)) < 0.1


def test_generic_ekf_wheel_speeds_map_back_to_its_velocity():
    ekf = GenericEkf(CONFIG)
    ekf.initialized = True
    ekf.s = np.array([1.0, 2.0, 0.3, 0.7, 0.0, 0.2])
    est = ekf._estimate(0.0)
    assert isinstance(est, Estimate)
    v, r = CONFIG.model.body_velocity(est.x)
    assert v == pytest.approx(0.7) and r == pytest.approx(0.2)
    assert np.all(np.linalg.eigvalsh(est.P) > 0)


def test_cv_transition_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = rng.normal(size=GENERIC_DIM)
        dt = 0.05
        _, A = cv_transition(s, dt)
        eps = 1e-6
        num = np.column_stack([
            (cv_transition(s + eps * e, dt)[0] - cv_transition(s - eps * e, dt)[0]) / (2 * eps)
            for e in np.eye(GENERIC_DIM)
        ])
        np.testing.assert_allclose(A, num, atol=1e-8)


def test_dead_reckoning_prediction_uses_the_shared_F():
    dr = DeadReckoning(CONFIG)
    dr.initialized = True
    dr.x = np.array([1.0, 2.0, 0.3, 4.0, 3.5, 0.125, 0.125, 0.0])
    P0 = dr.P.copy()
    dr._predict(1 / 60)
    F = CONFIG.model.F(np.array([1.0, 2.0, 0.3, 4.0, 3.5, 0.125, 0.125, 0.0]), 1 / 60)
    np.testing.assert_allclose(dr.P, F @ P0 @ F.T + CONFIG.model.Q(1 / 60), atol=1e-15)
