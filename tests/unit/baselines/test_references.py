"""The reference estimators: dead reckoning and the robot_localization-style generic EKF."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.dead_reckoning import DeadReckoning
from baselines.generic_ekf import GENERIC_DIM, GenericEkf, cv_transition
from compare.estimators import make_estimator
from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import load_robot_config
from fusion import STATE_DIM, S
from fusion.angles import wrap_angle
from fusion.types import Estimate
from tests.synthetic import TRUE_BIAS, synthetic_log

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


def test_calibration_stays_nominal(run):
    _, result = run
    assert result.x.shape[1] == STATE_DIM and result.P.shape[1:] == (STATE_DIM, STATE_DIM)
    np.testing.assert_array_equal(result.x[:, 5:], np.tile(CONFIG.geometry.nominal_calibration(), (len(result.t), 1)))


# -- each tick is the formula (independent of the estimators' code) ----------------------------------------

# the true heading starts at 2.6 rad and crosses +-pi at t = 3.8 s
ORACLE_LOG = synthetic_log(CONFIG, duration_s=6.0, seed=6, initial_pose=(2.0, -1.0, 2.6))


def _ticks():
    return [(tk.t, list(tk.measurements)) for tk in tick_schedule(ORACLE_LOG, 60.0)]


def test_dead_reckoning_is_the_shared_model_with_gyro_heading():
    """x_k = f(x_{k-1}, Ts) with psi advanced by (last gyro - nominal bias) Ts, then this tick's wheel speeds;
    P_k = F P F' + Q(Ts) on the shared model."""
    ticks = _ticks()
    dr = DeadReckoning(CONFIG)
    xs, Ps = [], []
    for t, ms in ticks:
        est = dr.step(t, ms)
        xs.append(est.x)
        Ps.append(est.P)
    k0 = next(k for k, (_, ms) in enumerate(ticks) if any(m.source == "map_pose" for m in ms))
    np.testing.assert_array_equal(xs[k0][:3], [m for m in ticks[k0][1] if m.source == "map_pose"][0].value)
    b = CONFIG.geometry.gyro_bias_rad_s
    gyro = None
    for k in range(k0 + 1, len(ticks)):
        gyro = next((m.value[0] for m in reversed(ticks[k - 1][1]) if m.source == "gyro"), gyro)
        Ts = ticks[k][0] - ticks[k - 1][0]
        x_prev = xs[k - 1]
        expected = CONFIG.model.f(x_prev, Ts)
        expected[S.PSI] = wrap_angle(x_prev[S.PSI] + (gyro - b) * Ts)
        enc = [m for m in ticks[k][1] if m.source == "encoders"]
        if enc:
            expected[[S.WR, S.WL]] = enc[-1].value
        np.testing.assert_allclose(xs[k], expected, rtol=0, atol=1e-9, err_msg=f"tick {k}")
        F = CONFIG.model.F(x_prev, Ts)
        np.testing.assert_allclose(Ps[k], F @ Ps[k - 1] @ F.T + CONFIG.model.Q(Ts), rtol=1e-12, atol=1e-15)
    assert np.any(np.abs(np.diff(np.array(xs)[k0:, S.PSI])) > math.pi)  # crossed +-pi, wrapped


def _generic_oracle_step(ekf, s, P, dt, measurements):
    """One step of the generic EKF from its state s (6,), P (6, 6): constant-velocity prediction, then each
    measurement on its axes in turn (Joseph form), as robot_localization does."""
    g = CONFIG.geometry
    if dt > 0:
        c, sn = math.cos(s[2]), math.sin(s[2])
        A = np.eye(6)
        A[0, 2], A[1, 2] = (-s[3] * sn - s[4] * c) * dt, (s[3] * c - s[4] * sn) * dt
        A[0, 3], A[0, 4], A[1, 3], A[1, 4], A[2, 5] = c * dt, -sn * dt, sn * dt, c * dt, dt
        s = s + np.array([(s[3] * c - s[4] * sn) * dt, (s[3] * sn + s[4] * c) * dt, s[5] * dt, 0, 0, 0])
        P = A @ P @ A.T + np.diag(np.array([0.05, 0.05, 0.06, 0.025, 0.025, 0.02]) * dt)
    B = np.array([[g.wheel_radius_right_m / 2, g.wheel_radius_left_m / 2],
                  [g.wheel_radius_right_m / g.track_width_m, -g.wheel_radius_left_m / g.track_width_m]])
    for m in measurements:
        model = CONFIG.sources[m.source].model
        R = model.R if m.covariance is None else m.covariance
        if model.kind == "encoders":
            z, axes, R = B @ m.value, [3, 5], B @ R @ B.T
        elif model.kind == "gyro":
            z, axes = m.value, [5]
        elif model.kind == "gnss":
            a = s[2] + model.lever_arm_alpha_rad
            z, axes = m.value - model.lever_arm_d_m * np.array([math.cos(a), math.sin(a)]), [0, 1]
        else:
            z, axes = m.value, [0, 1, 2]
        H = np.eye(6)[axes]
        nu = z - H @ s
        if model.kind == "pose":
            nu[2] = wrap_angle(nu[2])
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        s = s + K @ nu
        s[2] = wrap_angle(s[2])
        A = np.eye(6) - K @ H
        P = A @ P @ A.T + K @ R @ K.T
    return s, P


def test_generic_ekf_is_a_constant_velocity_ekf():
    ticks = _ticks()
    ekf = GenericEkf(CONFIG)
    k0 = next(k for k, (_, ms) in enumerate(ticks) if any(m.source == "map_pose" for m in ms))
    headings = []
    for k, (t, ms) in enumerate(ticks):
        s_prev, P_prev = ekf.s.copy(), ekf.P.copy()
        est = ekf.step(t, ms)
        headings.append(est.x[S.PSI])
        if k <= k0:
            continue
        s_e, P_e = _generic_oracle_step(ekf, s_prev, P_prev, t - ticks[k - 1][0], ms)
        np.testing.assert_allclose(ekf.s, s_e, rtol=0, atol=1e-9, err_msg=f"tick {k}")
        np.testing.assert_allclose(ekf.P, P_e, rtol=0, atol=1e-12, err_msg=f"tick {k}")
        assert est.x[S.PSI] == pytest.approx(float(wrap_angle(s_e[2])), abs=1e-12)
        np.testing.assert_allclose(est.P[:3, :3], P_e[:3, :3], rtol=0, atol=1e-12)
    assert np.any(np.abs(np.diff(headings[k0:])) > math.pi)  # it crossed +-pi (yaw residuals must wrap)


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
