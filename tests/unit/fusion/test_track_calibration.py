"""Calibrating the effective track on a world whose track is not the nominal one.

The synthetic robot (``tests/synthetic.py``) drives with a TRUE track 1.06x
the configured one (radii and gyro bias off nominal too); wheel speeds, gyro
and GNSS are generated from that truth. The estimators run on the nominal
config. With ``calibrate: [radii, bias, track]`` both the EKF and the
smoother must find the true track, and -- on a robot whose heading comes from
its wheels (no gyro, like MRCLAM's) -- hold the heading through a GNSS
outage far better than with ``[radii, bias]``, which can only trade the
track error against the distance scale.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from fusion import S
from fusion.ekf import Ekf
from tests.synthetic import TRUE_BIAS, synthetic_log

pytest.importorskip("gtsam")
from baselines.smoother import FixedLagSmoother  # noqa: E402

CONFIG = load_robot_config()
TRACK_FACTOR = 1.06
TRUE_TRACK = TRACK_FACTOR * CONFIG.geometry.track_width_m
DURATION_S = 100.0
OUTAGE_S = (60.0, 100.0)  # GNSS withheld from 60 s to the end of the log
WITH_TRACK = ("radii", "bias", "track")
WITHOUT_TRACK = ("radii", "bias")


def world(sources, seed=0):
    """(estimator config on the given sources, log of the world with the true track, ticks, tick times)."""
    config = CONFIG.with_sources(sources)
    truth = replace(config, geometry=replace(config.geometry, track_width_m=TRUE_TRACK))
    log = synthetic_log(truth, duration_s=DURATION_S, seed=seed, outage=OUTAGE_S)
    ticks = tick_schedule(log, config.estimator.rate_hz)
    return config, log, ticks, np.array([tk.t for tk in ticks])


def run(name, config, ticks):
    """x (K, n), P (K, n, n) of the EKF (offline path) or the smoother (a state every 6th tick)."""
    if name == "ekf":
        out = Ekf(config).run_ticks(ticks)
        return out.x, out.P
    est = FixedLagSmoother(config, every_n_ticks=6)
    estimates = [est.step(tk.t, tk.measurements) for tk in ticks]
    return np.array([e.x for e in estimates]), np.array([e.P for e in estimates])


def drift_m(log, t, x) -> float:
    """Position error at the end of the outage (the last tick the reference covers) [m]."""
    k = int(np.searchsorted(t, log.reference.t[-1], side="right")) - 1
    assert t[k] > OUTAGE_S[1] - 0.1
    xy, _ = log.reference.interpolate(t[k : k + 1])
    return float(np.linalg.norm(x[k, :2] - xy[0]))


@pytest.fixture(scope="module")
def wheel_heading_world():
    return world(["encoders", "gnss"])


@pytest.fixture(scope="module")
def gyro_world():
    return world(["encoders", "gyro", "gnss"])


@pytest.mark.parametrize("name", ["ekf", "smoother"])
def test_track_calibration_removes_the_outage_drift_of_a_wrong_track(wheel_heading_world, name):
    """Encoders and GNSS only: the heading comes from (wR RR - wL RL) / T, so a 6 % track error is a 6 %
    yaw-rate error. Measured (seeds 0, 1, 2), drift after the 40 s outage: EKF 2.86 / 3.16 / 2.98 m with
    [radii, bias], 0.21 / 0.05 / 0.06 m with the track; smoother 2.95 / 3.17 / 3.03 m against
    0.26 / 0.08 / 0.13 m. T at the outage: 0.5292 / 0.5297 / 0.5290 m (truth 0.53, sigma 1.2 mm)."""
    config, log, ticks, t = wheel_heading_world
    k_outage = int(np.searchsorted(t, OUTAGE_S[0])) - 1
    x_with, P_with = run(name, config.with_calibration(WITH_TRACK), ticks)
    x_without, _ = run(name, config.with_calibration(WITHOUT_TRACK), ticks)
    assert x_with.shape[1] == 9 and x_without.shape[1] == 8
    T, sigma_T = x_with[k_outage, S.T], np.sqrt(P_with[k_outage, S.T, S.T])
    assert abs(T - TRUE_TRACK) < 0.005 and abs(T - TRUE_TRACK) < 4 * sigma_T
    assert sigma_T < 0.005  # the 10 % prior (50 mm) has shrunk tenfold
    drift_with, drift_without = drift_m(log, t, x_with), drift_m(log, t, x_without)
    assert drift_without > 1.0  # the wrong track is visible: a test that could not fail would prove nothing
    assert drift_with < 0.25 * drift_without


@pytest.mark.parametrize("name", ["ekf", "smoother"])
def test_track_converges_with_a_gyro_too(gyro_world, name):
    """With a gyro the heading is held by the gyro, and T is seen through gyro against encoders.
    Measured (seeds 0, 1, 2) at the outage: EKF 0.5237 / 0.5244 / 0.5297 m (sigma 2.3 mm), smoother
    0.5305 / 0.5306 / 0.5296 m (sigma 1.0 mm). The outage drift is then small either way (not asserted):
    EKF 0.05 / 0.16 / 0.11 m with the track against 0.07 / 0.11 / 0.08 m without, smoother
    0.08 / 0.19 / 0.14 m against 0.24 / 0.30 / 0.27 m."""
    config, log, ticks, t = gyro_world
    k_outage = int(np.searchsorted(t, OUTAGE_S[0])) - 1
    x, P = run(name, config.with_calibration(WITH_TRACK), ticks)
    T, sigma_T = x[k_outage, S.T], np.sqrt(P[k_outage, S.T, S.T])
    assert abs(T - TRUE_TRACK) < 0.01 and abs(T - TRUE_TRACK) < 4 * sigma_T
    assert abs(T - TRUE_TRACK) < 0.5 * abs(CONFIG.geometry.track_width_m - TRUE_TRACK)
    assert abs(x[k_outage, S.B] - TRUE_BIAS) < 1e-3
    # GNSS withheld: the EKF corrects only the wheel speeds, so its calibration states stay put
    if name == "ekf":
        np.testing.assert_array_equal(x[-1, 5:], x[k_outage + 60, 5:])
