"""The real logs end to end: robot_localization's Husky bag and UTIAS MRCLAM D6 robot 1.

Figures asserted here were measured with the committed configs (configs/robots/husky.yaml,
configs/sources/husky.yaml, configs/robots/mrclam.yaml, configs/scenarios/husky_gnss_outage_130s.yaml,
configs/scenarios/mrclam_pose_outage_130s.yaml); margins are given per test. Skipped when
../shared/data (or $LOCBENCH_DATA) is absent.
"""

from __future__ import annotations

import numpy as np
import pytest
from data_paths import require

from compare.bags import read_log
from compare.config import builtin_config, load_robot_config
from compare.estimators import make_estimator
from compare.metrics import score_run
from compare.runner import run_estimator
from compare.scenarios import builtin_scenario
from compare.textlog import read_mrclam

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def husky_config():
    return load_robot_config(builtin_config("robots", "husky.yaml"))


@pytest.fixture(scope="module")
def husky(husky_config):
    path = require("husky_test1.bag")
    return read_log(path, builtin_config("sources", "husky.yaml"), husky_config)


@pytest.fixture(scope="module")
def husky_protocol(husky):
    """(input log, outage windows, all fixes, fixes inside the window)."""
    scenario = builtin_scenario("husky_gnss_outage_130s")
    inp = scenario.apply(husky)
    windows = scenario.outage_windows(husky)
    gnss = husky.source("gnss")
    (t0, t1), = windows
    return inp, windows, gnss, gnss.select((gnss.t >= t0) & (gnss.t <= t1))


def _protocol(name, config, protocol, **options):
    inp, windows, gnss, in_window = protocol
    run = run_estimator(make_estimator(name, config, **options), inp, rate_hz=config.estimator.rate_hz)
    window = score_run(run, inp, in_window, windows, config)
    drift = score_run(run, inp, gnss, windows, config)["outage"][0]
    return run, window, drift


# --------------------------------------------------------------------------- husky: reading


def test_husky_reads_all_sources(husky):
    assert {n: len(s) for n, s in husky.sources.items()} == {"encoders": 3952, "gyro": 11865, "gnss": 989}
    assert husky.duration_s == pytest.approx(395.3, abs=0.1)
    assert "dropped" not in husky.metadata  # clean bag: nothing dropped, every fix is an SBAS fix
    gnss = husky.source("gnss")
    np.testing.assert_allclose(gnss.z[0], [0.0, 0.0], atol=1e-9)  # datum = first fix
    assert gnss.cov is not None and np.all(gnss.cov[:, 0, 0] >= 0.64)  # reported covariance is used
    assert np.all(husky.source("gyro").cov[:, 0, 0] == pytest.approx(4e-4))


def test_husky_imu_mounting_gives_the_yaw_rate(husky, husky_config):
    """With the mounting rotation the IMU yaw rate agrees in sign and scale with the odometry twist."""
    enc, gyro = husky.source("encoders"), husky.source("gyro")
    g = husky_config.geometry
    wz_odom = (enc.z[:, 0] * g.wheel_radius_right_m - enc.z[:, 1] * g.wheel_radius_left_m) / 1.0406
    wz_imu = np.interp(enc.t, gyro.t, gyro.z[:, 0])
    assert np.corrcoef(wz_odom, wz_imu)[0, 1] > 0.8  # measured 0.855 (the README's roll -pi/2 gives -0.855)


def test_husky_effective_track_fit(husky, husky_config):
    """k = IMU / odometry yaw rate from 10 s heading increments (see configs/robots/husky.yaml)."""
    enc, gyro = husky.source("encoders"), husky.source("gyro")
    g = husky_config.geometry
    wz_odom = (enc.z[:, 0] * g.wheel_radius_right_m - enc.z[:, 1] * g.wheel_radius_left_m) / 1.0406

    def heading(t, w):
        return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])

    edges = np.arange(enc.t[0], enc.t[-1], 10.0)
    d_odom = np.diff(np.interp(edges, enc.t, heading(enc.t, wz_odom)))
    d_imu = np.diff(np.interp(edges, gyro.t, heading(gyro.t, gyro.z[:, 0])))
    turning = np.abs(d_odom) > 0.3
    k, _bias = np.linalg.lstsq(np.column_stack([d_odom[turning], np.full(turning.sum(), 10.0)]), d_imu[turning],
                               rcond=None)[0]
    assert k == pytest.approx(1.057, abs=0.01)
    total = heading(gyro.t, gyro.z[:, 0])[-1] / heading(enc.t, wz_odom)[-1]
    assert total == pytest.approx(1.040, abs=0.01)
    assert 1.0406 / k <= g.track_width_m <= 1.0406 / total + 1e-3  # configured 1.00 m lies between the fits


# --------------------------------------------------------------------------- husky: the paper's protocol


# Measured (EKF, 30 Hz): window RMSE / max vs withheld fixes, drift at t = 350 s.
HUSKY_EKF = {True: (9.80, 16.92, 16.44), False: (5.14, 8.92, 7.77)}


@pytest.mark.parametrize("calibration", [True, False])
def test_husky_ekf_withheld_gnss(husky_config, husky_protocol, calibration):
    config = husky_config.with_calibration(calibration)
    run, window, drift = _protocol("ekf", config, husky_protocol)
    assert np.all(np.isfinite(run.x))
    rmse, worst, end = HUSKY_EKF[calibration]
    assert window["position"]["count"] == 325  # fixes inside [220, 350] s
    assert window["position_rmse_m"] == pytest.approx(rmse, rel=0.1)
    assert window["position"]["max"] == pytest.approx(worst, rel=0.1)
    assert drift["drift_m"] == pytest.approx(end, rel=0.1)
    assert drift["distance_m"] == pytest.approx(115.6, abs=1.0)


def test_husky_calibration_does_not_help_here(husky_config, husky_protocol):
    """Honest result: on this log online radius/bias calibration roughly doubles the outage error."""
    with_cal = _protocol("ekf", husky_config.with_calibration(True), husky_protocol)[1]["position_rmse_m"]
    without = _protocol("ekf", husky_config.with_calibration(False), husky_protocol)[1]["position_rmse_m"]
    assert with_cal > 1.5 * without


def test_husky_smoother_withheld_gnss(husky_config, husky_protocol):
    config = husky_config.with_calibration(False)
    run, window, drift = _protocol("smoother", config, husky_protocol)
    assert window["position_rmse_m"] == pytest.approx(4.86, rel=0.1)
    assert drift["drift_m"] == pytest.approx(7.32, rel=0.15)


@pytest.mark.parametrize("name, rmse", [("dead-reckoning", 21.47), ("generic-ekf", 5.07)])
def test_husky_references_withheld_gnss(husky_config, husky_protocol, name, rmse):
    _run, window, _drift = _protocol(name, husky_config, husky_protocol)
    assert window["position_rmse_m"] == pytest.approx(rmse, rel=0.1)


def test_husky_pure_odometry(husky, husky_config):
    """Encoders + gyro, no GNSS, from the odometry-frame origin.

    robot_localization's own test expects (-40.05, -77.00) m (86.8 m from the start) in its odom
    frame; its heading comes from the IMU's magnetometer orientation, which we do not use, so only
    the distance from the start is comparable -- and it is not close: we end 11.4 m from the start,
    the GNSS fixes 13.5 m (13.38, -1.35). That reference is not a sensible target for us; we assert our
    own figure and that it is within 3 m of the GNSS displacement.
    """
    odometry = husky.with_sources({n: s for n, s in husky.sources.items() if n != "gnss"})
    config = husky_config.with_sources(["encoders", "gyro"])
    run = run_estimator(make_estimator("ekf", config), odometry, rate_hz=config.estimator.rate_hz)
    end = float(np.hypot(*run.x[-1, :2]))
    assert end == pytest.approx(11.43, abs=0.5)
    gnss = husky.source("gnss")
    assert abs(end - float(np.hypot(*gnss.z[-1]))) < 3.0


# --------------------------------------------------------------------------- MRCLAM


@pytest.fixture(scope="module")
def mrclam_config():
    return load_robot_config(builtin_config("robots", "mrclam.yaml"))


@pytest.fixture(scope="module")
def mrclam(mrclam_config):
    require("mrclam", "D6_R1")
    from data_paths import data_dir

    return read_mrclam(data_dir() / "mrclam" / "D6_R1", mrclam_config, seed=0)


def test_mrclam_reads(mrclam):
    assert {n: len(s) for n, s in mrclam.sources.items()} == {"encoders": 49236, "map_pose": 3799}
    assert mrclam.duration_s == pytest.approx(759.8, abs=0.2)  # cropped to the ground truth's span
    assert len(mrclam.reference) == 48561  # of 49241, cropped to the odometry start
    pose = mrclam.source("map_pose")
    rate = (len(pose) - 1) / (pose.t[-1] - pose.t[0])
    assert rate == pytest.approx(5.0, rel=0.02)
    xy, _ = mrclam.reference.interpolate(pose.t)
    assert np.std(pose.z[:, :2] - xy) == pytest.approx(0.05, rel=0.1)  # the added noise


def test_mrclam_noise_is_seeded(mrclam, mrclam_config):
    from data_paths import data_dir

    again = read_mrclam(data_dir() / "mrclam" / "D6_R1", mrclam_config, seed=0)
    np.testing.assert_array_equal(again.source("map_pose").z, mrclam.source("map_pose").z)
    other = read_mrclam(data_dir() / "mrclam" / "D6_R1", mrclam_config, seed=1)
    assert not np.array_equal(other.source("map_pose").z, mrclam.source("map_pose").z)


# Measured (EKF, 60 Hz, encoders + map_pose): RMSE vs ground truth, drift at the end of the outage.
MRCLAM_EKF = {True: (0.142, 0.239, 11.4), False: (0.203, 0.950, 54.0)}


@pytest.mark.parametrize("calibration", [True, False])
def test_mrclam_ekf_pose_outage(mrclam, mrclam_config, calibration):
    scenario = builtin_scenario("mrclam_pose_outage_130s")
    inp = scenario.apply(mrclam)
    config = mrclam_config.with_calibration(calibration)
    run = run_estimator(make_estimator("ekf", config), inp, rate_hz=config.estimator.rate_hz)
    score = score_run(run, inp, mrclam.reference, scenario.outage_windows(mrclam), config)
    rmse, drift, yaw = MRCLAM_EKF[calibration]
    outage = score["outage"][0]
    assert score["position_rmse_m"] == pytest.approx(rmse, rel=0.15)
    assert outage["drift_m"] == pytest.approx(drift, rel=0.15)
    assert outage["yaw_drift_deg"] == pytest.approx(yaw, rel=0.15)
    if calibration:  # the radii absorb the command-vs-real speed error: smaller than nominal 0.036 m
        assert 0.033 < run.x[-1, 5] < 0.0355 and 0.033 < run.x[-1, 6] < 0.0355
