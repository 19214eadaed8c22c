"""The smoother and the reference estimators guard themselves (issue 14) and refuse what they cannot honour
(issue 12: capability declarations), for the Python API where no converter runs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from baselines.dead_reckoning import DeadReckoning
from baselines.generic_ekf import GenericEkf
from baselines.smoother import FixedLagSmoother, OfflineSmoother
from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from fusion.config import RobustLoss
from fusion.errors import ConfigError, EstimatorError
from fusion.types import Measurement
from tests.synthetic import synthetic_log

CONFIG = load_robot_config()
RATE = CONFIG.estimator.rate_hz
ESTIMATORS = {"smoother": FixedLagSmoother, "offline": OfflineSmoother, "dead-reckoning": DeadReckoning,
              "generic-ekf": GenericEkf}


@pytest.fixture(scope="module")
def ticks():
    log = synthetic_log(CONFIG, duration_s=3.0, seed=1)
    return [(tk.t, list(tk.measurements)) for tk in tick_schedule(log, RATE)]


def _run(est, ticks):
    est.reset()
    return [est.step(t, ms) for t, ms in ticks]


def _with(ticks, k, m):
    out = list(ticks)
    out[k] = (out[k][0], out[k][1] + [m])
    return out


@pytest.mark.parametrize("name", list(ESTIMATORS))
@pytest.mark.parametrize("source", ["encoders", "gnss"])
def test_non_finite_values_are_dropped_counted_and_change_nothing(name, source, ticks):
    est = ESTIMATORS[name](CONFIG)
    clean = _run(est, ticks)
    dim = CONFIG.sources[source].model.dim
    bad = ticks
    for k in (40, 90, 120):
        value = np.full(dim, 1.0)
        value[k % dim] = [math.nan, math.inf, -math.inf][k % 3]
        bad = _with(bad, k, Measurement(bad[k][0] - 1e-3, source, value))
    dirty = _run(est, bad)
    assert est.dropped == {"non-finite": 3}
    for a, b in zip(clean, dirty):
        np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("name", list(ESTIMATORS))
@pytest.mark.parametrize(("source", "value", "field"), [
    ("encoders", [1e308, 1.0], "value[0]"), ("gyro", [150.0], "value[0]"), ("gnss", [3.0, 2e7], "value[1]")])
def test_absurd_values_are_an_error_naming_source_stamp_and_field(name, source, value, field, ticks):
    est = ESTIMATORS[name](CONFIG)
    k = 100
    stamp = ticks[k][0] - 1e-3
    bad = _with(ticks, k, Measurement(stamp, source, np.array(value)))
    with pytest.raises(EstimatorError) as info:
        _run(est, bad)
    text = str(info.value)
    assert source in text and f"t={stamp:.6f}" in text and field in text and est.name in text


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_a_covariance_that_is_not_positive_definite_is_an_error(name, ticks):
    est = ESTIMATORS[name](CONFIG)
    bad = _with(ticks, 100, Measurement(ticks[100][0] - 1e-3, "gnss", np.array([1.0, 2.0]),
                                         np.array([[1e-4, 2e-4], [2e-4, 1e-4]])))
    with pytest.raises(EstimatorError, match="gnss.*positive definite"):
        _run(est, bad)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_unknown_options_are_a_config_error_naming_them(name):
    with pytest.raises(ConfigError, match=r"unknown option\(s\) lags") as info:
        ESTIMATORS[name](CONFIG, lags=2.0)
    assert ESTIMATORS[name](CONFIG).name in str(info.value)


def _loss(config, source, loss):
    return replace(config, sources={n: replace(s, robust=loss) if n == source else s
                                    for n, s in config.sources.items()})


def _late(config, policy):
    return replace(config, estimator=replace(config.estimator, late_measurements=policy))


@pytest.mark.parametrize(("name", "config", "key"), [
    ("dead-reckoning", _loss(CONFIG, "encoders", RobustLoss("huber")), "sources.encoders.robust.kernel"),
    ("dead-reckoning", _loss(CONFIG, "gyro", RobustLoss("gate", probability=0.99)), "sources.gyro.robust.kernel"),
    ("dead-reckoning", _late(CONFIG, "replay"), "estimator.late_measurements"),
    ("generic-ekf", _loss(CONFIG, "gnss", RobustLoss("cauchy")), "sources.gnss.robust.kernel"),
    ("generic-ekf", _late(CONFIG, "replay"), "estimator.late_measurements"),
])
def test_settings_an_estimator_cannot_honour_are_refused(name, config, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as info:
        ESTIMATORS[name](config)
    assert name in str(info.value)


def _jump_gnss(ticks, after_k: int, jump_m: float = 7.0):
    return [(t, [replace(m, value=m.value + np.array([jump_m, 0.0])) if m.source == "gnss" and t > ticks[after_k][0]
                 else m for m in ms]) for t, ms in ticks]


def _delivered_late(ticks, delay_s: float):
    """The ticks with every measurement arriving delay_s after its stamp (delivered at the first tick after)."""
    times = np.array([t for t, _ in ticks])
    out = [(t, []) for t, _ in ticks]
    for _, ms in ticks:
        for m in ms:
            k = int(np.searchsorted(times, m.t + delay_s - 1e-12))
            if k < len(out):
                out[k][1].append(replace(m, t_arrival=m.t + delay_s))
    return out


def test_dead_reckoning_takes_a_loss_on_gnss_and_gnss_changes_nothing(ticks):
    """A setting on a source it does not fuse does not concern it: accepted, and GNSS leaves it untouched."""
    dr = DeadReckoning(_loss(CONFIG, "gnss", RobustLoss("huber")))
    with_gnss = _run(dr, _jump_gnss(ticks, 90))
    without = _run(dr, [(t, [m for m in ms if m.source != "gnss"]) for t, ms in ticks])
    for a, b in zip(with_gnss, without):
        np.testing.assert_array_equal(a.x, b.x)
    assert dr.dropped == {}


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_the_smoother_applies_a_robust_loss_it_accepts(kernel, ticks):
    """With a robust loss on GNSS the smoother is pulled less by a 7 m jump than without one."""
    jumped = _jump_gnss(ticks, 90)
    x_clean = _run(FixedLagSmoother(CONFIG), ticks)[-1].x
    x_plain = _run(FixedLagSmoother(CONFIG), jumped)[-1].x
    x_robust = _run(FixedLagSmoother(_loss(CONFIG, "gnss", RobustLoss(kernel))), jumped)[-1].x
    pulled_plain = np.linalg.norm(x_plain[:2] - x_clean[:2])
    pulled_robust = np.linalg.norm(x_robust[:2] - x_clean[:2])
    assert pulled_plain > 1.0 and pulled_robust < 0.5 * pulled_plain


def test_the_smoother_honours_every_late_policy(ticks):
    """drop counts every late sample and fuses none; apply fuses them all at arrival; replay places them at their
    stamps (dropping only those older than the window, at the start when the window is one state long)."""
    late = _delivered_late(ticks, 0.05)
    dropper = FixedLagSmoother(_late(CONFIG, "drop"))
    dropper.reset()
    n_late = 0  # late samples delivered once the smoother has a state (before, the initializer takes them)
    for t, ms in late:
        if dropper.window_states > 0:
            n_late += sum(1 for m in ms if m.t <= t - 1.0 / RATE + 1e-9)
        dropper.step(t, ms)
    assert n_late > 100 and sum(dropper.dropped.values()) == n_late
    assert set(dropper.dropped) <= {f"late:{s}" for s in CONFIG.sources}
    finals = {}
    for policy in ("apply", "replay"):
        est = FixedLagSmoother(_late(CONFIG, policy))
        finals[policy] = _run(est, late)[-1].x
        assert not any(k.startswith("late:") for k in est.dropped)
        assert est.dropped == {} if policy == "apply" else sum(est.dropped.values()) < 0.02 * n_late
    # replay attaches each sample at its stamp, apply at its arrival: two different estimates
    assert not np.array_equal(finals["apply"], finals["replay"])


def test_the_references_accept_apply_and_drop_and_never_calibrate():
    for policy in ("apply", "drop"):
        assert DeadReckoning(_late(CONFIG, policy)).dropped == {}
        assert GenericEkf(_late(CONFIG, policy)).dropped == {}
    # the references never calibrate: that is what they are for, not a setting they ignore
    for cls in (DeadReckoning, GenericEkf):
        assert cls.capabilities.calibration_groups == frozenset()
        est = cls(CONFIG.with_calibration(True))
        assert est.step(0.0, []).x.shape == (8,)


@pytest.mark.parametrize("name", ["dead-reckoning", "generic-ekf"])
def test_references_drop_late_samples_on_request(name, ticks):
    late = [(t, [replace(m, t_arrival=m.t + 0.05) for m in ms]) for t, ms in ticks]
    shifted = [(t, []) for t, _ in ticks]
    times = np.array([t for t, _ in ticks])
    for _, ms in late:
        for m in ms:
            k = int(np.searchsorted(times, m.t_arrival - 1e-12))
            if k < len(ticks):
                shifted[k][1].append(m)
    est = ESTIMATORS[name](_late(CONFIG, "drop"))
    _run(est, shifted)
    n_late = sum(1 for t, ms in shifted for m in ms if m.t <= t - 1.0 / RATE + 1e-9)
    assert n_late > 100 and sum(est.dropped.values()) == n_late
    assert set(est.dropped) <= {f"late:{s}" for s in CONFIG.sources}
    applier = ESTIMATORS[name](_late(CONFIG, "apply"))
    _run(applier, shifted)
    assert applier.dropped == {}


def test_generic_ekf_gate_rejects_a_jump(ticks):
    jumped = [(t, [replace(m, value=m.value + np.array([7.0, 0.0])) if m.source == "gnss" and t > ticks[90][0]
                   else m for m in ms]) for t, ms in ticks]
    n_jumped = sum(1 for t, ms in ticks for m in ms if m.source == "gnss" and t > ticks[90][0])
    gated = GenericEkf(_loss(CONFIG, "gnss", RobustLoss("gate", probability=0.997)))
    plain = GenericEkf(CONFIG)
    x_gated, x_plain = _run(gated, jumped)[-1].x, _run(plain, jumped)[-1].x
    x_clean = _run(plain, ticks)[-1].x
    assert gated.dropped == {"gated:gnss": n_jumped}
    assert np.linalg.norm(x_gated[:2] - x_clean[:2]) < 0.05 < 1.0 < np.linalg.norm(x_plain[:2] - x_clean[:2])


def test_a_non_finite_estimate_is_an_error_with_the_time():
    from fusion.plausibility import check_estimate

    check_estimate("smoother", 1.5, np.ones(8), np.eye(8))
    with pytest.raises(EstimatorError, match=r"smoother: the estimate became non-finite at t=1\.500000 s \(state"):
        check_estimate("smoother", 1.5, np.array([0.0, math.nan]), np.eye(2))
    with pytest.raises(EstimatorError, match="covariance not finite"):
        check_estimate("smoother", 1.5, np.ones(2), np.array([[1.0, math.inf], [0.0, 1.0]]))
    with pytest.raises(EstimatorError, match="overflow"):
        check_estimate("smoother", 1.5, np.array([1e308, 1e308]), np.eye(2))
