"""The uncertain kinematic differential-drive model (paper Section IV-B, eq. 2).

One definition, used by every estimator: the EKF calls ``f``/``F``/``Q``
directly, the fixed-lag smoother wraps the very same functions as factors.
The arithmetic of ``f`` and ``F`` is written once, in ``fusion.model_kernels``
(compiled), which the compiled EKF calls too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import model_kernels as kernels
from .errors import ConfigError
from .state import STATE_DIM, STATE_NAMES, S


@dataclass(frozen=True)
class RobotGeometry:
    """Nominal geometry of a differential-drive robot.

    track_width_m: distance T between the wheel contact points [m].
    wheel_radius_right_m, wheel_radius_left_m: nominal radii [m], the values
    a robot without calibration uses.
    gyro_bias_rad_s: nominal gyro yaw-rate bias [rad/s] (usually 0).
    """

    track_width_m: float
    wheel_radius_right_m: float
    wheel_radius_left_m: float
    gyro_bias_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("track_width_m", "wheel_radius_right_m", "wheel_radius_left_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"robot.{name} must be a positive number of metres, got {value!r}")
        if not math.isfinite(self.gyro_bias_rad_s):
            raise ConfigError(f"robot.gyro_bias_rad_s must be finite, got {self.gyro_bias_rad_s!r}")

    def nominal_calibration(self) -> np.ndarray:
        """[RR, RL, b] at their nominal values."""
        return np.array([self.wheel_radius_right_m, self.wheel_radius_left_m, self.gyro_bias_rad_s])


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous-time white-noise spectral densities, one per state.

    Units are the state's unit squared per second (m^2/s, rad^2/s,
    (rad/s)^2/s, ...): each state is a random walk driven by this noise over
    the sampling time, so ``Q(Ts) = diag(q) * Ts``. Wheel speeds get a large
    density (the model assumes them constant between ticks), calibration
    states a tiny one (slowly varying parameters).
    """

    X: float = 1e-4
    Y: float = 1e-4
    psi: float = 1e-5
    wR: float = 4.0
    wL: float = 4.0
    RR: float = 1e-9
    RL: float = 1e-9
    b: float = 1e-9

    def __post_init__(self) -> None:
        for name in STATE_NAMES:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"process_noise.{name} must be a non-negative spectral density, got {value!r}")

    def densities(self) -> np.ndarray:
        """The 8 densities in state order."""
        return np.array([getattr(self, name) for name in STATE_NAMES], dtype=float)


@dataclass(frozen=True)
class DiffDriveModel:
    """Transition ``f``, Jacobian ``F`` and process noise ``Q`` of paper eq. 2.

    With v = (wR RR + wL RL) / 2 and yaw rate r = (wR RR - wL RL) / T:

        X+ = X + v cos(psi) Ts,  Y+ = Y + v sin(psi) Ts,  psi+ = psi + r Ts

    and wheel speeds, radii and bias constant (random walks under Q).
    """

    geometry: RobotGeometry
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)

    def f(self, x: np.ndarray, Ts: float) -> np.ndarray:
        """Predicted state after Ts seconds. x: (8,), returns a new (8,) array."""
        out = np.empty(STATE_DIM)
        kernels.transition(np.asarray(x, dtype=float), float(Ts), self.geometry.track_width_m, out)
        return out

    def F(self, x: np.ndarray, Ts: float) -> np.ndarray:
        """Jacobian df/dx at x, (8, 8)."""
        J = np.empty((STATE_DIM, STATE_DIM))
        kernels.transition_jacobian(np.asarray(x, dtype=float), float(Ts), self.geometry.track_width_m, J)
        return J

    def Q(self, Ts: float) -> np.ndarray:
        """Discrete process noise over Ts seconds, (8, 8) diagonal."""
        return np.diag(self.process_noise.densities() * Ts)

    def body_velocity(self, x: np.ndarray) -> tuple[float, float]:
        """(forward speed [m/s], yaw rate [rad/s]) implied by the state."""
        right = x[S.WR] * x[S.RR]
        left = x[S.WL] * x[S.RL]
        return 0.5 * (right + left), (right - left) / self.geometry.track_width_m

    def wheel_speeds_from_body(self, v_m_s, yaw_rate_rad_s) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (wR, wL) [rad/s] that produce a body twist (inverse of body_velocity)."""
        g = self.geometry
        half = 0.5 * g.track_width_m * np.asarray(yaw_rate_rad_s)
        v = np.asarray(v_m_s)
        return (v + half) / g.wheel_radius_right_m, (v - half) / g.wheel_radius_left_m
