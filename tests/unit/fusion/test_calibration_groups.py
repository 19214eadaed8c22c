"""Per-group calibration (``estimator.calibrate: [radii, bias, track]``): config, model, prior, EKF, smoother.

A group that is not calibrated is held at nominal: exactly (bit for bit) in
the EKF, whose gain rows of it are masked at every tick, and by a pin factor
in the smoother. ``calibrate: [radii, bias]`` is ``calibration: true`` and
``calibrate: []`` is ``calibration: false``, array for array.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import builtin_config, load_robot_config, robot_config_mapping
from compare.log import crop_log
from compare.open_log import open_log
from fusion import ConfigError, RobotConfig, S
from fusion.ekf import Ekf
from fusion.initialization import FROZEN_CALIBRATION_SIGMA, prior_state
from fusion.state import BASE_LAYOUT, TRACK_LAYOUT

CONFIG = load_robot_config()
ALL = ("radii", "bias", "track")
TOL = 1e-9


def write_variant(tmp_path, mutate):
    data = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    mutate(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def estimator_section(**changes):
    def mutate(d):
        d["estimator"].pop("calibration")
        d["estimator"].update(changes)
    return mutate


# -- config ---------------------------------------------------------------------------------------------


def test_calibrate_list_in_canonical_order(tmp_path):
    config = load_robot_config(write_variant(tmp_path, estimator_section(calibrate=["track", "radii"])))
    assert config.calibrate == ("radii", "track") and config.layout == TRACK_LAYOUT
    config = load_robot_config(write_variant(tmp_path, estimator_section(calibrate=[])))
    assert config.calibrate == () and not config.estimator.calibration and config.layout == BASE_LAYOUT


def test_short_form_and_default():
    assert CONFIG.calibrate == ("radii", "bias") and CONFIG.estimator.calibration
    assert CONFIG.with_calibration(False).calibrate == ()
    assert CONFIG.with_calibration(True).calibrate == ("radii", "bias")
    assert CONFIG.with_calibration(["bias", "track"]).calibrate == ("bias", "track")
    assert CONFIG.with_calibration(iter(["radii"])).calibrate == ("radii",)
    noise = {"X": 1e-4, "Y": 1e-4, "psi": 1e-5, "wR": 4.0, "wL": 4.0, "RR": 1e-9, "RL": 1e-9, "b": 1e-9}
    assert RobotConfig.from_mapping({"name": "r", "geometry": {"track_width_m": 0.5, "wheel_radius_right_m": 0.1,
                                                             "wheel_radius_left_m": 0.1}, "process_noise": noise,
                                     "sources": {"encoders": {"kind": "encoders", "sigma_rad_s": 0.05}}}
                                    ).calibrate == ("radii", "bias")


def test_the_simulated_robot_keeps_the_papers_groups():
    config = load_robot_config(builtin_config("robots", "yape.yaml"))
    assert config.calibrate == ("radii", "bias") and config.layout == BASE_LAYOUT


@pytest.mark.parametrize("name, groups", [("husky.yaml", ()), ("mrclam.yaml", ("track",)), ("tuc.yaml", ("radii",))])
def test_real_robots_calibrate_the_groups_their_tuning_data_chose(name, groups):
    """The real robots' groups come from `locbench tune --select-calibration` (tuned/*_calibration.yaml), not
    from a hand edit: the file says so and lists the subsets' ratios."""
    config = load_robot_config(builtin_config("robots", name))
    assert config.calibrate == groups
    assert config.layout.track == ("track" in groups)
    chosen = builtin_config("robots", "tuned", name.replace(".yaml", "_calibration.yaml")).read_text()
    assert "--select-calibration 60:10" in chosen and "median ratio" in chosen


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"calibrate": ["radii", "wheels"]}, ["estimator.calibrate", "'wheels'", "allowed: radii, bias, track"]),
        ({"calibrate": ["bias", "bias"]}, ["estimator.calibrate", "bias", "more than once"]),
        ({"calibrate": "radii"}, ["estimator.calibrate", "list", "radii, bias, track"]),
        ({"calibrate": ["radii"], "calibration": True}, ["estimator", "calibrate", "calibration", "not both"]),
        ({"initial_sigma": {"T": -0.1}}, ["estimator.initial_sigma.T", "positive"]),
        ({"initial_sigma": {"track": 0.1}}, ["estimator.initial_sigma", "track", "allowed"]),
    ],
)
def test_bad_calibrate_names_file_and_key(tmp_path, changes, words):
    path = write_variant(tmp_path, estimator_section(**changes))
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message, message


def test_bad_track_process_noise_names_the_key(tmp_path):
    path = write_variant(tmp_path, lambda d: d["process_noise"].update(T=-1e-8))
    with pytest.raises(ConfigError, match=r"process_noise.*T"):
        load_robot_config(path)


def test_with_calibration_rejects_unknown_groups():
    with pytest.raises(ConfigError, match="unknown calibration group 'wheelbase'; allowed: radii, bias, track"):
        CONFIG.with_calibration(["wheelbase"])
    with pytest.raises(ConfigError, match="more than once"):
        CONFIG.with_calibration(["radii", "radii"])
    with pytest.raises(ConfigError, match="list of calibration groups"):
        CONFIG.with_calibration("radii")


def test_track_settings_from_yaml(tmp_path):
    def mutate(d):
        estimator_section(calibrate=["radii", "bias", "track"])(d)
        d["estimator"]["initial_sigma"]["T"] = 0.02
        d["process_noise"]["T"] = 3e-8
    config = load_robot_config(write_variant(tmp_path, mutate))
    assert config.estimator.initial_sigma_track_m == 0.02 and config.process_noise.T == 3e-8
    x0, P0 = prior_state(config)
    assert x0[S.T] == config.geometry.track_width_m and P0[S.T, S.T] == 0.02**2
    assert config.model.Q(0.5)[S.T, S.T] == 3e-8 * 0.5


@pytest.mark.parametrize("groups", [(), ("radii",), ("bias", "track"), ALL])
def test_resolved_config_round_trips_the_groups(groups):
    robot = CONFIG.with_calibration(groups)
    again = RobotConfig.from_mapping(yaml.safe_load(yaml.safe_dump(robot_config_mapping(robot))), "resolved")
    assert again.calibrate == robot.calibrate and again.layout == robot.layout
    np.testing.assert_array_equal(again.estimator.initial_sigma, robot.estimator.initial_sigma)
    assert again.estimator.initial_sigma_track_m == robot.estimator.initial_sigma_track_m
    assert again.process_noise == robot.process_noise


# -- model and prior per group --------------------------------------------------------------------------


@pytest.mark.parametrize("groups", [(), ("radii",), ("bias",), ("track",), ("radii", "track"), ALL])
def test_frozen_groups_get_no_process_noise_and_a_frozen_prior(groups):
    config = CONFIG.with_calibration(groups)
    layout = config.layout
    assert layout.track == ("track" in groups)
    q = np.diag(config.model.Q(1.0))
    x0, P0 = prior_state(config)
    assert q.shape == (layout.dim,) and x0.shape == (layout.dim,) and P0.shape == (layout.dim, layout.dim)
    sigma = np.sqrt(np.diag(P0))
    densities = CONFIG.process_noise.densities(layout)
    for group in layout.groups:
        idx = layout.group_indices(group)
        if group in groups:
            np.testing.assert_array_equal(q[idx], densities[idx])
            assert np.all(sigma[idx] > 100 * FROZEN_CALIBRATION_SIGMA)
        else:
            assert np.all(q[idx] == 0.0)
            np.testing.assert_allclose(sigma[idx], FROZEN_CALIBRATION_SIGMA, rtol=1e-12)
    np.testing.assert_array_equal(x0[layout.calibration], CONFIG.geometry.nominal_state_values(layout))
    np.testing.assert_array_equal(q[:5], densities[:5])  # pose and wheel speeds untouched


# -- the EKF per group ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim():
    log = crop_log(open_log("sim"), 60.0)
    return log, tick_schedule(log, CONFIG.estimator.rate_hz)


def _nominal(config):
    layout = config.layout
    return dict(zip(layout.calibration.tolist(), config.geometry.nominal_state_values(layout)))


@pytest.mark.parametrize("groups", [("radii",), ("bias",), ("track",), ("radii", "track"), ("bias", "track"), ALL])
def test_ekf_holds_exactly_the_frozen_groups(sim, groups):
    log, ticks = sim
    config = CONFIG.with_calibration(groups)
    run = Ekf(config).run_ticks(ticks)
    assert run.x.shape == (len(ticks), config.layout.dim)
    nominal = _nominal(config)
    for i in config.layout.calibration.tolist():
        moved = np.max(np.abs(run.x[:, i] - nominal[i]))
        if i in config.frozen_states:
            assert moved == 0.0, (groups, i)  # exactly nominal, at every tick
        else:
            assert moved > 1e-4, (groups, i)  # estimated: the sim's truth is off nominal
    assert np.all(np.linalg.eigvalsh(run.P)[:, 0] > 0)


@pytest.mark.portable
@pytest.mark.parametrize("groups", [("radii",), ("bias",), ("track",), ("radii", "track"), ALL])
def test_compiled_equals_numpy_backend_per_group(sim, groups):
    log, ticks = sim
    config = CONFIG.with_calibration(groups)
    ticks = ticks[:2400]
    ref = Ekf(config, backend="numpy").run_ticks(ticks)
    fast = Ekf(config).run_ticks(ticks)
    online = Ekf(config)
    steps = [online.step(tk.t, tk.measurements) for tk in ticks]
    assert np.max(np.abs(fast.x - ref.x)) <= TOL and np.max(np.abs(fast.P - ref.P)) <= TOL
    np.testing.assert_array_equal(np.array([e.x for e in steps]), fast.x)
    np.testing.assert_array_equal(np.array([e.P for e in steps]), fast.P)
    assert len(ref.innovations) == len(fast.innovations)
    np.testing.assert_allclose(fast.innovations.nis, ref.innovations.nis, rtol=1e-9, atol=1e-9)


@pytest.mark.portable
@pytest.mark.parametrize("groups, short", [(("radii", "bias"), True), ((), False)])
def test_calibrate_list_is_the_short_form_bit_for_bit(sim, groups, short):
    log, ticks = sim
    a, b = CONFIG.with_calibration(groups), CONFIG.with_calibration(short)
    for backend in ("compiled", "numpy"):
        ra = Ekf(a, backend=backend).run_ticks(ticks[:1800])
        rb = Ekf(b, backend=backend).run_ticks(ticks[:1800])
        np.testing.assert_array_equal(ra.x, rb.x)
        np.testing.assert_array_equal(ra.P, rb.P)


def test_ekf_on_a_world_with_the_nominal_track_keeps_it(sim):
    """The simulator is the 8-state model with the nominal track: calibrating the track finds it there
    (measured after 60 s: +3.9 mm, sigma 6.0 mm from a prior sigma of 50 mm), and the pose follows the
    8-state filter's (measured: within 0.07 mm)."""
    log, ticks = sim
    base = Ekf(CONFIG).run_ticks(ticks)
    track = Ekf(CONFIG.with_calibration(ALL)).run_ticks(ticks)
    sigma_T = np.sqrt(track.P[-1, S.T, S.T])
    assert sigma_T < 0.2 * 0.1 * CONFIG.geometry.track_width_m
    assert abs(track.x[-1, S.T] - CONFIG.geometry.track_width_m) < 2 * sigma_T
    ok = track.t > ticks[0].t + 5.0
    assert np.max(np.linalg.norm(track.x[ok, :2] - base.x[ok, :2], axis=1)) < 1e-3


# -- the smoother per group -----------------------------------------------------------------------------

pytest.importorskip("gtsam")
from baselines.smoother import FixedLagSmoother  # noqa: E402


def _run_smoother(config, log, ticks, **options):
    est = FixedLagSmoother(config, **options)
    estimates = [est.step(tk.t, tk.measurements) for tk in ticks]
    return est, np.array([e.x for e in estimates]), np.array([e.P for e in estimates])


@pytest.mark.parametrize("groups", [("radii",), ("bias", "track"), ALL])
def test_smoother_pins_exactly_the_frozen_groups(sim, groups):
    log, ticks = sim
    config = CONFIG.with_calibration(groups)
    est, x, P = _run_smoother(config, log, ticks[:1200], every_n_ticks=6)
    assert x.shape[1] == config.layout.dim and est.smoothed_trajectory().x.shape[1] == config.layout.dim
    np.testing.assert_array_equal(est._frozen, config.frozen_states)
    nominal = _nominal(config)
    started = np.any(x[:, :2] != 0.0, axis=1)
    for i in config.layout.calibration.tolist():
        moved = np.max(np.abs(x[started, i] - nominal[i]))
        if i in config.frozen_states:
            assert moved < 1e-5, (groups, i)
        else:
            assert moved > 1e-4, (groups, i)
    assert np.all(np.linalg.eigvalsh(P)[:, 0] > 0)


def test_smoother_relinearization_threshold_for_the_track():
    config = CONFIG.with_calibration(ALL)
    est = FixedLagSmoother(config)
    assert est.relinearize_threshold.shape == (9,) and est.relinearize_threshold[S.T] == 2e-3
    assert FixedLagSmoother(config, relinearize_threshold=np.full(9, 0.1)).relinearize_threshold[S.T] == 0.1
    assert FixedLagSmoother(CONFIG).relinearize_threshold.shape == (8,)
    with pytest.raises(ConfigError, match="relinearize_threshold must give 9"):
        FixedLagSmoother(config, relinearize_threshold=np.full(7, 0.1))
    with pytest.raises(ConfigError, match="relinearize_threshold must give 8"):
        FixedLagSmoother(CONFIG, relinearize_threshold=np.full(9, 0.1))


@pytest.mark.parametrize("batch, every", [(False, 1), (True, 6)])
def test_smoother_calibrate_list_is_the_short_form_bit_for_bit(sim, batch, every):
    log, ticks = sim
    ticks = ticks[:420]
    for groups, short in ((("radii", "bias"), True), ((), False)):
        _, xa, Pa = _run_smoother(CONFIG.with_calibration(groups), log, ticks, batch=batch, every_n_ticks=every)
        _, xb, Pb = _run_smoother(CONFIG.with_calibration(short), log, ticks, batch=batch, every_n_ticks=every)
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(Pa, Pb)


# -- the references do not calibrate: always the 8-state layout -----------------------------------------


@pytest.mark.parametrize("name", ["dead-reckoning", "generic-ekf"])
def test_references_return_the_8_state_layout_whatever_is_calibrated(sim, name):
    from compare.estimators import make_estimator

    log, ticks = sim
    ticks = ticks[:600]
    runs = {g: run_estimator(make_estimator(name, CONFIG.with_calibration(g)), log, ticks) for g in (True, ALL)}
    assert runs[ALL].x.shape == (len(ticks), 8)
    np.testing.assert_array_equal(runs[ALL].x, runs[True].x)
    np.testing.assert_array_equal(runs[ALL].P, runs[True].P)
