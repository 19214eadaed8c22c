"""The optional effective-track state T in the shared model: layouts, f/F/h/H, Jacobians, smoother factors.

With the track layout x = [X, Y, psi, wR, wL, RR, RL, b, T] the yaw rate is
(wR RR - wL RL) / x[S.T] instead of the configured track width, in the
transition (paper eq. 2) and in the gyro model (paper eq. 7).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compare.io.config import load_robot_config
from fusion import (
    DiffDriveModel,
    EncoderModel,
    Estimate,
    GnssModel,
    GyroModel,
    PoseModel,
    ProcessNoise,
    RobotGeometry,
    S,
)
from fusion import _ekf_kernels as kernels
from fusion.ekf import Ekf
from fusion.state import (
    BASE_LAYOUT,
    CALIBRATION,
    CALIBRATION_GROUPS,
    STATE_DIM,
    STATE_NAMES,
    STATE_UNITS,
    TRACK_LAYOUT,
    StateLayout,
)
from tests.states import central_difference, random_states

GEOMETRY = RobotGeometry(track_width_m=0.5, wheel_radius_right_m=0.125, wheel_radius_left_m=0.124)
MODEL = DiffDriveModel(GEOMETRY, ProcessNoise(), TRACK_LAYOUT)
MEASUREMENT_MODELS = [
    EncoderModel(sigma_rad_s=0.05),
    GyroModel(track_width_m=0.5, sigma_rad_s=0.005),
    GnssModel(lever_arm_d_m=0.3, lever_arm_alpha_rad=0.4, sigma_m=0.02),
    PoseModel(sigma_xy_m=0.05, sigma_yaw_rad=0.01),
]


def random_track_states(n, seed=0):
    """(n, 9) states: those of ``states.random_states`` and an effective track of 0.3-1.2 m."""
    rng = np.random.default_rng(1000 + seed)
    return np.column_stack([random_states(n, seed), rng.uniform(0.3, 1.2, n)])


def states_of(layout, n, seed):
    return random_track_states(n, seed) if layout.track else random_states(n, seed)


def relative_error(A, B):
    return np.linalg.norm(A - B) / max(np.linalg.norm(B), 1e-12)


# -- the layouts ----------------------------------------------------------------------------------------


def test_layouts_are_defined_once():
    assert BASE_LAYOUT == StateLayout() == StateLayout.for_groups(["radii", "bias"]) == StateLayout.for_groups([])
    assert TRACK_LAYOUT == StateLayout.for_groups(["track"]) == StateLayout.for_groups(["bias", "track", "radii"])
    assert (BASE_LAYOUT.dim, TRACK_LAYOUT.dim) == (8, 9) and STATE_DIM == 8 and S.T == 8
    assert BASE_LAYOUT.names == STATE_NAMES and TRACK_LAYOUT.names == (*STATE_NAMES, "T")
    assert BASE_LAYOUT.units == STATE_UNITS and TRACK_LAYOUT.units[-1] == "m"
    assert StateLayout.of_dim(8) is BASE_LAYOUT and StateLayout.of_dim(9) is TRACK_LAYOUT
    with pytest.raises(ValueError, match="no state layout has 7 states"):
        StateLayout.of_dim(7)


def test_group_indices():
    assert CALIBRATION_GROUPS == {"radii": (S.RR, S.RL), "bias": (S.B,), "track": (S.T,)}
    np.testing.assert_array_equal(BASE_LAYOUT.calibration, CALIBRATION)
    np.testing.assert_array_equal(TRACK_LAYOUT.calibration, [5, 6, 7, 8])
    np.testing.assert_array_equal(TRACK_LAYOUT.group_indices("radii"), [5, 6])
    assert BASE_LAYOUT.group_indices("track").size == 0  # T is no state of the base layout
    np.testing.assert_array_equal(BASE_LAYOUT.frozen(["radii"]), [S.B])
    np.testing.assert_array_equal(BASE_LAYOUT.frozen([]), CALIBRATION)
    np.testing.assert_array_equal(TRACK_LAYOUT.frozen(["track"]), [5, 6, 7])
    assert TRACK_LAYOUT.frozen(["radii", "bias", "track"]).size == 0


# -- f, F, h, H on the track layout ---------------------------------------------------------------------


@pytest.mark.parametrize("layout", [BASE_LAYOUT, TRACK_LAYOUT], ids=["8 states", "9 states"])
@pytest.mark.parametrize("Ts", [1 / 60, 0.1, 1.0])
def test_transition_jacobian_matches_finite_differences(layout, Ts):
    for x in states_of(layout, 200, seed=1):
        J = MODEL.F(x, Ts)
        assert J.shape == (layout.dim, layout.dim)
        assert relative_error(J, central_difference(lambda s: MODEL.f(s, Ts), x)) < 1e-6


@pytest.mark.parametrize("layout", [BASE_LAYOUT, TRACK_LAYOUT], ids=["8 states", "9 states"])
@pytest.mark.parametrize("model", MEASUREMENT_MODELS, ids=lambda m: m.kind)
def test_measurement_jacobians_match_finite_differences(layout, model):
    for x in states_of(layout, 200, seed=2):
        J = model.H(x)
        assert J.shape == (model.dim, layout.dim)
        assert relative_error(J, central_difference(model.h, x)) < 1e-6


def test_track_enters_the_yaw_rate_of_the_transition():
    x = np.array([1.0, 2.0, 0.3, 4.0, 3.0, 0.125, 0.124, 0.001, 0.9])
    Ts = 0.1
    diff = 4.0 * 0.125 - 3.0 * 0.124
    x_next = MODEL.f(x, Ts)
    assert x_next[S.PSI] == pytest.approx(0.3 + diff / 0.9 * Ts, abs=1e-15)
    np.testing.assert_array_equal(x_next[3:], x[3:])  # T constant (a random walk under Q)
    F = MODEL.F(x, Ts)
    assert F[S.PSI, S.T] == pytest.approx(-diff / 0.9**2 * Ts, abs=1e-15)
    np.testing.assert_array_equal(F[S.T], np.eye(9)[S.T])


def test_gyro_uses_the_track_state():
    x = np.array([0, 0, 0, 4.0, 3.0, 0.125, 0.124, 0.002, 0.8])
    diff = 4.0 * 0.125 - 3.0 * 0.124
    gyro = GyroModel(track_width_m=0.5)
    assert gyro.h(x)[0] == pytest.approx(diff / 0.8 + 0.002, abs=1e-15)
    assert gyro.H(x)[0, S.T] == pytest.approx(-diff / 0.8**2, abs=1e-15)
    for model in MEASUREMENT_MODELS:
        if model.kind != "gyro":
            assert np.all(model.H(x)[:, S.T] == 0.0), model.kind


def test_track_state_at_the_geometry_width_is_the_8_state_model_exactly():
    for x8 in random_states(50, seed=3):
        x9 = np.append(x8, GEOMETRY.track_width_m)
        np.testing.assert_array_equal(MODEL.f(x9, 0.02)[:8], MODEL.f(x8, 0.02))
        np.testing.assert_array_equal(MODEL.F(x9, 0.02)[:8, :8], MODEL.F(x8, 0.02))
        for model in MEASUREMENT_MODELS:
            np.testing.assert_array_equal(model.h(x9), model.h(x8))
            np.testing.assert_array_equal(model.H(x9)[:, :8], model.H(x8))
        assert MODEL.body_velocity(x9) == MODEL.body_velocity(x8)


def test_body_velocity_uses_the_track_state():
    x = np.array([0, 0, 0, 4.0, 3.0, 0.125, 0.124, 0.0, 1.0])
    v, r = MODEL.body_velocity(x)
    assert r == pytest.approx((4.0 * 0.125 - 3.0 * 0.124) / 1.0)
    assert v == pytest.approx((4.0 * 0.125 + 3.0 * 0.124) / 2)


def test_process_noise_of_the_track_layout():
    q = ProcessNoise(X=1, Y=2, psi=3, wR=4, wL=5, RR=6, RL=7, b=8, T=9)
    np.testing.assert_array_equal(DiffDriveModel(GEOMETRY, q, TRACK_LAYOUT).Q(0.5), np.diag(np.arange(1, 10) * 0.5))
    np.testing.assert_array_equal(DiffDriveModel(GEOMETRY, q).Q(0.5), np.diag(np.arange(1, 9) * 0.5))


@pytest.mark.parametrize("bad", [np.zeros(7), np.zeros(10), np.zeros((9, 1))])
def test_model_rejects_states_of_no_layout(bad):
    with pytest.raises(ValueError, match=r"n in \(8, 9\)"):
        MODEL.f(bad, 0.1)
    with pytest.raises(ValueError, match=r"n in \(8, 9\)"):
        MEASUREMENT_MODELS[1].H(bad)


def test_estimate_accepts_either_layout_and_nothing_else():
    assert Estimate(0.0, np.zeros(8), np.eye(8)).layout == BASE_LAYOUT
    assert Estimate(0.0, np.zeros(9), np.eye(9)).layout == TRACK_LAYOUT
    for x, P in ((np.zeros(7), np.eye(7)), (np.zeros(9), np.eye(8)), (np.zeros((9, 1)), np.eye(9))):
        with pytest.raises(ValueError, match=r"n in \(8, 9\)"):
            Estimate(0.0, x, P)


def test_compiled_measure_kernel_on_the_track_layout():
    """The EKF's packed source rows give each model's h and H on 9-state points too."""
    config = load_robot_config().with_calibration(["radii", "bias", "track"])
    ekf = Ekf(config)
    assert ekf.backend == "compiled" and ekf.layout == TRACK_LAYOUT
    z_hat, H = np.empty(3), np.empty((3, 9))
    for i, (name, m) in enumerate(ekf._models.items()):
        row = ekf._sources[i]
        for x in random_track_states(20, seed=i):
            dim = kernels.measure(int(row[kernels.SRC_KIND]), row[kernels.SRC_P0], row[kernels.SRC_P1], x, z_hat, H)
            np.testing.assert_array_equal(z_hat[:dim], m.h(x), err_msg=name)
            np.testing.assert_array_equal(H[:dim], m.H(x), err_msg=name)


# -- the smoother's factors are the shared model on 9-state points (linearized by gtsam) -------------------

gtsam_graph = pytest.importorskip("baselines.gtsam_graph")
from baselines.smoother import (  # noqa: E402
    IntervalPropagator,
    measurement_error,
    motion_error,
    pin_error,
    prior_error,
)
from fusion.angles import wrap_angle  # noqa: E402

TRACK_CONFIG = load_robot_config().with_calibration(["radii", "bias", "track"])
TRACK_MODEL = TRACK_CONFIG.model
TS = 1.0 / 60.0


@pytest.mark.parametrize("seed", range(5))
def test_motion_factor_linearizes_to_minus_F_and_identity_on_9_states(seed):
    x_i, x_j = random_track_states(2, seed)
    Q = TRACK_MODEL.Q(TS)
    assert Q.shape == (9, 9) and Q[S.T, S.T] == TRACK_CONFIG.process_noise.T * TS
    spec = gtsam_graph.FactorSpec((0, 1), motion_error(IntervalPropagator(TRACK_MODEL, TS), 1), Q)
    (A_i, A_j), b = gtsam_graph.linearize_factor(spec, [x_i, x_j])
    W = gtsam_graph.whitening(Q)
    np.testing.assert_allclose(A_i, W @ -TRACK_MODEL.F(x_i, TS), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(A_j, W, rtol=1e-12, atol=1e-9)
    e = x_j - TRACK_MODEL.f(x_i, TS)
    e[S.PSI] = wrap_angle(e[S.PSI])
    np.testing.assert_allclose(b, W @ e, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("source", list(TRACK_CONFIG.sources))
@pytest.mark.parametrize("seed", range(3))
def test_measurement_factor_linearizes_to_H_on_9_states(source, seed):
    meas = TRACK_CONFIG.sources[source].model
    x = random_track_states(1, seed)[0]
    z = meas.h(x) + np.random.default_rng(100 + seed).normal(0, 0.1, meas.dim)
    spec = gtsam_graph.FactorSpec((0,), measurement_error([(meas, z, None, 0)]), meas.R)
    (A,), b = gtsam_graph.linearize_factor(spec, [x])
    W = gtsam_graph.whitening(meas.R)
    assert A.shape == (meas.dim, 9)
    np.testing.assert_allclose(A, W @ meas.H(x), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b, W @ -meas.residual(z, meas.h(x)), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("steps", [1, 4])
def test_composed_factors_on_9_states_match_finite_differences(steps):
    x_i, x_j = random_track_states(2, 30 + steps)
    propagator = IntervalPropagator(TRACK_MODEL, TS)
    motion = motion_error(propagator, steps)
    _, (J_i, J_j) = motion([x_i, x_j], True)
    np.testing.assert_allclose(J_i, central_difference(lambda v: motion([v, x_j], False)[0], x_i), atol=1e-6)
    np.testing.assert_array_equal(J_j, np.eye(9))
    gyro = TRACK_CONFIG.sources["gyro"].model
    gnss = TRACK_CONFIG.sources["gnss"].model
    error = measurement_error([(gyro, gyro.h(x_i), propagator, steps), (gnss, gnss.h(x_i), propagator, steps)])
    _, (J,) = error([x_i], True)
    np.testing.assert_allclose(J, central_difference(lambda v: error([v], False)[0], x_i), atol=1e-6)


def test_prior_and_pin_on_9_states():
    x, x0 = random_track_states(2, 40)
    _, (J,) = prior_error(x0)([x], True)
    np.testing.assert_array_equal(J, np.eye(9))
    pin = pin_error(x0[[5, 6]], [5, 6], 9)
    e, (J,) = pin([x], True)
    np.testing.assert_array_equal(e, x[[5, 6]] - x0[[5, 6]])
    np.testing.assert_allclose(J, central_difference(lambda v: pin([v], False)[0], x), atol=1e-8)
    with pytest.raises(ValueError):
        pin_error(x0[[5, 6]], [5, 6, 7], 9)


def test_default_pin_is_the_papers_ablation():
    x, x0 = random_states(2, 41)
    e, (J,) = pin_error(x0[CALIBRATION])([x], True)
    np.testing.assert_array_equal(e, x[CALIBRATION] - x0[CALIBRATION])
    assert J.shape == (3, 8)


def test_track_sigma_default_is_ten_percent_of_the_nominal_track():
    sigma = TRACK_CONFIG.estimator.track_sigma_m(TRACK_CONFIG.geometry.track_width_m)
    assert sigma == pytest.approx(0.1 * TRACK_CONFIG.geometry.track_width_m)
    assert math.isclose(TRACK_CONFIG.process_noise.T, 1e-8)
