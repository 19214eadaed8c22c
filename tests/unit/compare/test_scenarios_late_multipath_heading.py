"""Issue 12 scenarios: arrival-only delays (late_absolute), multipath at RTK sigma with gates on
(multipath_rtk), a start with no heading prior (unknown_heading), and the robot settings a scenario
lays over the robot config."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from compare.estimators import ESTIMATOR_NAMES, make_estimator
from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import load_robot_config, robot_config_mapping
from compare.log import crop_log
from compare.open_log import open_log
from compare.scenarios.operations import AddNoise, Delay, OperationContext, ScaleCovariance
from compare.scenarios.scenario import Scenario, builtin_scenario, load_scenario
from fusion import Measurement
from fusion.errors import ConfigError
from fusion.initialization import PoseInitializer
from tests.unit.compare.test_scenarios import T0, make_log, write


def ctx(seed=0):
    return OperationContext(T0, T0 + 400.0, np.random.default_rng(seed))


# --------------------------------------------------------------------------- delay


def test_delay_moves_arrival_not_stamps():
    log = make_log(100.0, gnss_cov=True)
    out = Delay(("gnss", "map_pose"), delay_s=0.5, jitter_s=0.1).apply(log, ctx())
    for name in log.sources:
        np.testing.assert_array_equal(out.sources[name].t, log.sources[name].t)
        np.testing.assert_array_equal(out.sources[name].z, log.sources[name].z)
    for name in ("gnss", "map_pose"):
        late = out.sources[name].arrival - out.sources[name].t
        assert late.min() >= 0.5 and late.max() < 0.6
        assert np.std(late) == pytest.approx(0.1 / math.sqrt(12), rel=0.15)
    assert out.sources["encoders"].t_arrival_s is None
    # delays add up: a second delay moves the arrival on from where the first left it
    twice = Delay(("gnss",), delay_s=0.25).apply(out, ctx())
    np.testing.assert_allclose(twice.sources["gnss"].arrival - out.sources["gnss"].arrival, 0.25, atol=1e-9)
    # ...and the measurements carry it
    m = out.sources["gnss"].measurement(3)
    assert m.t == log.sources["gnss"].t[3] and 0.5 <= m.arrival - m.t < 0.6


def test_late_absolute_builtin():
    sc = builtin_scenario("late_absolute")
    assert [op.op for op in sc.operations] == ["delay"]
    log = make_log(100.0)
    out = sc.apply(log)
    for name in ("gnss", "map_pose"):
        late = out.sources[name].arrival - out.sources[name].t
        assert 0.5 <= late.min() and late.max() < 0.6
    assert sc.outage_windows(log) == []  # late is not out
    bad = {"name": "x", "operations": [{"delay": {"source": "gnss", "delay_s": -1.0}}]}
    with pytest.raises(ConfigError, match=r"operations\[0\]\.delay\.delay_s must be >= 0"):
        Scenario.from_mapping(bad, "f.yaml")


def test_windowed_noise_and_covariance():
    log = make_log(100.0, gnss_cov=True)
    noisy = AddNoise(("gnss",), sigma=(0.5,), start_s=10.0, duration_s=20.0).apply(log, ctx())
    t = log.sources["gnss"].t
    inside = (t >= T0 + 10.0) & (t < T0 + 30.0)
    diff = noisy.sources["gnss"].z - log.sources["gnss"].z
    assert np.all(diff[~inside] == 0.0)
    assert np.std(diff[inside]) == pytest.approx(0.5, rel=0.15)
    # without a window: the same draws as before windows existed
    whole = AddNoise(("gnss",), sigma=(0.5,)).apply(log, ctx())
    np.testing.assert_array_equal((whole.sources["gnss"].z - log.sources["gnss"].z)[inside], diff[inside])
    told = ScaleCovariance(("gnss",), factor=625.0, start_s=10.0, duration_s=20.0).apply(log, ctx())
    np.testing.assert_array_equal(told.sources["gnss"].cov[~inside], log.sources["gnss"].cov[~inside])
    np.testing.assert_allclose(told.sources["gnss"].cov[inside], log.sources["gnss"].cov[inside] * 625.0)
    built = ScaleCovariance(("map_pose",), factor=4.0, sigma=(0.05, 0.05, 0.01), start_s=50.0).apply(log, ctx())
    tm = log.sources["map_pose"].t
    np.testing.assert_allclose(built.sources["map_pose"].cov[tm < T0 + 50.0, 0, 0], 0.05**2)
    np.testing.assert_allclose(built.sources["map_pose"].cov[tm >= T0 + 50.0, 0, 0], 4 * 0.05**2)


# --------------------------------------------------------------------------- robot settings


def test_scenario_robot_settings_configure_every_run(tmp_path):
    path = write(tmp_path, """
name: gated
robot:
  estimator: {initial_heading: prior}
  sources:
    gnss: {gate_probability: 0.99}
operations: []
""")
    sc = load_scenario(path)
    robot = load_robot_config()
    configured = sc.configure(robot)
    assert configured.estimator.initial_heading == "prior" and configured.sources["gnss"].gate_probability == 0.99
    assert robot.estimator.initial_heading == "fixes" and robot.sources["gnss"].gate_probability is None
    assert robot_config_mapping(configured)["sources"]["map_pose"] == robot_config_mapping(robot)["sources"]["map_pose"]
    assert builtin_scenario("nominal").configure(robot) is robot  # no settings: the very same config
    # written back and loaded again (DIR/config/scenarios/*.yaml)
    again = Scenario.from_mapping(sc.to_mapping(), "again")
    assert again == sc
    assert robot_config_mapping(again.configure(robot)) == robot_config_mapping(configured)


@pytest.mark.parametrize("robot_yaml, message", [
    ("robot: {geometry: {track_width_m: 1.0}}", r"robot: unknown key\(s\) geometry"),
    ("robot: {estimator: {initial_heading: guess}}", "initial_heading must be one of fixes, prior"),
    ("robot: {estimator: {rate: 10}}", r"unknown key\(s\) rate"),
    ("robot: {sources: {gnss: {kind: pose}}}", "may tune a source, not change its kind"),
])
def test_scenario_robot_settings_errors_at_load(tmp_path, robot_yaml, message):
    path = write(tmp_path, f"name: bad\n{robot_yaml}\n")
    with pytest.raises(ConfigError, match=r"s\.yaml.*" + message):
        load_scenario(path)


def test_scenario_robot_settings_errors_per_robot(tmp_path):
    sc = load_scenario(write(tmp_path, "name: bad\nrobot: {sources: {gps: {gate_probability: 0.99}}}\n"))
    with pytest.raises(ConfigError, match=r"s\.yaml: robot\.sources\.gps: robot config yape has no source 'gps'"):
        sc.configure(load_robot_config())
    sc = load_scenario(write(tmp_path, "name: bad\nrobot: {sources: {gnss: {gate_probability: 2.0}}}\n"))
    with pytest.raises(ConfigError, match=r"s\.yaml: robot .*gnss\.gate_probability must lie in \(0, 1\)"):
        sc.configure(load_robot_config())


# --------------------------------------------------------------------------- multipath at RTK sigma


def test_multipath_rtk_is_a_7m_jump_at_rtk_sigma_with_the_map_pose_and_gates_on():
    sc = builtin_scenario("multipath_rtk")
    assert sc.withheld == ()
    log = open_log("sim:0")
    out = sc.apply(log)
    jump = np.linalg.norm(out.source("gnss").z - log.source("gnss").z, axis=1)
    assert np.count_nonzero(jump > 0) == 100  # 2 x 5 s at 10 Hz
    np.testing.assert_allclose(jump[jump > 0], 7.0)
    # reported at RTK sigma: the covariance is untouched, 2 cm
    np.testing.assert_array_equal(out.source("gnss").cov, log.source("gnss").cov)
    assert np.allclose(np.sqrt(out.source("gnss").cov[jump > 0, 0, 0]), 0.02)
    jumped_t = out.source("gnss").t[jump > 0] - log.t_start
    assert jumped_t.max() < log.metadata["gnss_degraded_from_t"] - log.t_start  # inside the RTK span
    assert len(out.source("map_pose")) == len(log.source("map_pose"))
    robot = sc.configure(load_robot_config())
    assert robot.sources["gnss"].gate_probability == robot.sources["map_pose"].gate_probability == 0.999


# --------------------------------------------------------------------------- unknown heading


def test_initializer_prior_heading_takes_the_position_only():
    config = builtin_scenario("unknown_heading").configure(load_robot_config())
    assert config.estimator.initial_heading == "prior"
    assert config.estimator.initial_sigma[2] == pytest.approx(math.pi)
    gnss = config.with_sources(["encoders", "gyro", "gnss"])
    init = PoseInitializer(gnss)
    found = init.offer(0.1, [Measurement(0.1, "gnss", np.array([3.0, 4.0]))])
    assert found is not None  # at the first fix: no baseline needed
    d = gnss.sources["gnss"].model.lever_arm_d_m
    np.testing.assert_allclose(found.pose, [3.0 - d, 4.0, 0.0])  # the prior heading, 0 rad
    assert found.covariance[2, 2] == pytest.approx(math.pi**2)
    assert found.covariance[0, 0] == pytest.approx(0.02**2 + d**2)
    # the default takes the heading from two fixes a baseline apart
    fixes = PoseInitializer(load_robot_config().with_sources(["encoders", "gyro", "gnss"]))
    assert fixes.offer(0.1, [Measurement(0.1, "gnss", np.array([3.0, 4.0]))]) is None
    found = fixes.offer(0.2, [Measurement(0.2, "gnss", np.array([3.0, 5.5]))])
    assert found.pose[2] == pytest.approx(math.pi / 2)


def test_unknown_heading_inputs():
    sc = builtin_scenario("unknown_heading")
    assert sc.withheld == ("map_pose",)
    log = open_log("sim:0")
    out = sc.apply(log)
    t = out.source("gnss").t - log.t_start
    err = out.source("gnss").z - log.source("gnss").z
    early = t < 30.0
    assert np.std(err[early]) == pytest.approx(0.5, rel=0.1) and np.all(err[~early] == 0.0)
    sigma = np.sqrt(out.source("gnss").cov[:, 0, 0])
    np.testing.assert_allclose(sigma[early], 0.5004, rtol=1e-3)
    np.testing.assert_allclose(sigma[~early], np.sqrt(log.source("gnss").cov[~early, 0, 0]))


@pytest.fixture(scope="module")
def unknown_heading_case():
    sc = builtin_scenario("unknown_heading")
    log = crop_log(open_log("sim:0"), 8.0)  # the first fixes and a 1 m baseline come within 1 s
    inputs = sc.apply(log)
    robot = sc.configure(load_robot_config())
    present = [n for n in robot.sources if n in inputs.sources and len(inputs.sources[n])]
    return log, inputs, robot.with_sources(present), tick_schedule(inputs, robot.estimator.rate_hz)


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_unknown_heading_is_honoured_by_every_estimator(unknown_heading_case, name):
    """Every estimator starts from the prior heading (0 rad, sigma pi) at the first fix, not from the fixes:
    the true start heading is 0.4 rad, which two 0.5 m-noisy fixes 1 m apart would give only roughly."""
    log, inputs, robot, ticks = unknown_heading_case
    run = run_estimator(make_estimator(name, robot), inputs, ticks)
    first = int(np.argmax(run.P[:, 0, 0] < 1.0))  # the first tick with a position
    assert run.t[first] - log.t_start < 0.2  # at the first fix (the first GNSS sample is at ~0.1 s)
    assert abs(run.x[first, 2]) < 0.05 and run.P[first, 2, 2] > 2.0
    with_fixes = run_estimator(make_estimator(name, dataclasses.replace(
        robot, estimator=dataclasses.replace(robot.estimator, initial_heading="fixes"))), inputs, ticks)
    first_fixes = int(np.argmax(with_fixes.P[:, 0, 0] < 1.0))
    assert with_fixes.t[first_fixes] > run.t[first]  # waits for a baseline
    if name.startswith("smoother"):  # it says which prior it started from, and factors the weak start stably
        assert run.info["heading_from"] == "prior" and run.info["heading_prior_sigma_rad"] > 3.0
        assert run.info["standstill"] is True and run.info["factorization"] == "qr"


def test_compare_and_run_lay_the_scenario_settings_over_the_robot(unknown_heading_case):
    """The harness paths (compare's run groups, locbench run) configure each run with the scenario."""
    from compare.harness.case import run_log
    from compare.harness.comparison import GroupSpec, RunSpec, run_groups

    log, _, _, _ = unknown_heading_case
    sc = builtin_scenario("unknown_heading")
    (group,) = run_groups([GroupSpec(log, sc, (RunSpec("ekf", True),))], load_robot_config())
    case = group.cases[0]
    first = int(np.argmax(case.sigma[:, 0] < 1.0))
    assert case.t[first] - log.t_start < 0.2 and abs(case.x[first, 2]) < 0.05
    run = run_log(log, "ekf", load_robot_config(), sc).run
    first = int(np.argmax(run.P[:, 0, 0] < 1.0))
    assert run.t[first] - log.t_start < 0.2 and abs(run.x[first, 2]) < 0.05
