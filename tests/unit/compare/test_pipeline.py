"""compare.harness.comparison: one case -> the results.json schema; identical ticks; resolved config."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping

import numpy as np
import pytest
import yaml

from compare.harness.comparison import GroupSpec, RunSpec, calibration_modes, run_groups
from compare.io.config import builtin_config, load_robot_config
from compare.io.converters import CONVERTERS
from compare.io.topicmap import TopicMap, load_topic_map
from compare.log import crop_log
from compare.open_log import open_log
from compare.report.resolved_config import write_resolved_config
from compare.report.results import check_results_entry, results_document
from compare.scenarios.scenario import Scenario, builtin_scenario, builtin_scenario_names, load_scenario, resolve_scenario
from fusion.config import EstimatorSettings, LogLimits, RobotConfig, RobustLoss, SourceConfig, Transform2D
from fusion.errors import ConfigError

SHORT_S = 60.0


@pytest.fixture(scope="module")
def short_log():
    return crop_log(open_log("sim:0"), SHORT_S)


#: the tests of the module fixture `groups`: one worker computes it
GROUPS = pytest.mark.xdist_group("pipeline_groups")


@pytest.fixture(scope="module")
def groups(short_log):
    outage = Scenario.from_mapping({"name": "short_outage", "experiment": "E3", "operations": [
        {"outage": {"sources": ["gnss", "map_pose"], "start_s": 30.0, "duration_s": 20.0}}]})
    e1 = resolve_scenario("e1_gnss_only")
    runs = (RunSpec("ekf", True), RunSpec("ekf", False), RunSpec("dead-reckoning", False))
    return run_groups([GroupSpec(short_log, outage, runs, "E3"), GroupSpec(short_log, e1, runs[:2], "E1")])


@GROUPS
def test_schema_of_every_entry(groups):
    doc = json.loads(json.dumps(results_document(groups, {"versions": {}}), allow_nan=False))
    assert len(doc["runs"]) == 5
    for entry in doc["runs"]:
        check_results_entry(entry)
        assert isinstance(entry["log"], str) and isinstance(entry["scenario"], str)
        assert isinstance(entry["estimator"], str) and isinstance(entry["calibration"], bool)
        assert entry["experiment"] in ("E1", "E3")
        m = entry["metrics"]
        for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "nees_mean",
                    "realtime_factor"):
            assert isinstance(m[key], float), key
        assert set(m["step_time_us"]) >= {"mean", "p50", "p99", "max"}
        assert all(isinstance(v, float) for v in m["step_time_us"].values())
        assert isinstance(m["outage"], list)
        for w in m["outage"]:
            for key in ("t0", "t1", "distance_m", "drift_m", "yaw_drift_deg"):
                assert isinstance(w[key], float), key
        assert m["reference"] == "ground_truth"
        assert "vs_gnss" in m and "vs_map_pose" in m
    e3 = [e for e in doc["runs"] if e["experiment"] == "E3"]
    assert all(len(e["metrics"]["outage"]) == 1 and e["metrics"]["outage"][0]["t0"] == pytest.approx(30.0)
               for e in e3)


@GROUPS
def test_every_estimator_of_a_group_gets_the_identical_ticks(groups):
    for g in groups:
        assert len({c.ticks_sha1 for c in g.cases}) == 1
        assert all(c.ticks_sha1 == g.ticks_sha1 and c.t.size == g.ticks for c in g.cases)


@GROUPS
def test_withheld_source_is_not_fused_and_is_a_reference(groups):
    g = groups[1]
    assert "map_pose" not in g.cases[0].fused
    ekf = g.cases[0]
    # GNSS only: the estimator initializes from GNSS and tracks the truth closely
    assert ekf.metrics.position_rmse_m < 0.5
    assert ekf.metrics.vs["map_pose"].yaw_deg.median < 5.0


@pytest.mark.slow
def test_parallel_results_equal_sequential(short_log):
    scen = resolve_scenario("nominal")
    specs = [GroupSpec("sim:0", scen, (RunSpec("dead-reckoning", False),)),
             GroupSpec("sim:0", resolve_scenario("e1_map_only"), (RunSpec("dead-reckoning", False),))]
    seq = run_groups(specs, workers=1)
    par = run_groups(specs, workers=2)
    for a, b in zip(seq, par):
        assert a.scenario.name == b.scenario.name
        assert a.cases[0].metrics.position_rmse_m == b.cases[0].metrics.position_rmse_m


def assert_same(loaded, expected, where="config"):
    """Every field of two (nested) config objects is equal: dataclasses field by field (fields with
    compare=False excepted), mappings key by key, arrays and sequences element by element."""
    if dataclasses.is_dataclass(expected):
        assert type(loaded) is type(expected), f"{where}: {type(loaded).__name__} != {type(expected).__name__}"
        for f in dataclasses.fields(expected):
            if f.compare:
                assert_same(getattr(loaded, f.name), getattr(expected, f.name), f"{where}.{f.name}")
    elif isinstance(expected, Mapping):
        assert isinstance(loaded, Mapping) and list(loaded) == list(expected), f"{where}: keys {list(loaded)}"
        for key in expected:
            assert_same(loaded[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, np.ndarray | list | tuple):
        assert len(loaded) == len(expected), f"{where}: length {len(loaded)} != {len(expected)}"
        for i, (a, b) in enumerate(zip(loaded, expected)):
            assert_same(a, b, f"{where}[{i}]")
    else:
        assert type(loaded) is type(expected) or {type(loaded), type(expected)} <= {int, float, np.float64}, \
            f"{where}: {loaded!r} ({type(loaded).__name__}) != {expected!r} ({type(expected).__name__})"
        assert loaded == expected, f"{where}: {loaded!r} != {expected!r}"


def _changed(value, where):
    """A valid value that differs from ``value`` (so a field the writer drops cannot round-trip by its default)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, float):
        return 0.9 * value + 0.001 if value > 0 else value - 0.25 if value < 0 else 0.25
    if isinstance(value, int):
        return value + 1
    if isinstance(value, str):
        return value + "_changed"
    raise AssertionError(f"{where}: no variant for {value!r}")


def changed_dataclass(obj, where, keep=()):
    values = {f.name: _changed(getattr(obj, f.name), f"{where}.{f.name}")
              for f in dataclasses.fields(obj) if f.init and f.name not in keep}
    return dataclasses.replace(obj, **values)


def changed_robot(robot: RobotConfig) -> RobotConfig:
    """The robot with every field changed: geometry, noise, estimator settings, every source's model,
    rate and gate, and the frame transform."""
    geometry = changed_dataclass(robot.geometry, "geometry")
    sources = {}
    for i, (name, src) in enumerate(robot.sources.items()):
        model = changed_dataclass(src.model, name, keep=("track_width_m",))
        if hasattr(model, "track_width_m"):  # the gyro's track is the geometry's (not a key of its own)
            model = dataclasses.replace(model, track_width_m=geometry.track_width_m)
        rate = 7.5 if src.rate_hz is None else src.rate_hz + 1.0
        if i % 2:  # the long form of a robust loss on every other source, the gate's short form on the rest
            sources[name] = SourceConfig(name, model, rate_hz=rate, robust=RobustLoss("cauchy", k=3.25 + i))
        else:
            sources[name] = SourceConfig(name, model, rate_hz=rate, gate_probability=0.95 if src.gate_probability is None
                                         else 0.5 * src.gate_probability)
    calibrate = ("radii", "bias", "track") if robot.estimator.calibrate != ("radii", "bias", "track") else ("radii",)
    estimator = EstimatorSettings(rate_hz=robot.estimator.rate_hz + 15.0, calibrate=calibrate,
                                  initial_sigma=robot.estimator.initial_sigma * 0.5, initial_sigma_track_m=0.0625,
                                  late_measurements="drop", history_s=robot.estimator.history_s + 0.5)
    return RobotConfig(robot.name + "_changed", geometry, changed_dataclass(robot.process_noise, "process_noise"),
                       estimator, sources, Transform2D(12.5, -3.25, 0.75),
                       changed_dataclass(LogLimits(max_wheel_speed_rad_s=20.0), "limits"))


#: one source per converter, each option away from its default
EVERY_CONVERTER = {"stamp": "receive", "sources": {
    "encoders": {"topic": "/joints", "type": "sensor_msgs/msg/JointState", "right_joint": "r", "left_joint": "l"},
    "gyro": {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "use_covariance": True, "stamp": "header",
             "mounting": {"roll_rad": 0.1, "pitch_rad": -0.2, "yaw_rad": 1.5}},
    "gnss": {"topic": "/fix", "type": "sensor_msgs/msg/NavSatFix", "use_covariance": False, "min_status": 1,
             "datum": {"lat_deg": 45.5, "lon_deg": 9.25, "alt_m": 120.5}},
    "map_pose": {"topic": "/pose", "type": "geometry_msgs/msg/PoseStamped"},
    "amcl_pose": {"topic": "/amcl", "type": "geometry_msgs/msg/PoseWithCovarianceStamped", "use_covariance": False},
    "odom": {"topic": "/odom", "type": "nav_msgs/msg/Odometry", "track_width_m": 0.75, "use_covariance": True},
}}


def test_every_converter_of_the_topic_map_is_exercised():
    tmap = TopicMap.from_mapping(EVERY_CONVERTER)
    assert {s.msgtype for s in tmap.sources.values()} == set(CONVERTERS)


@pytest.mark.parametrize("robot_file, topic_map", [
    ("yape.yaml", builtin_config("sources", "yape.yaml")),
    ("husky.yaml", builtin_config("sources", "husky.yaml")),
    ("mrclam.yaml", EVERY_CONVERTER),
    ("yape.yaml", None),
])
@pytest.mark.parametrize("variant", ["as configured", "every field changed"])
def test_resolved_config_round_trips(tmp_path, robot_file, topic_map, variant):
    """What write_resolved_config writes loads back to the very same robot config, topic map and scenarios."""
    robot = load_robot_config(builtin_config("robots", robot_file))
    if variant != "as configured":
        robot = changed_robot(robot)
    tmap = None
    if isinstance(topic_map, dict):
        tmap = TopicMap.from_mapping(topic_map)
    elif topic_map is not None:
        tmap = load_topic_map(topic_map)
    scenarios = [builtin_scenario(name) for name in builtin_scenario_names()]
    if variant != "as configured":
        scenarios = [dataclasses.replace(s, name=f"{s.name}_changed", seed=s.seed + 7, description=s.description + "!",
                                         experiment="E2" if s.experiment != "E2" else None) for s in scenarios]
    extra = {"seeds": [0, 3], "quick": True, "radius_errors": [-0.01, 0.005]}
    written = write_resolved_config(tmp_path, robot, tmap, scenarios + scenarios[:1], extra)

    assert_same(load_robot_config(tmp_path / "robot.yaml"), robot, "robot")
    if tmap is None:
        assert not (tmp_path / "topic_map.yaml").exists()
    else:
        again = load_topic_map(tmp_path / "topic_map.yaml")
        assert again.path == str(tmp_path / "topic_map.yaml")  # the only field that may differ: where it was read
        assert_same(dataclasses.replace(again, path=tmap.path), tmap, "topic_map")
    files = sorted((tmp_path / "scenarios").glob("*.yaml"))
    assert [p.stem for p in files] == sorted(s.name for s in scenarios)
    for s in scenarios:
        assert_same(load_scenario(tmp_path / "scenarios" / f"{s.name}.yaml"), s, f"scenario {s.name}")
    assert yaml.safe_load((tmp_path / "run.yaml").read_text()) == extra
    assert sorted(written) == sorted([tmp_path / "robot.yaml", tmp_path / "run.yaml", *files]
                                     + ([tmp_path / "topic_map.yaml"] if tmap is not None else []))


def test_round_trip_check_sees_a_dropped_field(tmp_path):
    """The comparison above fails when the writer loses a field (here: a gate the loader defaults to None)."""
    robot = changed_robot(load_robot_config())
    write_resolved_config(tmp_path, robot, None, [])
    data = yaml.safe_load((tmp_path / "robot.yaml").read_text())
    del data["sources"]["gnss"]["gate_probability"]
    with pytest.raises(AssertionError, match=r"robot\.sources\.gnss\.gate_probability"):
        assert_same(RobotConfig.from_mapping(data, "edited"), robot, "robot")


def test_bad_inputs_raise():
    with pytest.raises(ConfigError):
        resolve_scenario("no_such_scenario")
    with pytest.raises(ConfigError):
        calibration_modes("sometimes")
    assert calibration_modes("both") == (True, False)
