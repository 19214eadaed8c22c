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
from .state import BASE_LAYOUT, LAYOUTS, STATE_NAMES, TRACK_NAME, S, StateLayout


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

    def nominal_state_values(self, layout: StateLayout) -> np.ndarray:
        """Nominal values of ``layout.calibration``'s states: [RR, RL, b] or [RR, RL, b, T]."""
        nominal = self.nominal_calibration()
        return np.append(nominal, self.track_width_m) if layout.track else nominal


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous-time white-noise spectral densities, one per state.

    Units are the state's unit squared per second (m^2/s, rad^2/s,
    (rad/s)^2/s, ...): each state is a random walk driven by this noise over
    the sampling time, so ``Q(Ts) = diag(q) * Ts``. Wheel speeds get a large
    density (the model assumes them constant between ticks), calibration
    states a tiny one (slowly varying parameters).

    T [m^2/s] drives the effective track width when it is a state (the track
    layout; unused otherwise). Its default 1e-8 m^2/s lets T wander by
    sqrt(1e-8 * 600) ~ 2.4 mm in 10 minutes (0.5 % of a 0.5 m track): on the
    scale of the radii's default (1e-9 m^2/s on a 10x smaller value), i.e. a
    slowly varying parameter that still follows a change of surface over
    minutes, without letting the gyro's noise leak into it from tick to tick.
    """

    X: float = 1e-4
    Y: float = 1e-4
    psi: float = 1e-5
    wR: float = 4.0
    wL: float = 4.0
    RR: float = 1e-9
    RL: float = 1e-9
    b: float = 1e-9
    T: float = 1e-8

    def __post_init__(self) -> None:
        for name in (*STATE_NAMES, TRACK_NAME):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"process_noise.{name} must be a non-negative spectral density, got {value!r}")

    def densities(self, layout: StateLayout = BASE_LAYOUT) -> np.ndarray:
        """The layout's densities in state order: (8,), or (9,) with T's last."""
        return np.array([getattr(self, name) for name in layout.names], dtype=float)


@dataclass(frozen=True)
class DiffDriveModel:
    """Transition ``f``, Jacobian ``F`` and process noise ``Q`` of paper eq. 2.

    With v = (wR RR + wL RL) / 2 and yaw rate r = (wR RR - wL RL) / T:

        X+ = X + v cos(psi) Ts,  Y+ = Y + v sin(psi) Ts,  psi+ = psi + r Ts

    and wheel speeds, radii and bias constant (random walks under Q). T is
    the geometry's track width in the 8-state layout, and the state x[S.T]
    (constant, a random walk under Q) in the 9-state track layout: f and F
    take x of either layout (by its length); ``Q`` is of ``layout``'s size.
    """

    geometry: RobotGeometry
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)
    layout: StateLayout = BASE_LAYOUT

    def f(self, x: np.ndarray, Ts: float) -> np.ndarray:
        """Predicted state after Ts seconds. x: (n,) of a state layout, returns a new (n,) array."""
        x = _state(x)
        out = np.empty(x.size)
        kernels.transition(x, float(Ts), self.geometry.track_width_m, out)
        return out

    def F(self, x: np.ndarray, Ts: float) -> np.ndarray:
        """Jacobian df/dx at x (n,), (n, n)."""
        x = _state(x)
        J = np.empty((x.size, x.size))
        kernels.transition_jacobian(x, float(Ts), self.geometry.track_width_m, J)
        return J

    def propagate_covariance(self, x: np.ndarray, P: np.ndarray, Ts: float) -> np.ndarray:
        """F P F' + Q(Ts) with F = F(x, Ts): the covariance predicted over Ts seconds from P (n, n) at x (n,), a
        new (n, n) array. Compiled, the EKF's own prediction to the bit (numpy with a subclass's own ``F`` or ``Q``)."""
        x = _state(x)
        P = np.ascontiguousarray(P, dtype=float)
        if P.shape != (x.size, x.size):
            raise ValueError(f"a covariance of a state of {x.size} must have shape ({x.size}, {x.size}), got {P.shape}")
        if x.size != self.layout.dim:
            raise ValueError(f"a state of {x.size} in the model of the {self.layout.dim}-state layout")
        if type(self).F is not DiffDriveModel.F or type(self).Q is not DiffDriveModel.Q:  # a subclass's own
            F = self.F(x, Ts)
            return F @ P @ F.T + self.Q(Ts)
        out = np.empty((x.size, x.size))
        kernels.predicted_covariance(x, P, float(Ts), self.geometry.track_width_m, self._densities, out)
        return out

    @property
    def _densities(self) -> np.ndarray:
        """The process noise's densities in the layout's order (built once: the model is frozen)."""
        q = self.__dict__.get("_q_densities")
        if q is None:
            q = self.process_noise.densities(self.layout)
            q.flags.writeable = False
            object.__setattr__(self, "_q_densities", q)
        return q

    def Q(self, Ts: float) -> np.ndarray:
        """Discrete process noise over Ts seconds, (n, n) diagonal for the model's layout."""
        return np.diag(self._densities * Ts)

    def track_width(self, x: np.ndarray):
        """The track width T [m] the model uses at x (n,) or states as columns (n, ...): x[S.T] or the geometry's."""
        return x[S.T] if len(x) > BASE_LAYOUT.dim else self.geometry.track_width_m

    def body_velocity(self, x: np.ndarray) -> tuple[float, float]:
        """(forward speed [m/s], yaw rate [rad/s]) implied by the state (either layout)."""
        right = x[S.WR] * x[S.RR]
        left = x[S.WL] * x[S.RL]
        return 0.5 * (right + left), (right - left) / self.track_width(x)

    def wheel_speeds_from_body(self, v_m_s, yaw_rate_rad_s) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (wR, wL) [rad/s] that produce a body twist (inverse of body_velocity)."""
        g = self.geometry
        half = 0.5 * g.track_width_m * np.asarray(yaw_rate_rad_s)
        v = np.asarray(v_m_s)
        return (v + half) / g.wheel_radius_right_m, (v - half) / g.wheel_radius_left_m


_VALID_DIMS = tuple(layout.dim for layout in LAYOUTS)


def _state(x) -> np.ndarray:
    """x as a float (n,) array of a valid layout (ValueError otherwise: the kernels do not check bounds)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size not in _VALID_DIMS:
        raise ValueError(f"a state must have shape (n,) with n in {_VALID_DIMS}, got {x.shape}")
    return x
