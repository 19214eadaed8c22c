"""Measurement models, one per source kind (paper Section IV-C).

Each model owns ``h(x)`` (predicted measurement), ``H(x)`` (its Jacobian,
shape (m, n) for x of either state layout, n = 8 or 9 with the effective
track T; for the built-in kinds both are the compiled kernels of
``fusion.model_kernels``, the one definition every estimator uses), a default noise covariance ``R`` (m, m) used when a
measurement carries none, and ``residual(z, z_hat)`` that wraps angle
components to [-pi, pi). ``absolute`` says whether the source observes the
pose (GNSS, map pose): ticks without any absolute source correct only the
observable states (paper Section IV-D).

Adding a source kind is adding one class here (with its own ``h`` and ``H``)
and registering it in ``MEASUREMENT_KINDS``; the estimators do not change
(the EKF runs such a source on its numpy path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import model_kernels as kernels
from .angles import wrap_angle
from .errors import ConfigError
from .state import LAYOUTS

_VALID_DIMS = tuple(layout.dim for layout in LAYOUTS)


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
    # built-in kinds: their h and H are the compiled kernels of fusion.model_kernels
    kernel_kind: ClassVar[int | None] = None

    @property
    def kernel_params(self) -> tuple[float, float]:
        """The two scalar parameters ``model_kernels.measure`` takes for this model."""
        return 0.0, 0.0

    def _kernel(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.kernel_kind is None:  # pragma: no cover - a new kind overrides h and H
            raise NotImplementedError(f"{type(self).__name__} must define h and H")
        x = np.asarray(x, dtype=float)
        if x.ndim != 1 or x.size not in _VALID_DIMS:  # the kernels do not check bounds
            raise ValueError(f"{self.kind}: a state must have shape (n,) with n in {_VALID_DIMS}, got {x.shape}")
        z_hat = np.empty(self.dim)
        J = np.empty((self.dim, x.size))
        p0, p1 = self.kernel_params
        kernels.measure(self.kernel_kind, p0, p1, x, z_hat, J)
        return z_hat, J

    @property
    def R(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def h(self, x: np.ndarray) -> np.ndarray:
        """Predicted measurement (m,) at state x (n,) of either layout."""
        return self._kernel(x)[0]

    def H(self, x: np.ndarray) -> np.ndarray:
        """Jacobian dh/dx (m, n) at state x (n,)."""
        return self._kernel(x)[1]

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
    kernel_kind: ClassVar[int | None] = kernels.KIND_ENCODERS
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _positive("encoders.sigma_rad_s", self.sigma_rad_s)

    @property
    def R(self) -> np.ndarray:
        return np.eye(2) * self.sigma_rad_s**2


@dataclass(frozen=True)
class GyroModel(MeasurementModel):
    """Gyro yaw rate (paper eq. 7): z = (wR RR - wL RL) / T + b [rad/s].

    T is ``track_width_m`` (the configured geometry's) in the 8-state layout
    and the state x[S.T] in the track layout.
    """

    track_width_m: float = 0.5
    sigma_rad_s: float = 0.005
    kind: ClassVar[str] = "gyro"
    kernel_kind: ClassVar[int | None] = kernels.KIND_GYRO
    dim: ClassVar[int] = 1

    def __post_init__(self) -> None:
        _positive("gyro.sigma_rad_s", self.sigma_rad_s)
        _positive("robot.track_width_m", self.track_width_m)

    @property
    def kernel_params(self) -> tuple[float, float]:
        return float(self.track_width_m), 0.0

    @property
    def R(self) -> np.ndarray:
        return np.array([[self.sigma_rad_s**2]])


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
    kernel_kind: ClassVar[int | None] = kernels.KIND_GNSS
    dim: ClassVar[int] = 2
    absolute: ClassVar[bool] = True

    def __post_init__(self) -> None:
        _positive("gnss.sigma_m", self.sigma_m)
        if not (math.isfinite(self.lever_arm_d_m) and self.lever_arm_d_m >= 0.0):
            raise ConfigError(f"gnss.lever_arm.d_m must be >= 0, got {self.lever_arm_d_m!r}")
        if not math.isfinite(self.lever_arm_alpha_rad):
            raise ConfigError(f"gnss.lever_arm.alpha_rad must be finite, got {self.lever_arm_alpha_rad!r}")

    @property
    def kernel_params(self) -> tuple[float, float]:
        return float(self.lever_arm_d_m), float(self.lever_arm_alpha_rad)

    def antenna_offset(self, yaw_rad) -> np.ndarray:
        """Antenna minus reference point in the working frame at yaw(s) yaw_rad: (2,) or (N, 2) [m]."""
        return lever_arm_offset(yaw_rad, self.lever_arm_d_m, self.lever_arm_alpha_rad)

    @property
    def R(self) -> np.ndarray:
        return np.eye(2) * self.sigma_m**2


@dataclass(frozen=True)
class PoseModel(MeasurementModel):
    """Map-based absolute pose (paper eq. 5): z = [X, Y, psi] [m, m, rad]."""

    sigma_xy_m: float = 0.05
    sigma_yaw_rad: float = 0.01
    kind: ClassVar[str] = "pose"
    kernel_kind: ClassVar[int | None] = kernels.KIND_POSE
    dim: ClassVar[int] = 3
    absolute: ClassVar[bool] = True
    angle_components: ClassVar[tuple[int, ...]] = (2,)

    def __post_init__(self) -> None:
        _positive("pose.sigma_xy_m", self.sigma_xy_m)
        _positive("pose.sigma_yaw_rad", self.sigma_yaw_rad)

    @property
    def R(self) -> np.ndarray:
        return np.diag([self.sigma_xy_m**2, self.sigma_xy_m**2, self.sigma_yaw_rad**2])


def lever_arm_offset(yaw_rad, d_m: float, alpha_rad: float) -> np.ndarray:
    """d [cos(yaw + alpha), sin(yaw + alpha)] (paper eq. 6): (2,) for a scalar yaw, (N, 2) for (N,) yaws."""
    a = np.asarray(yaw_rad, dtype=float) + alpha_rad
    return d_m * np.stack([np.cos(a), np.sin(a)], axis=-1)


MEASUREMENT_KINDS: dict[str, type[MeasurementModel]] = {
    cls.kind: cls for cls in (EncoderModel, GyroModel, GnssModel, PoseModel)
}
