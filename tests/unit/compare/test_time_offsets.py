"""Source time offsets: the config key, its one application to a log, and what the harness does with it."""

from __future__ import annotations

import numpy as np
import pytest

from compare.harness.time_offsets import APPLIED_KEY, apply_time_offsets
from compare.io.config import load_robot_config, robot_config_mapping
from compare.log import Log, SourceSeries
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LogError


def _with_offsets(robot: RobotConfig, **offsets: float) -> RobotConfig:
    data = robot_config_mapping(robot)
    for name, dt in offsets.items():
        data["sources"][name]["time_offset_s"] = dt
    return RobotConfig.from_mapping(data, where="test")


def _log() -> Log:
    t = np.arange(1.0, 3.0, 0.5)
    return Log("l", {"encoders": SourceSeries("encoders", "encoders", t, np.ones((t.size, 2))),
                     "gyro": SourceSeries("gyro", "gyro", t + 0.01, np.zeros((t.size, 1)))})


def test_default_offset_is_zero_and_round_trips():
    robot = load_robot_config()
    assert all(s.time_offset_s == 0.0 for s in robot.sources.values())
    shifted = _with_offsets(robot, encoders=-0.4)
    assert shifted.sources["encoders"].time_offset_s == -0.4
    again = RobotConfig.from_mapping(robot_config_mapping(shifted), where="again")
    assert again.sources["encoders"].time_offset_s == -0.4
    assert "time_offset_s" not in robot_config_mapping(robot)["sources"]["gyro"]


@pytest.mark.parametrize("bad", ["0.4", float("nan"), 11.0])
def test_bad_offset_names_the_key(bad):
    data = robot_config_mapping(load_robot_config())
    data["sources"]["gyro"]["time_offset_s"] = bad
    with pytest.raises(ConfigError, match=r"f\.yaml: sources\.gyro.*time_offset_s"):
        RobotConfig.from_mapping(data, where="f.yaml")


def test_apply_adds_the_offset_to_that_source_only_and_once():
    log = _log()
    robot = _with_offsets(load_robot_config(), encoders=-0.4)
    out = apply_time_offsets(log, robot)
    np.testing.assert_allclose(out.source("encoders").t, log.source("encoders").t - 0.4)
    np.testing.assert_array_equal(out.source("gyro").t, log.source("gyro").t)
    assert out.metadata[APPLIED_KEY] == {"encoders": -0.4}
    assert apply_time_offsets(out, robot) is out  # idempotent for the same config
    with pytest.raises(LogError, match="already shifted"):
        apply_time_offsets(out, _with_offsets(load_robot_config(), encoders=0.2))
    assert apply_time_offsets(log, load_robot_config()) is log  # no offsets: the same log


def test_a_series_with_arrivals_keeps_each_delay():
    """A clock offset moves stamp and arrival together: arrival - stamp is unchanged, sample by sample."""
    t = np.arange(1.0, 3.0, 0.5)
    delay = np.array([0.0, 0.05, 0.3, 0.01])
    enc = SourceSeries("encoders", "encoders", t, np.ones((t.size, 2)), t_arrival_s=t + delay)
    log = Log("l", {"encoders": enc, "gyro": SourceSeries("gyro", "gyro", t, np.zeros((t.size, 1)))})
    out = apply_time_offsets(log, _with_offsets(load_robot_config(), encoders=-0.4))
    shifted = out.source("encoders")
    np.testing.assert_allclose(shifted.t, t - 0.4, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shifted.t_arrival_s, t + delay - 0.4, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shifted.delay, delay, rtol=0, atol=1e-12)
    assert out.source("gyro").t_arrival_s is None


def test_shift_moves_stamps_and_arrivals_and_keeps_on_time_series_on_time():
    t = np.array([0.0, 1.0, 2.0])
    on_time = SourceSeries("gyro", "gyro", t, np.zeros((3, 1)))
    assert on_time.shift(2.5).t_arrival_s is None
    np.testing.assert_array_equal(on_time.shift(2.5).t, t + 2.5)
    late = on_time.with_arrival(t + 1.0).shift(-0.5)
    np.testing.assert_array_equal(late.t, t - 0.5)
    np.testing.assert_array_equal(late.t_arrival_s, t + 0.5)


def test_every_prepared_case_applies_the_offsets():
    """prepare_case takes the robot (required), so no study can skip the offsets."""
    import inspect

    from compare.harness.case import prepare_case

    log = _log()
    robot = _with_offsets(load_robot_config(), encoders=-0.4)
    case = prepare_case(log, robot)
    np.testing.assert_allclose(case.original.source("encoders").t, log.source("encoders").t - 0.4)
    np.testing.assert_allclose(case.inputs.source("encoders").t, log.source("encoders").t - 0.4)
    assert inspect.signature(prepare_case).parameters["robot"].default is inspect.Parameter.empty


@pytest.mark.slow
def test_run_log_scores_the_shifted_stamps():
    """A sim log whose odometry stamps are made 0.3 s late is better with the offset that undoes it."""
    from compare.harness.case import run_log
    from compare.log import crop_log
    from compare.open_log import open_log
    from compare.scenarios.scenario import builtin_scenario

    robot = load_robot_config()
    log = crop_log(open_log("sim:1", robot_config=robot), 120.0)
    enc = log.source("encoders")
    late = log.with_sources({**log.sources, "encoders": SourceSeries(enc.name, enc.kind, enc.t + 0.3, enc.z)})
    scenario = builtin_scenario("nominal")
    plain = run_log(late, "ekf", robot.with_calibration(False), scenario).metrics
    fixed = run_log(late, "ekf", _with_offsets(robot, encoders=-0.3).with_calibration(False), scenario).metrics
    truth = run_log(log, "ekf", robot.with_calibration(False), scenario).metrics
    assert fixed.position_rmse_m == pytest.approx(truth.position_rmse_m, rel=1e-6)
    assert plain.position_rmse_m > fixed.position_rmse_m


@pytest.mark.slow
def test_husky_encoders_are_on_time_after_the_offsets():
    """The Husky bag's odometry carries a -0.396 s offset; its arrivals (record times) move with it, so no
    encoder sample arrives after its stamp by more than it did as read, and none is late for the EKF."""
    from compare.harness.case import prepare_case
    from tests.real_log_figures import husky_config, husky_log_as_read

    read = husky_log_as_read()
    robot = husky_config()
    assert robot.sources["encoders"].time_offset_s == pytest.approx(-0.396, abs=1e-3)
    enc_read = read.source("encoders")
    assert enc_read.t_arrival_s is not None  # bag record times
    case = prepare_case(read, robot)
    enc = case.original.source("encoders")
    np.testing.assert_allclose(enc.delay, enc_read.delay, rtol=0, atol=1e-9)
    assert float(np.max(enc.delay)) < 0.01  # as read: each record time within 1 ms of its stamp
    # the tick that delivers each encoder sample is the first at or after its stamp (nothing replayed)
    late = [m for tk in case.ticks for m in tk.measurements if m.source == "encoders" and m.arrival - m.t > 0.01]
    assert late == []
