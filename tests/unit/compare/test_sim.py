"""The simulated Yape: route, truth, sensors, determinism, config validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from compare.io.config import builtin_config, load_robot_config, load_yaml
from compare.io.converters import STATUS_FIX, STATUS_GBAS_FIX, STATUS_NO_FIX, STATUS_SBAS_FIX
from compare.io.topicmap import load_topic_map
from compare.open_log import open_log
from compare.sim.config import load_sim_config
from compare.sim.route import MAIN_ROUTE, commanded_twist, integrate_arcs
from compare.sim.simulator import simulate, simulated_log
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import S

OUTAGE = (220.0, 350.0)


@pytest.fixture(scope="module")
def sim():
    return simulate(3)


@pytest.fixture(scope="module")
def log():
    return simulated_log(3)


def _speeds(sim):
    x = sim.truth
    v = 0.5 * (x[:, S.WR] * x[:, S.RR] + x[:, S.WL] * x[:, S.RL])
    r = (x[:, S.WR] * x[:, S.RR] - x[:, S.WL] * x[:, S.RL]) / 0.5
    return v, r


def _runs(mask: np.ndarray, dt: float) -> list[tuple[int, float]]:
    """(start index, duration [s]) of the True runs of a mask."""
    out, start = [], None
    for i, m in enumerate(np.append(mask, False)):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, (i - start) * dt))
            start = None
    return out


# --------------------------------------------------------------------------- frames and configs


def test_sim_frames_agree_with_robot_config_and_topic_map():
    cfg = load_sim_config()
    robot = load_robot_config()
    T, W = cfg.T_map_enu, robot.T_work_enu
    assert (T.x_m, T.y_m, T.yaw_rad) == pytest.approx((W.x_m, W.y_m, W.yaw_rad), abs=1e-12)
    assert 30.0 <= math.degrees(T.yaw_rad) <= 40.0
    assert math.hypot(T.x_m, T.y_m) >= 10.0
    datum = load_topic_map().sources["gnss"].options.datum
    assert (datum.lat_deg, datum.lon_deg, datum.alt_m) == (cfg.datum.lat_deg, cfg.datum.lon_deg, cfg.datum.alt_m)


def _write_sim_config(tmp_path, edit):
    data = load_yaml(builtin_config("sim", "yape.yaml"))
    edit(data)
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda d: d["gnss"].update(sigma_typo=1.0), "sigma_typo"),
        (lambda d: d.update(extra_section={}), "extra_section"),
        (lambda d: d["gyro"].update(sigma_rad_s="small"), "gyro.sigma_rad_s"),
        (lambda d: d["map_pose"].update(sigma_xy_m=-0.05), "map_pose.sigma_xy_m"),
        (lambda d: d["encoders"].pop("counts_per_rev"), "counts_per_rev"),
        (lambda d: d.pop("truth"), "truth"),
        (lambda d: d["encoders"].update(counts_per_rev=4096.5), "encoders.counts_per_rev"),
        (lambda d: d["gnss"].update(rate_hz=3.0), "gnss.rate_hz"),
        (lambda d: d["frames"]["T_map_enu"].update(yaw_rad=True), "frames.T_map_enu.yaw_rad"),
    ],
)
def test_sim_config_errors_name_file_and_key(tmp_path, edit, key):
    path = _write_sim_config(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        load_sim_config(path)
    assert str(path) in str(err.value)
    assert key in str(err.value)


# --------------------------------------------------------------------------- route


def test_route_properties(sim, log):
    assert sim.duration_s >= 400.0
    assert 415.0 <= log.duration_s <= 425.0
    v, r = _speeds(sim)
    dt = 1.0 / sim.config.truth.output_rate_hz
    moving = v > 0.05
    assert v.max() <= 0.7 + 1e-9
    assert np.mean((v[moving] >= 0.4) & (v[moving] <= 0.7)) > 0.85
    # standing start (~2 s), then a straight of >= 5 m
    start_still = _runs((v < 1e-9) & (np.abs(r) < 1e-9), dt)[0]
    assert start_still[0] == 0 and start_still[1] >= 1.9
    first_turn = int(np.argmax(np.abs(r) > 1e-6))
    assert sim.reference.path_length()[first_turn] >= 5.0
    # in-place turns and stops later on
    turns = [d for _, d in _runs((v < 1e-3) & (np.abs(r) > 0.3), dt)]
    assert len(turns) >= 3 and max(turns) >= 2.0
    stops = [d for i, d in _runs((v < 1e-9) & (np.abs(r) < 1e-9), dt) if i > 0]
    assert len(stops) >= 3 and max(stops) >= 2.0
    # the paper's outage window covers ~70 m
    L = sim.reference.path_length()
    t0 = log.t_start
    travelled = np.interp(t0 + OUTAGE[1], sim.reference.t, L) - np.interp(t0 + OUTAGE[0], sim.reference.t, L)
    assert 65.0 <= travelled <= 75.0


def test_truth_integration_agrees_with_the_model(sim):
    cfg = sim.config
    rate = cfg.truth.integration_rate_hz
    v, r = commanded_twist(MAIN_ROUTE, rate, cfg.truth.max_accel_m_s2, cfg.truth.max_yaw_accel_rad_s2)
    pose = integrate_arcs(MAIN_ROUTE.start, v, r, 1.0 / rate)
    every = int(round(rate / cfg.truth.output_rate_hz))
    np.testing.assert_allclose(sim.truth[:, :3], pose[::every], atol=1e-12)
    robot = load_robot_config()
    g = robot.geometry
    model = DiffDriveModel(RobotGeometry(g.track_width_m, sim.true_radius_right_m, sim.true_radius_left_m))
    rng = np.random.default_rng(0)
    worst = 0.0
    for i in rng.choice(v.size, 3000, replace=False):
        x = np.zeros(8)
        x[:3] = pose[i]
        x[S.WR] = (v[i] + 0.5 * g.track_width_m * r[i]) / sim.true_radius_right_m
        x[S.WL] = (v[i] - 0.5 * g.track_width_m * r[i]) / sim.true_radius_left_m
        x[S.RR], x[S.RL] = sim.true_radius_right_m, sim.true_radius_left_m
        x_next = model.f(x, 1.0 / rate)
        worst = max(worst, float(np.max(np.abs(x_next[:3] - pose[i + 1]))))
    assert worst < 1e-6  # well under a millimetre per step


def test_true_calibration(sim):
    robot = load_robot_config()
    cfg = sim.config
    assert sim.true_radius_right_m == pytest.approx(robot.geometry.wheel_radius_right_m * 1.0075)
    assert sim.true_radius_left_m == pytest.approx(robot.geometry.wheel_radius_left_m * 0.995)
    cal = sim.calibration_truth
    assert cal.t.size == sim.truth.shape[0]
    assert np.all(cal.RR == sim.true_radius_right_m) and np.all(cal.RL == sim.true_radius_left_m)
    assert cal.b[0] == cfg.truth.gyro_bias_rad_s == pytest.approx(-0.001)
    walk = np.diff(cal.b)
    dt = 1.0 / cfg.truth.output_rate_hz
    assert np.std(walk) / math.sqrt(dt) == pytest.approx(5e-6, rel=0.1)
    assert abs(cal.b[-1] - cal.b[0]) < 5e-4


# --------------------------------------------------------------------------- sensors


def test_sensor_rates_and_stamps(log):
    expected = {"encoders": 100.0, "gyro": 100.0, "gnss": 10.0, "map_pose": 20.0}
    kinds = {"encoders": "encoders", "gyro": "gyro", "gnss": "gnss", "map_pose": "pose"}
    for name, rate in expected.items():
        s = log.source(name)
        assert s.kind == kinds[name]
        dt = np.diff(s.t)
        assert np.all(dt > 0)
        assert np.median(dt) == pytest.approx(1.0 / rate, rel=0.05)
        assert 0.0005 < np.std(dt[dt < 1.5 / rate]) < 0.005  # a few ms of jitter
    assert log.t_start > 1.6e9  # realistic absolute stamps


def test_sensor_noise_levels(sim, log):
    ref_t = sim.t
    x = sim.truth
    enc = log.source("encoders")
    err = enc.z - np.column_stack([np.interp(enc.t, ref_t, x[:, S.WR]), np.interp(enc.t, ref_t, x[:, S.WL])])
    assert 0.03 < np.std(err) < 0.08  # quantisation of 4096 counts/rev at 100 Hz plus white noise
    gyro = log.source("gyro")
    rate = (x[:, S.WR] * x[:, S.RR] - x[:, S.WL] * x[:, S.RL]) / 0.5 + x[:, S.B]
    g_err = gyro.z[:, 0] - np.interp(gyro.t, ref_t, rate)
    assert np.std(g_err) == pytest.approx(0.005, rel=0.1)
    assert abs(np.mean(g_err)) < 5e-4
    # GNSS at the antenna, in the working frame, RTK-level before the covered area
    robot = load_robot_config()
    model: GnssModel = robot.sources["gnss"].model
    gnss = log.source("gnss")
    truth_xy, truth_yaw = sim.reference.interpolate(gnss.t)
    antenna = np.array([model.h(np.array([p[0], p[1], y, 0, 0, 0, 0, 0])) for p, y in zip(truth_xy, truth_yaw)])
    good = gnss.t < log.metadata["gnss_degraded_from_t"]
    g_res = gnss.z - antenna
    assert np.std(g_res[good]) == pytest.approx(0.02, rel=0.15)
    assert np.allclose(gnss.cov[good, 0, 0], 0.02**2)
    bad = gnss.t > log.metadata["gnss_degraded_from_t"] + 10.0
    assert 0.3 < np.sqrt(np.mean(g_res[bad] ** 2)) < 2.0
    assert np.all(np.sqrt(gnss.cov[bad, 0, 0]) > 0.5)
    # map pose
    pose = log.source("map_pose")
    p_xy, p_yaw = sim.reference.interpolate(pose.t)
    assert np.std(pose.z[:, :2] - p_xy) == pytest.approx(0.05, rel=0.1)
    assert np.std(np.angle(np.exp(1j * (pose.z[:, 2] - p_yaw)))) == pytest.approx(0.01, rel=0.15)


def test_gnss_degraded_zone_status(sim, log):
    rows = sim.topics["/gnss/fix"]
    status = np.asarray(rows.columns["status"])
    t_rel = (rows.header_ns - sim.truth_ns[0]) * 1e-9
    degraded = t_rel > sim.duration_s - 40.0
    assert np.all(status[~degraded] == STATUS_GBAS_FIX)
    assert np.count_nonzero(status == STATUS_NO_FIX) == 5
    assert {STATUS_FIX, STATUS_SBAS_FIX} <= set(status[degraded].tolist())
    assert len(log.source("gnss")) == len(rows) - 5  # NO_FIX skipped


def test_mapping_run():
    m = simulate(3, "mapping")
    main = simulate(3, "main")
    assert 110.0 <= m.duration_s <= 130.0
    assert np.all(np.asarray(m.topics["/gnss/fix"].columns["status"]) == STATUS_GBAS_FIX)
    assert np.linalg.norm(m.truth[0, :2] - main.truth[0, :2]) > 10.0
    log = simulated_log(3, "mapping")
    assert log.name == "yape_mapping_seed3"
    assert log.metadata["run"] == "mapping" and log.metadata["seed"] == 3
    assert abs(log.t_start - simulated_log(3).t_start) > 100.0


def test_determinism():
    cfg = load_sim_config()  # explicit config: bypasses the cache
    a, b, c = simulate(5, sim_config=cfg), simulate(5, sim_config=cfg), simulate(6, sim_config=cfg)
    np.testing.assert_array_equal(a.truth, b.truth)
    for topic, rows in a.topics.items():
        np.testing.assert_array_equal(rows.header_ns, b.topics[topic].header_ns)
        for key, value in rows.columns.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, b.topics[topic].columns[key])
    np.testing.assert_array_equal(a.truth[:, :3], c.truth[:, :3])  # same route
    assert not np.array_equal(a.truth[:, S.B], c.truth[:, S.B])
    assert not np.array_equal(a.topics["/imu/data"].columns["angular_velocity"],
                              c.topics["/imu/data"].columns["angular_velocity"])
    assert not np.array_equal(a.topics["/gnss/fix"].header_ns, c.topics["/gnss/fix"].header_ns)


# --------------------------------------------------------------------------- open_log


def test_open_log_sim_specs(log):
    same = open_log("sim:3")
    for name, s in log.sources.items():
        np.testing.assert_array_equal(s.z, same.source(name).z)
    assert open_log("sim").metadata["seed"] == 0
    assert open_log("sim:3:mapping").metadata["run"] == "mapping"
    assert log.metadata["true_T_work_enu"] == load_sim_config().T_map_enu
    for bad in ("sim:x", "sim:3:other", "sim:1:2:3", "sim:-1"):
        with pytest.raises(LogError):
            open_log(bad)
    with pytest.raises(LogError, match="no such log"):
        open_log("/nonexistent/bag")


def test_runs_for_an_equal_robot_config_are_simulated_once():
    """Every case of a comparison opens sim:SEED with its own copy of the config: one simulation for all."""
    import dataclasses

    from compare.io.config import load_robot_config
    from compare.sim.simulator import simulate

    a = simulate(0, "mapping", robot_config=load_robot_config())
    assert simulate(0, "mapping", robot_config=load_robot_config()) is a
    assert np.array_equal(a.truth, simulate(0, "mapping").truth)  # the same as the default run
    wider = load_robot_config()
    wider = dataclasses.replace(wider, geometry=dataclasses.replace(wider.geometry, track_width_m=0.6))
    assert simulate(0, "mapping", robot_config=wider) is not a
