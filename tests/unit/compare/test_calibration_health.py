"""Calibration health: bounds, sigma-jumps, NIS and the half shift are diagnostics, not the verdict (which needs
an uncalibrated run with a gap: test_calibration_verdict.py)."""

from __future__ import annotations

import numpy as np
import pytest

from compare.io.config import load_robot_config
from compare.metrics.calibration_health import HealthBounds, calibration_health, nis_consistency
from fusion.types import Innovation


def _trace(robot, b_of_t, sigma_b=1e-4, n=600):
    t = np.arange(n, dtype=float)  # 1 Hz, 600 s
    g = robot.geometry
    x = np.zeros((n, 8))
    x[:, 5], x[:, 6], x[:, 7] = g.wheel_radius_right_m, g.wheel_radius_left_m, b_of_t(t)
    sigma = np.full((n, 8), 1e-4)
    sigma[:, 7] = sigma_b
    return t, x, sigma


def _consistent_innovations(n=2000, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        nu = rng.normal(size=2) * scale
        out.append(Innovation(40.0 + 0.1 * k, "gnss", nu, np.eye(2), float(nu @ nu)))
    return out


def test_a_steady_calibration_is_healthy():
    robot = load_robot_config()
    t, x, sigma = _trace(robot, lambda t: np.full(t.shape, -1e-3))
    h = calibration_health(t, x, sigma, robot, _consistent_innovations(), outage_windows=[(220.0, 350.0)])
    assert h["likely_harming"] is False and h["warnings"] == []
    assert h["states"]["b"]["final"] == pytest.approx(-1e-3)
    assert h["states"]["b"]["three_sigma"] == pytest.approx(3e-4)
    assert h["states"]["b"]["at_outage_start"][0]["value"] == pytest.approx(-1e-3)
    assert h["nis"]["gnss"]["mean_per_dof"] == pytest.approx(1.0, abs=0.1)
    assert h["nis"]["gnss"]["outside_95"] == pytest.approx(0.05, abs=0.02)


def test_a_jumping_bias_out_of_bounds_with_bad_nis_is_diagnosed_but_not_judged_alone():
    robot = load_robot_config()
    # +-3 mrad/s square wave every 50 s with sigma 0.8 mrad/s (the Husky's first look), then out of bounds
    t, x, sigma = _trace(robot, lambda t: np.where((t // 50) % 2, 3e-3, -3e-3) + np.where(t > 500, 0.02, 0.0),
                         sigma_b=8e-4)
    h = calibration_health(t, x, sigma, robot, _consistent_innovations(scale=2.0))
    text = " ".join(h["diagnostics"])
    assert "b left its physical bounds" in text
    assert "sigma within 10 s" in text
    assert "NIS inconsistent for gnss" in text
    assert h["states"]["b"]["max_step_sigma"] > 5
    assert h["states"]["RR"]["stayed_inside"] is True
    assert h["states"]["b"]["range"] == pytest.approx([-3e-3, 0.023])
    # settled halves [30, 314.5) and [314.5, 600): the square wave averages alike in both, the second holds 100 s
    # of the +20 mrad/s excursion: 20 * 100 / 285 = 7.0 mrad/s apart, 8.7 final sigmas of 0.8 mrad/s (> 3)
    assert h["states"]["b"]["half_shift_sigma"] == pytest.approx(8.7, abs=0.2)
    assert "b moved 8.7 sigma between the run's halves" in text
    assert h["likely_harming"] is False and h["verdict"]["basis"] == "none" and h["warnings"] == []


def test_diagnostics_alone_are_not_the_verdict():
    """Sigma-jumps and an inconsistent NIS around a steady mean (the helpful runs of the real logs show them
    too) do not say "likely harming"."""
    robot = load_robot_config()
    t, x, sigma = _trace(robot, lambda t: np.where((t // 50) % 2, 1e-3, -1e-3), sigma_b=1e-4)
    h = calibration_health(t, x, sigma, robot, _consistent_innovations(scale=2.0))
    assert h["diagnostics"] and h["states"]["b"]["max_step_sigma"] > 5
    assert h["states"]["b"]["half_shift_sigma"] < 3.0 and h["likely_harming"] is False and h["warnings"] == []
    assert "between the run's halves" not in " ".join(h["diagnostics"])


def test_only_calibrated_groups_are_judged():
    robot = load_robot_config().with_calibration(["radii"])
    t, x, sigma = _trace(robot, lambda t: np.full(t.shape, 0.05))  # a wild bias, but the bias is frozen
    h = calibration_health(t, x, sigma, robot, _consistent_innovations())
    assert set(h["states"]) == {"RR", "RL"} and not h["likely_harming"]
    off = calibration_health(t, x, sigma, robot.with_calibration(False), _consistent_innovations(scale=3.0))
    assert off["states"] == {} and off["likely_harming"] is False  # nothing calibrated: nothing to harm


def test_bounds_and_nis_with_gated_records():
    robot = load_robot_config()
    lim = HealthBounds(radius_fraction=0.1).limits(robot)
    assert lim["RR"] == pytest.approx((0.9 * robot.geometry.wheel_radius_right_m,
                                       1.1 * robot.geometry.wheel_radius_right_m))
    inn = [Innovation(0.0, "gyro", np.array([1.0]), np.eye(1), 1.0),
           Innovation(0.0, "gyro", np.array([9.0]), np.eye(1), 81.0, gated=True)]
    assert nis_consistency(inn)["gyro"] == {"records": 1, "mean_per_dof": 1.0, "outside_95": 0.0}


def test_the_report_row_writes_bounds_range_and_sigma_in_the_values_unit():
    from compare.report.calibration_health import health_markdown

    robot = load_robot_config()
    # a bias that wanders to 12 mrad/s for a while and ends back at -1.713 mrad/s
    t, x, sigma = _trace(robot, lambda t: np.where((t > 200) & (t < 300), 0.012, -1.713e-3), sigma_b=7.57e-4)
    h = calibration_health(t, x, sigma, robot, _consistent_innovations())
    assert h["states"]["b"]["range"] == pytest.approx([-1.713e-3, 0.012])
    lines = health_markdown([("ekf (cal on)", h)])
    row = next(line for line in lines if line.startswith("| ekf (cal on) | b |"))
    assert row == ("| ekf (cal on) | b | -1.713 mrad/s | 2.27 mrad/s | -10 to 10 mrad/s | -1.713 to 12 mrad/s | "
                   "NO (left them) | 18.1 | 6.3 |")  # a 13.7 mrad/s jump over 0.757 mrad/s; half shift: the
    # first settled half [30, 315) s averages 3.0 mrad/s (100 s at 12), the second -1.713: 4.8 / 0.757 = 6.3
    text = "\n".join(lines)
    assert "NO when the estimate left them at some time (its final value may be back inside)" in text
    assert "b left its physical bounds -10 mrad/s to 10 mrad/s (range after 30 s: -1.713 mrad/s to 12 mrad/s)" in text
