"""Generic text/CSV logs (issue 13 item 7): column maps, conversions, reading rules, errors, TUC and MRCLAM."""

from __future__ import annotations

import json
import math

import numpy as np
import pymap3d
import pytest
import yaml

from compare.cli.main import main as cli_main
from compare.io.config import builtin_config, load_robot_config
from compare.io.csvlog import CsvLogMap, read_csv_log
from compare.io.textlog import mrclam_column_map, read_mrclam
from compare.io.texttable import read_table
from compare.io.topicmap import load_topic_map, topic_map_from_mapping
from compare.open_log import open_log
from fusion.errors import ConfigError, LogError
from fusion.model import DiffDriveModel
from tests.data_paths import data_dir, require

YAPE = load_robot_config()  # encoders, gyro, gnss, map_pose; T_work_enu rotated 35 deg and shifted
DATUM = {"lat_deg": 45.4781, "lon_deg": 9.2273, "alt_m": 122.0}


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _cmap(data):
    return CsvLogMap.from_mapping(data, where="test map")


def _log_files(tmp_path):
    """A small robot in four CSV files (header, comma) plus a tagged whitespace ground-truth file."""
    t = np.round(np.arange(0.0, 2.0, 0.1), 3)
    _write(tmp_path / "run_wheels.csv", ["time_ms,right_rpm,left_rpm"] +
           [f"{1000 * ti:.0f},{60 + 10 * ti:.6f},{55 - 5 * ti:.6f}" for ti in t])
    _write(tmp_path / "run_gyro.csv", ["t,wz_deg_s,sd"] + [f"{ti},{30 * ti:.6f},0.5" for ti in t])
    _write(tmp_path / "run_fix.csv", ["t,lat,lon,var_n,var_e"] +
           [f"{ti},{45.4781 + 1e-5 * ti:.9f},{9.2273 + 2e-5 * ti:.9f},0.25,0.36" for ti in t[::5]])
    _write(tmp_path / "run_gt.txt", ["# tag t values"] +
           [f"xy {ti} {ti * 2:.6f} {-ti:.6f}" for ti in t] + [f"heading {ti} {10 * ti:.6f}" for ti in t])
    return t


def _full_map():
    return {
        "format": "csv", "delimiter": ",", "header": True,
        "sources": {
            "encoders": {"file": "{log}_wheels.csv", "time": "time_ms", "columns": {"right": "right_rpm", "left": 3},
                         "units": {"time": "ms", "right": "rpm", "left": "rpm"}},
            "gyro": {"file": "{log}_gyro.csv", "time": 1, "columns": {"w": 2}, "covariance": {"w": 3},
                     "covariance_is": "sigma", "units": {"w": "deg/s"}},
            "gnss": {"file": "{log}_fix.csv", "time": 1, "columns": {"lat": 2, "lon": 3},
                     "covariance": {"lat": 4, "lon": 5}, "datum": DATUM},
            "map_pose": {"from_reference": {"rate_hz": 2.0, "sigma_xy_m": 0.1, "sigma_yaw_rad": 0.05, "seed": 3}},
        },
        "reference": {"file": "{log}_gt.txt", "delimiter": "whitespace", "header": False, "time": 2,
                      "parts": [{"line_type": "xy", "columns": {"x": 3, "y": 4}},
                                {"line_type": "heading", "columns": {"yaw": 3}}], "units": {"yaw": "deg"}},
    }


def test_every_kind_in_its_units_and_frames(tmp_path):
    t = _log_files(tmp_path)
    log = read_csv_log(tmp_path / "run", _cmap(_full_map()), YAPE)
    assert log.name == "run" and set(log.sources) == {"encoders", "gyro", "gnss", "map_pose"}
    enc = log.source("encoders")
    np.testing.assert_allclose(enc.t, t, atol=1e-12)
    np.testing.assert_allclose(enc.z[:, 0], (60 + 10 * t) * 2 * math.pi / 60, rtol=1e-12)
    np.testing.assert_allclose(enc.z[:, 1], (55 - 5 * t) * 2 * math.pi / 60, rtol=1e-12)
    assert enc.cov is None
    gyro = log.source("gyro")
    np.testing.assert_allclose(gyro.z[:, 0], np.radians(30 * t), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gyro.cov[:, 0, 0], np.radians(0.5) ** 2, rtol=1e-12)  # a sigma in deg/s, squared
    gnss = log.source("gnss")
    lat, lon = 45.4781 + 1e-5 * t[::5], 9.2273 + 2e-5 * t[::5]
    e, n, _ = pymap3d.geodetic2enu(lat, lon, np.zeros_like(lat), DATUM["lat_deg"], DATUM["lon_deg"], DATUM["alt_m"])
    T = YAPE.T_work_enu
    np.testing.assert_allclose(gnss.z, T.apply(np.column_stack([e, n])), atol=1e-6)
    R = T.rotation
    np.testing.assert_allclose(gnss.cov[0], R @ np.diag([0.36, 0.25]) @ R.T, rtol=1e-12)  # ENU: east, north
    ref = log.reference
    np.testing.assert_allclose(ref.xy, np.column_stack([2 * t, -t]), atol=1e-12)
    np.testing.assert_allclose(ref.yaw, np.radians(10 * t), atol=1e-12)
    pose = log.source("map_pose")
    np.testing.assert_allclose(pose.t, t[::5], atol=1e-12)  # 2 Hz from a 10 Hz reference
    assert 0.0 < np.abs(pose.z[:, 0] - 2 * pose.t).max() < 0.5
    np.testing.assert_allclose(pose.cov[0], np.diag([0.01, 0.01, 0.0025]))
    assert log.metadata["from_reference"]["map_pose"]["seed"] == 3
    again = read_csv_log(tmp_path / "run", _cmap(_full_map()), YAPE)
    np.testing.assert_array_equal(again.source("map_pose").z, pose.z)  # seeded


def test_body_twist_becomes_wheel_speeds_with_its_covariance(tmp_path):
    t = np.arange(0.0, 1.0, 0.1)
    v, w = 0.5 + t, 0.3 - t
    _write(tmp_path / "odo.txt", [f"odom2 {a} {b} 0.01 {c} 0.0025 0.0025 0.0001" for a, b, c in zip(t, v, w)] +
           ["loop 0.1 0.5 0.9"])
    data = {"format": "csv", "sources": {"encoders": {
        "file": "odo.txt", "line_type": "odom2", "fields": 8, "time": 2, "columns": {"v": 3, "w": 5},
        "covariance": {"v": 6, "w": 8}, "track_width_m": 0.5}}}
    log = read_csv_log(tmp_path, _cmap(data), YAPE)  # a folder as the log: file relative to it
    g = YAPE.geometry
    model = DiffDriveModel(type(g)(**{**g.__dict__, "track_width_m": 0.5}))
    wR, wL = model.wheel_speeds_from_body(v, w)
    enc = log.source("encoders")
    np.testing.assert_allclose(enc.z, np.column_stack([wR, wL]), rtol=1e-12)
    J = np.array([[1 / g.wheel_radius_right_m, 0.25 / g.wheel_radius_right_m],
                  [1 / g.wheel_radius_left_m, -0.25 / g.wheel_radius_left_m]])
    np.testing.assert_allclose(enc.cov[3], J @ np.diag([0.0025, 0.0001]) @ J.T, rtol=1e-12)


def test_local_gnss_and_pose_columns_and_arrival(tmp_path):
    _write(tmp_path / "abs.csv", ["0.0,1.0,2.0,90,0.3", "0.5,1.5,2.5,-270,0.9", "1.0,2.0,3.0,190,1.05"])
    data = {"format": "csv", "delimiter": ",", "sources": {
        "gnss": {"file": "abs.csv", "time": 1, "columns": {"x": 2, "y": 3}, "arrival": 5},
        "map_pose": {"file": "abs.csv", "time": 1, "columns": {"x": 2, "y": 3, "yaw": 4}, "units": {"yaw": "deg"},
                     "frame": "work"}}}
    log = read_csv_log(tmp_path / "abs.csv", _cmap(data), YAPE)  # a file as the log: its folder
    gnss, pose = log.source("gnss"), log.source("map_pose")
    np.testing.assert_allclose(gnss.z, YAPE.T_work_enu.apply(np.array([[1.0, 2.0], [1.5, 2.5], [2.0, 3.0]])))
    np.testing.assert_allclose(gnss.t_arrival_s, [0.3, 0.9, 1.05])
    assert pose.t_arrival_s is None
    np.testing.assert_allclose(pose.z[:, :2], [[1.0, 2.0], [1.5, 2.5], [2.0, 3.0]])  # a pose is not re-framed
    np.testing.assert_allclose(pose.z[:, 2], [math.pi / 2, math.pi / 2, math.radians(-170)], atol=1e-12)


def test_reading_rules_sort_and_drop_with_counts(tmp_path):
    _write(tmp_path / "g.txt", ["0.2 0.2", "0.1 0.1", "0.3 0.3", "0.3 0.3", "0.4 nan", "0.5 0.5", "0.5 0.7"])
    _write(tmp_path / "r.txt", ["a 0.1 1 2", "a 0.2 1 2", "a 0.3 1 2", "b 0.1 0", "b 0.3 0", "b 0.4 0"])
    data = {"format": "csv", "sources": {"gyro": {"file": "g.txt", "time": 1, "columns": {"w": 2}}},
            "reference": {"file": "r.txt", "time": 2, "parts": [{"line_type": "a", "columns": {"x": 3, "y": 4}},
                                                               {"line_type": "b", "columns": {"yaw": 3}}]}}
    log = read_csv_log(tmp_path, _cmap(data), YAPE)
    np.testing.assert_array_equal(log.source("gyro").t, [0.1, 0.2, 0.3, 0.5])
    np.testing.assert_array_equal(log.source("gyro").z[:, 0], [0.1, 0.2, 0.3, 0.5])  # the first row of 0.5 kept
    assert log.metadata["dropped"]["gyro"] == {"non-finite w": 1, "duplicate row": 1, "conflicting duplicate stamp": 1}
    np.testing.assert_array_equal(log.reference.t, [0.1, 0.3])  # joined on equal stamps
    assert log.metadata["dropped"]["reference"] == {"no matching stamp in another part": 2}


@pytest.mark.parametrize("lines, fields, message", [
    (["0.0 1.0", "0.1"], None, r"g.txt:2, column 2 \(w\): missing; the line has 1 fields"),
    (["0.0 1.0", "# note", "0.2 x1"], None, r"g.txt:3, column 2 \(w\): not a number: 'x1'"),
    (["0.0 1.0 5", "0.1 1.0"], 3, r"g.txt:2: expected 3 fields \(lines\), got 2"),
    (["# only comments"], None, r"g.txt: no data lines"),
])
def test_bad_lines_name_the_file_line_and_column(tmp_path, lines, fields, message):
    _write(tmp_path / "g.txt", lines)
    spec = {"file": "g.txt", "time": 1, "columns": {"w": 2}} | ({"fields": fields} if fields else {})
    with pytest.raises(LogError, match=message):
        read_csv_log(tmp_path, _cmap({"format": "csv", "sources": {"gyro": spec}}), YAPE)


def test_missing_file_and_header_name(tmp_path):
    with pytest.raises(LogError, match=r"nope_g.txt: no such file \(test map: sources.gyro; file: '\{log\}_g.txt'\)"):
        read_csv_log(tmp_path / "nope", _cmap({"format": "csv", "sources": {"gyro": {
            "file": "{log}_g.txt", "time": 1, "columns": {"w": 2}}}}), YAPE)
    _write(tmp_path / "h.csv", ["t,wz", "0,1"])
    with pytest.raises(LogError, match=r"h.csv: no column named 'w_z' \(w\); the header has t, wz"):
        read_csv_log(tmp_path, _cmap({"format": "csv", "header": True, "delimiter": ",", "sources": {"gyro": {
            "file": "h.csv", "time": "t", "columns": {"w": "w_z"}}}}), YAPE)


@pytest.mark.parametrize("change, message", [
    (lambda s: s.update(units={"w": "rad/min"}), r"sources.gyro.units.w: unknown unit 'rad/min'; rate units: rad/s"),
    (lambda s: s.update(units={"v": "m/s"}), r"sources.gyro.units.v: not a role of this source"),
    (lambda s: s.update(columns={"w": 0}), r"sources.gyro.columns.w: columns count from 1"),
    (lambda s: s.update(columns={"w": "wz"}), r"column 'wz' by name needs header: true"),
    (lambda s: s.update(covariance={"x": 3}), r"sources.gyro.covariance.x: not a value role"),
    (lambda s: s.update(delimiter="::"), r"sources.gyro.delimiter must be 'whitespace' or one character"),
    (lambda s: s.update(colums={"w": 2}), r"sources.gyro.*colums"),
    (lambda s: s.pop("time"), r"sources.gyro.*time"),
])
def test_config_errors_name_the_key(change, message):
    spec = {"file": "g.txt", "time": 1, "columns": {"w": 2}}
    change(spec)
    with pytest.raises(ConfigError, match=message):
        _cmap({"format": "csv", "sources": {"gyro": spec}})


def test_roles_must_fit_the_robot_configs_kind(tmp_path):
    _write(tmp_path / "g.txt", ["0.0 1.0 2.0"])
    cmap = _cmap({"format": "csv", "sources": {"encoders": {"file": "g.txt", "time": 1, "columns": {"v": 2, "y": 3}}}})
    with pytest.raises(ConfigError, match=r"sources.encoders.columns: roles v, y do not make a source of this kind; "
                                          r"give one of: right, left; v, w"):
        read_csv_log(tmp_path, cmap, YAPE)
    with pytest.raises(ConfigError, match=r"sources.map_pose.from_reference needs a reference"):
        _cmap({"format": "csv", "sources": {"map_pose": {"from_reference": {}}}})


def test_the_map_round_trips_through_its_mapping():
    cmap = _cmap(_full_map())
    again = CsvLogMap.from_mapping(yaml.safe_load(yaml.safe_dump(cmap.to_mapping())), where="test map")
    assert again.sources == cmap.sources and again.reference == cmap.reference and again.crop == cmap.crop
    via_topic_maps = topic_map_from_mapping(cmap.to_mapping(), where="sweep cell")  # how a sweep cell reloads it
    assert isinstance(via_topic_maps, CsvLogMap) and via_topic_maps.sources == cmap.sources
    with pytest.raises(ConfigError, match=r"sweep cell: format must be 'csv'"):
        topic_map_from_mapping({"format": "parquet", "sources": {}}, where="sweep cell")


# --------------------------------------------------------------------------- MRCLAM is one column map


def test_mrclam_reads_through_the_column_map(tmp_path):
    _write(tmp_path / "R9_Odometry.dat", ["# odometry", "#", "#", "#"] +
           [f"{100 + 0.1 * k:.1f} 0.2 {0.1 * k:.2f}" for k in range(30)])
    _write(tmp_path / "R9_Groundtruth.dat", ["# truth", "#", "#", "#"] +
           [f"{100.05 + 0.05 * k:.2f} {0.01 * k} 0 0.5" for k in range(40)])
    config = load_robot_config(builtin_config("robots", "mrclam.yaml"))
    log = read_mrclam(tmp_path / "R9", config, seed=2)
    assert log.name == "mrclam_R9" and log.metadata["source"] == "mrclam"
    assert log.source("encoders").t[0] == pytest.approx(100.1) and log.reference.t[-1] == pytest.approx(102.0)
    wR, wL = config.model.wheel_speeds_from_body(0.2, 0.2)
    np.testing.assert_allclose(log.source("encoders").z[1], [wR, wL])  # t = 100.2: w = 0.2
    generic = read_csv_log(tmp_path / "R9", mrclam_column_map(tmp_path / "R9", seed=2), config)
    np.testing.assert_array_equal(generic.source("map_pose").z, log.source("map_pose").z)
    _write(tmp_path / "R9_Odometry.dat", ["100.0 0.2 0.0", "100.1 0.2"])
    with pytest.raises(LogError, match=r"R9_Odometry.dat:2: expected 3 fields \(lines\), got 2"):
        read_mrclam(tmp_path / "R9", config)


def test_read_table_is_the_shared_parser(tmp_path):
    _write(tmp_path / "t.dat", ["# h", "1 2 3", "4 5 6"])
    np.testing.assert_array_equal(read_table(tmp_path / "t.dat", 3, ("a", "b", "c")), [[1, 2, 3], [4, 5, 6]])
    _write(tmp_path / "t.dat", ["1 2 3", "4 five 6"])
    with pytest.raises(LogError, match=r"t.dat:2, column 2 \(b\): not a number: 'five'"):
        read_table(tmp_path / "t.dat", 3, ("a", "b", "c"))


# --------------------------------------------------------------------------- the TUC SLAM Lecture Hall run

TUC_ROBOT = builtin_config("robots", "tuc.yaml")
TUC_MAP = builtin_config("sources", "tuc_lecture_hall.yaml")


def _tuc_stem():
    require("tuc_slam", "Lecture_Hall_Input.txt")
    require("tuc_slam", "Lecture_Hall_GT.txt")
    return data_dir() / "tuc_slam" / "Lecture_Hall"


def test_tuc_lecture_hall_reads():
    stem = _tuc_stem()
    assert isinstance(load_topic_map(TUC_MAP), CsvLogMap)
    log = open_log(str(stem), load_robot_config(TUC_ROBOT), TUC_MAP)
    assert {n: len(s) for n, s in log.sources.items()} == {"encoders": 13836, "map_pose": 1384}  # 2 after the GT
    assert len(log.reference) == 6919 and log.duration_s == pytest.approx(1383.6, abs=0.05)
    assert log.reference.path_length()[-1] == pytest.approx(733.0, abs=1.0)  # the data README: about 733 m
    # the odometry's distance is 2.6 % longer than the truth's (data README): v read in m/s, unscaled
    config = load_robot_config(TUC_ROBOT)
    enc = log.source("encoders")
    v = 0.5 * (enc.z[:, 0] * config.geometry.wheel_radius_right_m + enc.z[:, 1] * config.geometry.wheel_radius_left_m)
    distance = float(np.sum(np.abs(v[:-1]) * np.diff(enc.t)))
    assert distance / log.reference.path_length()[-1] == pytest.approx(1.026, abs=0.005)
    xy, _ = log.reference.interpolate(log.source("map_pose").t)
    err = np.linalg.norm(log.source("map_pose").z[:, :2] - xy, axis=1)
    assert 0.04 < float(np.sqrt(np.mean(err**2))) / math.sqrt(2) < 0.06  # the configured 0.05 m noise


@pytest.mark.slow
def test_locbench_compare_runs_on_tuc(tmp_path):
    stem = _tuc_stem()
    out = tmp_path / "tuc"
    code = cli_main(["compare", str(stem), "--robot", str(TUC_ROBOT), "--topics", str(TUC_MAP),
                     "--estimators", "ekf,dead-reckoning", "--calibrate", "none", "-o", str(out), "-q",
                     "--no-figures", "--workers", "1"])
    assert code == 0
    runs = {r["estimator"]: r for r in json.loads((out / "results.json").read_text())["runs"]}
    assert runs["ekf"]["error"] is None and runs["dead-reckoning"]["error"] is None
    # the map pose at 1 Hz holds the EKF near the truth; dead reckoning drifts (data README: 21 m at the end)
    assert runs["ekf"]["metrics"]["position_rmse_m"] < 1.0 < 10.0 < runs["dead-reckoning"]["metrics"]["position_rmse_m"]
    assert isinstance(load_topic_map(out / "config" / "topic_map.yaml"), CsvLogMap)


def test_inspect_lists_each_part_and_the_sources(tmp_path):
    from compare.io.bag_summary import format_inspection, inspect_log

    _log_files(tmp_path)
    map_file = tmp_path / "map.yaml"
    map_file.write_text(yaml.safe_dump(_full_map(), sort_keys=False))
    ins = inspect_log(tmp_path / "run", map_file, YAPE)
    assert [t.topic for t in ins.topics] == ["run_wheels.csv", "run_gyro.csv", "run_fix.csv", "run_gt.txt [xy]",
                                             "run_gt.txt [heading]"]
    assert [t.count for t in ins.topics] == [20, 20, 4, 20, 20]
    assert ins.topics[0].rate_hz == pytest.approx(10.0)  # stamps in ms, read in s
    plans = {p.name: (p.status, p.samples) for p in ins.sources}
    assert plans == {"encoders": ("ok", 20), "gyro": ("ok", 20), "gnss": ("ok", 4), "map_pose": ("ok", 4),
                     "reference": ("ok", 20)}
    assert "run_gt.txt [heading]" in format_inspection(ins)
