"""ROS 1 / ROS 2 (sqlite3, mcap) bags: simulated bags round-trip to the in-memory log."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from compare.cli.main import main as cli_main
from compare.io.bags import FORMATS, bag_format, read_log, sidecar_paths, write_bag
from compare.io.converters import TopicRows
from compare.io.topicmap import TopicMap, load_topic_map
from compare.open_log import open_log
from compare.sim.bags import write_simulated_bags
from compare.sim.simulator import simulate, simulated_log
from fusion.errors import LogError

SEED = 3
#: the tests of the bags written once per format (module fixture `written`): one worker, slow
WRITTEN = pytest.mark.xdist_group("bags_written")


@pytest.fixture(scope="module")
def memory_log():
    return simulated_log(SEED)


@pytest.fixture(scope="module", params=FORMATS)
def written(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"bags_{request.param}")
    (run,) = write_simulated_bags(out, SEED, request.param, runs=("main",))
    return run


def _small_rows(n=50, run="mapping"):
    """The first n messages of each topic of a simulated run."""
    sim = simulate(SEED, run)
    return {topic: rows.take(np.arange(n)) for topic, rows in sim.topics.items()}


@pytest.mark.slow
@WRITTEN
def test_round_trip_equals_in_memory_log(written, memory_log):
    log = read_log(written.bag)  # detects ROS 1 / ROS 2 and the storage itself
    assert log.name == memory_log.name == "yape_main_seed3"
    assert set(log.sources) == set(memory_log.sources)
    for name, mem in memory_log.sources.items():
        got = log.source(name)
        assert got.kind == mem.kind
        np.testing.assert_array_equal(got.t, mem.t)
        tol = 1e-6 if name == "gnss" else 1e-12
        np.testing.assert_allclose(got.z, mem.z, rtol=0, atol=tol)
        if mem.cov is None:
            assert got.cov is None
        else:
            np.testing.assert_allclose(got.cov, mem.cov, rtol=1e-12, atol=1e-15)
    ref, mref = log.reference, memory_log.reference
    np.testing.assert_array_equal(ref.t, mref.t)  # shortest round-trip decimals
    np.testing.assert_allclose(ref.xy, mref.xy, rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.angle(np.exp(1j * (ref.yaw - mref.yaw))), 0.0, atol=1e-9)
    cal, mcal = log.calibration_truth, memory_log.calibration_truth
    for a, b in ((cal.RR, mcal.RR), (cal.RL, mcal.RL), (cal.b, mcal.b)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert log.metadata["format"] == ("ros1" if written.fmt == "ros1" else "ros2")
    assert bag_format(written.bag)[1] == {"ros2": "sqlite3", "mcap": "mcap", "ros1": "bag"}[written.fmt]


@pytest.mark.slow
@WRITTEN
def test_layout_and_sidecars(written):
    assert written.bag.name == ("yape_main_seed3.bag" if written.fmt == "ros1" else "yape_main_seed3")
    tum, calib = sidecar_paths(written.bag)
    assert tum == written.tum and calib == written.calibration
    assert tum.name == "yape_main_seed3.tum" and calib.name == "yape_main_seed3.calibration.csv"
    first = [ln for ln in tum.read_text().splitlines() if not ln.startswith("#")][0].split()
    assert len(first) == 8
    assert calib.read_text().splitlines()[0] == "t,RR,RL,b"


@pytest.mark.slow
@WRITTEN
@pytest.mark.parametrize("written", ["ros2"], indirect=True)
def test_independent_anyreader_check(written):
    """Plain rosbags, not our reader: topics, types, rates, a few message fields."""
    expected = {"/joint_states": ("sensor_msgs/msg/JointState", 100.0), "/imu/data": ("sensor_msgs/msg/Imu", 100.0),
                "/gnss/fix": ("sensor_msgs/msg/NavSatFix", 10.0),
                "/map_pose": ("geometry_msgs/msg/PoseStamped", 20.0)}
    with AnyReader([written.bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        topics = {t: (i.msgtype, i.msgcount) for t, i in reader.topics.items()}
        assert set(topics) == set(expected)
        duration = reader.duration * 1e-9
        assert duration > 400.0
        for topic, (msgtype, rate) in expected.items():
            assert topics[topic][0] == msgtype
            assert topics[topic][1] / duration == pytest.approx(rate, rel=0.02)
        seen = {}
        for conn, _ts, raw in reader.messages():
            if conn.topic not in seen:
                seen[conn.topic] = reader.deserialize(raw, conn.msgtype)
            if len(seen) == 4:
                break
    js = seen["/joint_states"]
    assert {"right_wheel_joint", "left_wheel_joint"} <= set(js.name)
    assert len(js.position) == len(js.velocity) == len(js.name)
    imu = seen["/imu/data"]
    assert imu.orientation_covariance[0] == -1.0 and imu.angular_velocity_covariance[8] > 0
    fix = seen["/gnss/fix"]
    assert fix.status.status == 2 and fix.position_covariance_type == 2
    assert 45.0 < fix.latitude < 46.0 and 9.0 < fix.longitude < 10.0
    assert seen["/map_pose"].header.frame_id == "map"


def test_open_log_on_a_bag(tmp_path):
    bag = write_bag(tmp_path / "small_mcap", _small_rows().values(), "mcap")
    log = open_log(str(bag))
    assert log.name == "small_mcap" and log.metadata["storage"] == "mcap"
    np.testing.assert_array_equal(log.source("encoders").z, read_log(bag).source("encoders").z)
    # a file inside the rosbag2 folder maps to the folder
    inner = next(bag.glob("*.mcap"))
    np.testing.assert_array_equal(read_log(inner).source("map_pose").z, log.source("map_pose").z)


@pytest.mark.parametrize("fmt", FORMATS)
def test_small_bag_reader_features(tmp_path, fmt):
    rows = _small_rows()
    # extra joints, another order
    js = rows["/joint_states"]
    n = len(js)
    names = [("caster_joint", "right_wheel_joint", "left_wheel_joint")] * n
    vel = np.column_stack([np.full(n, 7.0), js.columns["velocity"][:, 1], js.columns["velocity"][:, 0]])
    rows["/joint_states"] = TopicRows(js.topic, js.msgtype, js.header_ns, js.receive_ns,
                                      {"name": names, "position": vel, "velocity": vel}, js.frame_id)
    suffix = ".bag" if fmt == "ros1" else ""
    bag = write_bag(tmp_path / f"small{suffix}", rows.values(), fmt)
    log = read_log(bag)
    assert log.reference is None and log.calibration_truth is None
    np.testing.assert_array_equal(log.source("encoders").z[:, 0], js.columns["velocity"][:, 1])  # right
    np.testing.assert_array_equal(log.source("encoders").z[:, 1], js.columns["velocity"][:, 0])  # left
    # receive stamps instead of header stamps
    data = {"stamp": "receive", "sources": {"gyro": {"topic": "/imu/data", "type": "sensor_msgs/Imu"}}}
    log_r = read_log(bag, TopicMap.from_mapping(data))
    np.testing.assert_allclose(log_r.source("gyro").t - log.source("gyro").t, 0.0045, atol=0.0035)
    assert list(log_r.sources) == ["gyro"]


def test_missing_topic_and_wrong_type(tmp_path):
    rows = _small_rows()
    del rows["/imu/data"]
    bag = write_bag(tmp_path / "no_imu", rows.values(), "ros2")
    with pytest.raises(LogError) as err:
        read_log(bag)
    assert str(bag) in str(err.value) and "/imu/data" in str(err.value)
    tmap = load_topic_map()
    data = {"sources": {"map_pose": {"topic": "/gnss/fix", "type": "geometry_msgs/msg/PoseStamped"}}}
    with pytest.raises(LogError) as err:
        read_log(bag, TopicMap.from_mapping(data))
    msg = str(err.value)
    assert "/gnss/fix" in msg and "geometry_msgs/msg/PoseStamped" in msg and "sensor_msgs/msg/NavSatFix" in msg
    assert tmap.sources["gyro"].topic == "/imu/data"


def test_missing_joint_in_a_bag(tmp_path):
    rows = _small_rows(5)
    js = rows["/joint_states"]
    rows["/joint_states"] = TopicRows(js.topic, js.msgtype, js.header_ns, js.receive_ns,
                                      {"name": [("wheel_a", "wheel_b")] * 5, "position": js.columns["position"],
                                       "velocity": js.columns["velocity"]})
    bag = write_bag(tmp_path / "joints", rows.values(), "ros2")
    with pytest.raises(LogError) as err:
        read_log(bag)
    assert "/joint_states" in str(err.value) and "wheel_a" in str(err.value)


def test_bad_paths(tmp_path):
    with pytest.raises(LogError, match="no such bag"):
        read_log(tmp_path / "absent")
    rows = _small_rows(5)
    write_bag(tmp_path / "b", rows.values(), "ros2")
    with pytest.raises(LogError, match="exists"):
        write_bag(tmp_path / "b", rows.values(), "ros2")
    with pytest.raises(LogError, match="format"):
        write_bag(tmp_path / "c", rows.values(), "ros3")


@pytest.mark.slow
def test_cli_simulate(tmp_path, capsys):
    out = tmp_path / "sim"
    assert cli_main(["simulate", "--seed", "3", "-o", str(out), "--run", "mapping", "--format", "ros1"]) == 0
    text = capsys.readouterr().out
    assert "yape_mapping_seed3.bag" in text and "/gnss/fix" in text and "RR" in text
    assert (out / "yape_mapping_seed3.bag").is_file()
    assert (out / "yape_mapping_seed3.tum").is_file() and (out / "yape_mapping_seed3.calibration.csv").is_file()
    assert cli_main(["simulate", "--seed", "3", "-o", str(out), "--run", "mapping", "--format", "ros1"]) == 2
    assert "exists" in capsys.readouterr().err
    assert cli_main(["simulate", "--seed", "3", "-o", str(out), "--run", "mapping", "--format", "ros1",
                     "--force"]) == 0
    log = read_log(out / "yape_mapping_seed3.bag")
    mem = simulated_log(3, "mapping")
    np.testing.assert_allclose(log.source("gnss").z, mem.source("gnss").z, atol=1e-6)
