"""A vehicle-agnostic EKF in the style of robot_localization's ``ekf_node`` (a reference).

State s = [x, y, yaw, vx, vy, yaw_rate] (m, m, rad, m/s, m/s, rad/s): planar
omnidirectional constant-velocity kinematics, no nonholonomic constraint and
no calibration states -- the "off-the-shelf" filter the paper argues against
(Section I):

    x+ = x + (vx cos(yaw) - vy sin(yaw)) dt,  y+ = y + (vx sin(yaw) + vy cos(yaw)) dt,
    yaw+ = yaw + yaw_rate dt,  velocities constant (random walks).

Process noise is robot_localization's default ``process_noise_covariance``
diagonal for these axes, scaled by dt as r_l does: [0.05, 0.05, 0.06, 0.025,
0.025, 0.02] * dt.

Measurements, fused on the axes r_l would be configured to fuse:

- wheel encoders -> body twist (vx, yaw_rate) through the NOMINAL geometry
  (``DiffDriveModel.body_velocity`` with nominal radii), covariance
  propagated from the encoder noise; vy is not fused (r_l's usual
  differential-drive configuration fuses only vx and vyaw of wheel odometry);
- gyro -> yaw_rate, raw (no bias state);
- GNSS -> position (x, y). robot_localization's ``navsat_transform_node``
  moves the fix from the antenna to the robot's origin with the
  base_link->gps transform and the current heading before fusing it as a
  position; we do the same with the configured lever arm (d, alpha) and the
  filter's yaw, then fuse (x, y) with the GNSS R (the heading coupling is not
  linearized, as in r_l);
- map pose -> (x, y, yaw).

Yaw residuals are wrapped; the covariance update is in Joseph form. A source
with a gate (``robust: {kernel: gate}`` or ``gate_probability``) gets
robot_localization's Mahalanobis test: a sample whose NIS on the fused axes,
nu' (H P H' + R)^-1 nu, exceeds the chi-square quantile of that probability
(degrees of freedom: the fused axes) is rejected and counted
(``dropped["gated:SOURCE"]``); huber and cauchy losses are refused
(``CAPABILITIES``). Input guards (``fusion.plausibility``, as every
estimator here): a sample with a non-finite value or covariance is skipped
and counted (``dropped["non-finite"]``), an absurd finite value is an
``EstimatorError`` naming the source and the stamp, and so is a non-finite
estimate, with the time. Late samples (stamp before the previous tick) are
fused as they arrive (``estimator.late_measurements`` unset or ``apply``) or
dropped and counted (``drop``, ``dropped["late:SOURCE"]``); ``replay`` is
refused. The pose
starts at the ``PoseInitializer``'s pose (as every estimator here does);
until then the prior estimate is returned and only velocities are fused.

``step`` returns the common 8-state ``Estimate``: pose into x[0:3], wheel
speeds from (vx, yaw_rate) through the nominal geometry
(``DiffDriveModel.wheel_speeds_from_body``), radii and bias at nominal. Its
covariance is block diagonal: the pose block of the filter's P, the wheel
speeds' block propagated from the (vx, yaw_rate) block through that linear
map, and the prior variances (``initial_sigma**2``) for the calibration
entries it does not estimate; symmetric positive definite by construction.
It estimates no calibration, whatever ``estimator.calibrate`` says, so it
always returns the 8-state layout (a calibrated track is not a state here):
that is what this reference is for, so its capability check does not read
``estimator.calibrate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.stats import chi2

from fusion.angles import wrap_angle
from fusion.capabilities import Capabilities
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.initialization import PoseInitializer, prior_state
from fusion.measurements import GnssModel
from fusion.model_kernels import symmetrized
from fusion.plausibility import InputGuard, check_estimate
from fusion.state import CALIBRATION, POSE, STATE_DIM, S
from fusion.types import Estimate, Measurement, tick_interval

GX, GY, GYAW, GVX, GVY, GR = range(6)
GENERIC_DIM = 6
# robot_localization's default process_noise_covariance for x, y, yaw, vx, vy, vyaw (per second)
RL_PROCESS_NOISE = np.array([0.05, 0.05, 0.06, 0.025, 0.025, 0.02])
# the axes each built-in source kind is fused on (the gate's degrees of freedom)
FUSED_AXES = {"encoders": 2, "gyro": 1, "gnss": 2, "pose": 3}
CAPABILITIES = Capabilities(robust_kernels=frozenset({"gate"}), late_policies=frozenset({"apply", "drop"}),
                            fused_kinds=frozenset(FUSED_AXES), options=frozenset({"process_noise"}))


def cv_transition(s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity planar transition: (s+ (6,), its Jacobian (6, 6)) after dt seconds."""
    c, sn = math.cos(s[GYAW]), math.sin(s[GYAW])
    vx, vy = s[GVX], s[GVY]
    s_next = np.array(s, dtype=float, copy=True)
    s_next[GX] += (vx * c - vy * sn) * dt
    s_next[GY] += (vx * sn + vy * c) * dt
    s_next[GYAW] += s[GR] * dt
    A = np.eye(GENERIC_DIM)
    A[GX, GYAW] = (-vx * sn - vy * c) * dt
    A[GY, GYAW] = (vx * c - vy * sn) * dt
    A[GX, GVX], A[GX, GVY] = c * dt, -sn * dt
    A[GY, GVX], A[GY, GVY] = sn * dt, c * dt
    A[GYAW, GR] = dt
    return s_next, A


class GenericEkf:
    """Constant-velocity planar EKF without vehicle model; ``Estimator`` interface."""

    name = "generic-ekf"
    capabilities = CAPABILITIES

    def __init__(self, config: RobotConfig, process_noise: Sequence[float] | None = None, **options) -> None:
        self.capabilities.check_options(self.name, options)
        self.capabilities.check(self.name, config.with_calibration(False))  # never calibrates (see above)
        self._drop_late = config.estimator.late_measurements == "drop"
        config = config.without_track_state()  # it has no calibration states: the paper's 8-state output
        self.config = config
        self.model = config.model
        g = config.geometry
        self._nominal = g.nominal_calibration()
        self._q = np.array(RL_PROCESS_NOISE if process_noise is None else process_noise, dtype=float)
        if self._q.shape != (GENERIC_DIM,) or np.any(self._q <= 0):
            raise ConfigError("generic-ekf: process_noise must give 6 positive densities")
        self._models = {name: src.model for name, src in config.sources.items()}
        self._guard = InputGuard(self.name, self._models)
        self._gate = {name: float(chi2.ppf(src.loss.probability, FUSED_AXES[src.kind]))
                      for name, src in config.sources.items() if src.loss.kernel == "gate"}
        # d(vx, yaw_rate)/d(wR, wL) with nominal radii, and its inverse for the output mapping
        T = g.track_width_m
        self._B = np.array([[g.wheel_radius_right_m / 2, g.wheel_radius_left_m / 2],
                            [g.wheel_radius_right_m / T, -g.wheel_radius_left_m / T]])
        self._B_inv = np.linalg.inv(self._B)
        self._initializer = PoseInitializer(config)
        self.reset()

    def reset(self) -> None:
        x8, P8 = prior_state(self.config)
        self._P_calibration = P8[np.ix_(CALIBRATION, CALIBRATION)].copy()
        self.s = np.zeros(GENERIC_DIM)
        sig = np.asarray(self.config.estimator.initial_sigma, dtype=float)
        self.P = np.diag([sig[S.X] ** 2, sig[S.Y] ** 2, sig[S.PSI] ** 2, 1.0, 1.0, 1.0])
        self.t: float | None = None
        self.initialized = False
        self.initialized_at_s: float | None = None
        self._initializer.reset()
        self.dropped: dict[str, int] = {}

    # -- Estimator protocol ----------------------------------------------------------------------------

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        t = float(t)
        t_previous = self.t
        dt = tick_interval(self.name, t_previous, t)
        if dt > 0:
            self._predict(dt)
        self.t = t
        usable = []
        for m in measurements:
            if not self._guard.check(m):  # a non-finite value or covariance would poison s and P
                self._drop("non-finite")
            elif self._drop_late and t_previous is not None and m.t <= t_previous:
                self._drop(f"late:{m.source}")
            else:
                usable.append(m)
        if not self.initialized:
            found = self._initializer.offer(t, usable)
            if found is not None:
                self.s[[GX, GY, GYAW]] = found.pose
                self.P[:3, :] = 0.0
                self.P[:, :3] = 0.0
                self.P[:3, :3] = found.covariance
                self.initialized = True
                self.initialized_at_s = t
            usable = [m for m in usable if not self._models[m.source].absolute]
        for m in usable:
            self._fuse(m)
        return self._estimate(t)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    # -- internals ---------------------------------------------------------------------------------

    def _predict(self, dt: float) -> None:
        self.s, A = cv_transition(self.s, dt)
        P = A @ self.P @ A.T + np.diag(self._q * dt)
        self.P = symmetrized(P)

    def _fuse(self, m: Measurement) -> None:
        model = self._models[m.source]
        z = np.asarray(m.value, dtype=float)
        R_meas = model.R if m.covariance is None else np.asarray(m.covariance, dtype=float)
        update: tuple[np.ndarray, list[int], np.ndarray, tuple[int, ...]]  # z, axes, R, angle components of z
        if model.kind == "encoders":
            x8 = np.zeros(STATE_DIM)
            x8[[S.WR, S.WL]] = z
            x8[CALIBRATION] = self._nominal
            v, r = self.model.body_velocity(x8)  # nominal geometry
            update = (np.array([v, r]), [GVX, GR], self._B @ R_meas @ self._B.T, ())
        elif model.kind == "gyro":
            update = (z[:1], [GR], R_meas[:1, :1], ())
        elif isinstance(model, GnssModel):  # (kind "gnss") the one model with an antenna offset
            p = z - model.antenna_offset(self.s[GYAW])  # navsat_transform's offset removal
            update = (p, [GX, GY], R_meas, ())
        elif model.kind == "pose":
            update = (z, [GX, GY, GYAW], R_meas, (2,))
        else:  # other kinds: not configured for this filter (r_l fuses only configured axes)
            return
        z_fused, axes, R_fused, angle_rows = update
        if not self._update(z_fused, axes, R_fused, angle_rows, self._gate.get(m.source)):
            self._drop(f"gated:{m.source}")

    def _update(self, z: np.ndarray, axes: list[int], R: np.ndarray, angle_rows: tuple[int, ...],
                gate: float | None = None) -> bool:
        """Fuse z on ``axes``; False (nothing fused) when its NIS exceeds ``gate``."""
        H = np.zeros((len(axes), GENERIC_DIM))
        H[np.arange(len(axes)), axes] = 1.0
        nu = z - self.s[axes]
        for i in angle_rows:
            nu[i] = wrap_angle(nu[i])
        PHt = self.P @ H.T
        S_mat = H @ PHt + R
        if gate is not None and float(nu @ np.linalg.solve(S_mat, nu)) > gate:
            return False
        K = np.linalg.solve(S_mat, PHt.T).T
        self.s = self.s + K @ nu
        self.s[GYAW] = wrap_angle(self.s[GYAW])
        A = np.eye(GENERIC_DIM) - K @ H
        P = A @ self.P @ A.T + K @ R @ K.T
        self.P = symmetrized(P)
        return True

    def _estimate(self, t: float) -> Estimate:
        x = np.zeros(STATE_DIM)
        P = np.zeros((STATE_DIM, STATE_DIM))
        if not self.initialized:
            x, P = prior_state(self.config)
        else:
            x[POSE] = self.s[[GX, GY, GYAW]]
            x[S.PSI] = wrap_angle(x[S.PSI])
            P[np.ix_(POSE, POSE)] = self.P[:3, :3]
        wR, wL = self.model.wheel_speeds_from_body(self.s[GVX], self.s[GR])
        x[S.WR], x[S.WL] = float(wR), float(wL)
        x[CALIBRATION] = self._nominal
        idx = [GVX, GR]
        P[np.ix_([S.WR, S.WL], [S.WR, S.WL])] = self._B_inv @ self.P[np.ix_(idx, idx)] @ self._B_inv.T
        P[np.ix_(CALIBRATION, CALIBRATION)] = self._P_calibration
        P = symmetrized(P)
        check_estimate(self.name, t, x, P)
        return Estimate(t, x, P)
