"""Bad input: each case gives a clear error naming file, topic and field, or a warning and a count.

Bags are written with compare.io.bags.write_bag from the simulated Yape rows (the first messages of
the mapping run), damaged in one way each, and read with the built-in yape robot and topic map.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from compare.cli.main import main as cli_main
from compare.io.bags import read_log, write_bag
from compare.io.config import builtin_config, load_robot_config, load_yaml
from compare.io.converters import STATUS_NO_FIX, TopicRows
from compare.io.topicmap import TopicMap
from compare.sim.simulator import simulate
from fusion.errors import ConfigError, LocbenchError, LogError

N = 200


@pytest.fixture(scope="module")
def rows():
    sim = simulate(3, "mapping")
    return {topic: r.take(np.arange(N if topic in ("/joint_states", "/imu/data") else N // 10))
            for topic, r in sim.topics.items()}


def _with(rows, topic, **changes) -> dict[str, TopicRows]:
    out = dict(rows)
    r = rows[topic]
    cols = dict(r.columns)
    cols.update(changes.pop("columns", {}))
    out[topic] = replace(r, columns=cols, **changes)
    return out


def _bag(tmp_path, rows, name="bad", fmt="ros2"):
    return write_bag(tmp_path / (name + (".bag" if fmt == "ros1" else "")), rows.values(), fmt)


def _topic_map(**source_changes) -> TopicMap:
    data = load_yaml(builtin_config("sources", "yape.yaml"))
    for name, change in source_changes.items():
        if change is None:
            del data["sources"][name]
        else:
            data["sources"][name].update(change)
    return TopicMap.from_mapping(data, "test map")


def test_corrupt_bag(tmp_path):
    bag = tmp_path / "corrupt.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 20)
    with pytest.raises(LogError, match="corrupt.bag: cannot read bag"):
        read_log(bag)


def test_truncated_bag(tmp_path, rows):
    bag = _bag(tmp_path, rows, "whole", "ros1")
    data = bag.read_bytes()
    cut = tmp_path / "truncated.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="truncated.bag"):
        read_log(cut)


def test_missing_topic(tmp_path, rows):
    bag = _bag(tmp_path, rows)
    with pytest.raises(LogError, match=r"no topic /nope \(source gyro\)"):
        read_log(bag, _topic_map(gyro={"topic": "/nope"}))


def test_topic_of_wrong_type(tmp_path, rows):
    bag = _bag(tmp_path, rows)
    tmap = _topic_map(map_pose={"type": "geometry_msgs/msg/PoseWithCovarianceStamped"})
    with pytest.raises(LogError, match=r"/map_pose \(source map_pose\): expected geometry_msgs/msg/PoseWith"):
        read_log(bag, tmap)


def test_message_type_that_cannot_feed_the_source():
    with pytest.raises(ConfigError, match="cannot feed"):
        from compare.io.topicmap import check_topic_map

        tmap = _topic_map(gyro=None, map_pose={"type": "nav_msgs/msg/Odometry"})
        check_topic_map(replace(tmap, sources={**tmap.sources, "gyro": replace(tmap.sources["map_pose"],
                                                                                name="gyro")}),
                        load_robot_config())


def test_unsorted_and_duplicated_stamps(tmp_path, rows, caplog):
    r = rows["/imu/data"]
    order = np.arange(len(r))
    order[[10, 11]] = order[[11, 10]]  # two messages swapped: out-of-order arrival
    # message 50 three times (exact duplicates), message 60 twice (the second with another value)
    order = np.concatenate([order[:51], [50, 50], order[51:61], [60], order[61:]])
    bagged = r.take(order)
    w = np.array(bagged.columns["angular_velocity"], dtype=float)
    w[63, 2] += 0.5  # the repeated 60 (index 51 + 2 + 10 = 63)
    recv = np.sort(np.asarray(bagged.receive_ns)) + np.arange(order.size)  # arrival order = this order
    changed = _with(rows, "/imu/data", header_ns=bagged.header_ns, receive_ns=recv,
                    columns={**bagged.columns, "angular_velocity": w})
    bag = _bag(tmp_path, changed)
    with caplog.at_level(logging.WARNING):
        log = read_log(bag)
    gyro = log.source("gyro")
    assert len(gyro) == N and np.all(np.diff(gyro.t) > 0)
    assert log.metadata["dropped"]["gyro"] == {"duplicate message": 2, "conflicting duplicate stamp": 1}
    np.testing.assert_allclose(gyro.z[:, 0], np.asarray(r.columns["angular_velocity"])[:, 2])  # first kept
    assert "exact duplicate" in caplog.text and "/imu/data" in caplog.text


def test_nan_and_infinite_values_are_dropped_and_counted(tmp_path, rows, caplog):
    w = np.array(rows["/imu/data"].columns["angular_velocity"], dtype=float)
    w[[5, 6], 2] = np.nan
    w[7, 2] = np.inf
    bag = _bag(tmp_path, _with(rows, "/imu/data", columns={"angular_velocity": w}))
    with caplog.at_level(logging.WARNING):
        log = read_log(bag)
    assert len(log.source("gyro")) == N - 3
    assert log.metadata["dropped"]["gyro"] == {"non-finite angular_velocity": 3}
    assert "field(s) angular_velocity" in caplog.text and "/imu/data" in caplog.text


def test_navsatfix_without_fix_is_skipped(tmp_path, rows, caplog):
    status = np.array(rows["/gnss/fix"].columns["status"])
    status[:3] = STATUS_NO_FIX
    with caplog.at_level(logging.INFO, logger="compare.io.converters"):
        log = read_log(_bag(tmp_path, _with(rows, "/gnss/fix", columns={"status": status})))
    assert len(log.source("gnss")) == N // 10 - 3
    assert log.metadata["dropped"]["gnss"] == {"status below 0 (no fix)": 3}
    # a receiver reporting no fix is routine (the simulator writes some): one INFO line, no warning
    (record,) = [r for r in caplog.records if "/gnss/fix" in r.getMessage()]
    assert record.levelno == logging.INFO and "skipped 3 of" in record.getMessage()


def test_navsatfix_with_a_fix_but_no_position_warns(tmp_path, rows, caplog):
    lat = np.array(rows["/gnss/fix"].columns["latitude"], dtype=float)
    lat[4] = np.nan
    with caplog.at_level(logging.INFO, logger="compare.io.converters"):
        log = read_log(_bag(tmp_path, _with(rows, "/gnss/fix", columns={"latitude": lat})))
    assert log.metadata["dropped"]["gnss"] == {"non-finite latitude/longitude/altitude": 1}
    (record,) = [r for r in caplog.records if "/gnss/fix" in r.getMessage()]
    assert record.levelno == logging.WARNING and "latitude/longitude/altitude: skipped 1 of" in record.getMessage()


def test_navsatfix_never_fixed_is_an_error(tmp_path, rows):
    status = np.full(N // 10, STATUS_NO_FIX)
    bag = _bag(tmp_path, _with(rows, "/gnss/fix", columns={"status": status}))
    with pytest.raises(LogError, match=r"/gnss/fix \(source gnss\), field status: no valid fix"):
        read_log(bag)


def test_imu_covariance_minus_one_uses_the_configured_sigma(tmp_path, rows):
    cov = np.array(rows["/imu/data"].columns["angular_velocity_covariance"], dtype=float)
    cov[:20] = 0.0
    cov[:20, 0] = -1.0  # "not provided"
    bag = _bag(tmp_path, _with(rows, "/imu/data", columns={"angular_velocity_covariance": cov}))
    log = read_log(bag, _topic_map(gyro={"use_covariance": True}))
    gyro = log.source("gyro")
    sigma = load_robot_config().sources["gyro"].model.sigma_rad_s
    np.testing.assert_allclose(gyro.cov[:20, 0, 0], sigma**2)
    np.testing.assert_allclose(gyro.cov[20:, 0, 0], cov[20:, 8])
    assert log.metadata["dropped"]["gyro"] == {"covariance not provided": 20}


def test_topic_without_messages(tmp_path, rows):
    empty = rows["/map_pose"].take(np.arange(0))
    bag = _bag(tmp_path, {**rows, "/map_pose": empty})
    with pytest.raises(LogError, match=r"topic /map_pose \(source map_pose\) has no messages"):
        read_log(bag)


def test_empty_bag(tmp_path):
    bag = write_bag(tmp_path / "empty", [], "ros2")
    with pytest.raises(LogError, match="empty.*no topic /joint_states"):
        read_log(bag)


def test_time_jump_backwards(tmp_path, rows):
    header = np.array(rows["/imu/data"].header_ns)
    header[100:] -= 5_000_000_000  # the clock jumps back 5 s at message 100
    bag = _bag(tmp_path, _with(rows, "/imu/data", header_ns=header))
    with pytest.raises(LogError, match=r"/imu/data \(source gyro\), field header.stamp: time jumps back 4\.99"):
        read_log(bag)


def test_joint_names_do_not_match(tmp_path, rows):
    bag = _bag(tmp_path, rows)
    with pytest.raises(LogError, match=r"/joint_states \(source encoders\), field name: joint\(s\) rwheel"):
        read_log(bag, _topic_map(encoders={"right_joint": "rwheel"}))


def test_joint_order_and_extra_joints_do_not_matter(tmp_path, rows):
    r = rows["/joint_states"]
    names = [("caster", n[1], n[0]) for n in r.columns["name"]]
    pos = [np.array([0.0, p[1], p[0]]) for p in r.columns["position"]]
    vel = [np.array([9.9, v[1], v[0]]) for v in r.columns["velocity"]]
    shuffled = read_log(_bag(tmp_path, _with(rows, "/joint_states",
                                             columns={"name": names, "position": pos, "velocity": vel})))
    plain = read_log(_bag(tmp_path, rows, "plain"))
    np.testing.assert_array_equal(shuffled.source("encoders").z, plain.source("encoders").z)


@pytest.mark.parametrize("command", ["inspect", "convert"])
def test_cli_reports_bad_bags_without_traceback(tmp_path, capsys, command):
    bag = tmp_path / "corrupt.bag"
    bag.write_bytes(b"not a bag at all")
    argv = [command, str(bag)] + (["-o", str(tmp_path / "out")] if command == "convert" else [])
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert "corrupt.bag" in err and "Traceback" not in err


def test_cli_inspect_names_source_errors(tmp_path, capsys, rows):
    bag = _bag(tmp_path, rows)
    tmap = tmp_path / "map.yaml"
    text = builtin_config("sources", "yape.yaml").read_text().replace("right_wheel_joint", "rwheel")
    tmap.write_text(text)
    assert cli_main(["inspect", str(bag), "--topics", str(tmap), "--robot",
                     str(builtin_config("robots", "yape.yaml"))]) == 2  # a source cannot be read
    out, err = capsys.readouterr()
    assert "encoders" in out and "error" not in out.split("encoders")[0][-5:]
    assert "field name: joint(s) rwheel" in out
    (line,) = err.strip().splitlines()
    assert line.startswith("locbench inspect: error: ") and "source encoders cannot be read" in line


def test_errors_are_locbench_errors():
    assert issubclass(LogError, LocbenchError)
