"""Topic-map validation and message-to-measurement conversion."""

from __future__ import annotations

import logging
import math
from fractions import Fraction

import numpy as np
import pymap3d
import pytest
import yaml

from compare.io.assemble import log_from_rows, series_from_rows
from compare.io.config import builtin_config, load_yaml
from compare.io.converters import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_NO_FIX,
    TopicRows,
    normalize_msgtype,
    ns_to_s,
    quaternion_from_yaw,
    yaw_from_quaternion,
)
from compare.io.topicmap import TopicMap, load_topic_map
from fusion.errors import ConfigError, LogError

T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def tmap():
    return load_topic_map()


def _stamps(n, period_ms=10):
    h = T0 + np.arange(n, dtype=np.int64) * period_ms * 1_000_000
    return h, h + 3_000_000


def test_default_topic_map(tmap):
    assert list(tmap.sources) == ["encoders", "gyro", "gnss", "map_pose"]
    assert tmap.stamp == "header"
    assert tmap.sources["encoders"].options.right_joint == "right_wheel_joint"
    assert tmap.sources["gnss"].msgtype == "sensor_msgs/msg/NavSatFix"
    assert tmap.sources["map_pose"].topic == "/map_pose"


def test_msgtype_normalization():
    assert normalize_msgtype("sensor_msgs/JointState") == "sensor_msgs/msg/JointState"
    assert normalize_msgtype("sensor_msgs/msg/Imu") == "sensor_msgs/msg/Imu"
    m = TopicMap.from_mapping({"sources": {"gyro": {"topic": "/imu", "type": "sensor_msgs/Imu"}}})
    assert m.sources["gyro"].msgtype == "sensor_msgs/msg/Imu"


def _write_map(tmp_path, edit):
    data = load_yaml(builtin_config("sources", "yape.yaml"))
    edit(data)
    path = tmp_path / "topics.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda d: d["sources"]["encoders"].update(rigth_joint="x"), "rigth_joint"),
        (lambda d: d.update(stamps="header"), "stamps"),
        (lambda d: d["sources"]["encoders"].update(right_joint=3), "encoders.right_joint"),
        (lambda d: d["sources"]["encoders"].pop("left_joint"), "left_joint"),
        (lambda d: d["sources"]["gyro"].pop("topic"), "sources.gyro"),
        (lambda d: d["sources"]["gyro"].update(type="sensor_msgs/msg/Temperature"), "sources.gyro.type"),
        (lambda d: d["sources"]["gyro"].update(mounting={"yaw_deg": 1.0}), "gyro.mounting"),
        (lambda d: d["sources"]["gyro"].update(use_covariance="yes"), "gyro.use_covariance"),
        (lambda d: d["sources"]["gnss"]["datum"].update(lat_deg=123.0), "gnss.datum.lat_deg"),
        (lambda d: d["sources"]["gnss"]["datum"].pop("lon_deg"), "gnss.datum"),
        (lambda d: d.update(stamp="arrival"), "stamp"),
        (lambda d: d["sources"]["map_pose"].update(topic="/gnss/fix"), "map_pose.topic"),
        (lambda d: d["sources"]["map_pose"].update(covariance=True), "covariance"),
        (lambda d: d.pop("sources"), "sources"),
    ],
)
def test_topic_map_errors_name_file_and_key(tmp_path, edit, key):
    path = _write_map(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        load_topic_map(path)
    assert str(path) in str(err.value)
    assert key in str(err.value)


def test_kind_mismatch_is_a_config_error(robot):
    m = TopicMap.from_mapping({"sources": {"gyro": {"topic": "/odom", "type": "geometry_msgs/msg/PoseStamped"}}},
                              where="bad.yaml")
    rows = TopicRows("/odom", "geometry_msgs/msg/PoseStamped", *_stamps(2),
                     {"position": np.zeros((2, 3)), "orientation": quaternion_from_yaw([0.0, 0.0])})
    with pytest.raises(ConfigError, match="bad.yaml.*gyro"):
        log_from_rows("x", {"/odom": rows}, m, robot, "x")


def test_joint_state_by_name_any_order_extra_joints(robot, tmap):
    h, r = _stamps(3)
    names = [("caster", "left_wheel_joint", "right_wheel_joint"), ("right_wheel_joint", "left_wheel_joint"),
             ("left_wheel_joint", "caster", "right_wheel_joint")]
    vel = [np.array([9.0, 1.0, 2.0]), np.array([3.0, 4.0]), np.array([5.0, 9.0, 6.0])]
    rows = TopicRows("/joint_states", "sensor_msgs/msg/JointState", h, r,
                     {"name": names, "position": vel, "velocity": vel})
    s = series_from_rows(rows, tmap.sources["encoders"], robot, "test")
    np.testing.assert_array_equal(s.z, [[2.0, 1.0], [3.0, 4.0], [6.0, 5.0]])
    assert s.kind == "encoders" and s.cov is None


def test_joint_state_missing_joint(robot, tmap):
    h, r = _stamps(1)
    rows = TopicRows("/joint_states", "sensor_msgs/msg/JointState", h, r,
                     {"name": [("left_wheel_joint", "caster")], "position": [np.zeros(2)],
                      "velocity": [np.zeros(2)]})
    with pytest.raises(LogError) as err:
        series_from_rows(rows, tmap.sources["encoders"], robot, "test")
    msg = str(err.value)
    assert "/joint_states" in msg and "right_wheel_joint" in msg and "caster" in msg


def _imu_rows(w):
    w = np.atleast_2d(w)
    cov = np.zeros((w.shape[0], 9))
    cov[:, [0, 4, 8]] = [1e-4, 4e-4, 9e-4]
    return TopicRows("/imu/data", "sensor_msgs/msg/Imu", *_stamps(w.shape[0]),
                     {"angular_velocity": w, "angular_velocity_covariance": cov})


def test_imu_mounting_rotation(robot):
    rows = _imu_rows([[0.1, 0.2, 0.3]])
    ident = TopicMap.from_mapping({"sources": {"gyro": {"topic": "/imu/data", "type": "sensor_msgs/msg/Imu"}}})
    assert series_from_rows(rows, ident.sources["gyro"], robot, "t").z[0, 0] == 0.3
    upside_down = TopicMap.from_mapping({"sources": {"gyro": {
        "topic": "/imu/data", "type": "sensor_msgs/msg/Imu", "mounting": {"roll_rad": math.pi},
        "use_covariance": True}}})
    s = series_from_rows(rows, upside_down.sources["gyro"], robot, "t")
    assert s.z[0, 0] == pytest.approx(-0.3)
    assert s.cov[0, 0, 0] == pytest.approx(9e-4)
    pitched = TopicMap.from_mapping({"sources": {"gyro": {
        "topic": "/imu/data", "type": "sensor_msgs/msg/Imu", "mounting": {"pitch_rad": math.pi / 2}}}})
    # body z = -sensor x for a +90 deg pitch (R = Ry(pi/2))
    assert series_from_rows(rows, pitched.sources["gyro"], robot, "t").z[0, 0] == pytest.approx(-0.1)


def _fix_rows(lat, lon, alt, status, cov_diag, ctype):
    n = len(lat)
    cov = np.zeros((n, 9))
    cov[:, 0], cov[:, 4], cov[:, 8] = np.asarray(cov_diag).T
    return TopicRows("/gnss/fix", "sensor_msgs/msg/NavSatFix", *_stamps(n, 100),
                     {"status": np.asarray(status), "latitude": np.asarray(lat, float),
                      "longitude": np.asarray(lon, float), "altitude": np.asarray(alt, float),
                      "position_covariance": cov, "position_covariance_type": np.asarray(ctype)})


def test_navsatfix_datum_frames_covariance_and_no_fix(robot, tmap, caplog):
    datum = tmap.sources["gnss"].options.datum
    enu = np.array([[10.0, 0.0], [0.0, 5.0], [3.0, 4.0], [1.0, 1.0]])
    lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], np.zeros(4), datum.lat_deg, datum.lon_deg,
                                         datum.alt_m)
    lat, lon = np.array(lat), np.array(lon)
    lat[3] = lon[3] = np.nan
    rows = _fix_rows(lat, lon, np.full(4, datum.alt_m), [2, 2, 1, STATUS_NO_FIX],
                     [[0.04, 0.01, 0.1]] * 4,
                     [COVARIANCE_TYPE_DIAGONAL_KNOWN, COVARIANCE_TYPE_KNOWN, COVARIANCE_TYPE_UNKNOWN, 0])
    with caplog.at_level(logging.INFO, logger="compare.io.converters"):
        s = series_from_rows(rows, tmap.sources["gnss"], robot, "test")
    # a receiver saying it has no fix is routine: counted at INFO, never a warning
    (note,) = [r for r in caplog.records if "skipped" in r.getMessage()]
    assert note.levelno == logging.INFO and "skipped 1 of 4 fixes with status below 0" in note.getMessage()
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(s) == 3
    T = robot.T_work_enu
    np.testing.assert_allclose(s.z, T.apply(enu[:3]), atol=1e-6)
    R = T.rotation
    np.testing.assert_allclose(s.cov[0], R @ np.diag([0.04, 0.01]) @ R.T, atol=1e-15)
    np.testing.assert_allclose(s.cov[2], R @ robot.sources["gnss"].model.R @ R.T, atol=1e-15)  # unknown type
    # default datum: the first valid fix
    no_datum = TopicMap.from_mapping({"sources": {"gnss": {"topic": "/gnss/fix", "type": "sensor_msgs/msg/NavSatFix",
                                                           "use_covariance": False}}})
    s2 = series_from_rows(rows, no_datum.sources["gnss"], robot, "test")
    np.testing.assert_allclose(s2.z, T.apply(enu[:3] - enu[0]), atol=1e-4)  # another tangent plane
    assert s2.cov is None


def test_navsatfix_without_any_fix(robot, tmap):
    rows = _fix_rows([np.nan], [np.nan], [np.nan], [STATUS_NO_FIX], [[0, 0, 0]], [0])
    with pytest.raises(LogError, match="no valid fix"):
        series_from_rows(rows, tmap.sources["gnss"], robot, "test")


def test_pose_stamped_yaw_and_stamp_modes(robot):
    yaw = np.array([0.3, -2.0, 3.1])
    h = T0 + np.array([30, 10, 20], dtype=np.int64) * 1_000_000  # out of order on purpose
    recv = T0 + np.array([35, 16, 21], dtype=np.int64) * 1_000_000
    rows = TopicRows("/map_pose", "geometry_msgs/msg/PoseStamped", h, recv,
                     {"position": np.column_stack([yaw, -yaw, np.zeros(3)]), "orientation": quaternion_from_yaw(yaw)})
    m = TopicMap.from_mapping({"sources": {"map_pose": {"topic": "/map_pose",
                                                        "type": "geometry_msgs/msg/PoseStamped"}}})
    s = series_from_rows(rows, m.sources["map_pose"], robot, "t")
    order = [1, 2, 0]
    np.testing.assert_allclose(s.z[:, 2], yaw[order], atol=1e-12)
    np.testing.assert_allclose(s.z[:, 0], yaw[order])
    np.testing.assert_array_equal(s.t, ns_to_s(h[order]))
    m2 = TopicMap.from_mapping({"stamp": "receive", "sources": {"map_pose": {
        "topic": "/map_pose", "type": "geometry_msgs/msg/PoseStamped"}}})
    np.testing.assert_array_equal(series_from_rows(rows, m2.sources["map_pose"], robot, "t").t, ns_to_s(recv[order]))
    m3 = TopicMap.from_mapping({"stamp": "receive", "sources": {"map_pose": {
        "topic": "/map_pose", "type": "geometry_msgs/msg/PoseStamped", "stamp": "header"}}})
    assert m3.sources["map_pose"].stamp == "header"


def test_yaw_quaternion_round_trip():
    yaw = np.linspace(-math.pi + 1e-9, math.pi - 1e-9, 101)
    np.testing.assert_allclose(yaw_from_quaternion(quaternion_from_yaw(yaw)), yaw, atol=1e-12)


def _error_in_ulps(seconds: np.ndarray, ns: np.ndarray) -> np.ndarray:
    """|seconds - ns / 1e9| in units of the float spacing at each value, the reference exact (fractions)."""
    return np.array([float(abs(Fraction(float(s)) - Fraction(int(n), 10**9)) / Fraction(float(np.spacing(s))))
                     for s, n in zip(seconds, ns)])


def test_ns_to_s_keeps_nanoseconds():
    """Epoch nanoseconds (~1.7e18) do not fit a float64 (2**53 ~ 9e15): ``ns * 1e-9`` rounds twice and is
    often one float step (238 ns) off; ns_to_s must give the float nearest to the exact ns / 1e9."""
    rng = np.random.default_rng(0)
    ns = np.concatenate([
        np.array([0, 1, 999_999_999, 1_000_000_000, T0, T0 + 1, T0 + 999_999_999,
                  1_700_000_470_502_694_018],  # ns * 1e-9 is 1.47 float steps off here
                 dtype=np.int64),
        rng.integers(1_500_000_000 * 10**9, 1_900_000_000 * 10**9, 500, dtype=np.int64),  # 2017 .. 2030
        rng.integers(0, 10**13, 100, dtype=np.int64),  # simulated logs: seconds since start
    ])
    assert np.all(_error_in_ulps(ns_to_s(ns), ns) <= 0.5 + 1e-6)
    # the check has teeth: the naive conversions miss on many of these stamps
    naive = _error_in_ulps(ns * 1e-9, ns)
    assert np.count_nonzero(naive > 0.5 + 1e-6) > 100 and naive.max() > 1.4
    assert np.count_nonzero(_error_in_ulps(ns.astype(float) / 1e9, ns) > 0.5 + 1e-6) > 50


def test_log_from_rows_missing_topic_and_wrong_type(robot, tmap):
    rows = _imu_rows([[0.0, 0.0, 0.1]])
    with pytest.raises(LogError, match="/joint_states"):
        log_from_rows("x", {"/imu/data": rows}, tmap, robot, "where")
    wrong = TopicRows("/imu/data", "sensor_msgs/msg/JointState", rows.header_ns, rows.receive_ns, {})
    only_gyro = TopicMap.from_mapping({"sources": {"gyro": {"topic": "/imu/data", "type": "sensor_msgs/msg/Imu"}}})
    with pytest.raises(LogError) as err:
        log_from_rows("x", {"/imu/data": wrong}, only_gyro, robot, "where")
    assert "/imu/data" in str(err.value) and "sensor_msgs/msg/Imu" in str(err.value)
    assert "sensor_msgs/msg/JointState" in str(err.value)


def test_a_column_map_given_for_a_bag_or_a_simulated_run_is_a_config_error_naming_it(tmp_path):
    from compare.io.bags import read_log
    from compare.sim.simulator import simulated_log

    column_map = builtin_config("sources", "tuc_lecture_hall.yaml")
    bag = tmp_path / "run.bag"
    bag.write_bytes(b"")
    with pytest.raises(ConfigError, match=r"run\.bag: .*tuc_lecture_hall\.yaml is a column map of text files"):
        read_log(bag, topic_map=column_map)
    with pytest.raises(ConfigError, match=r"sim:0:main: .*tuc_lecture_hall\.yaml is a column map of text files"):
        simulated_log(0, "main", topic_map=column_map)
