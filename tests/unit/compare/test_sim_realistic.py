"""The simulator's realistic world (issue 13 item 3) and transport delays (issue 12 item 2).

Each effect is checked on a world where it is the only one switched on, with
numbers that fail when the effect is missing, wrong in size, or leaks into
another sensor; the ideal preset is checked against the numbers the
simulator gave before the realistic world existed (with tolerances, since
float bits differ between machines) and bit for bit against the default
config in the same process.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from compare.io.config import load_robot_config
from compare.open_log import open_log
from compare.sim.config import IDEAL, RealismConfig, SimConfig, TransportConfig, load_sim_config, preset_config
from compare.sim.noise import gauss_markov
from compare.sim.route import commanded_twist, integrate_arcs
from compare.sim.simulator import effective_track_m, simulate, simulated_log
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel
from fusion.state import S
from tests.sim_reference import (
    TUM_TOLERANCE,
    calibration_summary,
    load_reference,
    log_summary,
    mismatches,
    rows_summary,
    run_key,
    sim_summary,
    trajectory_summary,
)

REAL = preset_config("realistic")


def world(**realism) -> SimConfig:
    """The ideal world with only the given realism keys set (and no transport delay)."""
    return dataclasses.replace(load_sim_config(), realism=RealismConfig(**realism))


# --------------------------------------------------------------------------- the ideal preset is unchanged

REFERENCE = load_reference()


def _rows_equal(a, b) -> None:
    """Two simulated runs' topics and truth, bit for bit (computed in this process)."""
    assert sorted(a.topics) == sorted(b.topics)
    for topic, rows in a.topics.items():
        other = b.topics[topic]
        np.testing.assert_array_equal(rows.header_ns, other.header_ns, err_msg=topic)
        np.testing.assert_array_equal(rows.receive_ns, other.receive_ns, err_msg=topic)
        assert sorted(rows.columns) == sorted(other.columns), topic
        for key, value in rows.columns.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, other.columns[key], err_msg=f"{topic} {key}")
            else:
                assert list(value) == list(other.columns[key]), f"{topic} {key}"
    np.testing.assert_array_equal(a.truth_ns, b.truth_ns)
    np.testing.assert_array_equal(a.truth, b.truth)


def _logs_equal(a, b) -> None:
    assert sorted(a.sources) == sorted(b.sources)
    for name, s in a.sources.items():
        for field in ("t", "z", "cov"):
            np.testing.assert_array_equal(getattr(s, field), getattr(b.sources[name], field), err_msg=f"{name} {field}")
    for field in ("t", "xy", "yaw"):
        np.testing.assert_array_equal(getattr(a.reference, field), getattr(b.reference, field))
    for field in ("t", "RR", "RL", "b"):
        np.testing.assert_array_equal(getattr(a.calibration_truth, field), getattr(b.calibration_truth, field))


@pytest.mark.portable
@pytest.mark.parametrize("seed, run", [(0, "main"), (3, "mapping")])
def test_ideal_preset_is_the_default_config_bit_for_bit(seed, run):
    """Two paths in one process: the named ideal preset and the default sim config give the same bits."""
    _rows_equal(simulate(seed, run), simulate(seed, run, preset="ideal"))
    default, ideal = simulated_log(seed, run), simulated_log(seed, run, preset="ideal")
    _logs_equal(default, ideal)
    assert ideal.name == f"yape_{run}_seed{seed}" and "realism" not in ideal.metadata
    assert all(s.t_arrival_s is None for s in ideal.sources.values())


@pytest.mark.portable
@pytest.mark.parametrize("seed, run", [(0, "main"), (3, "mapping")])
def test_ideal_preset_matches_the_numbers_recorded_before(seed, run):
    """The topics, truth and log of the ideal preset hold the numbers the simulator gave before the realistic
    world existed (tests/regression/sim_ideal.yaml; tolerances of each unit in tests/sim_reference.py)."""
    recorded = REFERENCE[run_key(seed, run)]
    assert mismatches(sim_summary(simulate(seed, run, preset="ideal")), recorded["rows"], "rows") == []
    assert mismatches(log_summary(simulated_log(seed, run, preset="ideal")), recorded["log"], "log") == []


@pytest.mark.portable
def test_ideal_preset_bags_read_back_the_numbers_recorded_before(tmp_path):
    """The ROS 1 bag and its truth files, read back: the recorded numbers (the bag's doubles exactly as the
    simulator made them, the TUM file to its printed precision), and the in-memory run bit for bit."""
    from compare.io.bags import read_topic_rows
    from compare.io.tum import read_calibration_csv, read_tum
    from compare.sim.bags import write_simulated_bags

    (written,) = write_simulated_bags(tmp_path, seed=1, fmt="ros1", runs=("mapping",),
                                      sim_config=preset_config("ideal"))
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".locbench-")) == [
        "yape_mapping_seed1.bag", "yape_mapping_seed1.calibration.csv", "yape_mapping_seed1.tum"]
    recorded = REFERENCE[run_key(1, "mapping")]
    topics = read_topic_rows(written.bag)
    assert mismatches(rows_summary(topics), recorded["rows"]["topics"], "bag") == []
    assert mismatches(trajectory_summary(read_tum(written.tum)), recorded["log"]["reference"], "reference",
                      TUM_TOLERANCE) == []
    assert mismatches(calibration_summary(read_calibration_csv(written.calibration)), recorded["log"]["calibration"],
                      "calibration") == []
    sim = simulate(1, "mapping", preset="ideal")
    for topic, rows in sim.topics.items():  # what the bag holds is what was simulated, bit for bit
        back = topics[topic]
        np.testing.assert_array_equal(back.header_ns, rows.header_ns, err_msg=topic)
        np.testing.assert_array_equal(back.receive_ns, rows.receive_ns, err_msg=topic)
        for key, value in rows.columns.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(back.columns[key], value, err_msg=f"{topic} {key}")


@pytest.mark.portable
def test_the_recorded_numbers_see_a_one_percent_gyro_scale_factor():
    """A realistic world with only a 1 % gyro scale factor misses the recorded numbers, in the gyro's yaw rate
    alone: its mean and spread, and samples taken in turns."""
    changed = simulate(3, "mapping", sim_config=world(gyro_scale_factor_error=0.01))
    missed = mismatches(sim_summary(changed), REFERENCE[run_key(3, "mapping")]["rows"], "rows")
    assert missed and all(m.startswith("rows.topics./imu/data.angular_velocity[2] ") for m in missed), missed
    assert any(" mean: " in m for m in missed) and any(" std: " in m for m in missed)


# --------------------------------------------------------------------------- config


def test_realistic_preset_switches_every_effect_on():
    r = REAL.realism
    assert set(r.active) == {f.name for f in dataclasses.fields(RealismConfig) if not f.name.endswith("_tau_s")}
    assert 0.5 <= math.sqrt(2) * r.gnss_correlated_sigma_m <= 1.5  # SBAS-like: about 1 m horizontal
    assert 30.0 <= r.gnss_correlated_tau_s <= 120.0
    assert REAL.transport_of("gnss").delay_s > 0 and REAL.transport_of("encoders").on_time
    # everything else is the ideal world's
    ideal = load_sim_config()
    for section in ("clock", "truth", "encoders", "gyro", "gnss", "map_pose", "T_map_enu", "datum"):
        assert getattr(REAL, section) == getattr(ideal, section)
    assert ideal.realism == IDEAL and ideal.transport == {}


@pytest.mark.parametrize("edit, key", [
    ("realism:\n  slip: 0.1\n", "realism: unknown key(s) slip"),
    ("realism:\n  track_excess: -0.1\n", "realism.track_excess must not be negative"),
    ("realism:\n  gnss_correlated_tau_s: 0\n", "realism.gnss_correlated_tau_s must be positive"),
    ("realism:\n  gyro_scale_factor_error: 0.7\n", "realism.gyro_scale_factor_error must be a relative error"),
    ("transport:\n  gps: {delay_s: 0.1}\n", "transport: unknown key(s) gps"),
    ("transport:\n  gnss: {delay_s: -0.1}\n", "transport.gnss.delay_s must not be negative"),
    ("transport:\n  gnss: {delay: 0.1}\n", "transport.gnss: unknown key(s) delay"),
])
def test_realism_and_transport_errors_name_file_and_key(tmp_path, edit, key):
    path = tmp_path / "mine.yaml"
    path.write_text("include: " + str(load_sim_config().path) + "\n" + edit)
    with pytest.raises(ConfigError, match=r"mine\.yaml.*" + key.replace("(", r"\(").replace(")", r"\)")):
        load_sim_config(path)


def test_preset_names():
    with pytest.raises(ConfigError, match="preset must be one of ideal, realistic"):
        preset_config("rough")
    with pytest.raises(ConfigError, match="not both"):
        simulate(0, preset="realistic", sim_config=load_sim_config())
    with pytest.raises(LogError, match="unknown simulator preset 'rough'"):
        open_log("sim:0:main:rough")


# --------------------------------------------------------------------------- each effect alone


@pytest.fixture(scope="module")
def ideal_sim():
    return simulate(0, "mapping", sim_config=load_sim_config())


def _body_motion(sim):
    """Ground speed, lateral speed (body frame) [m/s] and yaw rate [rad/s] of the truth, by differences."""
    dt = 1.0 / sim.config.truth.output_rate_hz
    xy, psi = sim.truth[:, :2], sim.truth[:, S.PSI]
    d = np.diff(xy, axis=0) / dt
    mid = psi[:-1] + 0.5 * np.diff(psi)
    c, s = np.cos(mid), np.sin(mid)
    return d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c, np.diff(psi) / dt


def _sensors_equal(a, b, topics) -> None:
    for topic in topics:
        for key, value in a.topics[topic].columns.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, b.topics[topic].columns[key], err_msg=f"{topic} {key}")


def test_effective_track_varies_with_turn_rate(ideal_sim):
    sim = simulate(0, "mapping", sim_config=world(track_excess=0.03, track_excess_per_rad_s=0.15))
    x = sim.truth
    _, _, r = _body_motion(sim)
    wheel_rate_diff = 0.5 * (x[:-1, S.WR] * x[:-1, S.RR] - x[:-1, S.WL] * x[:-1, S.RL]
                             + x[1:, S.WR] * x[1:, S.RR] - x[1:, S.WL] * x[1:, S.RL])
    turning = np.abs(r) > 0.1
    track = wheel_rate_diff[turning] / r[turning]
    # T_eff / T against |r|: a line with the configured intercept and slope
    slope, intercept = np.polyfit(np.abs(r[turning]), track / 0.5, 1)
    assert intercept == pytest.approx(1.03, abs=0.01)
    assert slope == pytest.approx(0.15, abs=0.02)
    assert np.ptp(track) > 0.02  # it really varies along the run (turns of different rates)
    np.testing.assert_allclose(effective_track_m(sim.config.realism, 0.5, 0.5), 0.5 * (1.03 + 0.075))
    # the body moves exactly as in the ideal world; only the wheels and what sees them differ
    np.testing.assert_array_equal(sim.truth[:, :3], ideal_sim.truth[:, :3])
    _sensors_equal(sim, ideal_sim, ("/imu/data", "/gnss/fix", "/map_pose"))
    assert not np.array_equal(sim.topics["/joint_states"].columns["velocity"],
                              ideal_sim.topics["/joint_states"].columns["velocity"])


def test_longitudinal_slip_grows_with_acceleration():
    k = 0.04
    sim = simulate(0, "mapping", sim_config=world(longitudinal_slip_per_accel_s2_m=k))
    x = sim.truth
    v, _, _ = _body_motion(sim)
    rim = 0.5 * (x[:, S.WR] * x[:, S.RR] + x[:, S.WL] * x[:, S.RL])
    rim = 0.5 * (rim[:-1] + rim[1:])
    dt = 1.0 / sim.config.truth.output_rate_hz
    accel = np.gradient(v, dt)
    moving = v > 0.2
    ratio = rim[moving] / v[moving]
    a = accel[moving]
    accelerating, braking, cruising = a > 0.4, a < -0.4, np.abs(a) < 0.01
    assert accelerating.sum() > 50 and braking.sum() > 50 and cruising.sum() > 1000
    assert np.median(ratio[accelerating]) == pytest.approx(1.0 + k * 0.5, abs=0.003)   # the 0.5 m/s^2 limit
    assert np.median(ratio[braking]) == pytest.approx(1.0 - k * 0.5, abs=0.003)
    assert np.median(ratio[cruising]) == pytest.approx(1.0, abs=1e-4)


def test_icr_offset_makes_the_body_slide_in_turns(ideal_sim):
    sim = simulate(0, "mapping", sim_config=world(icr_offset_m=0.03))
    _, lateral, r = _body_motion(sim)
    turning = np.abs(r) > 0.3
    np.testing.assert_allclose(lateral[turning], -0.03 * r[turning], atol=2e-3)
    _, lateral_ideal, _ = _body_motion(ideal_sim)
    assert np.max(np.abs(lateral_ideal)) < 1e-3
    # the truth is our own exact integration, with the lateral velocity
    cfg = sim.config.truth
    v, rr = commanded_twist(sim_route("mapping"), cfg.integration_rate_hz, cfg.max_accel_m_s2, cfg.max_yaw_accel_rad_s2)
    pose = integrate_arcs(sim_route("mapping").start, v, rr, 1.0 / cfg.integration_rate_hz, -0.03 * rr)
    every = int(round(cfg.integration_rate_hz / cfg.output_rate_hz))
    np.testing.assert_allclose(sim.truth[:, :3], pose[::every], atol=1e-12)


def sim_route(run):
    from compare.sim.route import ROUTES

    return ROUTES[run]


def test_tyre_radii_vary_slowly():
    sigma, tau = 0.003, 300.0
    sim = simulate(0, "main", sim_config=world(radius_variation_sigma=sigma, radius_variation_tau_s=tau))
    cal = sim.calibration_truth
    for radius, base in ((cal.RR, sim.true_radius_right_m), (cal.RL, sim.true_radius_left_m)):
        rel = radius / base - 1.0
        assert 0.1 * sigma < np.std(rel) < 3.0 * sigma
        assert np.max(np.abs(rel)) < 5 * sigma
        # slow: over one second it moves by ~sigma sqrt(2 / tau) at most, not by sigma
        step = np.abs(np.diff(rel[::200]))
        assert np.percentile(step, 99) < 4 * sigma * math.sqrt(2.0 / tau)
    assert not np.allclose(cal.RR / sim.true_radius_right_m, cal.RL / sim.true_radius_left_m)  # independent wheels
    # the encoders see the varying radius: wheel speed x radius is still the ground speed
    x = sim.truth
    v = 0.5 * (x[:, S.WR] * x[:, S.RR] + x[:, S.WL] * x[:, S.RL])
    v_nominal = 0.5 * (x[:, S.WR] * sim.true_radius_right_m + x[:, S.WL] * sim.true_radius_left_m)
    ground, _, _ = _body_motion(sim)
    moving = ground > 0.3
    v_mid = 0.5 * (v[:-1] + v[1:])[moving]
    vn_mid = 0.5 * (v_nominal[:-1] + v_nominal[1:])[moving]
    assert np.max(np.abs(v_mid / ground[moving] - 1.0)) < 1e-3
    assert np.std(vn_mid / ground[moving] - 1.0) > 0.2 * sigma


def test_gyro_scale_factor(ideal_sim):
    sim = simulate(0, "mapping", sim_config=world(gyro_scale_factor_error=0.01))
    z = sim.topics["/imu/data"].columns["angular_velocity"][:, 2]
    z_ideal = ideal_sim.topics["/imu/data"].columns["angular_velocity"][:, 2]
    # same noise draws: the difference is exactly 1 % of the true yaw rate
    idx = np.searchsorted(ideal_sim.truth_ns, sim.topics["/imu/data"].header_ns)
    rate = np.interp(sim.topics["/imu/data"].header_ns, sim.truth_ns[1:], np.diff(sim.truth[:, S.PSI]) * 200.0)
    assert idx.size == z.size
    slope = np.polyfit(rate, z - z_ideal, 1)[0]
    assert slope == pytest.approx(0.01, abs=5e-4)
    _sensors_equal(sim, ideal_sim, ("/joint_states", "/gnss/fix", "/map_pose"))
    np.testing.assert_array_equal(sim.truth, ideal_sim.truth)


def _gnss_error(sim, log):
    model: GnssModel = load_robot_config().sources["gnss"].model
    gnss = log.source("gnss")
    xy, yaw = sim.reference.interpolate(gnss.t)
    antenna = np.array([model.h(np.array([p[0], p[1], y, 0, 0, 0, 0, 0])) for p, y in zip(xy, yaw)])
    keep = gnss.t < log.metadata["gnss_degraded_from_t"] if "gnss_degraded_from_t" in log.metadata and \
        log.metadata["gnss_degraded_from_t"] else np.ones(len(gnss), dtype=bool)
    return gnss.t[keep], (gnss.z - antenna)[keep], gnss.cov[keep]


def test_gauss_markov_process_has_the_configured_std_and_correlation():
    rng = np.random.default_rng(11)
    tau, dt = 60.0, 0.1
    x = gauss_markov(400_000, 0.7, tau, dt, rng, dim=2)
    assert np.std(x) == pytest.approx(0.7, rel=0.05)
    for lag_s in (10.0, 30.0, 60.0):
        k = int(lag_s / dt)
        rho = np.mean(x[:-k] * x[k:]) / np.mean(x * x)
        assert rho == pytest.approx(math.exp(-lag_s / tau), abs=0.04)


def test_gnss_error_is_correlated_over_tens_of_seconds():
    """The simulated fixes' error: ~0.7 m per axis, reported, and its autocorrelation at 30 s lies in the
    range a 30-120 s correlation time gives (pooled over seeds, both axes)."""
    cfg = world(gnss_correlated_sigma_m=0.7, gnss_correlated_tau_s=60.0)
    num = den = 0.0
    lag = 300  # 30 s at 10 Hz
    stds = []
    for seed in range(6):
        sim = simulate(seed, "main", sim_config=cfg)
        t, err, cov = _gnss_error(sim, simulated_log(seed, "main", sim_config=cfg))
        assert np.all(np.diff(t) < 0.2)  # contiguous fixes (the lag is in samples)
        num += float(np.sum(err[:-lag] * err[lag:]))
        den += float(np.sum(err * err)) * (len(err) - lag) / len(err)
        stds.append(np.std(err))
        np.testing.assert_allclose(np.sqrt(cov[:, 0, 0]), math.hypot(0.02, 0.7), rtol=1e-9)
    rho = num / den
    assert math.exp(-30.0 / 30.0) <= rho <= math.exp(-30.0 / 120.0)
    assert 0.35 < np.median(stds) < 1.05
    # the ideal world's RTK error is white: no correlation at 30 s
    sim = simulate(0, "main")
    _, err, _ = _gnss_error(sim, simulated_log(0, "main"))
    assert abs(np.mean(err[:-lag] * err[lag:]) / np.mean(err * err)) < 0.1


def test_gnss_solution_latency():
    latency = 0.05
    cfg = world(gnss_solution_latency_s=latency)
    sim = simulate(0, "main", sim_config=cfg)
    t, err, _ = _gnss_error(sim, simulated_log(0, "main", sim_config=cfg))
    ref = sim.reference
    xy_next, _ = ref.interpolate(t + 0.005)
    xy_prev, _ = ref.interpolate(t - 0.005)
    vel = (xy_next - xy_prev) / 0.01
    moving = np.linalg.norm(vel, axis=1) > 0.3
    # the fix lags: error ~ -latency * velocity (least squares over both axes)
    fit = -np.sum(err[moving] * vel[moving]) / np.sum(vel[moving] ** 2)
    assert fit == pytest.approx(latency, abs=0.01)


# --------------------------------------------------------------------------- the realistic preset as a whole


def test_realistic_world_disagrees_with_the_model():
    """Wheel odometry (the estimators' model with the true constant radii and the physical track) no longer
    gives the true yaw rate: the realistic world turns ~10 % slower than its wheels say in turns."""
    sim = simulate(0, "mapping", preset="realistic")
    x = sim.truth
    _, _, r = _body_motion(sim)
    model_rate = (x[:, S.WR] * sim.true_radius_right_m - x[:, S.WL] * sim.true_radius_left_m) / 0.5
    model_rate = 0.5 * (model_rate[:-1] + model_rate[1:])
    turning = np.abs(r) > 0.3
    excess = np.median(model_rate[turning] / r[turning])
    assert 1.06 < excess < 1.14
    ideal = simulate(0, "mapping")
    x = ideal.truth
    _, _, r = _body_motion(ideal)
    model_rate = (x[:, S.WR] * ideal.true_radius_right_m - x[:, S.WL] * ideal.true_radius_left_m) / 0.5
    model_rate = 0.5 * (model_rate[:-1] + model_rate[1:])
    turning = np.abs(r) > 0.3
    assert np.median(model_rate[turning] / r[turning]) == pytest.approx(1.0, abs=1e-3)


def test_realistic_api_and_spec():
    log = simulated_log(2, "mapping", preset="realistic")
    assert log.name == "yape_mapping_seed2_realistic"
    assert "gyro_scale_factor_error" in log.metadata["realism"]
    assert log.metadata["transport"] == {"gnss": [0.15, 0.05]}
    same = open_log("sim:2:mapping:realistic")
    for name, s in log.sources.items():
        np.testing.assert_array_equal(s.z, same.source(name).z)
        np.testing.assert_array_equal(s.arrival, same.source(name).arrival)


# --------------------------------------------------------------------------- transport delay


def test_transport_delay_moves_arrival_only():
    cfg = dataclasses.replace(load_sim_config(), transport={"gnss": TransportConfig(0.5, 0.1),
                                                            "map_pose": TransportConfig(0.2, 0.0)})
    log = simulated_log(3, "mapping", sim_config=cfg)
    ideal = simulated_log(3, "mapping")
    assert log.name == "yape_mapping_seed3_yape"
    for name in log.sources:
        np.testing.assert_array_equal(log.source(name).t, ideal.source(name).t)  # stamps true
        np.testing.assert_array_equal(log.source(name).z, ideal.source(name).z)
    late = log.source("gnss").arrival - log.source("gnss").t
    ulp = 1e-6  # stamps near 1.7e9 s: float seconds resolve ~0.24 us
    assert late.min() >= 0.5 - ulp and late.max() < 0.6 + ulp
    assert np.mean(late) == pytest.approx(0.55, abs=0.01) and np.std(late) == pytest.approx(0.1 / math.sqrt(12), rel=0.1)
    np.testing.assert_allclose(log.source("map_pose").arrival - log.source("map_pose").t, 0.2, atol=ulp)
    assert log.source("encoders").t_arrival_s is None and log.source("gyro").t_arrival_s is None
    # the bag's record times move by the same delay: the recorder sees the message when it arrives
    sim, sim_ideal = simulate(3, "mapping", sim_config=cfg), simulate(3, "mapping")
    moved = (sim.topics["/gnss/fix"].receive_ns - sim_ideal.topics["/gnss/fix"].receive_ns) * 1e-9
    assert moved.min() >= 0.5 - 1e-9 and moved.max() < 0.6
    np.testing.assert_array_equal(sim.topics["/imu/data"].receive_ns, sim_ideal.topics["/imu/data"].receive_ns)


def test_simulate_cli_preset(tmp_path, capsys):
    from compare.cli.main import main

    assert main(["simulate", "--preset", "realistic", "--run", "mapping", "--format", "ros1", "--seed", "4",
                 "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "yape_mapping_seed4_realistic.bag" in out and "gyro_scale_factor_error" in out
    assert "transport delay gnss: 150 ms" in out
    bag = open_log(str(tmp_path / "yape_mapping_seed4_realistic.bag"))
    mem = simulated_log(4, "mapping", preset="realistic")
    for name in ("encoders", "gyro", "map_pose"):
        np.testing.assert_allclose(bag.source(name).z, mem.source(name).z, atol=1e-9)
    truth = np.loadtxt(tmp_path / "yape_mapping_seed4_realistic.calibration.csv", delimiter=",", skiprows=1)
    assert np.ptp(truth[:, 1]) > 0  # the varying radius is in the calibration truth
    with pytest.raises(SystemExit):
        main(["simulate", "--preset", "realistic", "--sim-config", "x.yaml", "-o", str(tmp_path)])
