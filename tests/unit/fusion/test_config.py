"""Robot config loading: clear errors naming the file and the key."""

import pytest
import yaml

from compare.io.config import builtin_config, load_robot_config
from fusion import ConfigError


def write_variant(tmp_path, mutate):
    data = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    mutate(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_builtin_config_loads():
    config = load_robot_config()
    assert set(config.sources) == {"encoders", "gyro", "gnss", "map_pose"}
    assert config.estimator.rate_hz == 60.0
    assert config.sources["gyro"].model.track_width_m == config.geometry.track_width_m


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda d: d["geometry"].update(wheel_radius_rigth_m=0.1), ["geometry", "wheel_radius_rigth_m", "unknown"]),
        (lambda d: d.update(colour="red"), ["colour", "unknown"]),
        (lambda d: d["sources"]["gnss"].update(sigma_m="small"), ["sources.gnss.sigma_m", "number"]),
        (lambda d: d["sources"]["gyro"].update(sigma_rad_s=-0.1), ["sources.gyro", "sigma_rad_s", "positive"]),
        (lambda d: d["geometry"].pop("track_width_m"), ["geometry", "missing", "track_width_m"]),
        (lambda d: d["sources"]["gnss"].update(kind="lidar"), ["sources.gnss.kind", "lidar"]),
        (lambda d: d["sources"]["encoders"].pop("kind"), ["sources.encoders", "kind"]),
        (lambda d: d["process_noise"].update(wR=-1.0), ["process_noise", "wR"]),
        (lambda d: d["estimator"].update(calibration="yes"), ["estimator.calibration", "true or false"]),
        (lambda d: d["estimator"]["initial_sigma"].update(psi=0.0), ["initial_sigma.psi"]),
        (lambda d: d["geometry"].update(track_width_m=0.0), ["geometry", "track_width_m"]),
        (lambda d: d["sources"]["gnss"].update(gate_probability=1.5), ["gate_probability"]),
        (lambda d: d.update(sources={}), ["sources"]),
    ],
)
def test_bad_config_names_file_and_key(tmp_path, mutate, words):
    path = write_variant(tmp_path, mutate)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message, message


def test_invalid_yaml_names_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml"):
        load_robot_config(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot_config(tmp_path / "nope.yaml")


def test_include_merges_frames(tmp_path):
    base = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    base.pop("frames", None)
    base["include"] = ["alignment.yaml"]
    (tmp_path / "alignment.yaml").write_text("frames:\n  T_work_enu: {x_m: 1.5, y_m: -2.0, yaw_rad: 0.3}\n")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(base))
    config = load_robot_config(tmp_path / "robot.yaml")
    assert (config.T_work_enu.x_m, config.T_work_enu.y_m, config.T_work_enu.yaw_rad) == (1.5, -2.0, 0.3)


def test_include_conflict_is_an_error(tmp_path):
    base = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    base["include"] = "alignment.yaml"
    (tmp_path / "alignment.yaml").write_text("frames:\n  T_work_enu: {x_m: 1.5, y_m: -2.0, yaw_rad: 0.3}\n")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match=r"robot.yaml: key 'frames.T_work_enu.x_m' is also set in .*alignment.yaml"):
        load_robot_config(tmp_path / "robot.yaml")


def test_include_merges_mappings_key_by_key(tmp_path):
    """A tuned file may add estimator.calibrate to the robot file's estimator section; the same key twice is
    still an error."""
    base = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    base["estimator"].pop("calibration", None)
    base["include"] = ["calibration.yaml"]
    (tmp_path / "calibration.yaml").write_text("estimator:\n  calibrate: [track]\n")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(base))
    config = load_robot_config(tmp_path / "robot.yaml")
    assert config.calibrate == ("track",)
    assert config.estimator.rate_hz == base["estimator"]["rate_hz"]  # the robot file's keys stay
    base["estimator"]["calibrate"] = ["radii"]
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match="'estimator.calibrate' is also set"):
        load_robot_config(tmp_path / "robot.yaml")


def test_includes_nest(tmp_path):
    """robot.yaml -> geometry.yaml -> frames.yaml: the innermost file's keys reach the config."""
    base = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    base.pop("frames", None)
    geometry = base.pop("geometry")
    base["include"] = "geometry.yaml"
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(base))
    (tmp_path / "geometry.yaml").write_text(yaml.safe_dump({"include": ["sub/frames.yaml"], "geometry": geometry}))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "frames.yaml").write_text("frames:\n  T_work_enu: {x_m: 1.5, y_m: -2.0, yaw_rad: 0.3}\n")
    config = load_robot_config(tmp_path / "robot.yaml")
    assert config.T_work_enu.x_m == 1.5
    assert config.geometry.track_width_m == geometry["track_width_m"]


def test_an_include_cycle_is_an_error_naming_the_chain(tmp_path):
    (tmp_path / "a.yaml").write_text("include: b.yaml\nname: a\n")
    (tmp_path / "b.yaml").write_text("include: [a.yaml]\nlimits: {}\n")
    with pytest.raises(ConfigError) as info:
        load_robot_config(tmp_path / "a.yaml")
    assert str(info.value) == f"{tmp_path / 'a.yaml'}: include cycle: a.yaml includes b.yaml includes a.yaml"


def test_a_self_include_is_an_error(tmp_path):
    (tmp_path / "a.yaml").write_text("include: ./a.yaml\nname: a\n")
    with pytest.raises(ConfigError, match="include cycle: a.yaml includes a.yaml$"):
        load_robot_config(tmp_path / "a.yaml")


def test_a_cycle_below_the_first_file_names_only_the_cycle(tmp_path):
    (tmp_path / "top.yaml").write_text("include: b.yaml\n")
    (tmp_path / "b.yaml").write_text("include: c.yaml\n")
    (tmp_path / "c.yaml").write_text("include: b.yaml\n")
    with pytest.raises(ConfigError, match="top.yaml: include cycle: b.yaml includes c.yaml includes b.yaml$"):
        load_robot_config(tmp_path / "top.yaml")


def test_a_missing_include_names_the_including_file(tmp_path):
    (tmp_path / "a.yaml").write_text("include: nope.yaml\n")
    with pytest.raises(ConfigError, match=r"a.yaml: include 'nope.yaml': no such file"):
        load_robot_config(tmp_path / "a.yaml")


def test_a_topic_map_may_include_another(tmp_path):
    from compare.io.topicmap import load_topic_map

    whole = yaml.safe_load(builtin_config("sources", "yape.yaml").read_text())
    gnss = whole["sources"].pop("gnss")
    (tmp_path / "topics.yaml").write_text(yaml.safe_dump({**whole, "include": "gnss.yaml"}))
    (tmp_path / "gnss.yaml").write_text(yaml.safe_dump({"sources": {"gnss": gnss}}))
    included, whole_map = load_topic_map(tmp_path / "topics.yaml"), load_topic_map(builtin_config("sources", "yape.yaml"))
    assert included.sources == whole_map.sources and included.sources["gnss"].topic == "/gnss/fix"
    (tmp_path / "gnss.yaml").write_text("include: topics.yaml\n")
    with pytest.raises(ConfigError, match="topics.yaml includes gnss.yaml includes topics.yaml"):
        load_topic_map(tmp_path / "topics.yaml")
