"""``locbench tune``: time offsets by yaw-rate cross-correlation and noise by innovation ML, on a simulated
log whose true noise is known (configs/sim/yape.yaml) and whose odometry stamps are made late on purpose."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from compare.io.config import load_robot_config
from compare.studies.tune import (
    cross_correlation_offset,
    estimate_time_offsets,
    innovation_nll,
    parameters_from_names,
    parse_window,
    tune,
    window_log,
)
from fusion.config import RobotConfig
from fusion.errors import ConfigError

LATE_S = 0.25  # the odometry stamps are made this late: tune must answer -0.25 s


@pytest.fixture(scope="module")
def late_log():
    from compare.log import crop_log
    from compare.open_log import open_log

    log = crop_log(open_log("sim:2", robot_config=load_robot_config()), 80.0)
    enc = log.source("encoders")
    return log.with_sources({**log.sources, "encoders": dataclasses.replace(enc, t=enc.t + LATE_S)})


def test_cross_correlation_recovers_a_known_shift():
    t = np.arange(0.0, 120.0, 0.02)
    rng = np.random.default_rng(0)
    rate = np.convolve(rng.normal(size=t.size), np.ones(100) / 100, mode="same")
    # the source reads the reference 0.37 s late, at 0.9 of its scale
    d, c0, c1, scale = cross_correlation_offset(t + 0.37, 0.9 * rate, t, rate, max_lag_s=1.0)
    assert d == pytest.approx(-0.37, abs=0.005)
    assert c1 > 0.99 > c0
    assert scale == pytest.approx(1 / 0.9, rel=0.01)


def test_window_and_parameter_errors_name_the_option():
    with pytest.raises(ConfigError, match="--window"):
        parse_window("220")
    with pytest.raises(ConfigError, match="--window"):
        parse_window("30:10")
    with pytest.raises(ConfigError, match="tune parameter 'gyro.sigma_m'"):
        parameters_from_names(["gyro.sigma_m"], load_robot_config())


@pytest.mark.slow
def test_time_offset_of_late_odometry_is_recovered(late_log):
    offsets = {o.source: o for o in estimate_time_offsets(window_log(late_log, 0, 80), load_robot_config())}
    assert offsets["encoders"].anchor == "map_pose"
    assert offsets["encoders"].offset_s == pytest.approx(-LATE_S, abs=0.02)
    assert offsets["encoders"].corr_peak > offsets["encoders"].corr_zero
    assert abs(offsets["gyro"].offset_s) < 0.02  # the gyro is on time (the simulator's jitter only)


@pytest.mark.slow
def test_tune_recovers_offset_and_noise(late_log):
    """Started 4x off, the ML sigmas land within 10 % of the simulator's (gyro 5 mrad/s, map pose 5 cm and
    10 mrad), the likelihood improves, and the includable YAML loads back into a robot config."""
    start = load_robot_config()
    wrong = {"gyro.sigma_rad_s": 0.02, "map_pose.sigma_xy_m": 0.2, "map_pose.sigma_yaw_rad": 0.04}
    for p in parameters_from_names(list(wrong), start):
        start = p.set(start, wrong[p.name])
    result = tune(late_log, start, (0.0, 80.0), parameters=list(wrong), max_evaluations=80)
    assert result.robot.sources["encoders"].time_offset_s == pytest.approx(-LATE_S, abs=0.02)
    truth = {"gyro.sigma_rad_s": 0.005, "map_pose.sigma_xy_m": 0.05, "map_pose.sigma_yaw_rad": 0.01}
    for name, value in truth.items():
        assert result.values_after[name] == pytest.approx(value, rel=0.10), name
    assert result.nll_after < result.nll_before
    assert result.nis_after["map_pose"].mean_per_dof == pytest.approx(1.0, abs=0.15)
    data = yaml.safe_load(yaml.safe_dump(result.includable()))
    assert set(data) == {"process_noise", "sources"}
    full = {"name": "yape"} | {"geometry": dataclasses.asdict(start.geometry)} | data
    loaded = RobotConfig.from_mapping(full, where="tuned")
    assert loaded.sources["encoders"].time_offset_s == pytest.approx(result.robot.sources["encoders"].time_offset_s)
    assert loaded.sources["gyro"].model.sigma_rad_s == pytest.approx(result.values_after["gyro.sigma_rad_s"])


def test_innovation_nll_matches_the_gaussian_density():
    from fusion.ekf import _innovations_to_arrays
    from fusion.types import Innovation

    S = np.array([[2.0, 0.3], [0.3, 1.0]])
    nu = np.array([0.5, -1.0])
    nis = float(nu @ np.linalg.solve(S, nu))
    arr = _innovations_to_arrays([Innovation(1.0, "gnss", nu, S, nis), Innovation(1.0, "gyro", np.array([0.1]),
                                  np.array([[0.04]]), 0.25)], 0, ("gnss", "gyro"))
    from scipy.stats import multivariate_normal, norm

    expected = -multivariate_normal(np.zeros(2), S).logpdf(nu) - norm(0, 0.2).logpdf(0.1)
    assert innovation_nll(arr) == pytest.approx(expected, rel=1e-12)
    assert math.isfinite(innovation_nll(arr, t_min=2.0)) and innovation_nll(arr, t_min=2.0) == 0.0
