"""The shared model: Jacobians against central finite differences, wrap-around, Q."""

import math

import numpy as np
import pytest

from fusion import (
    STATE_DIM,
    DiffDriveModel,
    EncoderModel,
    GnssModel,
    GyroModel,
    PoseModel,
    ProcessNoise,
    RobotGeometry,
    S,
)
from fusion.angles import wrap_angle
from fusion.state import BASE_LAYOUT, TRACK_LAYOUT
from tests.states import central_difference, random_states

GEOMETRY = RobotGeometry(track_width_m=0.5, wheel_radius_right_m=0.125, wheel_radius_left_m=0.124)
MODEL = DiffDriveModel(GEOMETRY, ProcessNoise())
MEASUREMENT_MODELS = [
    EncoderModel(sigma_rad_s=0.05),
    GyroModel(track_width_m=0.5, sigma_rad_s=0.005),
    GnssModel(lever_arm_d_m=0.3, lever_arm_alpha_rad=0.4, sigma_m=0.02),
    PoseModel(sigma_xy_m=0.05, sigma_yaw_rad=0.01),
]




def relative_error(A, B):
    return np.linalg.norm(A - B) / max(np.linalg.norm(B), 1e-12)


@pytest.mark.parametrize("Ts", [1 / 60, 0.1, 1.0])
def test_transition_jacobian_matches_finite_differences(Ts):
    for x in random_states(200, seed=1):
        J_num = central_difference(lambda s: MODEL.f(s, Ts), x)
        assert relative_error(MODEL.F(x, Ts), J_num) < 1e-6


@pytest.mark.parametrize("model", MEASUREMENT_MODELS, ids=lambda m: m.kind)
def test_measurement_jacobians_match_finite_differences(model):
    for x in random_states(200, seed=2):
        J_num = central_difference(model.h, x)
        J = model.H(x)
        assert J.shape == (model.dim, STATE_DIM)
        assert relative_error(J, J_num) < 1e-6


def test_transition_matches_paper_equation():
    x = np.array([1.0, 2.0, 0.3, 4.0, 3.0, 0.125, 0.124, 0.001])
    Ts, T = 0.1, GEOMETRY.track_width_m
    v = (4.0 * 0.125 + 3.0 * 0.124) / 2
    x_next = MODEL.f(x, Ts)
    assert x_next[S.X] == pytest.approx(1.0 + v * math.cos(0.3) * Ts, abs=1e-15)
    assert x_next[S.Y] == pytest.approx(2.0 + v * math.sin(0.3) * Ts, abs=1e-15)
    assert x_next[S.PSI] == pytest.approx(0.3 + (4.0 * 0.125 - 3.0 * 0.124) / T * Ts, abs=1e-15)
    np.testing.assert_array_equal(x_next[3:], x[3:])
    assert x[S.X] == 1.0  # input unchanged


def test_gyro_model_is_paper_equation_7():
    x = np.array([0, 0, 0, 4.0, 3.0, 0.125, 0.124, 0.002])
    expected = (4.0 * 0.125 - 3.0 * 0.124) / 0.5 + 0.002
    assert GyroModel(track_width_m=0.5).h(x)[0] == pytest.approx(expected, abs=1e-15)


def test_gnss_lever_arm_rotates_with_yaw():
    model = GnssModel(lever_arm_d_m=0.3, lever_arm_alpha_rad=0.0)
    x = np.zeros(STATE_DIM)
    x[S.PSI] = math.pi / 2
    np.testing.assert_allclose(model.h(x), [0.0, 0.3], atol=1e-15)


def test_an_omitted_lever_arm_angle_puts_the_antenna_straight_ahead():
    x = np.zeros(STATE_DIM)
    x[S.PSI] = math.pi / 2
    np.testing.assert_allclose(GnssModel(lever_arm_d_m=0.3).h(x), [0.0, 0.3], atol=1e-15)


def test_process_noise_is_diagonal_densities_times_ts():
    q = ProcessNoise(X=1, Y=2, psi=3, wR=4, wL=5, RR=6, RL=7, b=8)
    Q = DiffDriveModel(GEOMETRY, q).Q(0.5)
    np.testing.assert_array_equal(Q, np.diag(np.arange(1, 9) * 0.5))


def _covariances(n, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        A = rng.normal(size=(n, n)) * rng.uniform(0.01, 10.0, n)
        yield A @ A.T


@pytest.mark.parametrize("layout", [BASE_LAYOUT, TRACK_LAYOUT], ids=["8 states", "9 states"])
def test_propagated_covariance_is_F_P_Ft_plus_Q(layout):
    q = ProcessNoise(X=1e-3, Y=2e-3, psi=3e-4, wR=4.0, wL=5.0, RR=6e-9, RL=7e-9, b=8e-9, T=9e-8)
    model = DiffDriveModel(GEOMETRY, q, layout)
    states = random_states(100, seed=21)
    if layout.track:
        states = np.column_stack([states, np.random.default_rng(22).uniform(0.3, 0.8, len(states))])
    for x, P, Ts in zip(states, _covariances(layout.dim, len(states), seed=23), np.linspace(1e-3, 0.5, len(states))):
        F = model.F(x, Ts)
        expected = F @ P @ F.T + model.Q(Ts)
        got = model.propagate_covariance(x, P, Ts)
        assert relative_error(got, expected) < 1e-14
        assert np.abs(got - expected).max() <= 1e-13 * np.abs(expected).max()
    # P itself is not modified, and a covariance of the wrong size is refused
    P0 = np.eye(layout.dim)
    model.propagate_covariance(states[0], P0, 0.1)
    np.testing.assert_array_equal(P0, np.eye(layout.dim))
    with pytest.raises(ValueError, match="shape"):
        model.propagate_covariance(states[0], np.eye(layout.dim + 1), 0.1)


def test_symmetrized_is_numpys_half_sum_to_the_bit_for_every_memory_order():
    from fusion.model_kernels import symmetrized

    rng = np.random.default_rng(31)
    for n in (8, 9):
        A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-6, 6, (n, n))  # far from symmetric, wide magnitudes
        strided = np.zeros((2 * n, 2 * n))
        strided[::2, ::2] = A
        for P in (A, np.asfortranarray(A), A.T, strided[::2, ::2]):  # C, Fortran, transposed, strided views
            S = symmetrized(P)
            np.testing.assert_array_equal(S, 0.5 * (P + P.T))
            np.testing.assert_array_equal(S, S.T)
            assert S is not P and not np.shares_memory(S, P)
    P = rng.normal(size=(8, 8))
    before = P.copy()
    symmetrized(P)
    np.testing.assert_array_equal(P, before)  # P itself is left alone
    with pytest.raises(ValueError, match="square"):
        symmetrized(np.zeros((8, 9)))


def test_propagated_covariance_uses_a_subclass_jacobian_and_noise():
    class ScaledF(DiffDriveModel):
        def F(self, x, Ts):
            return 2.0 * DiffDriveModel.F(self, x, Ts)

    class ScaledQ(DiffDriveModel):
        def Q(self, Ts):
            return 3.0 * DiffDriveModel.Q(self, Ts)

    x, P = random_states(1, seed=24)[0], np.eye(STATE_DIM)
    for model in (ScaledF(GEOMETRY, ProcessNoise()), ScaledQ(GEOMETRY, ProcessNoise())):
        F = model.F(x, 0.1)
        expected = F @ P @ F.T + model.Q(0.1)
        np.testing.assert_allclose(model.propagate_covariance(x, P, 0.1), expected, rtol=1e-14)
        assert not np.allclose(expected, MODEL.propagate_covariance(x, P, 0.1), rtol=1e-3)


@pytest.mark.parametrize(
    "z_yaw, zhat_yaw, expected",
    [
        (math.pi - 0.01, -math.pi + 0.01, -0.02),
        (-math.pi + 0.01, math.pi - 0.01, 0.02),
        (0.1, -0.1, 0.2),
        (3 * math.pi, 0.0, -math.pi),
    ],
)
def test_pose_residual_wraps_yaw(z_yaw, zhat_yaw, expected):
    r = PoseModel().residual(np.array([1.0, 2.0, z_yaw]), np.array([0.5, 2.5, zhat_yaw]))
    assert r[0] == pytest.approx(0.5)
    assert r[1] == pytest.approx(-0.5)
    assert r[2] == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_range():
    a = np.linspace(-20, 20, 10001)
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)


def test_body_velocity_round_trip():
    w_r, w_l = MODEL.wheel_speeds_from_body(0.6, 0.3)
    x = np.zeros(STATE_DIM)
    x[[S.WR, S.WL, S.RR, S.RL]] = [w_r, w_l, GEOMETRY.wheel_radius_right_m, GEOMETRY.wheel_radius_left_m]
    v, r = MODEL.body_velocity(x)
    assert v == pytest.approx(0.6) and r == pytest.approx(0.3)


def test_antenna_offset_is_the_gnss_model_minus_the_reference_point():
    model = GnssModel(lever_arm_d_m=0.3, lever_arm_alpha_rad=0.4)
    xs = random_states(50, seed=5)
    offsets = model.antenna_offset(xs[:, S.PSI])
    assert offsets.shape == (50, 2)
    for x, offset in zip(xs, offsets, strict=True):
        np.testing.assert_allclose(offset, model.h(x) - x[[S.X, S.Y]], rtol=0, atol=1e-12)


def test_residual_wraps_in_floating_point_even_for_integer_inputs():
    r = PoseModel().residual(np.array([0, 0, 3]), np.array([0, 0, -3]))
    assert r[2] == pytest.approx(6 - 2 * math.pi, abs=1e-12)
    r = PoseModel().residual(np.array([0.0, 0.0, 3.0]), np.array([0, 0, -3]))
    assert r[2] == pytest.approx(6 - 2 * math.pi, abs=1e-12)


@pytest.mark.parametrize("make, key", [
    (lambda: RobotGeometry(0.5, 0.125, 0.125, gyro_bias_rad_s=math.nan), "robot.gyro_bias_rad_s"),
    (lambda: RobotGeometry(0.0, 0.125, 0.125), "robot.track_width_m"),
    (lambda: EncoderModel(sigma_rad_s=0.0), "encoders.sigma_rad_s"),
    (lambda: GyroModel(sigma_rad_s=-1.0), "gyro.sigma_rad_s"),
    (lambda: GyroModel(track_width_m=math.inf), "robot.track_width_m"),
    (lambda: GnssModel(sigma_m=0.0), "gnss.sigma_m"),
    (lambda: GnssModel(lever_arm_d_m=-0.1), "gnss.lever_arm.d_m"),
    (lambda: GnssModel(lever_arm_d_m=math.inf), "gnss.lever_arm.d_m"),
    (lambda: GnssModel(lever_arm_alpha_rad=math.nan), "gnss.lever_arm.alpha_rad"),
    (lambda: PoseModel(sigma_xy_m=0.0), "pose.sigma_xy_m"),
    (lambda: PoseModel(sigma_yaw_rad=math.nan), "pose.sigma_yaw_rad"),
    (lambda: ProcessNoise(wR=-1.0), "process_noise.wR"),
])
def test_bad_model_parameters_are_config_errors_naming_the_key(make, key):
    from fusion.errors import ConfigError

    with pytest.raises(ConfigError) as exc:
        make()
    assert str(exc.value).startswith(key + " must be")


def test_boundary_parameters_are_valid():
    assert GnssModel().lever_arm_d_m == 0.0  # no lever arm
    assert ProcessNoise(RR=0.0, RL=0.0, b=0.0).densities()[5:].tolist() == [0.0, 0.0, 0.0]
    assert RobotGeometry(0.5, 0.125, 0.125, gyro_bias_rad_s=-0.01).nominal_calibration().tolist() == [0.125, 0.125, -0.01]


def test_a_model_without_kernel_must_define_h_and_H():
    from dataclasses import dataclass
    from typing import ClassVar

    from fusion.measurements import MeasurementModel

    @dataclass(frozen=True)
    class Bare(MeasurementModel):
        kind: ClassVar[str] = "bare"
        dim: ClassVar[int] = 1

    with pytest.raises(NotImplementedError, match="Bare must define h and H"):
        Bare().h(np.zeros(STATE_DIM))


def test_single_precision_inputs_are_computed_in_double_precision():
    """A float32 state (e.g. read from a message) must not make the model compute in float32."""
    x = random_states(1, seed=11)[0].astype(np.float32)
    x64 = x.astype(float)
    np.testing.assert_array_equal(MODEL.f(x, 0.1), MODEL.f(x64, 0.1))
    np.testing.assert_array_equal(MODEL.F(x, 0.1), MODEL.F(x64, 0.1))
    for model in MEASUREMENT_MODELS:
        np.testing.assert_array_equal(model.h(x), model.h(x64))
        np.testing.assert_array_equal(model.H(x), model.H(x64))
    gnss = MEASUREMENT_MODELS[2]
    yaw = np.float32(0.7)
    np.testing.assert_array_equal(gnss.antenna_offset(yaw), gnss.antenna_offset(float(yaw)))
    np.testing.assert_array_equal(gnss.antenna_offset(np.array([yaw, yaw])), gnss.antenna_offset(np.array([0.7, 0.7],
                                  dtype=np.float32).astype(float)))
