"""A vehicle-agnostic EKF in the style of robot_localization's ``ekf_node`` (a reference).

State s = [x, y, yaw, vx, vy, yaw_rate] (m, m, rad, m/s, m/s, rad/s): planar
omnidirectional constant-velocity kinematics, no nonholonomic constraint and
no calibration states -- the "off-the-shelf" filter the paper argues against
(Section I). Process noise is robot_localization's default diagonal for these
axes, times dt, as r_l does.

Fused axes, as r_l would be configured: wheel encoders -> (vx, yaw_rate)
through the NOMINAL geometry; gyro -> yaw_rate, raw (no bias state); GNSS ->
(x, y), moved from the antenna to the robot's origin with the lever arm and
the filter's yaw first, as ``navsat_transform_node`` does; map pose -> (x, y,
yaw). Yaw residuals are wrapped, the update is in Joseph form, and a gated
source gets r_l's Mahalanobis test on the fused axes (``dropped["gated:SOURCE"]``);
huber and cauchy losses are refused. Inputs pass the reference front end
(``baselines.admission``); until the ``PoseInitializer`` gives a pose only
velocities are fused.

``step`` returns the common 8-state ``Estimate``: the pose, wheel speeds from
(vx, yaw_rate) through the nominal geometry, radii and bias at nominal, with a
block-diagonal covariance (the calibration entries at their prior variances).
It estimates no calibration, whatever ``estimator.calibrate`` says.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.stats import chi2

from baselines.admission import MeasurementAdmission
from fusion.angles import wrap_angle
from fusion.capabilities import Capabilities
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.initialization import PoseInitializer, prior_state
from fusion.measurements import GnssModel
from fusion.model_kernels import symmetrized
from fusion.plausibility import check_estimate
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
        config = config.without_track_state()  # it has no calibration states: the paper's 8-state output
        self.config = config
        self.model = config.model
        g = config.geometry
        self._nominal = g.nominal_calibration()
        self._q = np.array(RL_PROCESS_NOISE if process_noise is None else process_noise, dtype=float)
        if self._q.shape != (GENERIC_DIM,) or np.any(self._q <= 0):
            raise ConfigError("generic-ekf: process_noise must give 6 positive densities")
        self._models = {name: src.model for name, src in config.sources.items()}
        self._admission = MeasurementAdmission(self.name, self._models,
                                               drop_late=config.estimator.late_measurements == "drop")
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
        self._admission.reset()

    # -- Estimator protocol ----------------------------------------------------------------------------

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        t = float(t)
        t_previous = self.t
        dt = tick_interval(self.name, t_previous, t)
        if dt > 0:
            self._predict(dt)
        self.t = t
        usable = self._admission.admit(measurements, t_previous)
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

    @property
    def dropped(self) -> dict[str, int]:
        """{reason: count} of the measurements not used since the last reset (``HasDropCounts``)."""
        return self._admission.dropped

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
            self._admission.count(f"gated:{m.source}")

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
