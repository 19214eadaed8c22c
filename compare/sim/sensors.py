"""The simulated robot's sensors: one function per sensor, each sampling the truth into ``TopicRows``.

Every sensor samples the true motion (``TruthSamples``, on the 1 kHz
integration grid) at its own rate and phase, adds its own noise from its own
random generator, and gets header stamps (jitter) and bag record times
(latency) from the shared ``SensorClock``. The clock's generator is drawn by
the sensors in a fixed order (encoders, gyro, GNSS, map pose), so the
functions must be called in that order for a seed to reproduce its log.

* ``simulate_encoders`` (sensor_msgs/JointState): wheel angular speeds [rad/s]
  from quantised encoder counts (count difference / dt) plus white noise, and
  the quantised wheel angles;
* ``simulate_gyro`` (sensor_msgs/Imu): yaw rate = true rate + the walking
  bias + white noise;
* ``simulate_gnss`` (sensor_msgs/NavSatFix): the antenna (lever arm through
  ``fusion.measurements.GnssModel.h``) in ENU, as lat/lon/alt at the datum;
  RTK noise, and over the degraded span larger noise, a time-correlated
  multipath bias, FIX/SBAS status and a few NO_FIX;
* ``simulate_map_pose`` (geometry_msgs/PoseStamped): the pose in the map frame
  with white noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from compare.io.converters import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_FIX,
    STATUS_GBAS_FIX,
    STATUS_NO_FIX,
    STATUS_SBAS_FIX,
    Datum,
    TopicRows,
    quaternion_from_yaw,
)
from compare.sim.config import ClockConfig, EncodersSimConfig, GnssSimConfig, GyroSimConfig, MapPoseSimConfig
from compare.sim.noise import gauss_markov
from fusion.angles import wrap_angle
from fusion.config import Transform2D
from fusion.errors import LogError
from fusion.measurements import GnssModel
from fusion.state import S

TOPIC_JOINTS, TOPIC_IMU, TOPIC_GNSS, TOPIC_MAP_POSE = "/joint_states", "/imu/data", "/gnss/fix", "/map_pose"
RIGHT_JOINT, LEFT_JOINT = "right_wheel_joint", "left_wheel_joint"
# written left first on purpose: readers must pick joints by name
JOINT_NAMES = (LEFT_JOINT, RIGHT_JOINT)

# per-sensor sampling phase [s] after the truth grid's start (so sources do not share stamps)
PHASE_S = {"encoders": 0.002, "gyro": 0.004, "gnss": 0.007, "map_pose": 0.013}


@dataclass(frozen=True)
class TruthSamples:
    """The true motion on the integration grid (N steps, N + 1 points).

    state: (N + 1, n) true state [X, Y, psi (unwrapped), wR, wL, RR, RL, b] in
    the map frame; wR, wL: (N + 1,) the true wheel speeds [rad/s]; yaw_rate:
    (N + 1,) [rad/s] and bias: (N + 1,) [rad/s], each held from its point on; grid_ns: (N + 1,) int64 stamps [ns]; rate_hz: the grid's rate.
    """

    state: np.ndarray
    wR: np.ndarray
    wL: np.ndarray
    yaw_rate: np.ndarray
    bias: np.ndarray
    grid_ns: np.ndarray
    rate_hz: float

    @property
    def n_steps(self) -> int:
        return int(self.grid_ns.size - 1)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


class SensorClock:
    """Where on the truth grid a sensor samples, and its header and record stamps.

    One generator serves every sensor's stamps, drawn in the order the
    sensors call ``stamps``.
    """

    def __init__(self, truth: TruthSamples, config: ClockConfig, rng: np.random.Generator) -> None:
        self.truth = truth
        self.config = config
        self.rng = rng

    def sample_indices(self, source: str, rate_hz: float, first: int = 1) -> np.ndarray:
        """Grid indices of a sensor's samples (its period and phase, from the first-th period on)."""
        rate, n_steps = self.truth.rate_hz, self.truth.n_steps
        period = int(round(rate / rate_hz))
        phase = int(round(PHASE_S[source] * rate))
        return phase + period * np.arange(first, (n_steps - phase) // period + 1, dtype=np.int64)

    def stamps(self, idx: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """(header stamps, record times) [ns] of the samples at grid indices idx."""
        clock = self.config
        limit = min(2.5 * clock.jitter_sigma_s, 0.4 / rate_hz)
        jitter = np.clip(self.rng.normal(0.0, clock.jitter_sigma_s, idx.size), -limit, limit)
        header = self.truth.grid_ns[idx] + np.round(jitter * 1e9).astype(np.int64)
        latency = clock.latency_s + np.abs(self.rng.normal(0.0, clock.latency_jitter_s, idx.size))
        receive = header + np.round(latency * 1e9).astype(np.int64)
        if np.any(np.diff(header) <= 0):  # pragma: no cover - the clipping above prevents it
            raise LogError("simulator produced non-increasing stamps")
        return header, receive


def simulate_encoders(truth: TruthSamples, config: EncodersSimConfig, clock: SensorClock,
                      rng: np.random.Generator) -> TopicRows:
    """Wheel encoders: quantised wheel angles, speed = count difference / sample period, plus white noise."""
    dt = truth.dt
    idx_all = clock.sample_indices("encoders", config.rate_hz, first=0)
    cpr = int(config.counts_per_rev)
    rad_per_count = 2.0 * math.pi / cpr
    theta0 = rng.uniform(0.0, 2.0 * math.pi, 2)
    theta = np.column_stack([theta0[0] + np.concatenate([[0.0], np.cumsum(truth.wR[:-1] * dt)]),
                             theta0[1] + np.concatenate([[0.0], np.cumsum(truth.wL[:-1] * dt)])])
    counts = np.floor(theta[idx_all] / rad_per_count)
    period_s = 1.0 / config.rate_hz
    speed = np.diff(counts, axis=0) * rad_per_count / period_s
    speed = speed + rng.normal(0.0, config.sigma_rad_s, speed.shape)
    angle = counts[1:] * rad_per_count
    idx = idx_all[1:]
    header, receive = clock.stamps(idx, config.rate_hz)
    # JOINT_NAMES is (left, right): columns in that order
    return TopicRows(
        TOPIC_JOINTS, "sensor_msgs/msg/JointState", header, receive,
        {"name": [JOINT_NAMES] * idx.size, "position": angle[:, ::-1].copy(), "velocity": speed[:, ::-1].copy()},
        frame_id="base_link")


def simulate_gyro(truth: TruthSamples, config: GyroSimConfig, clock: SensorClock,
                  rng: np.random.Generator, scale_factor_error: float = 0.0) -> TopicRows:
    """IMU angular velocity: z = (1 + scale_factor_error) true yaw rate + gyro bias + white noise (x, y: noise only)."""
    idx = clock.sample_indices("gyro", config.rate_hz)
    noise = rng.normal(0.0, config.sigma_rad_s, (idx.size, 3))
    omega = noise.copy()
    rate = truth.yaw_rate[idx] if scale_factor_error == 0.0 else (1.0 + scale_factor_error) * truth.yaw_rate[idx]
    omega[:, 2] += rate + truth.bias[idx]
    cov = np.zeros((idx.size, 9))
    cov[:, [0, 4, 8]] = config.sigma_rad_s**2  # the diagonal of the row-major 3x3 covariance
    header, receive = clock.stamps(idx, config.rate_hz)
    return TopicRows(TOPIC_IMU, "sensor_msgs/msg/Imu", header, receive,
                     {"angular_velocity": omega, "angular_velocity_covariance": cov}, frame_id="imu_link")


@dataclass(frozen=True)
class CorrelatedGnssError:
    """An SBAS-like horizontal error (``RealismConfig``): Gauss-Markov per axis, std sigma_m [m],
    correlation time tau_s [s], drawn from rng at the fix rate; latency_steps: the fix describes the
    antenna this many integration steps before its stamp."""

    sigma_m: float
    tau_s: float
    rng: np.random.Generator
    latency_steps: int = 0


def simulate_gnss(truth: TruthSamples, config: GnssSimConfig, gnss_model: GnssModel, T_map_enu: Transform2D,
                  datum: Datum, degraded_s: float, clock: SensorClock, rng: np.random.Generator,
                  correlated: CorrelatedGnssError | None = None) -> TopicRows:
    """NavSatFix of the antenna: ENU through T_map_enu^-1, then geodetic at the datum.

    degraded_s: length [s] of the covered area at the end of the run (0: none),
    entered over ``config.degraded_ramp_s``; correlated: the realistic world's
    correlated error and solution latency (None: neither).
    """
    dt = truth.dt
    idx = clock.sample_indices("gnss", config.rate_hz)
    where = idx if correlated is None or not correlated.latency_steps else np.maximum(idx - correlated.latency_steps, 0)
    antenna_map = np.array([gnss_model.h(truth.state[i]) for i in where])
    p_enu = T_map_enu.inverse().apply(antenna_map)
    t_rel = idx * dt
    t_deg = truth.n_steps * dt - degraded_s
    if degraded_s > 0:
        s = np.clip((t_rel - t_deg) / config.degraded_ramp_s, 0.0, 1.0) if config.degraded_ramp_s > 0 \
            else (t_rel >= t_deg).astype(float)
        s = s * s * (3.0 - 2.0 * s)
    else:
        s = np.zeros(idx.size)
    phi = math.exp(-1.0 / (config.rate_hz * config.degraded_bias_tau_s))
    gm = np.empty((idx.size, 2))
    gm[0] = rng.normal(0.0, 1.0, 2)
    kicks = rng.normal(0.0, math.sqrt(1.0 - phi * phi), (idx.size, 2))
    for k in range(1, idx.size):
        gm[k] = phi * gm[k - 1] + kicks[k]
    white_sigma = config.sigma_m + s * (config.degraded_sigma_m - config.sigma_m)
    bias_sigma = s * config.degraded_bias_sigma_m
    sigma_h = np.sqrt(white_sigma**2 + bias_sigma**2)
    sigma_up = config.sigma_up_m * sigma_h / config.sigma_m
    e = p_enu[:, 0] + white_sigma * rng.standard_normal(idx.size) + bias_sigma * gm[:, 0]
    n = p_enu[:, 1] + white_sigma * rng.standard_normal(idx.size) + bias_sigma * gm[:, 1]
    u = config.antenna_height_m + sigma_up * rng.standard_normal(idx.size)
    if correlated is not None and correlated.sigma_m > 0:
        # its own generator: switching it on leaves every other draw of the log as it was
        drift = gauss_markov(idx.size, correlated.sigma_m, correlated.tau_s, 1.0 / config.rate_hz, correlated.rng, 2)
        e, n = e + drift[:, 0], n + drift[:, 1]
        sigma_h = np.sqrt(sigma_h**2 + correlated.sigma_m**2)  # what the receiver reports: size, not correlation
    status = np.where(sigma_h < 0.1, STATUS_GBAS_FIX, np.where(sigma_h < 0.5, STATUS_SBAS_FIX, STATUS_FIX))
    lat, lon, alt = (np.asarray(a, dtype=float) for a in
                     pymap3d.enu2geodetic(e, n, u, datum.lat_deg, datum.lon_deg, datum.alt_m))
    pcov = np.zeros((idx.size, 9))  # row-major 3x3: east, north, up variances on the diagonal
    pcov[:, 0] = pcov[:, 4] = sigma_h**2
    pcov[:, 8] = sigma_up**2
    ctype = np.full(idx.size, COVARIANCE_TYPE_DIAGONAL_KNOWN, dtype=np.int64)
    full = np.flatnonzero(s >= 1.0)
    n_nofix = min(int(config.no_fix_count), full.size) if degraded_s > 0 else 0
    if n_nofix:
        lost = np.sort(rng.choice(full, n_nofix, replace=False))
        status[lost] = STATUS_NO_FIX
        lat[lost] = lon[lost] = alt[lost] = np.nan
        pcov[lost] = 0.0
        ctype[lost] = COVARIANCE_TYPE_UNKNOWN
    header, receive = clock.stamps(idx, config.rate_hz)
    return TopicRows(
        TOPIC_GNSS, "sensor_msgs/msg/NavSatFix", header, receive,
        {"status": status.astype(np.int64), "latitude": lat, "longitude": lon, "altitude": alt,
         "position_covariance": pcov, "position_covariance_type": ctype}, frame_id="gnss_link")


def simulate_map_pose(truth: TruthSamples, config: MapPoseSimConfig, clock: SensorClock,
                      rng: np.random.Generator) -> TopicRows:
    """A map-based localizer's pose in the map frame: the true pose plus white noise."""
    idx = clock.sample_indices("map_pose", config.rate_hz)
    state = truth.state
    xy = state[idx][:, [S.X, S.Y]] + rng.normal(0.0, config.sigma_xy_m, (idx.size, 2))
    yaw = wrap_angle(state[idx, S.PSI] + rng.normal(0.0, config.sigma_yaw_rad, idx.size))
    header, receive = clock.stamps(idx, config.rate_hz)
    return TopicRows(
        TOPIC_MAP_POSE, "geometry_msgs/msg/PoseStamped", header, receive,
        {"position": np.column_stack([xy, np.zeros(idx.size)]), "orientation": quaternion_from_yaw(yaw)},
        frame_id="map")
