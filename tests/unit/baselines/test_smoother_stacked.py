"""The smoother's stacked factor (one gtsam callback per state): the compiled kernel against the numpy
reference, and both against central finite differences and the shared model's own f, h."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.smoother import IntervalPropagator, MeasurementItem, StackedError
from compare.io.config import load_robot_config
from fusion import STATE_DIM, S
from tests.states import central_difference, random_states

CONFIG = load_robot_config()
MODEL = CONFIG.model
TS = 1.0 / 60.0
MODELS = {name: src.model for name, src in CONFIG.sources.items()}
FULL_R = np.array([[2.5e-3, 1e-3], [1e-3, 4e-3]])  # a GNSS sample's own, non-diagonal covariance


def _stack(x_i, compiled, steps=4):
    """A state factor as the smoother builds it: motion over ``steps`` ticks, samples predicted inside the
    interval (slot 0, with steps), samples at x_j (slot 1), two with a full covariance, and a pin."""
    rng = np.random.default_rng(3)
    propagator = IntervalPropagator(MODEL, TS)
    items = []
    for name, model in MODELS.items():
        z = model.h(x_i) + rng.normal(0.0, 0.05, model.dim)
        R = FULL_R if name == "gnss" else np.diag(model.R)
        items.append(MeasurementItem(0, model, z, R, propagator, 2))
        items.append(MeasurementItem(1, model, z + 0.01, np.diag(model.R)))
    # a second full-covariance sample in the same group (slot, model, prediction): its rows follow the first's
    gnss = MODELS["gnss"]
    items.append(MeasurementItem(0, gnss, gnss.h(x_i) - 0.03, 2.0 * FULL_R, propagator, 2))
    pose = MODELS["map_pose"]
    items.append(MeasurementItem(0, pose, pose.h(x_i) + 0.02, np.diag(pose.R), propagator, 3))
    pin = (1, np.array([S.RR, S.RL, S.B]), CONFIG.geometry.nominal_calibration())
    return StackedError(2, items, motion=(propagator, steps), pin=pin, compiled=compiled)


def _error(stack, xs):
    return stack(list(xs), False)[0]


@pytest.mark.parametrize("seed", range(4))
def test_compiled_stack_equals_the_numpy_reference(seed):
    x_i, x_j = random_states(2, 40 + seed)
    compiled, reference = _stack(x_i, None), _stack(x_i, False)
    assert compiled.compiled and not reference.compiled
    e_c, (J0_c, J1_c) = compiled([x_i, x_j], True)
    e_r, (J0_r, J1_r) = reference([x_i, x_j], True)
    assert e_c.shape == (compiled.rows(STATE_DIM),)
    np.testing.assert_allclose(e_c, e_r, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J0_c, J0_r, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J1_c, J1_r, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(compiled([x_i, x_j], False)[0], e_c)


@pytest.mark.parametrize("compiled", [None, False], ids=["compiled", "numpy"])
def test_stack_jacobians_match_finite_differences(compiled):
    x_i, x_j = random_states(2, 50)
    stack = _stack(x_i, compiled)
    _, (J0, J1) = stack([x_i, x_j], True)
    np.testing.assert_allclose(J0, central_difference(lambda v: _error(stack, [v, x_j]), x_i), atol=2e-6)
    np.testing.assert_allclose(J1, central_difference(lambda v: _error(stack, [x_i, v]), x_j), atol=2e-6)


@pytest.mark.parametrize("compiled", [None, False], ids=["compiled", "numpy"])
def test_stack_rows_are_the_shared_models_errors(compiled):
    x_i, x_j = random_states(2, 60)
    x_j[S.PSI] = x_i[S.PSI] + 2 * math.pi + 0.3  # psi wraps in the motion part
    stack = _stack(x_i, compiled)
    e, _ = stack([x_i, x_j], False)
    x_pred = x_i
    for _ in range(4):
        x_pred = MODEL.f(x_pred, TS)
    motion = x_j - x_pred
    motion[S.PSI] = (motion[S.PSI] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(e[:STATE_DIM], motion, atol=1e-12)
    row = STATE_DIM
    for item in stack.items:
        x = x_j if item.slot == 1 else x_i
        for _ in range(item.steps if item.propagator is not None else 0):
            x = MODEL.f(x, TS)
        want = -item.model.residual(item.z, item.model.h(x))
        if item.R.ndim == 2:  # whitened: L^-1 e with L L' = R
            want = np.linalg.solve(np.linalg.cholesky(item.R), want)
        np.testing.assert_allclose(e[row : row + item.model.dim], want, atol=1e-10, err_msg=item.model.kind)
        row += item.model.dim
    np.testing.assert_allclose(e[row:], x_j[[S.RR, S.RL, S.B]] - CONFIG.geometry.nominal_calibration(), atol=1e-15)
    covariance = stack.covariance(STATE_DIM)
    assert covariance is None  # no motion covariance given
    with_noise = StackedError(2, stack.items, motion=(IntervalPropagator(MODEL, TS), 4),
                              motion_covariance=np.full(STATE_DIM, 2.0), compiled=compiled,
                              pin=(1, [S.RR, S.RL, S.B], CONFIG.geometry.nominal_calibration()),
                              pin_variances=np.full(3, 1e-12))
    variances = with_noise.covariance(STATE_DIM)
    assert variances.shape == (with_noise.rows(STATE_DIM),)
    np.testing.assert_array_equal(variances[:STATE_DIM], 2.0)
    np.testing.assert_array_equal(variances[-3:], 1e-12)
    gnss_rows = [i for i, it in enumerate(with_noise.items) if it.R.ndim == 2]
    assert gnss_rows  # the full-covariance sample became unit variances (it is whitened in the error)
    start = STATE_DIM + sum(it.model.dim for it in with_noise.items[: gnss_rows[0]])
    np.testing.assert_array_equal(variances[start : start + 2], 1.0)


# -- the smoother's state factor packed straight from its samples (PackedStateStack) ----------------------


def _samples(rng, t0):
    """Samples of every source at x_i's neighbourhood: plain ones, a GNSS fix with its own full covariance, a
    map pose with its own diagonal one."""
    from fusion import Measurement

    x = random_states(1, int(rng.integers(1 << 30)))[0]
    out = []
    for name, model in MODELS.items():
        out.append(Measurement(t0, name, model.h(x) + rng.normal(0.0, 0.05, model.dim)))
    gnss, pose = MODELS["gnss"], MODELS["map_pose"]
    out.append(Measurement(t0, "gnss", gnss.h(x) + 0.01, FULL_R))
    out.append(Measurement(t0, "map_pose", pose.h(x) - 0.01, pose.R * 4.0))
    return out


@pytest.mark.parametrize("calibrate", [True, False], ids=["calibration", "no-calibration"])
@pytest.mark.parametrize("seed", range(3))
def test_packed_state_stack_equals_the_stacked_error_of_the_same_samples(calibrate, seed):
    """The fast path packs exactly what StackedError packs from the smoother's items: same ints, floats, noise,
    so the same rows, errors and Jacobians (pending samples predicted 0..steps ticks, pose-free sources attached
    without prediction, a full sample covariance whitened, the pin when calibration is off)."""
    from baselines.smoother import FixedLagSmoother

    rng = np.random.default_rng(seed)
    config = CONFIG.with_calibration(calibrate)
    smoother = FixedLagSmoother(config)
    steps, Ts = 5, 5 * TS
    pending = [(m, int(rng.integers(0, steps + 1))) for m in _samples(rng, 0.0) + _samples(rng, 0.01)]
    current = _samples(rng, Ts)
    packed = smoother._packed_state_stack(pending, current, steps, Ts)
    assert packed is not None and packed.compiled
    propagator = IntervalPropagator(config.model, Ts / steps)
    plain_i, robust_i = smoother._split_robust(pending, 0, 0, propagator)
    plain_j, robust_j = smoother._split_robust([(m, 0) for m in current], 1, 0, propagator)
    assert not robust_i and not robust_j
    pin = (1, smoother._frozen, smoother._nominal) if smoother._frozen.size else None
    assert (pin is None) == calibrate
    reference = StackedError(2, plain_i + plain_j, motion=(propagator, steps), pin=pin,
                             motion_covariance=smoother._q * Ts, pin_variances=smoother._pin_variances)
    assert reference.compiled
    np.testing.assert_array_equal(packed.ints, reference._packed[0])
    np.testing.assert_array_equal(packed.floats, reference._packed[1])
    np.testing.assert_array_equal(packed.covariance(STATE_DIM), reference.covariance(STATE_DIM))
    assert packed.rows(STATE_DIM) == reference.rows(STATE_DIM)
    x_i, x_j = random_states(2, seed + 100)
    e_p, (J0_p, J1_p) = packed([x_i, x_j], True)
    e_r, (J0_r, J1_r) = reference([x_i, x_j], True)
    np.testing.assert_array_equal(e_p, e_r)
    np.testing.assert_array_equal(J0_p, J0_r)
    np.testing.assert_array_equal(J1_p, J1_r)


def test_packed_state_stack_leaves_robust_sources_to_stacked_error():
    """A sample of a source with a robust loss gets a factor of its own: the fast path declines the state."""
    from baselines.smoother import FixedLagSmoother

    smoother = FixedLagSmoother(CONFIG)
    smoother._robust = {"gnss": ("huber", 2.0)}  # as a huber loss on gnss in the config sets it
    current = _samples(np.random.default_rng(0), TS)
    assert smoother._packed_state_stack([], current, 1, TS) is None
    assert smoother._packed_state_stack([], [m for m in current if m.source != "gnss"], 1, TS) is not None


@pytest.mark.parametrize("calibrate", [True, False], ids=["calibration", "no-calibration"])
@pytest.mark.parametrize("every_n_ticks", [1, 3])
def test_smoother_runs_bit_identical_with_and_without_the_packed_state_factors(every_n_ticks, calibrate):
    """The whole run: causal estimates, covariances and smoothed states equal to the bit with the state factors
    built by StackedError (the reference) and by PackedStateStack."""
    from baselines.smoother import FixedLagSmoother
    from compare.harness.runner import tick_schedule
    from tests.synthetic import synthetic_log

    log = synthetic_log(CONFIG, duration_s=4.0, seed=11)
    ticks = [(tk.t, list(tk.measurements)) for tk in tick_schedule(log, 60.0)]
    ticks = [(t, [type(m)(m.t, m.source, m.value, FULL_R) if m.source == "gnss" and k % 2 else m for m in ms])
             for k, (t, ms) in enumerate(ticks)]
    runs = []
    for pack in (True, False):
        smoother = FixedLagSmoother(CONFIG.with_calibration(calibrate), lag_s=1.0, every_n_ticks=every_n_ticks)
        smoother._pack_states = pack
        estimates = [smoother.step(t, ms) for t, ms in ticks]
        runs.append((np.array([e.x for e in estimates]), np.array([e.P for e in estimates]),
                     smoother.smoothed_trajectory().x))
    assert runs[0][2].shape[0] > 30
    for a, b in zip(runs[0], runs[1]):
        np.testing.assert_array_equal(a, b)
