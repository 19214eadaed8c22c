"""``locbench inspect`` and ``locbench convert``: on the real Husky bag and on small simulated bags."""

from __future__ import annotations

import numpy as np
import pytest

from compare.cli.main import main as cli_main
from compare.io.bag_summary import format_inspection, inspect_log, topic_info
from compare.io.bags import bag_format, read_log, write_bag
from compare.io.config import builtin_config, load_robot_config
from compare.io.convert import convert_bag, infer_format
from compare.sim.simulator import simulate
from fusion.errors import LogError
from tests.data_paths import require


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    sim = simulate(3, "mapping")
    rows = {t: r.take(np.arange(300)) for t, r in sim.topics.items()}
    return write_bag(tmp_path_factory.mktemp("small") / "small", rows.values(), "ros2")


def test_topic_info_gaps_order_repeats():
    ns = (np.array([0.0, 0.1, 0.2, 0.15, 0.3, 0.3, 1.0, 1.1]) * 1e9).astype(np.int64)
    info = topic_info("/x", "t", ns, "header")
    assert info.count == 8 and info.out_of_order == 1 and info.repeated_stamps == 1
    assert info.gap_count == 1 and info.gaps[0][1] == pytest.approx(0.7)
    assert info.max_backward_s == pytest.approx(0.05)


def test_inspect_husky_with_topic_map(capsys):
    bag = require("husky_test1.bag")
    assert cli_main(["inspect", str(bag), "--topics", str(builtin_config("sources", "husky.yaml"))]) == 0
    out = capsys.readouterr().out
    assert "ros1 (bag)" in out and "(395.3 s)" in out
    assert "/imu/data" in out and "sensor_msgs/msg/Imu" in out and "11865" in out
    assert "gyro       (gyro)     <- /imu/data [sensor_msgs/msg/Imu]: 11865 samples" in out
    assert "encoders   (encoders) <- /husky_velocity_controller/odom" in out


def test_inspect_reports_missing_and_wrong_sources(small_bag, tmp_path):
    tmap = tmp_path / "map.yaml"
    tmap.write_text(builtin_config("sources", "yape.yaml").read_text()
                    .replace("/gnss/fix", "/nope").replace("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"))
    ins = inspect_log(small_bag, tmap, load_robot_config())
    status = {s.name: s.status for s in ins.sources}
    assert status == {"encoders": "ok", "gyro": "ok", "gnss": "missing topic", "map_pose": "wrong type"}
    text = format_inspection(ins)
    assert "gnss" in text and "missing topic" in text and "found geometry_msgs/msg/PoseStamped" in text


def test_inspect_mrclam_text():
    require("mrclam", "D6_R1")
    from tests.data_paths import data_dir

    ins = inspect_log(data_dir() / "mrclam" / "D6_R1")
    counts = {t.topic: t.count for t in ins.topics}
    assert counts == {"D6_R1_Odometry.dat": 61785, "D6_R1_Groundtruth.dat": 49241}


def test_inspect_json(small_bag, capsys):
    assert cli_main(["inspect", str(small_bag), "--json"]) == 0
    assert '"/imu/data"' in capsys.readouterr().out


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "ros2"])
def test_convert_round_trip(small_bag, tmp_path, fmt):
    dst = tmp_path / {"ros1": "out.bag", "mcap": "out.mcap", "ros2": "out"}[fmt]
    assert infer_format(dst) == fmt
    result = convert_bag(small_bag, dst)
    assert result.fmt == fmt and result.topics["/imu/data"] == 300
    assert bag_format(dst)[1] == {"ros1": "bag", "mcap": "mcap", "ros2": "sqlite3"}[fmt]
    a, b = read_log(small_bag), read_log(dst)
    for name in a.sources:
        np.testing.assert_array_equal(a.source(name).t, b.source(name).t)
        np.testing.assert_array_equal(a.source(name).z, b.source(name).z)


@pytest.mark.slow
def test_convert_husky_to_mcap_reads_the_same(tmp_path):
    bag = require("husky_test1.bag")
    config = load_robot_config(builtin_config("robots", "husky.yaml"))
    tmap = builtin_config("sources", "husky.yaml")
    assert cli_main(["convert", str(bag), "-o", str(tmp_path / "husky.mcap")]) == 0
    a, b = read_log(bag, tmap, config), read_log(tmp_path / "husky.mcap", tmap, config)
    for name in a.sources:
        np.testing.assert_array_equal(a.source(name).z, b.source(name).z)


def test_convert_errors(small_bag, tmp_path):
    with pytest.raises(LogError, match="exists already"):
        convert_bag(small_bag, small_bag)
    with pytest.raises(LogError, match="must end in .bag"):
        convert_bag(small_bag, tmp_path / "x", "ros1")
    with pytest.raises(LogError, match="no such bag"):
        convert_bag(tmp_path / "missing.bag", tmp_path / "y")
    with pytest.raises(LogError, match="no topic"):
        convert_bag(small_bag, tmp_path / "z", topics=["/nope"])
