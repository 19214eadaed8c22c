"""The smoother's stacked factor (one gtsam callback per state): the compiled kernel against the numpy
reference, and both against central finite differences and the shared model's own f, h."""

from __future__ import annotations

import math

import numpy as np
import pytest
from states import central_difference, random_states

from baselines.smoother import IntervalPropagator, MeasurementItem, StackedError
from compare.io.config import load_robot_config
from fusion import STATE_DIM, S

CONFIG = load_robot_config()
MODEL = CONFIG.model
TS = 1.0 / 60.0
MODELS = {name: src.model for name, src in CONFIG.sources.items()}
FULL_R = np.array([[2.5e-3, 1e-3], [1e-3, 4e-3]])  # a GNSS sample's own, non-diagonal covariance


def _stack(x_i, compiled, steps=4):
    """A state factor as the smoother builds it: motion over ``steps`` ticks, samples predicted inside the
    interval (slot 0, with steps), samples at x_j (slot 1), one with a full covariance, and a pin."""
    rng = np.random.default_rng(3)
    propagator = IntervalPropagator(MODEL, TS)
    items = []
    for name, model in MODELS.items():
        z = model.h(x_i) + rng.normal(0.0, 0.05, model.dim)
        R = FULL_R if name == "gnss" else np.diag(model.R)
        items.append(MeasurementItem(0, model, z, R, propagator, 2))
        items.append(MeasurementItem(1, model, z + 0.01, np.diag(model.R)))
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
