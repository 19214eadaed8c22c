"""Robust losses and gates in the smoother (issue 12 item 3): a 7 m GNSS multipath jump at RTK sigma, with a
map pose present, is rejected by the gates (NIS at insertion against the causal prediction) and damped by
huber / cauchy (gtsam.noiseModel.Robust); nothing is silently ignored."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from baselines.gtsam_graph import FactorSpec, linearize_factor, robust_weight
from baselines.smoother import FixedLagSmoother, MeasurementItem, StackedError
from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.log import crop_log
from compare.sim.simulator import simulated_log
from fusion import Measurement
from fusion.config import RobustLoss

CONFIG = load_robot_config()
RATE = CONFIG.estimator.rate_hz
JUMP_M = 7.0
JUMP_S = (15.0, 17.0)  # after the log's start


def _with_losses(config, **losses):
    """The config with sources.NAME.robust = losses[NAME] (a RobustLoss)."""
    return replace(config, sources={n: replace(s, robust=losses.get(n, s.robust)) for n, s in config.sources.items()})


@pytest.fixture(scope="module")
def jump_log():
    """30 s of the simulated log whose GNSS fixes jump 7 m east for 2 s, still reported at RTK sigma (2 cm)."""
    log = crop_log(simulated_log(seed=3), 30.0)
    gnss = log.sources["gnss"]
    z = gnss.z.copy()
    jumped = (gnss.t > log.t_start + JUMP_S[0]) & (gnss.t < log.t_start + JUMP_S[1])
    z[jumped, 0] += JUMP_M
    assert gnss.cov is not None  # each fix reports its own covariance: RTK, 2 cm
    np.testing.assert_allclose(gnss.cov, np.broadcast_to(np.eye(2) * 0.02**2, gnss.cov.shape), atol=1e-12)
    return log.with_sources({**log.sources, "gnss": replace(gnss, z=z)}), int(jumped.sum())


def _max_error(log, config, every_n_ticks=6):
    est = FixedLagSmoother(config, every_n_ticks=every_n_ticks)
    ticks = tick_schedule(log, RATE)
    innovations = []
    t = np.array([tk.t for tk in ticks])
    x = np.empty((len(ticks), 2))
    for k, tk in enumerate(ticks):
        x[k] = est.step(tk.t, tk.measurements).x[:2]
        innovations += est.last_innovations
    xy, _ = log.reference.interpolate(t)
    after = t > log.t_start + 5.0
    smoothed = est.smoothed_trajectory()
    sxy, _ = log.reference.interpolate(smoothed.t)
    s_after = smoothed.t > log.t_start + 5.0
    return (float(np.max(np.linalg.norm(x - xy, axis=1)[after])),
            float(np.max(np.linalg.norm(smoothed.x[:, :2] - sxy, axis=1)[s_after])), est, innovations)


def test_without_a_loss_the_jump_pulls_the_smoother_off(jump_log):
    log, _ = jump_log
    causal, smoothed, est, innovations = _max_error(log, CONFIG)
    assert causal > 1.0 and smoothed > 1.0
    assert est.dropped == {} and innovations == []


@pytest.mark.parametrize("every_n_ticks", [1, 6])
def test_gates_reject_the_jump(jump_log, every_n_ticks):
    log, n_jumped = jump_log
    gate = RobustLoss("gate", probability=0.997)
    config = _with_losses(CONFIG, gnss=gate, map_pose=gate)
    causal, smoothed, est, innovations = _max_error(log, config, every_n_ticks)
    assert causal <= 0.2 and smoothed <= 0.2, (causal, smoothed)
    assert n_jumped <= est.dropped["gated:gnss"] <= n_jumped + 3
    assert est.dropped.get("gated:map_pose", 0) < 10
    # every sample of a gated source is recorded at insertion, the rejected ones flagged
    gnss = [r for r in innovations if r.source == "gnss"]
    assert len(gnss) >= len(log.sources["gnss"].t) - 1  # all (but the initializing fix, if one was)
    assert sum(r.gated for r in gnss) == est.dropped["gated:gnss"]
    threshold = chi2.ppf(0.997, 2)
    for r in gnss:
        assert r.gated == (r.nis > threshold)
        assert r.nis == pytest.approx(float(r.nu @ np.linalg.solve(r.S, r.nu)), rel=1e-9)
        assert np.all(np.linalg.eigvalsh(r.S) >= CONFIG.sources["gnss"].model.R[0, 0] * (1 - 1e-9))
    assert not any(r.source == "encoders" for r in innovations)  # not gated, not recorded


def test_the_gate_probability_short_form_is_honoured(jump_log):
    log, n_jumped = jump_log
    config = replace(CONFIG, sources={n: replace(s, gate_probability=0.997) if n in ("gnss", "map_pose") else s
                                      for n, s in CONFIG.sources.items()})
    causal, smoothed, est, _ = _max_error(log, config)
    assert causal <= 0.2 and smoothed <= 0.2
    assert est.dropped["gated:gnss"] >= n_jumped


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_m_estimators_damp_the_jump(jump_log, kernel):
    log, _ = jump_log
    plain_causal, plain_smoothed, _, _ = _max_error(log, CONFIG)
    loss = RobustLoss(kernel)
    causal, smoothed, est, _ = _max_error(log, _with_losses(CONFIG, gnss=loss, map_pose=loss))
    assert est.dropped == {}
    # cauchy's weight falls as 1/r^2: the jump barely moves it; huber's as 1/r: it still drags
    assert smoothed < (0.2 if kernel == "cauchy" else 0.5) * plain_smoothed, (smoothed, plain_smoothed)
    assert causal < plain_causal


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_factor_is_the_least_squares_one_reweighted(kernel):
    model = CONFIG.sources["gnss"].model
    x = np.array([1.0, 2.0, 0.3, 4.0, 4.1, 0.125, 0.125, 0.0])
    R = model.R
    for offset in (0.01, 0.2):  # inside and far outside the kernel's quadratic part (k ~ 1.3-2.4 sigmas)
        z = model.h(x) + np.array([offset, 0.0])
        stack = StackedError(1, [MeasurementItem(0, model, z, np.diag(R))])
        plain_J, plain_e = linearize_factor(FactorSpec((0,), stack, stack.covariance(8)), [x])
        k = RobustLoss(kernel).k
        robust_J, robust_e = linearize_factor(FactorSpec((0,), stack, stack.covariance(8), robust=(kernel, k)), [x])
        w = robust_weight(kernel, k, float(np.linalg.norm(plain_e)))
        assert (w == 1.0) if (kernel == "huber" and offset == 0.01) else (w < 0.2 if offset == 0.2 else w < 1.0)
        np.testing.assert_allclose(robust_e, np.sqrt(w) * plain_e, rtol=1e-9)
        np.testing.assert_allclose(robust_J[0], np.sqrt(w) * plain_J[0], rtol=1e-9, atol=1e-12)


INIT_TICK_T = 0.0


def _initializing_tick(encoders):
    return [Measurement(INIT_TICK_T, "map_pose", np.array([1.0, 2.0, 0.3])),
            Measurement(INIT_TICK_T, "encoders", np.asarray(encoders, dtype=float))]


def test_the_initializing_tick_records_its_relative_samples_without_a_gate():
    smoother = FixedLagSmoother(CONFIG, record_innovations=True)
    smoother.step(INIT_TICK_T, _initializing_tick([1.0, 1.0]))
    records = smoother.last_innovations
    assert [r.source for r in records] == ["encoders"] and not records[0].gated


def test_the_initializing_tick_gates_its_relative_samples_without_records():
    gated = replace(CONFIG, sources={n: replace(s, gate_probability=0.999) if n == "encoders" else s
                                     for n, s in CONFIG.sources.items()})
    smoother = FixedLagSmoother(gated)  # record_innovations off: only the gate tests the samples
    smoother.step(INIT_TICK_T, _initializing_tick([400.0, -400.0]))  # wheel speeds far outside their prior
    assert smoother.dropped.get("gated:encoders") == 1
