"""The GTSAM fixed-lag smoother: its factors are the shared model's, and it tracks the truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.gtsam_graph import FactorSpec, linearize_factor, whitening  # noqa: E402
from baselines.smoother import (  # noqa: E402
    FixedLagSmoother,
    IntervalPropagator,
    SmoothedTrajectory,
    measurement_error,
    motion_error,
    pin_error,
    prior_error,
)
from compare.estimators import make_estimator  # noqa: E402
from compare.harness.runner import run_estimator, tick_schedule  # noqa: E402
from compare.io.config import load_robot_config  # noqa: E402
from fusion import STATE_DIM, S  # noqa: E402
from fusion.angles import wrap_angle  # noqa: E402
from fusion.errors import ConfigError  # noqa: E402
from tests.oracles import smoother_factors, solve_factors
from tests.states import central_difference, random_states
from tests.synthetic import TRUE_BIAS, TRUE_RL, TRUE_RR, synthetic_log  # noqa: E402

CONFIG = load_robot_config()
MODEL = CONFIG.model
TS = 1.0 / 60.0




def _error_only(spec, xs):
    e, _ = spec.error(list(xs), False)
    return e


# -- factors equal the shared model (linearized by gtsam, whitening accounted for) ----------------------


@pytest.mark.parametrize("seed", range(5))
def test_motion_factor_linearizes_to_minus_F_and_identity(seed):
    x_i, x_j = random_states(2, seed)
    Q = MODEL.Q(TS)
    spec = FactorSpec((0, 1), motion_error(IntervalPropagator(MODEL, TS), 1), Q)
    (A_i, A_j), b = linearize_factor(spec, [x_i, x_j])
    W = whitening(Q)
    np.testing.assert_allclose(A_i, W @ -MODEL.F(x_i, TS), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(A_j, W, rtol=1e-12, atol=1e-9)
    e = x_j - MODEL.f(x_i, TS)
    e[S.PSI] = wrap_angle(e[S.PSI])
    np.testing.assert_allclose(b, W @ e, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("source", list(CONFIG.sources))
@pytest.mark.parametrize("seed", range(3))
def test_measurement_factor_linearizes_to_H(source, seed):
    meas = CONFIG.sources[source].model
    x = random_states(1, seed)[0]
    rng = np.random.default_rng(100 + seed)
    z = meas.h(x) + rng.normal(0, 0.1, meas.dim)
    spec = FactorSpec((0,), measurement_error([(meas, z, None, 0)]), meas.R)
    (A,), b = linearize_factor(spec, [x])
    W = whitening(meas.R)
    np.testing.assert_allclose(A, W @ meas.H(x), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b, W @ -meas.residual(z, meas.h(x)), rtol=1e-9, atol=1e-9)


def test_stacked_measurement_factor_uses_each_samples_covariance():
    enc, pose = CONFIG.sources["encoders"].model, CONFIG.sources["map_pose"].model
    x = random_states(1, 7)[0]
    items = [(enc, enc.h(x) + 0.1, None, 0), (enc, enc.h(x) - 0.05, None, 0), (pose, pose.h(x) + 0.01, None, 0)]
    R_pose = np.diag([0.1, 0.2, 0.01]) ** 2
    cov = np.zeros((7, 7))
    cov[:2, :2] = enc.R
    cov[2:4, 2:4] = enc.R
    cov[4:, 4:] = R_pose
    spec = FactorSpec((0,), measurement_error(items), cov)
    (A,), b = linearize_factor(spec, [x])
    W = whitening(cov)
    H = np.vstack([enc.H(x), enc.H(x), pose.H(x)])
    np.testing.assert_allclose(A, W @ H, atol=1e-9)
    np.testing.assert_allclose(W.T @ W, np.linalg.inv(cov), rtol=1e-9)


# -- Jacobians of the new pieces vs central finite differences -----------------------------------------


@pytest.mark.parametrize("steps", [1, 3, 6])
def test_composed_motion_factor_jacobian_matches_finite_differences(steps):
    x_i, x_j = random_states(2, 11 + steps)
    spec = FactorSpec((0, 1), motion_error(IntervalPropagator(MODEL, TS), steps), MODEL.Q(steps * TS))
    _, (J_i, J_j) = spec.error([x_i, x_j], True)
    np.testing.assert_allclose(J_i, central_difference(lambda v: _error_only(spec, [v, x_j]), x_i), atol=1e-6)
    np.testing.assert_allclose(J_j, central_difference(lambda v: _error_only(spec, [x_i, v]), x_j), atol=1e-6)
    if steps == 1:
        np.testing.assert_allclose(J_i, -MODEL.F(x_i, TS), atol=1e-15)


@pytest.mark.parametrize("source", list(CONFIG.sources))
def test_predicted_measurement_jacobian_matches_finite_differences(source):
    meas = CONFIG.sources[source].model
    x = random_states(1, 21)[0]
    z = meas.h(x)
    propagator = IntervalPropagator(MODEL, TS)
    spec = FactorSpec((0,), measurement_error([(meas, z, propagator, 4), (meas, z, None, 0)]), np.eye(2 * meas.dim))
    _, (J,) = spec.error([x], True)
    np.testing.assert_allclose(J, central_difference(lambda v: _error_only(spec, [v]), x), atol=1e-6)
    x4 = x
    for _ in range(4):
        x4 = MODEL.f(x4, TS)
    e, _ = spec.error([x], False)
    np.testing.assert_allclose(e[: meas.dim], -meas.residual(z, meas.h(x4)), atol=1e-12)


def test_prior_and_pin_jacobians_match_finite_differences():
    x = random_states(1, 5)[0]
    x0 = random_states(1, 6)[0]
    for spec in (FactorSpec((0,), prior_error(x0), np.eye(8)), FactorSpec((0,), pin_error(x0[5:]), np.eye(3))):
        _, (J,) = spec.error([x], True)
        np.testing.assert_allclose(J, central_difference(lambda v, s=spec: _error_only(s, [v]), x), atol=1e-8)


@pytest.mark.parametrize("turns", [-1, 1, 2])
def test_motion_error_wraps_psi(turns):
    x_i = random_states(1, 10)[0]
    x_j = MODEL.f(x_i, TS)
    x_j[S.PSI] += turns * 2 * math.pi + 0.01
    x_j[S.Y] -= 0.2
    e, _ = motion_error(IntervalPropagator(MODEL, TS), 1)([x_i, x_j], False)
    np.testing.assert_allclose(e, np.eye(STATE_DIM)[S.PSI] * 0.01 - np.eye(STATE_DIM)[S.Y] * 0.2, atol=1e-9)


def test_prior_wraps_psi_and_pin_is_the_calibration_offset():
    x0 = random_states(1, 8)[0]
    x = x0.copy()
    x[S.PSI] = x0[S.PSI] + 2 * math.pi - 0.01
    x[S.X] += 0.5
    e, _ = prior_error(x0)([x], False)
    np.testing.assert_allclose(e, np.eye(STATE_DIM)[S.X] * 0.5 - np.eye(STATE_DIM)[S.PSI] * 0.01, atol=1e-12)
    nominal = CONFIG.geometry.nominal_calibration()
    e, (J,) = pin_error(nominal)([x], True)
    np.testing.assert_array_equal(e, x[5:] - nominal)
    np.testing.assert_array_equal(J, np.eye(STATE_DIM)[5:])


def test_interval_propagator_is_the_model_composed_per_step():
    x = random_states(1, 9)[0]
    propagator = IntervalPropagator(MODEL, TS)
    x_m, J = x.copy(), np.eye(STATE_DIM)
    for m in range(5):
        got, got_J = propagator(x, m, True)
        np.testing.assert_allclose(got, x_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_J, J, rtol=0, atol=1e-12)
        J = MODEL.F(x_m, TS) @ J
        x_m = MODEL.f(x_m, TS)
    got, none = propagator(x, 4, False)
    assert none is None
    np.testing.assert_allclose(propagator(x + 1e-3, 2, False)[0], MODEL.f(MODEL.f(x + 1e-3, TS), TS), atol=1e-12)


# -- the smoother solves the problem it promises (oracle: tests/oracles.py, Gauss-Newton in full) ---------

# 1.2 s whose true heading crosses +pi; a state every 3rd tick, so samples of skipped ticks are attached
# through the shared model's prediction; the lag exceeds the run, so the window keeps every state
MAP_LOG = synthetic_log(CONFIG, duration_s=1.2, seed=7, initial_pose=(2.0, -1.0, math.pi - 0.06))
MAP_EVERY_N = 3


def _map_ticks():
    ticks = [(tk.t, list(tk.measurements)) for tk in tick_schedule(MAP_LOG, 60.0)]
    out, n_gnss = [], 0
    for t, ms in ticks:  # every other GNSS fix carries its own covariance
        tick = []
        for m in ms:
            if m.source == "gnss":
                n_gnss += 1
                if n_gnss % 2:
                    m = type(m)(m.t, m.source, m.value, np.array([[2.5e-3, 1e-3], [1e-3, 4e-3]]))
            tick.append(m)
        out.append((t, tick))
    return out


@pytest.fixture(scope="module", params=[True, False], ids=["calibration", "no-calibration"])
def map_solution(request):
    config = CONFIG.with_calibration(request.param)
    ticks = _map_ticks()
    states, values, factors = smoother_factors(config, ticks, MAP_EVERY_N)
    X, information = solve_factors(values, factors)
    newest = slice(information.shape[0] - STATE_DIM, None)
    return config, ticks, np.array([ticks[k][0] for k in states]), X, np.linalg.inv(information)[newest, newest]


@pytest.mark.parametrize("batch", [True, False], ids=["batch", "isam2"])
def test_smoothed_states_are_the_full_problems_optimum(map_solution, batch):
    config, ticks, t_states, X, P_newest = map_solution
    if not batch and not config.estimator.calibration:
        pytest.skip("iSAM2 against the oracle once is enough (calibration on)")
    est = FixedLagSmoother(config, batch=batch, lag_s=10.0, every_n_ticks=MAP_EVERY_N)
    for t, ms in ticks:  # up to the last state (later samples would wait for the next one)
        estimate = est.step(t, ms)
        if t == t_states[-1]:
            break
    # the newest state's covariance is its marginal: the block of the inverse information matrix
    scale = np.sqrt(np.outer(np.diag(P_newest), np.diag(P_newest)))
    # (calibration off: the oracle ties the frozen states with sigma 1e-9 where gtsam constrains them)
    assert np.max(np.abs(estimate.P - P_newest) / scale) < (1e-2 if not batch else 1e-5 if config.estimator.calibration
                                                            else 1e-3)
    smoothed = est.smoothed_trajectory()
    np.testing.assert_array_equal(smoothed.t, t_states)
    assert np.all(smoothed.x[:, S.PSI] >= -math.pi) and np.all(smoothed.x[:, S.PSI] < math.pi)
    assert np.max(X[:, S.PSI]) > math.pi  # the heading crossed pi (the oracle does not wrap between states)
    d = smoothed.x - X
    d[:, S.PSI] = wrap_angle(d[:, S.PSI])
    # batch LM converges to the optimum; iSAM2 relinearizes lazily (per-variable thresholds)
    tol = 1e-5 if batch else 5e-4
    assert np.max(np.abs(d)) < tol, np.max(np.abs(d), axis=0)
    if not config.estimator.calibration:
        assert np.max(np.abs(smoothed.x[:, 5:] - config.geometry.nominal_calibration())) < 1e-7  # pinned


# -- behaviour on a synthetic log ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_log():
    return synthetic_log(CONFIG, duration_s=25.0, seed=3)


class WindowRecorder:
    """Steps a smoother and records how many states its window holds after each tick."""

    def __init__(self, inner):
        self.inner, self.name, self.window = inner, inner.name, []

    def reset(self):
        self.window.clear()
        self.inner.reset()

    @property
    def initialized_at_s(self):
        return self.inner.initialized_at_s

    def step(self, t, measurements):
        estimate = self.inner.step(t, measurements)
        self.window.append(self.inner.window_states)
        return estimate

    def smoothed_trajectory(self):
        return self.inner.smoothed_trajectory()


@pytest.fixture(scope="module")
def smoother_run(short_log):
    est = WindowRecorder(FixedLagSmoother(CONFIG))
    return est, run_estimator(est, short_log, rate_hz=60.0)


def _first_state_tick(config, log, ticks):
    from fusion.initialization import PoseInitializer

    init = PoseInitializer(config)
    return next(k for k, tk in enumerate(ticks) if init.offer(tk.t, tk.measurements) is not None)


def _position_rmse(log, t, x, after_s=5.0):
    xy, _ = log.reference.interpolate(t)
    err = np.linalg.norm(x[:, :2] - xy, axis=1)
    ok = (t > log.t_start + after_s) & np.isfinite(err)
    return float(np.sqrt(np.mean(err[ok] ** 2)))


def test_names_and_factory():
    assert make_estimator("smoother", CONFIG).name == "smoother"
    batch = make_estimator("smoother-batch", CONFIG)
    assert batch.name == "smoother-batch" and batch.batch
    with pytest.raises(ConfigError):
        FixedLagSmoother(CONFIG, every_n_ticks=0)
    with pytest.raises(ConfigError):
        FixedLagSmoother(CONFIG, lag_s=0.01, every_n_ticks=6)


@pytest.mark.parametrize("option, value, key", [
    ("relinearize_threshold", np.zeros(STATE_DIM), "relinearize_threshold"),  # zero: relinearize always
    ("relinearize_threshold", -np.ones(STATE_DIM), "relinearize_threshold"),
    ("pin_sigma", np.array([1e-6, 1e-6, 0.0]), "pin_sigma"),
    ("covariance_every_n", 0, "covariance_every_n"),
    ("relinearize_skip", 0, "relinearize_skip"),
    ("lag_s", 1.0 / 60.0, "lag_s"),  # no longer than the state period
], ids=lambda v: v if isinstance(v, str) else None)
def test_impossible_options_are_config_errors_naming_the_option(option, value, key):
    with pytest.raises(ConfigError, match=key):
        FixedLagSmoother(CONFIG, **{option: value})


def test_smoother_tracks_truth_and_calibration(short_log, smoother_run):
    est, run = smoother_run
    assert _position_rmse(short_log, run.t, run.x) < 0.02
    final = run.x[-1]
    assert abs(final[S.RR] - TRUE_RR) < 5e-4 and abs(final[S.RL] - TRUE_RL) < 5e-4
    assert abs(final[S.B] - TRUE_BIAS) < 3e-3


def test_smoothed_trajectory_covers_every_state_and_beats_the_causal_estimate(short_log, smoother_run):
    """Every state (one per tick from the first, here), at its own time, the newest one included; the
    fixed-lag estimates, which saw up to lag_s of later data, are clearly better than the causal ones."""
    est, run = smoother_run
    ticks = tick_schedule(short_log, 60.0)
    assert all(tk.measurements for tk in ticks)  # so a state is due at every tick
    k0 = _first_state_tick(CONFIG, short_log, ticks)
    smoothed = run.smoothed
    assert isinstance(smoothed, SmoothedTrajectory)
    assert smoothed.x.shape == (len(smoothed), STATE_DIM)
    np.testing.assert_array_equal(smoothed.t, run.t[k0:])
    np.testing.assert_allclose(smoothed.x[-1], run.x[-1], rtol=0, atol=1e-12)  # the newest: the causal estimate
    assert np.all(smoothed.x[:, S.PSI] >= -math.pi) and np.all(smoothed.x[:, S.PSI] < math.pi)
    causal = _position_rmse(short_log, run.t, run.x)
    assert _position_rmse(short_log, smoothed.t, smoothed.x) <= 0.95 * causal


def test_window_holds_lag_times_state_rate_states(smoother_run):
    est, run = smoother_run
    window = np.array(est.window)
    bound = est.inner.lag_s * 60.0 + 2  # states at 60 Hz; gtsam keeps a state until it is older than the lag
    assert window.max() <= bound, window.max()
    assert window.max() >= bound - 4  # the window did fill
    assert window[-1] >= bound - 4


def test_prior_until_initialized_then_initializer_pose(short_log, smoother_run):
    _, run = smoother_run
    first_pose = short_log.source("map_pose").t[0]
    before = run.t < first_pose
    assert before.any()
    assert np.all(run.x[before, :3] == 0.0)
    after = np.argmax(run.t >= first_pose)
    z0 = short_log.source("map_pose").z[0]
    np.testing.assert_allclose(run.x[after, :2], z0[:2], atol=0.2)


def test_calibration_off_holds_nominal(short_log):
    cfg = CONFIG.with_calibration(False)
    ticks = tick_schedule(short_log, 60.0)[:900]
    run = run_estimator(FixedLagSmoother(cfg), short_log, ticks)
    nominal = cfg.geometry.nominal_calibration()
    assert np.max(np.abs(run.x[:, 5:] - nominal)) < 1e-5
    assert np.all(np.linalg.eigvalsh(run.P)[:, 0] > 0)


def test_causal_estimate_agrees_with_the_ekf(short_log, smoother_run):
    from fusion import ekf as ekf_module
    _, run = smoother_run
    ekf_run = run_estimator(ekf_module.Ekf(CONFIG), short_log, rate_hz=60.0)
    ok = run.t > short_log.t_start + 5.0
    d = np.linalg.norm(run.x[ok, :2] - ekf_run.x[ok, :2], axis=1)
    assert np.sqrt(np.mean(d**2)) < 0.01
    dyaw = wrap_angle(run.x[ok, S.PSI] - ekf_run.x[ok, S.PSI])
    assert np.sqrt(np.mean(dyaw**2)) < 0.005


def test_every_sixth_tick_as_accurate_as_every_tick(short_log, smoother_run):
    _, run = smoother_run
    est6 = WindowRecorder(FixedLagSmoother(CONFIG, every_n_ticks=6))
    run6 = run_estimator(est6, short_log, rate_hz=60.0)
    assert _position_rmse(short_log, run6.t, run6.x) < 1.1 * _position_rmse(short_log, run.t, run.x)
    k0 = _first_state_tick(CONFIG, short_log, tick_schedule(short_log, 60.0))
    np.testing.assert_array_equal(run6.smoothed.t, run6.t[k0::6])  # a state every 6th tick
    assert max(est6.window) <= 2.0 * 10 + 2
    assert np.all(np.linalg.eigvalsh(run6.P)[:, 0] > 0)
    # between states the causal estimate is the shared model's prediction, tick by tick
    skipped = [k for k in range(k0 + 1, len(run6.t)) if (k - k0) % 6]
    for k in skipped[::7]:
        Ts = run6.t[k] - run6.t[k - 1]
        F = MODEL.F(run6.x[k - 1], Ts)
        x_pred = MODEL.f(run6.x[k - 1], Ts)
        x_pred[S.PSI] = wrap_angle(x_pred[S.PSI])
        np.testing.assert_allclose(run6.x[k], x_pred, rtol=0, atol=1e-9, err_msg=f"tick {k}")
        np.testing.assert_allclose(run6.P[k], F @ run6.P[k - 1] @ F.T + MODEL.Q(Ts), rtol=1e-9, atol=1e-15)


def test_covariance_every_n_keeps_spd(short_log):
    ticks = tick_schedule(short_log, 60.0)[:600]
    run = run_estimator(FixedLagSmoother(CONFIG, covariance_every_n=10), short_log, ticks)
    assert np.all(np.linalg.eigvalsh(run.P)[:, 0] > 0)


def test_batch_smoother_agrees_with_isam2(short_log, smoother_run):
    _, run = smoother_run
    ticks = tick_schedule(short_log, 60.0)[:300]  # 5 s: the 1 s window slides for 4 s
    batch = run_estimator(FixedLagSmoother(CONFIG, batch=True, lag_s=1.0), short_log, ticks)
    ok = batch.t > short_log.t_start + 3.0
    d = np.linalg.norm(batch.x[ok, :2] - run.x[:300][ok, :2], axis=1)
    assert np.max(d) < 0.01
    assert np.all(np.linalg.eigvalsh(batch.P)[:, 0] > 0)


# -- the paper's total outage on the simulated robot --------------------------------------------------


@pytest.mark.slow
def test_calibration_cuts_outage_drift():
    """Paper Section V-C: gnss and map_pose removed from t = 220 s to 350 s; drift at the end of the outage.

    The smoother with calibration must show the paper's >= 90 % drift reduction, as the EKF does
    (tests/integration/test_paper_claims.py), and not drift more than 1.5 times the EKF. This is the suite's one
    smoother E3 check. The run starts at 140 s, which halves its cost and gives the full run's drifts
    (EKF 0.31 m with calibration, 4.58 m without; smoother 0.33 m and 4.58 m).
    """
    from compare.sim.simulator import simulated_log
    from fusion.ekf import Ekf

    log = simulated_log(0, "main")
    t0 = log.t_start
    outage = (t0 + 220.0, t0 + 350.0)
    sources = {}
    for name, series in log.sources.items():
        series = series.select(series.t >= t0 + 140.0)
        if name in ("gnss", "map_pose"):
            series = series.select(~((series.t >= outage[0]) & (series.t <= outage[1])))
        sources[name] = series
    log = log.with_sources(sources)
    ticks = tick_schedule(log, 60.0, t_end=outage[1])
    drift = {}
    for label, make in (("smoother", FixedLagSmoother), ("ekf", Ekf)):
        for calibration in (True, False):
            run = run_estimator(make(CONFIG.with_calibration(calibration)), log, ticks)
            xy, _ = log.reference.interpolate(run.t[-1:])
            drift[label, calibration] = float(np.linalg.norm(run.x[-1, :2] - xy[0]))
    assert drift["smoother", True] <= 0.10 * drift["smoother", False], drift
    assert drift["smoother", True] <= 1.5 * drift["ekf", True], drift


@pytest.mark.parametrize("batch", [False, True])
def test_a_silence_longer_than_the_lag_then_tracking_resumes(short_log, batch):
    t0 = short_log.t_start
    silent = lambda s: s.select(~((s.t >= t0 + 10.0) & (s.t < t0 + 14.0)))  # noqa: E731 - 4 s of nothing at all
    log = short_log.with_sources({n: silent(s) for n, s in short_log.sources.items()})
    run = run_estimator(FixedLagSmoother(CONFIG, batch=batch, every_n_ticks=1 if not batch else 6), log, rate_hz=60.0)
    assert np.all(np.isfinite(run.x))
    after = (run.t > t0 + 16.0) & (run.t <= log.reference.t[-1])
    xy, _ = log.reference.interpolate(run.t[after])
    assert np.max(np.linalg.norm(run.x[after, :2] - xy, axis=1)) < 0.05
