"""E4's final yaw error is the heading error accumulated over the run, never wrapped to +-180 deg."""

from __future__ import annotations

import numpy as np
import pytest

from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from compare.studies.paper import odometry_sensitivity

RADIUS_M = 0.125
BIAS_RAD_S = 0.002


def _circling_log(track_width_m: float, duration_s: float = 100.0, rate_hz: float = 50.0) -> tuple[Log, float]:
    """A robot on a circle at a constant yaw rate, its gyro carrying a constant bias; returns (log, yaw rate)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    wR, wL = np.full(t.size, 10.0), np.full(t.size, 8.0)
    yaw_rate = (wR[0] - wL[0]) * RADIUS_M / track_width_m
    v = 0.5 * (wR[0] + wL[0]) * RADIUS_M
    yaw = yaw_rate * t
    xy = np.column_stack([v / yaw_rate * np.sin(yaw), v / yaw_rate * (1.0 - np.cos(yaw))])
    sources = {"encoders": SourceSeries("encoders", "encoders", t, np.column_stack([wR, wL])),
               "gyro": SourceSeries("gyro", "gyro", t, np.full(t.size, yaw_rate + BIAS_RAD_S))}
    ones = np.ones(2)
    truth = CalibrationTruth(np.array([0.0, duration_s]), RADIUS_M * ones, RADIUS_M * ones, BIAS_RAD_S * ones)
    wrapped_yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return Log("circle", sources, reference=Trajectory(t, xy, wrapped_yaw), calibration_truth=truth), yaw_rate


def test_final_yaw_error_is_accumulated_not_wrapped(robot):
    log, _ = _circling_log(robot.geometry.track_width_m)
    offset_rad_s = 0.04  # over 100 s: 4 rad = 229 deg of accumulated heading error, -131 deg when wrapped
    runs = odometry_sensitivity(log, robot, radius_errors=(0.0,), bias_offsets=(0.0, offset_rad_s))
    by_label = {r.label: r for r in runs}
    t_end = log.source("gyro").t[-1]
    assert by_label["true bias"].final_yaw_unwrapped_deg == pytest.approx(0.0, abs=1e-6)
    assert by_label["true R_L"].final_yaw_unwrapped_deg == pytest.approx(0.0, abs=1e-6)
    perturbed = by_label["+40.0 mrad/s bias"]
    # forward Euler: sample k moves the heading to t_{k+1}, so the error at the last sample spans t_end
    assert perturbed.final_yaw_unwrapped_deg == pytest.approx(np.degrees(offset_rad_s * t_end), rel=1e-9)
    assert perturbed.final_yaw_unwrapped_deg > 180.0
    assert perturbed.row()["final_yaw_unwrapped_deg"] == perturbed.final_yaw_unwrapped_deg


def test_a_larger_radius_error_never_shows_a_smaller_yaw_error(robot):
    log, _ = _circling_log(robot.geometry.track_width_m)
    errors = (0.01, 0.02, 0.04)
    runs = odometry_sensitivity(log, robot, radius_errors=errors, bias_offsets=())
    finals = [r.final_yaw_unwrapped_deg for r in runs]
    assert finals == sorted(finals) and finals[-1] > 360.0
