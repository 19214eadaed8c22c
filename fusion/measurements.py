"""Measurement models, one per source kind (paper Section IV-C).

Each model owns ``h(x)`` (predicted measurement), ``H(x)`` (its Jacobian,
shape (m, 8)), a default noise covariance ``R`` (m, m) used when a
measurement carries none, and ``residual(z, z_hat)`` that wraps angle
components to [-pi, pi). ``absolute`` says whether the source observes the
pose (GNSS, map pose): ticks without any absolute source correct only the
observable states (paper Section IV-D).

Adding a source kind is adding one class here and registering it in
``MEASUREMENT_KINDS``; the estimators do not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .angles import wrap_angle
from .errors import ConfigError
from .state import STATE_DIM, S


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be a positive number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class MeasurementModel:
    """Base class. Subclasses set ``kind``, ``dim``, ``absolute``, ``angle_components``."""

    kind: ClassVar[str] = ""
    dim: ClassVar[int] = 0
    absolute: ClassVar[bool] = False
    angle_components: ClassVar[tuple[int, ...]] = ()

    @property
    def R(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def h(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def H(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def residual(self, z: np.ndarray, z_hat: np.ndarray) -> np.ndarray:
        """z - z_hat with angle components wrapped to [-pi, pi)."""
        r = np.asarray(z, dtype=float) - np.asarray(z_hat, dtype=float)
        for i in self.angle_components:
            r[i] = wrap_angle(r[i])
        return r


@dataclass(frozen=True)
class EncoderModel(MeasurementModel):
    """Wheel encoders: z = [wR, wL] [rad/s]."""

    sigma_rad_s: float = 0.05
    kind: ClassVar[str] = "encoders"
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _positive("encoders.sigma_rad_s", self.sigma_rad_s)

    @property
    def R(self) -> np.ndarray:
        return np.eye(2) * self.sigma_rad_s**2

    def h(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[S.WR], x[S.WL]], dtype=float)

    def H(self, x: np.ndarray) -> np.ndarray:
        J = np.zeros((2, STATE_DIM))
        J[0, S.WR] = 1.0
        J[1, S.WL] = 1.0
        return J


@dataclass(frozen=True)
class GyroModel(MeasurementModel):
    """Gyro yaw rate (paper eq. 7): z = (wR RR - wL RL) / T + b [rad/s]."""

    track_width_m: float = 0.5
    sigma_rad_s: float = 0.005
    kind: ClassVar[str] = "gyro"
    dim: ClassVar[int] = 1

    def __post_init__(self) -> None:
        _positive("gyro.sigma_rad_s", self.sigma_rad_s)
        _positive("robot.track_width_m", self.track_width_m)

    @property
    def R(self) -> np.ndarray:
        return np.array([[self.sigma_rad_s**2]])

    def h(self, x: np.ndarray) -> np.ndarray:
        T = self.track_width_m
        return np.array([(x[S.WR] * x[S.RR] - x[S.WL] * x[S.RL]) / T + x[S.B]])

    def H(self, x: np.ndarray) -> np.ndarray:
        # The paper's C matrix (Section IV-D) prints +wL/T; the derivative is -wL/T.
        T = self.track_width_m
        J = np.zeros((1, STATE_DIM))
        J[0, S.WR] = x[S.RR] / T
        J[0, S.WL] = -x[S.RL] / T
        J[0, S.RR] = x[S.WR] / T
        J[0, S.RL] = -x[S.WL] / T
        J[0, S.B] = 1.0
        return J


@dataclass(frozen=True)
class GnssModel(MeasurementModel):
    """GNSS antenna position (paper eq. 6) with lever arm in polar form.

    z = [X + d cos(psi + alpha), Y + d sin(psi + alpha)] [m], d [m] and
    alpha [rad] the antenna's offset from the robot's reference point in the
    body frame.
    """

    lever_arm_d_m: float = 0.0
    lever_arm_alpha_rad: float = 0.0
    sigma_m: float = 0.02
    kind: ClassVar[str] = "gnss"
    dim: ClassVar[int] = 2
    absolute: ClassVar[bool] = True

    def __post_init__(self) -> None:
        _positive("gnss.sigma_m", self.sigma_m)
        if not (math.isfinite(self.lever_arm_d_m) and self.lever_arm_d_m >= 0.0):
            raise ConfigError(f"gnss.lever_arm.d_m must be >= 0, got {self.lever_arm_d_m!r}")
        if not math.isfinite(self.lever_arm_alpha_rad):
            raise ConfigError(f"gnss.lever_arm.alpha_rad must be finite, got {self.lever_arm_alpha_rad!r}")

    @property
    def R(self) -> np.ndarray:
        return np.eye(2) * self.sigma_m**2

    def h(self, x: np.ndarray) -> np.ndarray:
        a = x[S.PSI] + self.lever_arm_alpha_rad
        d = self.lever_arm_d_m
        return np.array([x[S.X] + d * math.cos(a), x[S.Y] + d * math.sin(a)])

    def H(self, x: np.ndarray) -> np.ndarray:
        a = x[S.PSI] + self.lever_arm_alpha_rad
        d = self.lever_arm_d_m
        J = np.zeros((2, STATE_DIM))
        J[0, S.X] = 1.0
        J[1, S.Y] = 1.0
        J[0, S.PSI] = -d * math.sin(a)
        J[1, S.PSI] = d * math.cos(a)
        return J


@dataclass(frozen=True)
class PoseModel(MeasurementModel):
    """Map-based absolute pose (paper eq. 5): z = [X, Y, psi] [m, m, rad]."""

    sigma_xy_m: float = 0.05
    sigma_yaw_rad: float = 0.01
    kind: ClassVar[str] = "pose"
    dim: ClassVar[int] = 3
    absolute: ClassVar[bool] = True
    angle_components: ClassVar[tuple[int, ...]] = (2,)

    def __post_init__(self) -> None:
        _positive("pose.sigma_xy_m", self.sigma_xy_m)
        _positive("pose.sigma_yaw_rad", self.sigma_yaw_rad)

    @property
    def R(self) -> np.ndarray:
        return np.diag([self.sigma_xy_m**2, self.sigma_xy_m**2, self.sigma_yaw_rad**2])

    def h(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[S.X], x[S.Y], x[S.PSI]], dtype=float)

    def H(self, x: np.ndarray) -> np.ndarray:
        J = np.zeros((3, STATE_DIM))
        J[0, S.X] = 1.0
        J[1, S.Y] = 1.0
        J[2, S.PSI] = 1.0
        return J


MEASUREMENT_KINDS: dict[str, type[MeasurementModel]] = {
    cls.kind: cls for cls in (EncoderModel, GyroModel, GnssModel, PoseModel)
}
