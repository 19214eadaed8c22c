"""The EKF's mechanics on hand-made ticks: masking, ablation, stacking, Joseph form, gating, streaming."""

import math

import numpy as np
import pytest

from compare.config import load_robot_config
from fusion import CALIBRATION, POSE, EstimatorError, Measurement, S
from fusion.config import SourceConfig
from fusion.ekf import Ekf
from fusion.measurements import GnssModel

CONFIG = load_robot_config()
TS = 1.0 / 60


def enc(t, wr=4.0, wl=4.2):
    return Measurement(t, "encoders", np.array([wr, wl]))


def gyro(t, r=0.05):
    return Measurement(t, "gyro", np.array([r]))


def pose(t, x=0.0, y=0.0, psi=0.0):
    return Measurement(t, "map_pose", np.array([x, y, psi]))


def gnss(t, x=0.0, y=0.0, source="gnss"):
    return Measurement(t, source, np.array([x, y]))


def initialized_filter(config=CONFIG):
    ekf = Ekf(config)
    ekf.step(0.0, [pose(0.0, 1.0, 2.0, 0.3), enc(0.0)])
    assert ekf.initialized
    # a few ticks with absolute sources so that the state is correlated
    for k in range(1, 30):
        t = k * TS
        ekf.step(t, [enc(t), gyro(t), pose(t, 1.0 + 0.5 * t, 2.0, 0.3)])
    return ekf


def predicted(ekf, Ts):
    F = ekf.model.F(ekf.x, Ts)
    return ekf.model.f(ekf.x, Ts), F @ ekf.P @ F.T + ekf.model.Q(Ts)


def test_relative_tick_corrects_only_wheel_speeds():
    ekf = initialized_filter()
    t = ekf.t + TS
    x_pred, P_pred = predicted(ekf, TS)
    est = ekf.step(t, [enc(t, 5.0, 3.0), gyro(t, 0.4)])
    keep = [S.X, S.Y, S.PSI, S.RR, S.RL, S.B]
    np.testing.assert_allclose(est.x[keep], x_pred[keep], rtol=0, atol=1e-12)
    assert not np.allclose(est.x[[S.WR, S.WL]], x_pred[[S.WR, S.WL]])
    # the uncorrected block keeps its predicted covariance (it grows under Q)
    np.testing.assert_allclose(est.P[np.ix_(keep, keep)], P_pred[np.ix_(keep, keep)], rtol=1e-12, atol=1e-15)


def test_calibration_covariance_grows_without_absolute_sources():
    ekf = initialized_filter()
    before = np.diag(ekf.P)[CALIBRATION].copy()
    for _k in range(1, 200):
        t = ekf.t + TS
        ekf.step(t, [enc(t), gyro(t)])
    assert np.all(np.diag(ekf.P)[CALIBRATION] > before)


def test_absolute_tick_corrects_calibration():
    ekf = initialized_filter()
    t = ekf.t + TS
    x_pred, _ = predicted(ekf, TS)
    est = ekf.step(t, [enc(t), gyro(t), pose(t, 3.0, 2.5, 0.4)])
    assert np.all(np.abs(est.x[CALIBRATION] - x_pred[CALIBRATION]) > 0)


def test_calibration_off_holds_nominal_values():
    config = CONFIG.with_calibration(False)
    ekf = initialized_filter(config)
    for _k in range(100):
        t = ekf.t + TS
        est = ekf.step(t, [enc(t), gyro(t, 0.3), pose(t, 2.0 + t, 1.0, 0.2 + t)])
    np.testing.assert_array_equal(est.x[CALIBRATION], config.geometry.nominal_calibration())
    np.linalg.cholesky(est.P)


def test_innovations_per_source_and_variable_size():
    ekf = initialized_filter()
    t = ekf.t + TS
    ekf.step(t, [enc(t), enc(t + 1e-3), gyro(t), pose(t, 2.0, 2.0, 0.3)])
    by_source = {i.source: i for i in ekf.last_innovations}
    assert set(by_source) == {"encoders", "gyro", "map_pose"}
    assert by_source["encoders"].nu.shape == (4,)  # two encoder samples stacked
    assert by_source["map_pose"].S.shape == (3, 3)
    for inn in by_source.values():
        assert inn.nis == pytest.approx(float(inn.nu @ np.linalg.solve(inn.S, inn.nu)))
    t += TS
    ekf.step(t, [])
    assert ekf.last_innovations == []


def test_joseph_update_keeps_covariance_symmetric_positive_definite():
    ekf = initialized_filter()
    rng = np.random.default_rng(0)
    for k in range(600):
        t = ekf.t + TS
        ms = [enc(t, *rng.normal(4, 1, 2)), gyro(t, rng.normal(0, 0.3))]
        if k % 3 == 0:
            ms.append(pose(t, *rng.normal(0, 5, 2), rng.uniform(-math.pi, math.pi)))
        est = ekf.step(t, ms)
        np.testing.assert_array_equal(est.P, est.P.T)
        np.linalg.cholesky(est.P)


def test_streaming_api_matches_batch_steps():
    batch, stream = Ekf(CONFIG), Ekf(CONFIG)
    rng = np.random.default_rng(1)
    for k in range(120):
        t = k * TS
        ms = [enc(t - 0.004, *rng.normal(4, 0.1, 2)), gyro(t - 0.002, rng.normal(0, 0.1))]
        if k % 3 == 0:
            ms.append(pose(t - 0.001, 0.01 * k, 0.0, 0.0))
        for m in reversed(ms):  # arrival order differs from stamp order
            stream.push(m)
        a = batch.step(t, sorted(ms, key=lambda m: m.t))
        b = stream.tick(t)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12)


def test_two_gnss_receivers_without_code_changes():
    sources = dict(CONFIG.sources)
    sources.pop("map_pose")
    sources["gnss2"] = SourceConfig("gnss2", GnssModel(lever_arm_d_m=0.1, lever_arm_alpha_rad=math.pi, sigma_m=0.05))
    from dataclasses import replace

    config = replace(CONFIG, sources=sources)
    ekf = Ekf(config)
    seen = set()
    for k in range(400):
        t = k * TS
        x = 0.5 * t
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms += [gnss(t, x + 0.3, 0.0), gnss(t, x - 0.1, 0.0, source="gnss2")]
        est = ekf.step(t, ms)
        seen |= {i.source for i in ekf.last_innovations}
    assert seen == {"encoders", "gyro", "gnss", "gnss2"}
    assert abs(est.x[S.Y]) < 0.05 and abs(est.x[S.PSI]) < 0.05


def test_gating_rejects_outlier_but_not_inliers():
    sources = dict(CONFIG.sources)
    sources["map_pose"] = SourceConfig("map_pose", sources["map_pose"].model, gate_probability=0.997)
    from dataclasses import replace

    ekf = initialized_filter(replace(CONFIG, sources=sources))
    t = ekf.t + TS
    x_before = ekf.x.copy()
    ekf.step(t, [pose(t, 50.0, -40.0, 2.0)])
    gated = [i for i in ekf.last_innovations if i.gated]
    assert len(gated) == 1 and gated[0].source == "map_pose"
    assert abs(ekf.x[S.X] - x_before[S.X]) < 0.1
    assert ekf.dropped["gated:map_pose"] == 1


def test_pure_odometry_initializes_at_origin():
    ekf = Ekf(CONFIG.with_sources(["encoders", "gyro"]))
    est = ekf.step(0.0, [enc(0.0)])
    assert ekf.initialized
    np.testing.assert_array_equal(est.x[POSE], [0.0, 0.0, 0.0])


def test_gnss_only_heading_initialization():
    ekf = Ekf(CONFIG.with_sources(["encoders", "gyro", "gnss"]))
    heading = 0.7
    for k in range(200):
        t = k * TS
        d = 0.5 * t
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms.append(gnss(t, (d + 0.3) * math.cos(heading), (d + 0.3) * math.sin(heading)))
        est = ekf.step(t, ms)
    assert ekf.initialized
    assert est.x[S.PSI] == pytest.approx(heading, abs=0.02)


def test_errors_unknown_source_and_time_backwards():
    ekf = Ekf(CONFIG)
    with pytest.raises(EstimatorError, match="unknown source 'lidar'"):
        ekf.step(0.0, [Measurement(0.0, "lidar", np.zeros(2))])
    ekf.step(1.0, [])
    with pytest.raises(EstimatorError, match="backwards"):
        ekf.step(0.5, [])
    with pytest.raises(EstimatorError, match="shape"):
        ekf.step(2.0, [Measurement(2.0, "gyro", np.zeros(2))])


def test_non_finite_measurements_are_dropped_and_counted():
    ekf = initialized_filter()
    t = ekf.t + TS
    est = ekf.step(t, [Measurement(t, "gyro", np.array([np.nan]))])
    assert ekf.dropped == {"non-finite": 1}
    assert np.all(np.isfinite(est.x))


def test_gnss_initializes_when_configured_pose_source_never_arrives():
    ekf = Ekf(CONFIG)  # map_pose configured, but the localizer is lost from the start
    for k in range(200):
        t = k * TS
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms.append(gnss(t, 0.5 * t + 0.3, 0.0))
        est = ekf.step(t, ms)
    assert ekf.initialized
    assert abs(est.x[S.PSI]) < 0.02 and abs(est.x[S.Y]) < 0.05
