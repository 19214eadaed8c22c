"""Initial pose from the first absolute measurements, shared by every estimator.

Estimators start from the configured prior (pose at the origin, wheel speeds
zero, calibration states nominal -- the effective track, when it is a state,
at the geometry's track width -- covariance ``initial_sigma**2``). The pose
is then set once from the absolute sources:

whichever of these comes first:

- a pose source (map-based localizer): its first measurement;
- GNSS: the first fix, then the first later fix at least ``min_baseline_m``
  away gives the heading (atan2 of the displacement, reversed when the wheels
  say the robot drove backwards), and the robot's reference point is the
  antenna position minus the rotated lever arm (a configured pose source that
  never delivers, e.g. a lost localizer, does not block this). With
  ``estimator.initial_heading: prior`` the fixes give the position only: the
  first fix sets it at once and the heading stays the prior's (0 rad, sigma
  ``initial_sigma.psi``; sigma pi means no heading prior), for starts where
  the heading must be found by the filter itself (scenario ``unknown_heading``);
- no absolute source at all (pure odometry): the origin of an odometry frame,
  with a tiny covariance, at once.

Until then estimators do not fuse absolute measurements, and their estimate
is the prior's; each reports the tick it initialized at
(``Estimator.initialized_at_s``), where the harness starts scoring it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .config import RobotConfig
from .measurements import GnssModel, PoseModel
from .state import POSE
from .types import Measurement

_ODOMETRY_FRAME_SIGMA = 1e-3  # [m], [rad]: the odometry frame's origin is known by definition
# A calibration group that is not estimated (radii [m], bias [rad/s]) holds fixed
# parameters; a tiny sigma (not zero) keeps P positive definite without weighting anything.
FROZEN_CALIBRATION_SIGMA = 1e-6


@dataclass(frozen=True)
class InitialPose:
    """Pose [X, Y, psi] (3,) and its covariance (3, 3), valid from time t [s]."""

    t: float
    pose: np.ndarray
    covariance: np.ndarray

    def apply_to(self, x: np.ndarray, P: np.ndarray) -> None:
        """Set the pose of an estimator's own x (n,) and P (n, n) in place; pose cross-covariances are zeroed."""
        x[POSE] = self.pose
        P[POSE, :] = 0.0
        P[:, POSE] = 0.0
        P[np.ix_(POSE, POSE)] = self.covariance


def prior_state(config: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """The configured prior in the config's layout: x0 (n,) and P0 (n, n).

    Calibration states start at nominal (T at ``geometry.track_width_m``);
    the states of a group that is not calibrated get FROZEN_CALIBRATION_SIGMA
    (they are parameters, not estimated).
    """
    layout = config.layout
    x0 = np.zeros(layout.dim)
    x0[layout.calibration] = config.geometry.nominal_state_values(layout)
    sigma = np.asarray(config.estimator.initial_sigma, dtype=float).copy()
    if layout.track:
        sigma = np.append(sigma, config.estimator.track_sigma_m(config.geometry.track_width_m))
    sigma[config.frozen_states] = FROZEN_CALIBRATION_SIGMA
    return x0, np.diag(sigma**2)


class PoseInitializer:
    """Watches the measurement stream and yields an ``InitialPose`` once it can."""

    def __init__(self, config: RobotConfig, min_baseline_m: float = 1.0) -> None:
        self._config = config
        self._min_baseline_m = float(min_baseline_m)
        self._absolute = {n: s.model for n, s in config.sources.items() if s.model.absolute}
        self._pose_sources = {n for n, m in self._absolute.items() if isinstance(m, PoseModel)}
        self.reset()

    def reset(self) -> None:
        self._first_fix: dict[str, np.ndarray] = {}
        self._signed_speed = 0.0
        self._result: InitialPose | None = None

    @property
    def needs_absolute(self) -> bool:
        """False for pure odometry (initialised at once at the origin)."""
        return bool(self._absolute)

    @property
    def result(self) -> InitialPose | None:
        return self._result

    def offer(self, t: float, measurements: Sequence[Measurement]) -> InitialPose | None:
        """Feed one tick's measurements; returns the initial pose on the tick it becomes known."""
        if self._result is not None:
            return None
        if not self._absolute:
            sigma2 = _ODOMETRY_FRAME_SIGMA**2
            self._result = InitialPose(t, np.zeros(3), np.eye(3) * sigma2)
            return self._result
        for m in measurements:
            model = self._config.sources[m.source].model if m.source in self._config.sources else None
            if model is None or not _finite(m):
                continue
            if model.kind == "encoders":
                # sign of the forward speed, for GNSS heading when reversing
                self._signed_speed = float(m.value[0] + m.value[1])
            elif m.source in self._pose_sources:
                R = model.R if m.covariance is None else np.asarray(m.covariance, dtype=float)
                self._result = InitialPose(t, np.array(m.value, dtype=float), R.copy())
                return self._result
            elif isinstance(model, GnssModel):
                result = self._offer_fix(t, m, model)
                if result is not None:
                    self._result = result
                    return result
        return None

    def _offer_fix(self, t: float, m: Measurement, model: GnssModel) -> InitialPose | None:
        if self._config.estimator.initial_heading == "prior":
            return self._position_from_fix(t, m, model)
        p = np.asarray(m.value, dtype=float)
        first = self._first_fix.setdefault(m.source, p)
        baseline = p - first
        length = float(np.hypot(*baseline))
        if length < self._min_baseline_m:
            return None
        heading = math.atan2(baseline[1], baseline[0])
        if self._signed_speed < 0:
            heading += math.pi
        heading = (heading + math.pi) % (2 * math.pi) - math.pi
        R = model.R if m.covariance is None else np.asarray(m.covariance, dtype=float)
        sigma_p2 = float(np.max(np.linalg.eigvalsh(R)))
        # heading from two noisy fixes, plus an allowance for curvature over the baseline
        sigma_yaw = math.hypot(math.sqrt(2 * sigma_p2) / length, 0.1)
        xy = p - model.antenna_offset(heading)
        P = np.zeros((3, 3))
        P[:2, :2] = R + np.eye(2) * (model.lever_arm_d_m * sigma_yaw) ** 2
        P[2, 2] = sigma_yaw**2
        return InitialPose(t, np.array([xy[0], xy[1], heading]), P)

    def _position_from_fix(self, t: float, m: Measurement, model: GnssModel) -> InitialPose:
        """Position from one fix, heading from the prior (its mean and sigma)."""
        x0, P0 = prior_state(self._config)
        heading = float(x0[POSE][2])
        R = model.R if m.covariance is None else np.asarray(m.covariance, dtype=float)
        xy = np.asarray(m.value, dtype=float) - model.antenna_offset(heading)
        P = np.zeros((3, 3))
        # the antenna can sit anywhere on its lever-arm circle around the reference point
        P[:2, :2] = R + np.eye(2) * model.lever_arm_d_m**2
        P[2, 2] = P0[POSE, POSE][2]
        return InitialPose(t, np.array([xy[0], xy[1], heading]), P)


def _finite(m: Measurement) -> bool:
    """A measurement an initial pose may be taken from (finite value and covariance)."""
    if not np.all(np.isfinite(m.value)):
        return False
    return m.covariance is None or bool(np.all(np.isfinite(m.covariance)))
