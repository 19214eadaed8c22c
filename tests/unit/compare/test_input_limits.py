"""Issue 14 pieces one by one: config strictness, the limits section, range checks, and the harness's
refusal of non-finite estimates (the end-to-end cases are in test_bad_input_cases.py)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
import yaml

from compare.harness.runner import RunResult, check_finite_run, run_estimator, tick_schedule
from compare.io.assemble import series_from_rows_with_report
from compare.io.config import builtin_config, load_robot_config, load_yaml, robot_config_mapping
from compare.io.topicmap import load_topic_map
from compare.log import Log, SourceSeries
from compare.metrics.score import score_run
from compare.sim.simulator import simulate
from fusion.config import LogLimits, RobotConfig
from fusion.errors import ConfigError, EstimatorError, LogError
from fusion.types import Estimate

YAPE = builtin_config("robots", "yape.yaml")


def _yape_mapping():
    return yaml.safe_load(YAPE.read_text())


# ------------------------------------------------------------------ required fields


@pytest.mark.parametrize("path, key", [
    (("process_noise",), "b"), (("process_noise",), "X"), (("sources", "gnss"), "sigma_m"),
    (("sources", "gnss"), "lever_arm_d_m"), (("sources", "encoders"), "sigma_rad_s"),
    (("sources", "map_pose"), "sigma_yaw_rad"), (("geometry",), "track_width_m"), ((), "process_noise"),
])
def test_every_required_field_is_required(path, key):
    data = _yape_mapping()
    node = data
    for p in path:
        node = node[p]
    del node[key]
    with pytest.raises(ConfigError, match=f"missing required key\\(s\\) {key}"):
        RobotConfig.from_mapping(data, "robot.yaml")


NOT_DEFAULT = {"gyro_bias_rad_s": 0.002, "estimator": {"rate_hz": 50.0}, "limits": {"gyro_range_rad_s": 10.0},
               "frames": {"T_work_enu": {"x_m": 1.0, "y_m": 0.0, "yaw_rad": 0.0}}, "rate_hz": 5.0}


def _default_taken(key: str, robot: RobotConfig) -> bool:
    """Whether ``robot`` holds the documented default of ``key`` (README: the keys that have defaults)."""
    from fusion.config import DEFAULT_CALIBRATION, DEFAULT_LOG_LIMITS, Transform2D

    return {"gyro_bias_rad_s": lambda: robot.geometry.gyro_bias_rad_s == 0.0,
            "estimator": lambda: robot.estimator.rate_hz == 60.0 and robot.estimator.calibrate == DEFAULT_CALIBRATION,
            "limits": lambda: robot.limits == DEFAULT_LOG_LIMITS,
            "frames": lambda: robot.T_work_enu == Transform2D(),
            "rate_hz": lambda: robot.sources["gnss"].rate_hz is None}[key]()


@pytest.mark.parametrize("path, key", [(("geometry",), "gyro_bias_rad_s"), ((), "estimator"), ((), "limits"),
                                       ((), "frames"), (("sources", "gnss"), "rate_hz")])
def test_documented_defaults_may_be_left_out(path, key):
    data = _yape_mapping()
    node = data
    for p in path:
        node = node[p]
    node[key] = NOT_DEFAULT[key]  # given: a value other than the default, so the test sees the default taken
    assert not _default_taken(key, RobotConfig.from_mapping(data, "robot.yaml"))
    del node[key]
    assert _default_taken(key, RobotConfig.from_mapping(data, "robot.yaml"))


# ------------------------------------------------------------------ duplicate keys


@pytest.mark.parametrize("text, line, first", [
    ("a: 1\nb:\n  c: 2\n  c: 3\n", 4, 3),
    ("a: {x: 1, y: 2, x: 3}\n", 1, 1),
    ("a: 1\nb: 2\na: 3\n", 3, 1),
    ("list:\n  - {k: 1}\n  - k: 1\n    k: 2\n", 4, 3),
])
def test_duplicate_yaml_key_names_both_lines(tmp_path, text, line, first):
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"dup.yaml: line {line}: duplicate key .* \\(first given at line {first}\\)"):
        load_yaml(path)


def test_yaml_merge_keys_may_be_overridden(tmp_path):
    path = tmp_path / "merge.yaml"
    path.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 5\n")
    assert load_yaml(path)["other"] == {"x": 5, "y": 2}


# ------------------------------------------------------------------ limits


def test_limits_round_trip_and_validation():
    robot = load_robot_config()
    assert robot.limits.max_wheel_speed_rad_s == 12.0
    again = RobotConfig.from_mapping(yaml.safe_load(yaml.safe_dump(robot_config_mapping(robot))), "resolved")
    assert again.limits == robot.limits
    data = _yape_mapping()
    data["limits"] = {"gyro_range_rad_s": -1.0}
    with pytest.raises(ConfigError, match="limits.gyro_range_rad_s must be a positive number"):
        RobotConfig.from_mapping(data, "robot.yaml")
    data["limits"] = {"max_rate_hz": 10.0}  # below the config's own 60 Hz
    with pytest.raises(ConfigError, match="robot.yaml: estimator.rate_hz 60 Hz is outside the sane band 1 to 10 Hz"):
        RobotConfig.from_mapping(data, "robot.yaml")
    data["limits"] = {"speed": 3.0}
    with pytest.raises(ConfigError, match="limits: unknown key"):
        RobotConfig.from_mapping(data, "robot.yaml")


@pytest.mark.parametrize("rate", [0.1, 0.999, 1000.5, 1e7])
def test_rate_outside_the_band_is_a_config_error(rate):
    with pytest.raises(ConfigError, match="outside the sane band"):
        load_robot_config().with_rate(rate)


def test_rate_band_is_configurable():
    robot = replace(load_robot_config(), limits=LogLimits(min_rate_hz=0.05, max_rate_hz=2e4))
    assert robot.with_rate(0.1).estimator.rate_hz == 0.1
    assert robot.with_rate(1e4).estimator.rate_hz == 1e4


def test_default_wheel_speed_limit_follows_the_radius():
    geometry = load_robot_config().geometry
    assert LogLimits().wheel_speed_limit_rad_s(geometry) == pytest.approx(3.0 * 10.0 / 0.125)
    assert LogLimits(max_wheel_speed_rad_s=12.0, wheel_speed_factor=2.0).wheel_speed_limit_rad_s(geometry) == 24.0


# ------------------------------------------------------------------ range checks on rows


@pytest.fixture(scope="module")
def sim_rows():
    return simulate(2, "mapping").topics


def _series(rows, name, robot=None):
    robot = robot or load_robot_config()
    tmap = load_topic_map()
    return series_from_rows_with_report(rows, tmap.sources[name], robot, "test.bag")


def _edit(rows, **columns):
    return replace(rows, columns={**rows.columns, **columns})


def test_clean_simulated_topics_lose_nothing(sim_rows):
    for topic, name in (("/joint_states", "encoders"), ("/imu/data", "gyro"), ("/gnss/fix", "gnss"),
                        ("/map_pose", "map_pose")):
        series, report = _series(sim_rows[topic], name)
        assert report.dropped == {} and len(series) == len(sim_rows[topic])


def test_wheel_speed_beyond_the_limit_is_dropped_and_counted(sim_rows, caplog):
    r = sim_rows["/joint_states"]
    vel = [np.array(v, dtype=float) for v in r.columns["velocity"]]
    vel[10][0] = 36.5  # just beyond 3 x 12 rad/s
    vel[11][1] = -35.9  # just inside
    with caplog.at_level(logging.WARNING):
        series, report = _series(_edit(r, velocity=vel), "encoders")
    assert report.dropped == {"wheel speed beyond 36": 1} and len(series) == len(r) - 1
    assert "limits.wheel_speed_factor x limits.max_wheel_speed_rad_s" in caplog.text


def test_longitude_beyond_180_is_dropped_and_the_datum_is_a_valid_fix(sim_rows):
    r = sim_rows["/gnss/fix"]
    lon = np.array(r.columns["longitude"], dtype=float)
    lon[0] = 400.0  # the first fix would have been the datum
    series, report = _series(_edit(r, longitude=lon), "gnss")
    clean, _ = _series(r, "gnss")
    assert report.dropped == {"longitude beyond +-180 deg": 1}
    np.testing.assert_allclose(series.z, clean.z[1:], atol=1e-6)


def test_a_topic_mostly_out_of_range_is_rejected(sim_rows):
    r = sim_rows["/imu/data"]
    w = np.array(r.columns["angular_velocity"], dtype=float)
    w[:, 2] *= 1e4
    w[: len(r) // 2 + 10, 2] = 50.0  # beyond the 34.9 rad/s range for more than half the messages
    with pytest.raises(LogError, match=r"topic /imu/data \(source gyro\): \d+ of \d+ messages are out of physical "
                                       r"range \(yaw rate beyond 34.9: \d+\).*limits.max_dropped_fraction"):
        _series(_edit(r, angular_velocity=w), "gyro")


def test_a_quaternion_off_unit_norm_is_dropped(sim_rows):
    r = sim_rows["/map_pose"]
    q = np.array(r.columns["orientation"], dtype=float)
    q[3] *= 1.02  # norm 1.02: beyond the 0.01 tolerance
    q[4] *= 1.005  # within it
    series, report = _series(_edit(r, orientation=q), "map_pose")
    assert report.dropped == {"quaternion norm not 1": 1} and len(series) == len(r) - 1


def test_a_far_off_stamp_is_dropped_with_its_message_index(sim_rows, caplog):
    r = sim_rows["/imu/data"]
    header = np.array(r.header_ns)
    header[200] += 3_600_000_000_000  # an hour ahead: without the check, a time jump error at message 201
    with caplog.at_level(logging.WARNING):
        series, report = _series(replace(r, header_ns=header), "gyro")
    assert report.dropped == {"stamp more than 60 s off": 1} and len(series) == len(r) - 1
    assert "first: message 200" in caplog.text


def test_a_steady_clock_offset_between_robot_and_recorder_is_normal(sim_rows):
    r = sim_rows["/imu/data"]
    drift = np.linspace(0, 300e9, len(r)).astype(np.int64)  # recorder clock 5 min off by the end
    series, report = _series(replace(r, receive_ns=np.asarray(r.receive_ns) + 3_600_000_000_000 + drift), "gyro")
    assert report.dropped == {} and len(series) == len(r)


# ------------------------------------------------------------------ the harness refuses non-finite estimates


class _Scripted:
    """An estimator whose step returns x from a function of the tick index (or raises)."""

    name = "scripted"
    initialized_at_s = None  # never: the tests here only run it

    def __init__(self, x_of_k):
        self.x_of_k, self.k = x_of_k, 0

    def reset(self):
        self.k = 0

    def step(self, t, measurements):
        self.k += 1
        return Estimate(t, self.x_of_k(self.k), np.eye(8))


def _tiny_log():
    t = np.arange(0.0, 2.0, 0.01)
    return Log("tiny", {"gyro": SourceSeries("gyro", "gyro", t, np.zeros((t.size, 1)))})


def test_runner_fails_the_case_on_a_nan_estimate():
    x = np.array([0, 0, 0, 1, 1, 0.125, 0.125, 0.0])
    est = _Scripted(lambda k: np.where(np.arange(8) == 2, np.nan, x) if k == 30 else x)
    with pytest.raises(EstimatorError, match=r"estimator scripted returned a non-finite estimate on log 'tiny': "
                                             r"state psi at tick t=0\.500000 s \(30 of 120; 1 such ticks\)"):
        run_estimator(est, _tiny_log(), rate_hz=60.0)


def test_runner_turns_a_numerical_failure_into_an_estimator_error():
    def boom(k):
        if k == 7:
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs")
        return np.zeros(8)

    with pytest.raises(EstimatorError, match=r"estimator scripted failed on log 'tiny' at tick t=0\.116667 s "
                                             r"\(7 of 120\): LinAlgError: Array must not contain infs"):
        run_estimator(_Scripted(boom), _tiny_log(), rate_hz=60.0)


def test_metrics_refuse_a_run_with_non_finite_rows():
    log = _tiny_log()
    ticks = tick_schedule(log, 60.0)
    t = np.array([k.t for k in ticks])
    x = np.zeros((t.size, 8))
    x[5, 0] = np.inf
    run = RunResult("ekf", "tiny", t, x, np.tile(np.eye(8), (t.size, 1, 1)), np.zeros(t.size, np.int64), 0.0, 0.0)
    with pytest.raises(EstimatorError, match="state X at tick"):
        check_finite_run(run)
    from compare.log import Trajectory

    truth = Trajectory(t, np.zeros((t.size, 2)), np.zeros(t.size))
    with pytest.raises(EstimatorError, match="non-finite estimate"):
        score_run(run, log, truth)


# ------------------------------------------------------------------ memory bounded by the work


def _log_spanning(span_s: float):
    t = np.array([0.0, 0.5, span_s])
    return Log("spanning", {"gyro": SourceSeries("gyro", "gyro", t, np.zeros((3, 1)))})


def test_a_span_beyond_the_limit_is_a_clear_error_not_an_allocation():
    with pytest.raises(LogError, match=r"log 'spanning': its stamps span 1\.7e\+09 s .* more than "
                                       r"limits.max_span_s = 86400 s; a far-off stamp"):
        tick_schedule(_log_spanning(1.7e9), 60.0)


def test_too_many_ticks_is_a_clear_error():
    with pytest.raises(LogError, match=r"3600 s at 1000 Hz is 3600000 ticks, more than limits.max_ticks = 1e\+06"):
        tick_schedule(_log_spanning(3600.0), 1000.0, limits=LogLimits(max_ticks=1e6))


@pytest.mark.parametrize("rate", [0.1, 1e7])
def test_tick_schedule_refuses_a_rate_outside_the_band(rate):
    with pytest.raises(ConfigError, match="tick rate .* outside the sane band 1 to 1000 Hz"):
        tick_schedule(_log_spanning(10.0), rate)


def test_schedule_at_the_edges_of_the_band_is_the_work_itself():
    assert len(tick_schedule(_log_spanning(10.0), 1.0)) == 10
    assert len(tick_schedule(_log_spanning(10.0), 1000.0)) == 10000
