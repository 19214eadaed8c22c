"""Text/CSV logs as users write them: byte-order marks, wrong delimiters, empty files, time units,
arrival columns, wheel speeds in m/s, a position-only reference, and errors reported per source."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
import yaml

from compare.cli.main import main as cli_main
from compare.io.bag_summary import inspect_log
from compare.io.config import builtin_config, load_robot_config
from compare.io.csvlog import CsvLogMap, heading_from_motion, read_csv_log
from compare.io.textlog import read_mrclam
from compare.log import crop_log
from compare.metrics.score import score_run
from fusion.angles import wrap_angle
from fusion.errors import ConfigError, LogError

YAPE = load_robot_config()  # encoders 100 Hz, gyro 100 Hz, gnss 10 Hz, map_pose 20 Hz
CSV = {"format": "csv", "delimiter": ",", "header": True}


def _cmap(sources, reference=None, **top):
    data = CSV | top | {"sources": sources}
    if reference is not None:
        data["reference"] = reference
    return CsvLogMap.from_mapping(data, where="test map")


def _gyro_file(path, t, header="t,wz,arr", delay_s=0.002, sep=","):
    rows = [sep.join(f"{v:.6f}" for v in (ti, 0.1 * ti, ti + delay_s)) for ti in t]
    path.write_text("\n".join([header.replace(",", sep)] + rows) + "\n")
    return path


GYRO = {"file": "g.csv", "time": "t", "columns": {"w": "wz"}}


# --------------------------------------------------------------------------- what the file holds


def test_a_byte_order_mark_is_stripped(tmp_path):
    t = np.arange(0.0, 1.0, 0.01)
    _gyro_file(tmp_path / "plain.csv", t)
    (tmp_path / "g.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "plain.csv").read_bytes())
    log = read_csv_log(tmp_path, _cmap({"gyro": GYRO}), YAPE)
    np.testing.assert_allclose(log.source("gyro").t, t)
    np.testing.assert_allclose(log.source("gyro").z[:, 0], 0.1 * t, atol=1e-6)


@pytest.mark.parametrize("sep, configured, message", [
    (";", {}, r"g.csv:1: the header line has no ',' delimiter but splits into 3 fields at ';': set delimiter: ';'"),
    ("\t", {}, r"g.csv:1: the header line has no ',' delimiter but splits into 3 fields at tab"),
    (",", {"delimiter": "whitespace"}, r"g.csv:1: the header line has no whitespace delimiter but splits into 3 "
                                       r"fields at ',': set delimiter: ','"),
])
def test_a_delimiter_that_does_not_split_the_file_is_named(tmp_path, sep, configured, message):
    _gyro_file(tmp_path / "g.csv", np.arange(0.0, 1.0, 0.01), sep=sep)
    with pytest.raises(LogError, match=message):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO | configured}), YAPE)


def test_a_delimiter_mismatch_in_the_data_lines_is_named(tmp_path):
    (tmp_path / "g.txt").write_text("0.0;1.0\n0.1;1.1\n")
    with pytest.raises(LogError, match=r"g.txt:1: the line has no whitespace delimiter but splits into 2 fields "
                                       r"at ';'"):
        read_csv_log(tmp_path, _cmap({"gyro": {"file": "g.txt", "time": 1, "columns": {"w": 2}}},
                                     delimiter="whitespace", header=False), YAPE)


@pytest.mark.parametrize("text, why", [("", "the file is empty"), ("\n  \n", "the file is empty"),
                                       ("t,wz\n", "only the header line"),
                                       ("# a comment\n", "only comments and blank lines")])
def test_an_empty_file_is_named_as_such(tmp_path, text, why):
    (tmp_path / "g.csv").write_text(text)
    with pytest.raises(LogError, match=rf"g.csv: no data lines \({why}\)"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO}), YAPE)


# --------------------------------------------------------------------------- time units and arrival


def test_a_time_column_in_the_wrong_unit_is_a_warning_with_the_numbers(tmp_path, caplog):
    t = np.arange(0.0, 60.0, 0.01)  # seconds, 100 Hz as the robot config says
    _gyro_file(tmp_path / "g.csv", t)
    _gyro_file(tmp_path / "e.csv", t, header="t,r,l")
    enc = {"file": "e.csv", "time": "t", "columns": {"right": "r", "left": "l"}}
    with caplog.at_level(logging.WARNING, logger="compare.io.csvlog"):
        log = read_csv_log(tmp_path, _cmap({"gyro": GYRO | {"units": {"time": "ms"}}, "encoders": enc}), YAPE)
    assert log.source("gyro").t[-1] == pytest.approx(0.05999)  # read as told: 60 s of stamps as 0.06 s
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, warnings
    w = warnings[0]
    assert "sources.gyro" in w and "g.csv" in w and "declared in 'ms'" in w
    assert "(100000 Hz), 1,000 times the 100 Hz robot yape configures for gyro" in w
    assert "a span of 0.05999 s, 1,000 times shorter than the 59.99 s of" in w and "e.csv" in w
    assert "in 's' it would fit" in w


def test_a_time_column_declared_in_seconds_holding_milliseconds_is_warned(tmp_path, caplog):
    t_ms = np.arange(0.0, 10_000.0, 10.0)  # a 100 Hz gyro stamped in ms, read as s: 0.1 Hz over 2.8 h
    _gyro_file(tmp_path / "g.csv", t_ms)
    with caplog.at_level(logging.WARNING, logger="compare.io.csvlog"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO}), YAPE)
    (w,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert "in 's' (the default)" in w and "median period of 10 s (0.1 Hz), 0.001 times the 100 Hz" in w
    assert "in 'ms' it would fit" in w


def test_a_reference_time_column_in_the_wrong_unit_is_warned_by_its_span(tmp_path, caplog):
    t = np.arange(0.0, 60.0, 0.01)
    _gyro_file(tmp_path / "g.csv", t)
    (tmp_path / "r.csv").write_text("t,x,y\n" + "".join(f"{1000 * ti:.0f},{ti},0\n" for ti in t[::10]))
    ref = {"file": "r.csv", "time": "t", "columns": {"x": "x", "y": "y"}}  # stamps in ms, read as s
    with caplog.at_level(logging.WARNING, logger="compare.io.csvlog"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO}, ref), YAPE)
    (w,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert w.startswith("test map: reference (") and "in 's' (the default)" in w
    assert "a span of 59900 s, 998 times longer than the 59.99 s of" in w and "in 'ms' it would fit" in w


def test_plausible_time_columns_are_not_warned(tmp_path, caplog):
    t = np.arange(0.0, 60.0, 0.01)
    _gyro_file(tmp_path / "g.csv", 1000 * t)
    _gyro_file(tmp_path / "e.csv", t[:200], header="t,r,l")  # encoders for 2 s only, at their 100 Hz
    enc = {"file": "e.csv", "time": "t", "columns": {"right": "r", "left": "l"}}
    with caplog.at_level(logging.WARNING, logger="compare.io.csvlog"):
        log = read_csv_log(tmp_path, _cmap({"gyro": GYRO | {"units": {"time": "ms"}}, "encoders": enc}), YAPE)
    assert log.source("gyro").t[-1] == pytest.approx(59.99) and log.source("encoders").t[-1] == pytest.approx(1.99)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_arrival_before_the_stamp_is_an_error_naming_file_and_column(tmp_path):
    t = np.arange(0.0, 1.0, 0.01)
    _gyro_file(tmp_path / "g.csv", t, delay_s=-5.0)
    with pytest.raises(LogError, match=r"g.csv \(test map: sources.gyro\): column 'arr' \(arrival\): 100 of 100 "
                                       r"rows arrive before their stamp \(column 't'\), the first stamped 0.000000 s "
                                       r"arriving -5.000000 s \(5 s early\)"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO | {"arrival": "arr"}}), YAPE)


def test_arrival_has_its_own_unit_and_may_equal_the_stamp(tmp_path):
    t = np.arange(0.0, 1.0, 0.01)
    rows = [f"{ti:.2f},0.1,{1000 * ti + (0.0 if k % 2 else 30.0):.1f}" for k, ti in enumerate(t)]
    (tmp_path / "g.csv").write_text("\n".join(["t,wz,arr_ms"] + rows) + "\n")
    gyro = GYRO | {"arrival": "arr_ms", "units": {"arrival": "ms"}}
    log = read_csv_log(tmp_path, _cmap({"gyro": gyro}), YAPE)
    delay = log.source("gyro").delay
    np.testing.assert_allclose(delay[::2], 0.03, atol=1e-9)
    np.testing.assert_allclose(delay[1::2], 0.0, atol=1e-9)  # on time: its arrival is its stamp


# --------------------------------------------------------------------------- the map against the robot


def test_a_map_source_the_robot_lacks_warns_as_for_bags(tmp_path, caplog):
    _gyro_file(tmp_path / "g.csv", np.arange(0.0, 1.0, 0.01))
    cmap = _cmap({"gyro": GYRO, "imu2": GYRO})
    with caplog.at_level(logging.WARNING, logger="compare.io.csvlog"):
        log = read_csv_log(tmp_path, cmap, YAPE)
    assert set(log.sources) == {"gyro"}
    (w,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert w == ("test map: column-map source imu2 (g.csv) is not configured for robot yape (its sources: encoders, "
                 "gyro, gnss, map_pose); skipped")


def test_mrclam_without_a_pose_source_in_the_robot_is_silent(tmp_path, caplog):
    (tmp_path / "R1_Odometry.dat").write_text("".join(f"{100 + 0.1 * k:.1f} 0.2 0.0\n" for k in range(30)))
    (tmp_path / "R1_Groundtruth.dat").write_text("".join(f"{100 + 0.05 * k:.2f} {0.01 * k} 0 0\n" for k in range(60)))
    mrclam = load_robot_config(builtin_config("robots", "mrclam.yaml"))
    robot = mrclam.with_sources(["encoders"])
    with caplog.at_level(logging.WARNING):
        log = read_mrclam(tmp_path / "R1", robot)
    assert set(log.sources) == {"encoders"}
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []


@pytest.mark.parametrize("rate, message", [
    (1e9, r"test map: sources.map_pose.from_reference.rate_hz 1e\+09 Hz is above 1000 Hz"),
    (0.0, r"test map: sources.map_pose.from_reference.rate_hz must be a positive number"),
])
def test_from_reference_rate_is_bounded(rate, message):
    with pytest.raises(ConfigError, match=message):
        _cmap({"map_pose": {"from_reference": {"rate_hz": rate}}},
              {"file": "r.csv", "time": "t", "columns": {"x": "x", "y": "y", "yaw": "yaw"}})


def test_from_reference_rate_is_a_one_line_cli_error(tmp_path, capsys):
    cmap = CSV | {"sources": {"map_pose": {"from_reference": {"rate_hz": 1e9}}},
                  "reference": {"file": "r.csv", "time": "t", "columns": {"x": "x", "y": "y", "yaw": "yaw"}}}
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(cmap))
    code = cli_main(["inspect", str(tmp_path / "run"), "--topics", str(tmp_path / "map.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "from_reference.rate_hz 1e+09 Hz is above 1000 Hz" in err[0]


def test_from_reference_over_a_huge_span_is_an_error_not_an_allocation(tmp_path):
    t = np.array([0.0, 1e6, 2e6])  # stamps in us read as s: 23 days
    (tmp_path / "r.csv").write_text("t,x,y,yaw\n" + "".join(f"{v},0,0,0\n" for v in t))
    cmap = _cmap({"map_pose": {"from_reference": {"rate_hz": 100.0}}},
                 {"file": "r.csv", "time": "t", "columns": {"x": "x", "y": "y", "yaw": "yaw"}})
    with pytest.raises(LogError, match=r"sources.map_pose.from_reference: rate_hz 100 over the reference's 2e\+06 s "
                                       r"makes 2e\+08 grid times"):
        read_csv_log(tmp_path, cmap, YAPE)


# --------------------------------------------------------------------------- wheel speeds in m/s


def _wheels(tmp_path, t, right, left, cov=None):
    lines = ["t,vr,vl" + (",var_r,var_l" if cov is not None else "")]
    for k, ti in enumerate(t):
        extra = f",{cov[0]},{cov[1]}" if cov is not None else ""
        lines.append(f"{ti:.2f},{right[k]:.9f},{left[k]:.9f}{extra}")
    (tmp_path / "w.csv").write_text("\n".join(lines) + "\n")


def test_wheel_speeds_in_m_per_s_go_through_the_nominal_radii(tmp_path):
    robot = replace(YAPE, geometry=replace(YAPE.geometry, wheel_radius_right_m=0.10, wheel_radius_left_m=0.125))
    t = np.arange(0.0, 1.0, 0.01)
    w_right, w_left = 4.0 + t, 3.0 - t  # wheel rates [rad/s]; the file holds R * w [m/s]
    enc = {"file": "w.csv", "time": "t", "columns": {"right": "vr", "left": "vl"},
           "covariance": {"right": "var_r", "left": "var_l"}, "units": {"right": "m/s", "left": "cm/s"}}
    _wheels(tmp_path, t, 0.10 * w_right, 100 * 0.125 * w_left, cov=(1e-4, 4e-4 * 1e4))
    z = read_csv_log(tmp_path, _cmap({"encoders": enc}), robot).source("encoders")
    np.testing.assert_allclose(z.z, np.column_stack([w_right, w_left]), rtol=1e-9)
    np.testing.assert_allclose(z.cov[0], np.diag([1e-4 / 0.10**2, 4e-4 / 0.125**2]), rtol=1e-9)


def test_wheel_speed_units_name_both_quantities():
    enc = {"file": "w.csv", "time": "t", "columns": {"right": "vr", "left": "vl"}, "units": {"right": "m/min"}}
    with pytest.raises(ConfigError, match=r"sources.encoders.units.right: unknown unit 'm/min'; rate units: rad/s, "
                                          r"deg/s, rpm; speed units \(through the robot config wheel radii\): m/s"):
        _cmap({"encoders": enc})


# --------------------------------------------------------------------------- a position-only reference


def test_heading_from_motion_follows_the_path_and_holds_at_standstill():
    s = np.linspace(0.0, np.pi, 200)
    xy = np.column_stack([np.cos(s), np.sin(s)])  # a half circle, counter-clockwise: heading s + 90 deg
    yaw = heading_from_motion(np.vstack([xy, np.repeat(xy[-1:], 5, axis=0)]))
    err = wrap_angle(yaw[:200] - s - np.pi / 2)
    assert np.abs(err[2:-2]).max() < 1e-9 and np.abs(err).max() < 0.02  # central chords; one-sided at the ends
    assert np.all(yaw[-5:] == yaw[199])
    np.testing.assert_array_equal(heading_from_motion(np.zeros((4, 2))), np.zeros(4))


def test_a_position_only_reference_is_scored_on_position(tmp_path):
    t = np.arange(0.0, 20.0, 0.1)
    (tmp_path / "ref.csv").write_text("t,x,y\n" + "".join(f"{ti:.1f},{0.5 * ti:.4f},0\n" for ti in t))
    ref = {"file": "ref.csv", "time": "t", "columns": {"x": "x", "y": "y"}}
    log = read_csv_log(tmp_path, _cmap({"gnss": {"from_reference": {"rate_hz": 1.0, "sigma_xy_m": 0.0}}}, ref), YAPE)
    assert log.reference is not None and not log.reference.yaw_known
    np.testing.assert_allclose(log.reference.yaw, 0.0)  # the direction of travel, +x
    np.testing.assert_allclose(log.source("gnss").z[:, 0], 0.5 * np.arange(20.0))
    assert not crop_log(log, 10.0).reference.yaw_known
    # an estimate 0.3 m to the side with a wrong heading: position scored, yaw and pose NEES not
    from compare.harness.runner import RunResult

    K = t.size
    x = np.zeros((K, 8))
    x[:, 0], x[:, 1], x[:, 2] = 0.5 * t, 0.3, 1.0
    run = RunResult("ekf", "run", t, x, np.broadcast_to(np.eye(8), (K, 8, 8)).copy(),
                    np.zeros(K, dtype=np.int64), 0.0, 0.0)
    m = score_run(run, log, warmup_s=0.0)
    assert m.position_rmse_m == pytest.approx(0.3, abs=1e-9)
    assert m.yaw_rmse_deg is None and m.nees_mean is None and m.rpe is None
    assert m.reference == "ground_truth (position only)"


def test_a_pose_from_a_position_only_reference_is_a_config_error(tmp_path):
    (tmp_path / "ref.csv").write_text("t,x,y\n0,0,0\n1,1,0\n")
    cmap = _cmap({"map_pose": {"from_reference": {}}}, {"file": "ref.csv", "time": "t", "columns": {"x": "x", "y": "y"}})
    with pytest.raises(ConfigError, match=r"sources.map_pose.from_reference: a pose source needs a reference with "
                                          r"yaw; the reference gives x, y"):
        read_csv_log(tmp_path, cmap, YAPE)


# --------------------------------------------------------------------------- inspect: errors per source


def _three_sources(tmp_path, gyro_column):
    t = np.arange(0.0, 2.0, 0.01)
    _gyro_file(tmp_path / "g.csv", t)
    _wheels(tmp_path, t, 0.5 + 0 * t, 0.5 + 0 * t)
    (tmp_path / "f.csv").write_text("t,x,y\n" + "".join(f"{ti:.1f},{ti},0\n" for ti in t[::10]))
    data = CSV | {"sources": {
        "encoders": {"file": "w.csv", "time": "t", "columns": {"right": "vr", "left": "vl"},
                     "units": {"right": "m/s", "left": "m/s"}},
        "gyro": {"file": "g.csv", "time": "t", "columns": {"w": gyro_column}},
        "gnss": {"file": "f.csv", "time": "t", "columns": {"x": "x", "y": "y"}}},
        "reference": {"file": "f.csv", "time": "t", "columns": {"x": "x", "y": "y"}}}
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "map.yaml"


def test_inspect_reports_a_typo_against_its_source_only(tmp_path):
    ins = inspect_log(tmp_path, _three_sources(tmp_path, "w_z"), YAPE)
    status = {p.name: (p.status, p.samples) for p in ins.sources}
    assert status == {"encoders": ("ok", 200), "gyro": ("error", None), "gnss": ("ok", 20), "reference": ("ok", 20)}
    gyro = next(p for p in ins.sources if p.name == "gyro")
    assert "no column named 'w_z' (w); the header has t, wz, arr" in gyro.detail and "sources.gyro" in gyro.detail
    assert [p.name for p in ins.unreadable] == ["gyro"]


def test_inspect_exits_2_when_a_source_cannot_be_read(tmp_path, capsys):
    code = cli_main(["inspect", str(tmp_path), "--topics", str(_three_sources(tmp_path, "w_z")),
                     "--robot", str(builtin_config("robots", "yape.yaml"))])
    out, err = capsys.readouterr()
    assert code == 2
    assert "gyro" in out and "encoders" in out  # the listing is printed, then the error
    (line,) = err.strip().splitlines()
    assert line.startswith("locbench inspect: error: ") and "source gyro cannot be read" in line and "w_z" in line
    code = cli_main(["inspect", str(tmp_path), "--topics", str(_three_sources(tmp_path, "wz")),
                     "--robot", str(builtin_config("robots", "yape.yaml"))])
    assert code == 0


def test_m_per_s_wheel_speeds_are_calibrated_through_the_radius_states(tmp_path):
    """The logger multiplied each wheel's rate by the nominal radius; the right wheel is really 4 % larger.
    Read in m/s and divided back, the EKF's right-radius state finds the true radius from GNSS."""
    from compare.estimators import make_estimator
    from compare.harness.runner import run_estimator
    from fusion.alignment import apply_lever_arm
    from fusion.state import S

    g, rng = YAPE.geometry, np.random.default_rng(4)
    r_true, l_true = 1.04 * g.wheel_radius_right_m, g.wheel_radius_left_m
    t = np.round(np.arange(0.0, 120.0, 0.01), 2)
    w_r, w_l = 4.4 + 0.8 * np.sin(0.21 * t), 4.4 - 0.8 * np.sin(0.13 * t)  # wheel rates [rad/s]
    v, yaw_rate = 0.5 * (r_true * w_r + l_true * w_l), (r_true * w_r - l_true * w_l) / g.track_width_m
    yaw = np.concatenate([[0.0], np.cumsum(yaw_rate[:-1] * 0.01)])
    xy = np.column_stack([np.concatenate([[0.0], np.cumsum((v * np.cos(yaw))[:-1] * 0.01)]),
                          np.concatenate([[0.0], np.cumsum((v * np.sin(yaw))[:-1] * 0.01)])])
    _wheels(tmp_path, t, g.wheel_radius_right_m * w_r, g.wheel_radius_left_m * w_l)
    (tmp_path / "g.csv").write_text("t,wz\n" + "".join(
        f"{a:.2f},{b:.6f}\n" for a, b in zip(t, yaw_rate + rng.normal(0, 0.005, t.size))))
    gnss_cfg = YAPE.sources["gnss"].model
    ant = apply_lever_arm(xy, yaw, gnss_cfg.lever_arm_d_m, gnss_cfg.lever_arm_alpha_rad)[::10]
    ant += rng.normal(0, 0.02, ant.shape)
    (tmp_path / "f.csv").write_text("t,x,y\n" + "".join(f"{a:.2f},{p[0]:.4f},{p[1]:.4f}\n" for a, p in zip(t[::10], ant)))
    cmap = _cmap({"encoders": {"file": "w.csv", "time": "t", "columns": {"right": "vr", "left": "vl"},
                               "units": {"right": "m/s", "left": "m/s"}},
                  "gyro": {"file": "g.csv", "time": "t", "columns": {"w": "wz"}},
                  "gnss": {"file": "f.csv", "time": "t", "columns": {"x": "x", "y": "y"}, "frame": "work"}})
    log = read_csv_log(tmp_path, cmap, YAPE)
    config = YAPE.with_calibration(["radii"])
    run = run_estimator(make_estimator("ekf", config), log, rate_hz=config.estimator.rate_hz, warmup_ticks=0)
    rr, rl = run.x[-1, S.RR], run.x[-1, S.RL]
    assert abs(rr - r_true) < 0.25 * (r_true - g.wheel_radius_right_m)  # within 1 % of 4 %: found, not nominal
    assert abs(rl - l_true) < 0.25 * (r_true - g.wheel_radius_right_m)


# --------------------------------------------------------------------------- spreadsheet and pandas exports


def test_quoted_fields_and_a_wide_table_with_empty_cells(tmp_path):
    rows = ['"t","wz","x","y"']
    for k in range(100):  # 100 Hz gyro, 10 Hz fixes in the same rows; the fix columns empty in between
        fix = f'"{0.01 * k:.4f}","0.5"' if k % 10 == 0 else ","
        rows.append(f'"{0.01 * k:.2f}","{0.001 * k:.4f}",{fix}')
    (tmp_path / "wide.csv").write_text("\n".join(rows) + "\n")
    cmap = _cmap({"gyro": {"file": "wide.csv", "time": "t", "columns": {"w": "wz"}},
                  "gnss": {"file": "wide.csv", "time": "t", "columns": {"x": "x", "y": "y"}, "frame": "work"}})
    log = read_csv_log(tmp_path, cmap, YAPE)
    assert len(log.source("gyro")) == 100 and len(log.source("gnss")) == 10
    np.testing.assert_allclose(log.source("gnss").t, 0.1 * np.arange(10), atol=1e-12)
    np.testing.assert_allclose(log.source("gnss").z[:, 1], 0.5)
    rows[5] = '"0.04","0.004","0.04",'  # x given, y empty
    (tmp_path / "wide.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(LogError, match=r"wide.csv:6, column 4 \(y\): empty, while other columns of the row are not"):
        read_csv_log(tmp_path, cmap, YAPE)


def test_a_commented_out_header_and_decimal_commas_are_named(tmp_path):
    (tmp_path / "g.csv").write_text("# t,wz\n0.00,0.1\n0.01,0.1\n")
    with pytest.raises(LogError, match=r"g.csv:2: header: true, but the first line that is not a comment holds "
                                       r"numbers \('0.00,0.1'\): is the header line commented out"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO}), YAPE)
    (tmp_path / "g.csv").write_text("t;wz\n0,00;0,1\n")
    with pytest.raises(LogError, match=r"g.csv:2, column 1 \(time\): not a number: '0,00'; it holds ',': is that "
                                       r"the delimiter\? \(decimal commas are not read"):
        read_csv_log(tmp_path, _cmap({"gyro": GYRO}, delimiter=";"), YAPE)


@pytest.mark.parametrize("units, message", [
    ({"wz": "deg/s"}, r"sources.gyro.units.wz: not a role of this source \(time, w\); units are keyed by role, and "
                      r"'wz' is the column of role w"),
    ({"arrival": "ms"}, r"sources.gyro.units.arrival: not a role of this source \(time, w\)$"),
])
def test_a_units_key_that_is_not_a_role_is_named(units, message):
    with pytest.raises(ConfigError, match=message):
        _cmap({"gyro": GYRO | {"units": units}})


def test_iso_8601_date_times_as_the_time_column(tmp_path):
    rows = ["when,wz,got"] + [f"2024-05-01 12:00:{k / 10:04.1f},0.1,2024-05-01T12:00:{k / 10 + 0.05:05.2f}Z"
                              for k in range(20)]
    (tmp_path / "g.csv").write_text("\n".join(rows) + "\n")
    gyro = {"file": "g.csv", "time": "when", "columns": {"w": "wz"}, "arrival": "got", "units": {"time": "iso8601"}}
    s = read_csv_log(tmp_path, _cmap({"gyro": gyro}), YAPE).source("gyro")
    assert s.t[0] == 1714564800.0  # 2024-05-01T12:00:00 UTC: no offset means UTC
    np.testing.assert_allclose(s.t - s.t[0], 0.1 * np.arange(20), atol=1e-6)
    np.testing.assert_allclose(s.delay, 0.05, atol=1e-6)
    (tmp_path / "g.csv").write_text("when,wz\n2024-05-01 12:00:00,0.1\n2024-05-01 12:00:00.1+02:00,0.1\n"
                                    "yesterday,0.1\n")
    with pytest.raises(LogError, match=r"g.csv:4, column 1 \(time\): not an ISO 8601 date-time \(units: iso8601\): "
                                       r"'yesterday'"):
        read_csv_log(tmp_path, _cmap({"gyro": gyro | {"arrival": None}}), YAPE)


def test_the_readme_column_map_reads_its_example_files(tmp_path):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[3] / "README.md").read_text()
    section = readme[readme.index("## Text and CSV logs"):]
    block = section[section.index("```yaml\n") + 8:section.index("```", section.index("```yaml\n") + 8)]
    (tmp_path / "map.yaml").write_text(block)
    t = np.arange(0.0, 10.0, 0.01)
    _wheels(tmp_path, t, 0.5 + 0 * t, 0.5 + 0 * t)
    (tmp_path / "w.csv").rename(tmp_path / "run_wheels.csv")
    _gyro_file(tmp_path / "run_gyro.csv", t, header="t,wz,t_arr")
    (tmp_path / "run_gps.csv").write_text("t,x,y\n" + "".join(f"{ti:.1f},{0.5 * ti:.3f},0\n" for ti in t[::10]))
    (tmp_path / "run_gt.csv").write_text("t,x,y\n" + "".join(f"{ti:.2f},{0.5 * ti:.3f},0\n" for ti in t[::5]))
    log = read_csv_log(tmp_path / "run", CsvLogMap.from_mapping(yaml.safe_load(block), "README"), YAPE)
    assert {n: len(s) for n, s in log.sources.items()} == {"encoders": 1000, "gyro": 1000, "gnss": 100}
    np.testing.assert_allclose(log.source("encoders").z, 0.5 / 0.125)  # m/s through the 0.125 m radii
    assert log.reference is not None and not log.reference.yaw_known
