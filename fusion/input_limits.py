"""Plausibility limits of measurement values, for estimators that guard their own inputs (issue 14).

The converters of ``compare`` drop out-of-range samples before an estimator
sees them; a program that calls an estimator directly has no converter, so
the EKF checks each measurement itself:

- a non-finite stamp, value or covariance is a sensor glitch: dropped and
  counted (``Ekf.dropped["non-finite"]``), as before;
- a finite value beyond its limit, or a covariance that is not symmetric
  positive semi-definite, is a bug or a unit mix-up upstream: ``EstimatorError``
  naming the source, the time and the limit (the estimator is left as it was
  before the tick, so a caller may catch it and go on).

The limits (``InputLimits``; pass ``Ekf(config, input_limits=InputLimits(...))``
to change them) are far beyond anything physical, so that they only catch
the absurd: positions beyond 1e7 m (Earth-sized: a local frame never gets
there; a latitude/longitude mistaken for metres does), angles beyond 1e4 rad,
wheel speeds beyond what ``max_speed_m_s`` (30 m/s, over 100 km/h) gives on
the smaller nominal wheel, yaw rates beyond what two wheels at that speed
give over the track (plus the nominal gyro bias).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .measurements import EncoderModel, GnssModel, GyroModel, MeasurementModel, PoseModel
from .model import RobotGeometry

COVARIANCE_SYMMETRY_RTOL = 1e-9  # |C - C'| <= rtol * max |diag C|
COVARIANCE_PSD_RTOL = 1e-9  # eigenvalues >= -rtol * max |diag C|


@dataclass(frozen=True)
class InputLimits:
    """The largest plausible |value| of each measurement kind's components.

    position_m: GNSS and pose X, Y [m]; angle_rad: pose yaw [rad];
    max_speed_m_s: the fastest plausible ground speed [m/s], from which the
    wheel-speed limit (on the smaller nominal radius) and the yaw-rate limit
    (both wheels at that speed, opposite, over the nominal track) follow
    unless given: wheel_speed_rad_s [rad/s], yaw_rate_rad_s [rad/s].
    """

    position_m: float = 1e7
    angle_rad: float = 1e4
    max_speed_m_s: float = 30.0
    wheel_speed_rad_s: float | None = None
    yaw_rate_rad_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("position_m", "angle_rad", "max_speed_m_s", "wheel_speed_rad_s", "yaw_rate_rad_s"):
            value = getattr(self, name)
            if value is None and name in ("wheel_speed_rad_s", "yaw_rate_rad_s"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f"input_limits.{name} must be a positive number, got {value!r}")

    def wheel_speed(self, geometry: RobotGeometry) -> float:
        """The wheel-speed limit [rad/s] for this geometry."""
        if self.wheel_speed_rad_s is not None:
            return float(self.wheel_speed_rad_s)
        return self.max_speed_m_s / min(geometry.wheel_radius_right_m, geometry.wheel_radius_left_m)

    def yaw_rate(self, geometry: RobotGeometry) -> float:
        """The gyro yaw-rate limit [rad/s] for this geometry."""
        if self.yaw_rate_rad_s is not None:
            return float(self.yaw_rate_rad_s)
        return 2.0 * self.max_speed_m_s / geometry.track_width_m + abs(geometry.gyro_bias_rad_s)

    def component_limits(self, model: MeasurementModel, geometry: RobotGeometry) -> tuple[np.ndarray, tuple[str, ...]]:
        """(limits (dim,), the InputLimits field behind each) for a source's model; inf where none applies
        (a measurement kind this module does not know)."""
        if isinstance(model, EncoderModel):
            w = self.wheel_speed(geometry)
            field = "wheel_speed_rad_s" if self.wheel_speed_rad_s is not None else "max_speed_m_s"
            return np.array([w, w]), (field, field)
        if isinstance(model, GyroModel):
            field = "yaw_rate_rad_s" if self.yaw_rate_rad_s is not None else "max_speed_m_s"
            return np.array([self.yaw_rate(geometry)]), (field,)
        if isinstance(model, GnssModel):
            return np.array([self.position_m, self.position_m]), ("position_m", "position_m")
        if isinstance(model, PoseModel):
            return np.array([self.position_m, self.position_m, self.angle_rad]), ("position_m", "position_m",
                                                                                  "angle_rad")
        return np.full(model.dim, math.inf), ("",) * model.dim


DEFAULT_INPUT_LIMITS = InputLimits()


def absurd_value_message(estimator: str, source: str, t: float, component: int, value: float, limit: float,
                         field: str) -> str:
    return (f"{estimator}: source {source!r} at t={t:.6f} s: value[{component}] = {value:.6g} is beyond the "
            f"plausible bound {limit:.6g} (InputLimits.{field}; pass input_limits=InputLimits(...) to change it)")


def bad_covariance_message(estimator: str, source: str, t: float, problem: str) -> str:
    return (f"{estimator}: source {source!r} at t={t:.6f} s: its covariance is not {problem} "
            "(a measurement covariance must be symmetric positive semi-definite)")


def covariance_problem(C: np.ndarray) -> str | None:
    """None for a symmetric positive semi-definite C (finite), else what it is not."""
    scale = float(np.max(np.abs(np.diag(C)))) if C.size else 0.0
    if np.any(np.abs(C - C.T) > COVARIANCE_SYMMETRY_RTOL * scale):
        return "symmetric"
    if C.size and float(np.min(np.linalg.eigvalsh(0.5 * (C + C.T)))) < -COVARIANCE_PSD_RTOL * max(scale, 0.0):
        return "positive semi-definite"
    return None
