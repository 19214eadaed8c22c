"""The smoother's smoothed outputs (issue 12 items 1 and 4): the fixed-lag trajectory as each state leaves
the window, the whole-log optimum (OfflineSmoother) against the Gauss-Newton oracle, and a start without
a heading prior."""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import smoother_factors, solve_factors
from synthetic import synthetic_log

from baselines.smoother import FixedLagSmoother, FixedLagTrajectory, OfflineSmoother
from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.log import crop_log
from compare.sim.simulator import simulated_log
from fusion import STATE_DIM, S
from fusion.angles import wrap_angle
from fusion.errors import ConfigError

CONFIG = load_robot_config()
EVERY_N = 3
# 1.2 s whose true heading crosses +pi, a state every 3rd tick (as tests/test_smoother.py's oracle run)
LOG = synthetic_log(CONFIG, duration_s=1.2, seed=7, initial_pose=(2.0, -1.0, math.pi - 0.06))


@pytest.fixture(scope="module")
def oracle():
    ticks = [(tk.t, list(tk.measurements)) for tk in tick_schedule(LOG, CONFIG.estimator.rate_hz)]
    states, values, factors = smoother_factors(CONFIG, ticks, EVERY_N)
    X, information = solve_factors(values, factors)
    t_states = np.array([ticks[k][0] for k in states])
    # the oracle's states end at its last state: samples after it would wait for the next one
    ticks = [(t, ms) for t, ms in ticks if t <= t_states[-1]]
    return ticks, t_states, X, np.linalg.inv(information)


def _run(est, ticks):
    for t, ms in ticks:
        est.step(t, ms)
    return est.smoothed_trajectory()


def _max_difference(x, X):
    d = x - X
    d[:, S.PSI] = wrap_angle(d[:, S.PSI])
    return float(np.max(np.abs(d)))


@pytest.mark.parametrize("batch", [False, True], ids=["isam2", "batch"])
def test_offline_smoother_is_the_whole_problems_optimum(oracle, batch):
    ticks, t_states, X, _ = oracle
    # a window of 0.2 s: the online smoother marginalizes most states, the offline solve keeps them all
    est = OfflineSmoother(CONFIG, batch=batch, lag_s=0.2, every_n_ticks=EVERY_N)
    offline = _run(est, ticks)
    assert isinstance(offline, FixedLagTrajectory) and offline.lag_s == math.inf and offline.P is None
    np.testing.assert_array_equal(offline.t, t_states)
    assert _max_difference(offline.x, X) < 1e-6
    assert np.all(offline.x[:, S.PSI] >= -math.pi) and np.all(offline.x[:, S.PSI] < math.pi)
    # the fixed-lag estimate of the same run is not the optimum (it had at most 0.2 s of later data)
    fixed_lag = FixedLagSmoother.smoothed_trajectory(est)
    np.testing.assert_array_equal(fixed_lag.t, t_states)
    assert _max_difference(fixed_lag.x, X) > 10 * _max_difference(offline.x, X)
    assert est.smoothed_trajectory() is offline  # solved once per run end


def test_smoothed_covariance_is_the_marginal_of_the_whole_problem(oracle):
    ticks, t_states, X, covariance = oracle
    est = FixedLagSmoother(CONFIG, batch=True, lag_s=10.0, every_n_ticks=EVERY_N, smoothed_covariance=True)
    smoothed = _run(est, ticks)
    assert smoothed.lag_s == 10.0 and smoothed.P.shape == (len(t_states), STATE_DIM, STATE_DIM)
    for i in (0, len(t_states) // 2, len(t_states) - 1):
        block = covariance[i * STATE_DIM : (i + 1) * STATE_DIM, i * STATE_DIM : (i + 1) * STATE_DIM]
        scale = np.sqrt(np.outer(np.diag(block), np.diag(block)))
        assert np.max(np.abs(smoothed.P[i] - block) / scale) < 1e-4, i
    np.testing.assert_allclose(smoothed.sigma, np.sqrt(np.diagonal(smoothed.P, axis1=1, axis2=2)))
    assert FixedLagSmoother(CONFIG).smoothed_trajectory().P is None  # off by default (it is costly)


def test_states_leaving_the_window_keep_their_estimate_then():
    log = synthetic_log(CONFIG, duration_s=8.0, seed=5)
    ticks = [(tk.t, tk.measurements) for tk in tick_schedule(log, CONFIG.estimator.rate_hz)]
    est = FixedLagSmoother(CONFIG, lag_s=1.0, every_n_ticks=6, smoothed_covariance=True)
    kept = {}
    for t, ms in ticks:
        est.step(t, ms)
        live = est._live_index
        kept.update({i: est._graph.estimate(i) for i in live})  # each live state's latest estimate
    smoothed = est.smoothed_trajectory()
    assert np.all(np.diff(smoothed.t) > 0) and len(smoothed) > 50
    assert est.window_states < len(smoothed)  # most of them left the window
    # each state's smoothed value is its estimate just before it left (not its causal one)
    first = smoothed.x[: len(smoothed) - len(est._live_index)]
    want = np.array([kept[i] for i in range(len(first))])
    want[:, S.PSI] = wrap_angle(want[:, S.PSI])
    np.testing.assert_allclose(first, want, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(smoothed.P) > 0)
    # what it keeps on purpose: at least the arrays' bytes of every state that left
    assert est.retained_output_bytes >= len(first) * 8 * (1 + 8 + 64)
    assert FixedLagSmoother(CONFIG).retained_output_bytes == 0


def test_a_window_must_be_finite():
    with pytest.raises(ConfigError, match="lag_s.*OfflineSmoother"):
        FixedLagSmoother(CONFIG, lag_s=math.inf)


def _yaw_error_deg(log, t, x):
    _, yaw = log.reference.interpolate(t)
    return np.degrees(np.abs(wrap_angle(x[:, S.PSI] - yaw)))


@pytest.mark.parametrize("batch", [False, True], ids=["isam2", "batch"])
def test_start_without_a_heading_prior_converges(batch):
    """Issue 12 item 4: no heading prior (sigma pi), noisy first fixes, no map pose; the heading comes from
    the GNSS track through the motion factors."""
    sigma = CONFIG.estimator.initial_sigma.copy()
    sigma[S.PSI] = math.pi
    base = CONFIG.with_sources([n for n in CONFIG.sources if n != "map_pose"])
    config = type(base)(**{**base.__dict__, "estimator": type(base.estimator)(
        **{**base.estimator.__dict__, "initial_sigma": sigma})})
    log = crop_log(simulated_log(seed=4), 40.0)
    gnss = log.sources["gnss"]
    rng = np.random.default_rng(0)
    noisy = gnss.z.copy()
    noisy[:20] += rng.normal(0.0, 0.5, noisy[:20].shape)  # the first two seconds of fixes 0.5 m off
    log = log.with_sources({**log.sources, "gnss": type(gnss)(**{**gnss.__dict__, "z": noisy})})
    log = log.with_sources({n: s for n, s in log.sources.items() if n != "map_pose"})
    ticks = [(tk.t, tk.measurements) for tk in tick_schedule(log, config.estimator.rate_hz)]
    est = FixedLagSmoother(config, batch=batch, every_n_ticks=6)
    t = np.array([tk[0] for tk in ticks])
    x = np.array([est.step(tk_t, ms).x for tk_t, ms in ticks])
    causal = _yaw_error_deg(log, t, x)
    late = t > log.t_start + 20.0
    assert np.max(causal[late]) < 2.0, np.max(causal[late])
    smoothed = est.smoothed_trajectory()
    err = _yaw_error_deg(log, smoothed.t, smoothed.x)
    assert np.max(err[smoothed.t > log.t_start + 20.0]) < 2.0
