"""A simulated Yape-like differential-drive robot with known truth.

``simulate(seed, run)`` drives a fixed sidewalk/courtyard route (a sequence
of commanded body twists with acceleration limits), integrates the truth at
1 kHz with the TRUE wheel radii (exact arc integration; it agrees with
``fusion.model.DiffDriveModel.f`` to ~1e-7 m per step), and samples the
sensors a real Yape carries, message by message, as ``TopicRows``:

* ``/joint_states`` (sensor_msgs/JointState, 100 Hz): wheel angular speeds
  [rad/s] from quantised encoder counts (count difference / dt) plus white
  noise, and the quantised wheel angles;
* ``/imu/data`` (sensor_msgs/Imu, 100 Hz): yaw rate = true rate + slowly
  walking bias + white noise;
* ``/gnss/fix`` (sensor_msgs/NavSatFix, 10 Hz): the antenna (lever arm from
  the robot config, through ``fusion.measurements.GnssModel.h``) in ENU,
  turned into lat/lon/alt at the site's datum; RTK noise, and a covered area
  over the last seconds of the main run (larger noise, multipath bias,
  FIX/SBAS status, a few NO_FIX);
* ``/map_pose`` (geometry_msgs/PoseStamped, 20 Hz): the pose in the map
  frame, which is rotated and shifted from ENU (``frames.T_map_enu``).

Header stamps carry jitter; bag record times add a latency. The truth (map
frame, the estimators' working frame) is kept at 200 Hz together with the
true calibration [RR, RL, b]. ``simulated_log(seed, run)`` converts the rows
through the very same topic-map conversion a bag read goes through, so it
equals writing the bags (``compare.io.bags``) and reading them back.

Everything is deterministic for a given seed (numpy Generators spawned from
``SeedSequence([seed, run])``, one per noise process).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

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
    ns_to_s,
    quaternion_from_yaw,
)
from compare.io.topicmap import TopicMap, log_from_rows, resolve_topic_map
from compare.log import CalibrationTruth, Log, Trajectory
from fusion.angles import wrap_angle
from fusion.config import RobotConfig, Transform2D, as_mapping, build_flat_dataclass, check_keys
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel
from fusion.state import STATE_DIM, S

logger = logging.getLogger(__name__)

RUNS = ("main", "mapping", "long")
#: Default length [s] of the "long" run (the main route driven again and again, for soak tests).
LONG_RUN_DEFAULT_S = 3600.0
#: Default lap length [s] of the "long" run (the main route, then standing until the lap ends).
LONG_RUN_LAP_S = 600.0

TOPIC_JOINTS, TOPIC_IMU, TOPIC_GNSS, TOPIC_MAP_POSE = "/joint_states", "/imu/data", "/gnss/fix", "/map_pose"
RIGHT_JOINT, LEFT_JOINT = "right_wheel_joint", "left_wheel_joint"
# written left first on purpose: readers must pick joints by name
JOINT_NAMES = (LEFT_JOINT, RIGHT_JOINT)

# per-sensor sampling phase [s] after the truth grid's start (so sources do not share stamps)
_PHASE_S = {"encoders": 0.002, "gyro": 0.004, "gnss": 0.007, "map_pose": 0.013}

# --------------------------------------------------------------------------- config

POSITIVE = {"check": "positive"}
NONNEG = {"check": "nonneg"}
NONNEG_INT = {"check": "nonneg", "integer": True}
POSITIVE_INT = {"check": "positive", "integer": True}
RADIUS_ERROR = {"check": "radius_error"}


@dataclass(frozen=True)
class ClockConfig:
    """epoch_unix_s: header stamp of the main run's first truth sample [s];
    mapping_offset_s: the mapping run's start relative to it; jitter and latency [s]."""

    epoch_unix_s: float = field(metadata=NONNEG)
    mapping_offset_s: float = field()
    jitter_sigma_s: float = field(metadata=NONNEG)
    latency_s: float = field(metadata=NONNEG)
    latency_jitter_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class TruthConfig:
    integration_rate_hz: float = field(metadata=POSITIVE)
    output_rate_hz: float = field(metadata=POSITIVE)
    wheel_radius_right_error: float = field(metadata=RADIUS_ERROR)
    wheel_radius_left_error: float = field(metadata=RADIUS_ERROR)
    gyro_bias_rad_s: float = field()
    gyro_bias_walk_rad_s_sqrt_s: float = field(metadata=NONNEG)
    max_accel_m_s2: float = field(metadata=POSITIVE)
    max_yaw_accel_rad_s2: float = field(metadata=POSITIVE)


@dataclass(frozen=True)
class EncodersSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    counts_per_rev: float = field(metadata=POSITIVE_INT)
    sigma_rad_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class GyroSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_rad_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class GnssSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_m: float = field(metadata=POSITIVE)
    sigma_up_m: float = field(metadata=NONNEG)
    antenna_height_m: float = field()
    degraded_duration_s: float = field(metadata=NONNEG)
    degraded_ramp_s: float = field(metadata=NONNEG)
    degraded_sigma_m: float = field(metadata=NONNEG)
    degraded_bias_sigma_m: float = field(metadata=NONNEG)
    degraded_bias_tau_s: float = field(metadata=POSITIVE)
    no_fix_count: float = field(metadata=NONNEG_INT)


@dataclass(frozen=True)
class MapPoseSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_xy_m: float = field(metadata=NONNEG)
    sigma_yaw_rad: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class SimConfig:
    """The simulator's parameters (configs/sim/yape.yaml)."""

    clock: ClockConfig
    truth: TruthConfig
    encoders: EncodersSimConfig
    gyro: GyroSimConfig
    gnss: GnssSimConfig
    map_pose: MapPoseSimConfig
    T_map_enu: Transform2D
    datum: Datum
    path: str = ""

    _SECTIONS = {"clock": ClockConfig, "truth": TruthConfig, "encoders": EncodersSimConfig,
                 "gyro": GyroSimConfig, "gnss": GnssSimConfig, "map_pose": MapPoseSimConfig}

    @classmethod
    def from_mapping(cls, data: Any, where: str = "sim config") -> SimConfig:
        data = as_mapping(data, where)
        allowed = set(cls._SECTIONS) | {"frames"}
        check_keys(data, allowed, allowed, where)
        sections = {}
        for key, section_cls in cls._SECTIONS.items():
            obj = build_flat_dataclass(section_cls, data[key], f"{where}: {key}")
            _check_ranges(obj, f"{where}: {key}")
            sections[key] = obj
        frames = as_mapping(data["frames"], f"{where}: frames")
        check_keys(frames, {"T_map_enu", "datum"}, {"T_map_enu", "datum"}, f"{where}: frames")
        T = build_flat_dataclass(Transform2D, frames["T_map_enu"], f"{where}: frames.T_map_enu")
        datum = build_flat_dataclass(Datum, frames["datum"], f"{where}: frames.datum")
        if not -90.0 <= datum.lat_deg <= 90.0:
            raise ConfigError(f"{where}: frames.datum.lat_deg must lie in [-90, 90], got {datum.lat_deg!r}")
        cfg = cls(T_map_enu=T, datum=datum, path=where, **sections)
        cfg._check_rates(where)
        return cfg

    def _check_rates(self, where: str) -> None:
        base = self.truth.integration_rate_hz
        for key, rate in (("truth.output_rate_hz", self.truth.output_rate_hz),
                          ("encoders.rate_hz", self.encoders.rate_hz), ("gyro.rate_hz", self.gyro.rate_hz),
                          ("gnss.rate_hz", self.gnss.rate_hz), ("map_pose.rate_hz", self.map_pose.rate_hz)):
            ratio = base / rate
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ConfigError(f"{where}: {key} ({rate:g} Hz) must divide truth.integration_rate_hz ({base:g} Hz)")


def _check_ranges(obj: Any, where: str) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        key = f"{where}.{f.name}"
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {value!r}")
        check = f.metadata.get("check")
        if check == "positive" and not value > 0:
            raise ConfigError(f"{key} must be positive, got {value!r}")
        if check == "nonneg" and not value >= 0:
            raise ConfigError(f"{key} must not be negative, got {value!r}")
        if check == "radius_error" and not -0.5 < value < 0.5:
            raise ConfigError(f"{key} must be a relative error in (-0.5, 0.5), got {value!r}")
        if f.metadata.get("integer") and value != int(value):
            raise ConfigError(f"{key} must be a whole number, got {value!r}")


def load_sim_config(path: str | Path | None = None) -> SimConfig:
    """Load the simulator config (default: the built-in configs/sim/yape.yaml)."""
    from compare.io.config import builtin_config, load_yaml

    path = Path(path) if path is not None else builtin_config("sim", "yape.yaml")
    return SimConfig.from_mapping(load_yaml(path), where=str(path))


# --------------------------------------------------------------------------- route


@dataclass(frozen=True)
class Segment:
    """Hold a commanded body twist (v [m/s], yaw rate [rad/s]) for duration_s (rate limits smooth the changes)."""

    duration_s: float
    v_m_s: float
    yaw_rate_rad_s: float
    label: str = ""


def stop(duration_s: float) -> Segment:
    return Segment(duration_s, 0.0, 0.0, "stop")


def straight(length_m: float, v_m_s: float = 0.55) -> Segment:
    return Segment(length_m / v_m_s, v_m_s, 0.0, "straight")


def arc(radius_m: float, angle_deg: float, v_m_s: float = 0.5) -> Segment:
    """Left (positive angle) or right arc of the given radius."""
    angle = math.radians(abs(angle_deg))
    return Segment(radius_m * angle / v_m_s, v_m_s, math.copysign(v_m_s / radius_m, angle_deg), "arc")


def turn(angle_deg: float, rate_rad_s: float = 0.5) -> Segment:
    """In-place turn (positive: left)."""
    return Segment(math.radians(abs(angle_deg)) / rate_rad_s, 0.0, math.copysign(rate_rad_s, angle_deg), "turn")


@dataclass(frozen=True)
class Route:
    """Start pose [X, Y, psi] in the map frame and the commanded segments."""

    start: tuple[float, float, float]
    segments: tuple[Segment, ...]

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)


# A courtyard-and-sidewalk tour: a standing start and a long first straight (so a
# GNSS-only filter finds its heading), arcs, in-place turns and stops; the
# paper's GNSS outage t = [220, 350] s covers ~70 m of it.
MAIN_ROUTE = Route(
    start=(3.0, -2.0, 0.4),
    segments=(
        stop(2.0), straight(8.0, 0.55), arc(6.0, 90, 0.5), straight(15.0, 0.6), stop(3.0), turn(-90, 0.5),
        straight(10.0, 0.5), arc(10.0, -45, 0.6), straight(12.0, 0.65), stop(4.0), turn(180, 0.6),
        straight(12.0, 0.45), arc(5.0, 120, 0.45), straight(10.0, 0.6), stop(3.0), turn(-60, 0.5),
        straight(6.0, 0.55), arc(8.0, -70, 0.55),
        straight(20.0, 0.6), arc(12.0, 60, 0.6), straight(10.0, 0.65), turn(90, 0.5),
        straight(12.0, 0.55), arc(7.0, -90, 0.5), stop(3.0),
        straight(10.0, 0.5), arc(6.0, 90, 0.45), straight(12.0, 0.5), stop(8.0),
    ),
)

# The mapping run: another part of the same site, ~120 s, GNSS and map pose good throughout.
MAPPING_ROUTE = Route(
    start=(-20.0, 25.0, -1.2),
    segments=(
        stop(2.0), straight(10.0, 0.55), arc(8.0, 90, 0.5), straight(12.0, 0.6), stop(2.0), turn(90, 0.5),
        straight(8.0, 0.5), arc(6.0, -90, 0.5), straight(8.0, 0.55), stop(3.0),
    ),
)

ROUTES = {"main": MAIN_ROUTE, "mapping": MAPPING_ROUTE}


def long_route(duration_s: float = LONG_RUN_DEFAULT_S, lap_s: float = LONG_RUN_LAP_S) -> Route:
    """Laps of exactly lap_s seconds of command for at least duration_s: each lap drives the main route
    (cut to lap_s - 10 s when longer) and then stands until the lap's end.

    Equal laps make equal windows of a soak test comparable (same manoeuvres,
    same sensor mix). The "long" run crops the commanded twist to exactly
    duration_s; same sensors, GNSS good throughout (no covered area).
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise LogError(f"long run: duration must be a positive number of seconds, got {duration_s!r}")
    if not (math.isfinite(lap_s) and lap_s >= 20.0):
        raise LogError(f"long run: a lap must last at least 20 s, got {lap_s!r}")
    drive_s = min(MAIN_ROUTE.duration_s, lap_s - 10.0)
    lap: list[Segment] = []
    used = 0.0
    for seg in MAIN_ROUTE.segments:
        if used + seg.duration_s > drive_s:
            if drive_s - used > 0:
                lap.append(Segment(drive_s - used, seg.v_m_s, seg.yaw_rate_rad_s, seg.label))
            used = drive_s
            break
        lap.append(seg)
        used += seg.duration_s
    lap.append(stop(lap_s - used))
    laps = max(1, math.ceil(duration_s / lap_s))
    return Route(start=MAIN_ROUTE.start, segments=tuple(lap) * laps)


def commanded_twist(route: Route, rate_hz: float, max_accel: float, max_yaw_accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Rate-limited commanded (v, yaw rate) per integration step, each (N,), held over [t_i, t_i+1)."""
    dt = 1.0 / rate_hz
    v_parts, r_parts = [], []
    v0 = r0 = 0.0
    for seg in route.segments:
        n = int(round(seg.duration_s * rate_hz))
        if n <= 0:
            continue
        tk = dt * np.arange(n)
        v = v0 + np.sign(seg.v_m_s - v0) * np.minimum(max_accel * tk, abs(seg.v_m_s - v0))
        r = r0 + np.sign(seg.yaw_rate_rad_s - r0) * np.minimum(max_yaw_accel * tk, abs(seg.yaw_rate_rad_s - r0))
        v_parts.append(v)
        r_parts.append(r)
        v0 = float(v0 + np.sign(seg.v_m_s - v0) * min(max_accel * n * dt, abs(seg.v_m_s - v0)))
        r0 = float(r0 + np.sign(seg.yaw_rate_rad_s - r0) * min(max_yaw_accel * n * dt, abs(seg.yaw_rate_rad_s - r0)))
    return np.concatenate(v_parts), np.concatenate(r_parts)


def integrate_arcs(start: tuple[float, float, float], v: np.ndarray, r: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of piecewise-constant twists: (N+1, 3) poses [X, Y, psi (unwrapped)]."""
    psi = start[2] + np.concatenate([[0.0], np.cumsum(r * dt)])
    half = 0.5 * r * dt
    chord = v * dt * np.sinc(half / np.pi)  # 2 v/r sin(r dt / 2), exact also for r = 0
    heading = psi[:-1] + half
    x = start[0] + np.concatenate([[0.0], np.cumsum(chord * np.cos(heading))])
    y = start[1] + np.concatenate([[0.0], np.cumsum(chord * np.sin(heading))])
    return np.column_stack([x, y, psi])


# --------------------------------------------------------------------------- simulation


@dataclass(frozen=True)
class SimRun:
    """One simulated recording.

    truth_ns (M,) int64 stamps [ns]; truth (M, 8) true state [X, Y, psi, wR,
    wL, RR, RL, b] in the map frame at truth.output_rate_hz; topics: the
    messages as ``TopicRows`` by topic; T_map_enu, datum: the site's frames.
    """

    name: str
    seed: int
    run: str
    truth_ns: np.ndarray
    truth: np.ndarray
    topics: dict[str, TopicRows]
    T_map_enu: Transform2D
    datum: Datum
    true_radius_right_m: float
    true_radius_left_m: float
    gnss_degraded_from_ns: int | None
    config: SimConfig

    @property
    def t(self) -> np.ndarray:
        return ns_to_s(self.truth_ns)

    @property
    def reference(self) -> Trajectory:
        return Trajectory(self.t, self.truth[:, [S.X, S.Y]], wrap_angle(self.truth[:, S.PSI]))

    @property
    def calibration_truth(self) -> CalibrationTruth:
        return CalibrationTruth(self.t, self.truth[:, S.RR], self.truth[:, S.RL], self.truth[:, S.B])

    @property
    def duration_s(self) -> float:
        return float((self.truth_ns[-1] - self.truth_ns[0]) * 1e-9)

    @property
    def distance_m(self) -> float:
        return float(self.reference.path_length()[-1])

    def metadata(self) -> dict[str, Any]:
        return {
            "source": "sim",
            "seed": self.seed,
            "run": self.run,
            "true_T_work_enu": self.T_map_enu,
            "datum": (self.datum.lat_deg, self.datum.lon_deg, self.datum.alt_m),
            "true_wheel_radius_right_m": self.true_radius_right_m,
            "true_wheel_radius_left_m": self.true_radius_left_m,
            "true_gyro_bias_rad_s": float(self.truth[0, S.B]),
            "epoch_unix_s": float(ns_to_s(self.truth_ns[:1])[0]),
            "gnss_degraded_from_t": None if self.gnss_degraded_from_ns is None
            else float(ns_to_s([self.gnss_degraded_from_ns])[0]),
        }


def run_name(seed: int, run: str) -> str:
    return f"yape_{run}_seed{seed}"


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def simulate(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
             robot_config: RobotConfig | None = None, duration_s: float | None = None,
             lap_s: float | None = None) -> SimRun:
    """Simulate one run ("main" ~420 s, "mapping" ~120 s, or "long") for a seed.

    duration_s: only for run "long" (default ``LONG_RUN_DEFAULT_S``): the main
    route repeated in laps of lap_s (default ``LONG_RUN_LAP_S``; ``long_route``)
    and cut to this length [s]. Long runs are
    not cached (an hour is ~0.5 GB of messages).

    Nominal geometry (track width, nominal radii) and the GNSS lever arm come
    from robot_config (default: the built-in yape); everything else from
    sim_config (default: configs/sim/yape.yaml). Deterministic for a seed.
    """
    if (duration_s is not None or lap_s is not None) and run != "long":
        raise LogError(f"duration_s and lap_s are only for the 'long' simulated run, not {run!r}")
    if run == "long":
        return _simulate(int(seed), run, sim_config or load_sim_config(), robot_config or _default_robot(),
                         LONG_RUN_DEFAULT_S if duration_s is None else float(duration_s),
                         LONG_RUN_LAP_S if lap_s is None else float(lap_s))
    if sim_config is None and robot_config is None:
        return _simulate_default(int(seed), run)
    return _simulate(int(seed), run, sim_config or load_sim_config(), robot_config or _default_robot())


def _default_robot() -> RobotConfig:
    from compare.io.config import load_robot_config

    return load_robot_config()


@functools.lru_cache(maxsize=8)
def _simulate_default(seed: int, run: str) -> SimRun:
    return _simulate(seed, run, load_sim_config(), _default_robot())


def _simulate(seed: int, run: str, cfg: SimConfig, robot: RobotConfig, duration_s: float | None = None,
              lap_s: float | None = None) -> SimRun:
    if run not in ROUTES and run != "long":
        raise LogError(f"unknown simulated run {run!r}; runs: {', '.join(RUNS)}")
    if seed < 0:
        raise LogError(f"simulation seed must be >= 0, got {seed}")
    if "gnss" not in robot.sources or not isinstance(robot.sources["gnss"].model, GnssModel):
        raise ConfigError(f"robot config {robot.name}: the simulator needs a gnss source (for the lever arm)")
    route = long_route(duration_s or LONG_RUN_DEFAULT_S, lap_s or LONG_RUN_LAP_S) if run == "long" else ROUTES[run]
    tc = cfg.truth
    rate = tc.integration_rate_hz
    dt = 1.0 / rate
    step_ns = int(round(1e9 / rate))
    rngs = dict(zip(("bias", "encoders", "gyro", "gnss", "map_pose", "clock"),
                    (np.random.default_rng(s) for s in np.random.SeedSequence([seed, RUNS.index(run)]).spawn(6))))

    # --- truth at the integration rate
    geom = robot.geometry
    RR = geom.wheel_radius_right_m * (1.0 + tc.wheel_radius_right_error)
    RL = geom.wheel_radius_left_m * (1.0 + tc.wheel_radius_left_error)
    T = geom.track_width_m
    v, r = commanded_twist(route, rate, tc.max_accel_m_s2, tc.max_yaw_accel_rad_s2)
    if run == "long":
        n_long = int(round((duration_s or LONG_RUN_DEFAULT_S) * rate))
        v, r = v[:n_long], r[:n_long]
    n_steps = v.size
    pose = integrate_arcs(route.start, v, r, dt)
    v_pts = np.append(v, v[-1])  # twist held from each point on (last one repeated)
    r_pts = np.append(r, r[-1])
    wR = (v_pts + 0.5 * T * r_pts) / RR
    wL = (v_pts - 0.5 * T * r_pts) / RL
    bias = tc.gyro_bias_rad_s + np.concatenate(
        [[0.0], np.cumsum(rngs["bias"].normal(0.0, tc.gyro_bias_walk_rad_s_sqrt_s * math.sqrt(dt), n_steps))])
    state = np.empty((n_steps + 1, STATE_DIM))
    state[:, S.X], state[:, S.Y], state[:, S.PSI] = pose.T
    state[:, S.WR], state[:, S.WL] = wR, wL
    state[:, S.RR], state[:, S.RL], state[:, S.B] = RR, RL, bias

    clock = cfg.clock
    epoch_s = clock.epoch_unix_s + (clock.mapping_offset_s if run == "mapping" else 0.0)
    epoch_ns = int(round(epoch_s * 1e6)) * 1000
    grid_ns = epoch_ns + step_ns * np.arange(n_steps + 1, dtype=np.int64)
    clock_rng = rngs["clock"]

    def sample_indices(source: str, rate_hz: float, first: int = 1) -> np.ndarray:
        period = int(round(rate / rate_hz))
        phase = int(round(_PHASE_S[source] * rate))
        return phase + period * np.arange(first, (n_steps - phase) // period + 1, dtype=np.int64)

    def stamps(idx: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        limit = min(2.5 * clock.jitter_sigma_s, 0.4 / rate_hz)
        jitter = np.clip(clock_rng.normal(0.0, clock.jitter_sigma_s, idx.size), -limit, limit)
        header = grid_ns[idx] + np.round(jitter * 1e9).astype(np.int64)
        latency = clock.latency_s + np.abs(clock_rng.normal(0.0, clock.latency_jitter_s, idx.size))
        receive = header + np.round(latency * 1e9).astype(np.int64)
        if np.any(np.diff(header) <= 0):  # pragma: no cover - the clipping above prevents it
            raise LogError("simulator produced non-increasing stamps")
        return header, receive

    topics: dict[str, TopicRows] = {}

    # --- encoders: quantised wheel angles, speed = count difference / dt
    ec = cfg.encoders
    idx_all = sample_indices("encoders", ec.rate_hz, first=0)
    cpr = int(ec.counts_per_rev)
    rad_per_count = 2.0 * math.pi / cpr
    erng = rngs["encoders"]
    theta0 = erng.uniform(0.0, 2.0 * math.pi, 2)
    theta = np.column_stack([theta0[0] + np.concatenate([[0.0], np.cumsum(wR[:-1] * dt)]),
                             theta0[1] + np.concatenate([[0.0], np.cumsum(wL[:-1] * dt)])])
    counts = np.floor(theta[idx_all] / rad_per_count)
    period_s = 1.0 / ec.rate_hz
    speed = np.diff(counts, axis=0) * rad_per_count / period_s
    speed = speed + erng.normal(0.0, ec.sigma_rad_s, speed.shape)
    angle = counts[1:] * rad_per_count
    idx = idx_all[1:]
    header, receive = stamps(idx, ec.rate_hz)
    # JOINT_NAMES is (left, right): columns in that order
    topics[TOPIC_JOINTS] = TopicRows(
        TOPIC_JOINTS, "sensor_msgs/msg/JointState", header, receive,
        {"name": [JOINT_NAMES] * idx.size, "position": angle[:, ::-1].copy(), "velocity": speed[:, ::-1].copy()},
        frame_id="base_link")

    # --- gyro
    gc = cfg.gyro
    idx = sample_indices("gyro", gc.rate_hz)
    grng = rngs["gyro"]
    noise = grng.normal(0.0, gc.sigma_rad_s, (idx.size, 3))
    omega = noise.copy()
    omega[:, 2] += r_pts[idx] + bias[idx]
    cov = np.zeros((idx.size, 9))
    cov[:, [0, 4, 8]] = gc.sigma_rad_s**2
    header, receive = stamps(idx, gc.rate_hz)
    topics[TOPIC_IMU] = TopicRows(TOPIC_IMU, "sensor_msgs/msg/Imu", header, receive,
                                  {"angular_velocity": omega, "angular_velocity_covariance": cov}, frame_id="imu_link")

    # --- GNSS at the antenna, in ENU, then geodetic
    nc = cfg.gnss
    idx = sample_indices("gnss", nc.rate_hz)
    nrng = rngs["gnss"]
    gnss_model: GnssModel = robot.sources["gnss"].model
    antenna_map = np.array([gnss_model.h(state[i]) for i in idx])
    p_enu = cfg.T_map_enu.inverse().apply(antenna_map)
    t_rel = idx * dt
    degraded_s = nc.degraded_duration_s if run == "main" else 0.0
    t_deg = n_steps * dt - degraded_s
    if degraded_s > 0:
        s = np.clip((t_rel - t_deg) / nc.degraded_ramp_s, 0.0, 1.0) if nc.degraded_ramp_s > 0 \
            else (t_rel >= t_deg).astype(float)
        s = s * s * (3.0 - 2.0 * s)
    else:
        s = np.zeros(idx.size)
    phi = math.exp(-1.0 / (nc.rate_hz * nc.degraded_bias_tau_s))
    gm = np.empty((idx.size, 2))
    gm[0] = nrng.normal(0.0, 1.0, 2)
    kicks = nrng.normal(0.0, math.sqrt(1.0 - phi * phi), (idx.size, 2))
    for k in range(1, idx.size):
        gm[k] = phi * gm[k - 1] + kicks[k]
    white_sigma = nc.sigma_m + s * (nc.degraded_sigma_m - nc.sigma_m)
    bias_sigma = s * nc.degraded_bias_sigma_m
    sigma_h = np.sqrt(white_sigma**2 + bias_sigma**2)
    sigma_up = nc.sigma_up_m * sigma_h / nc.sigma_m
    e = p_enu[:, 0] + white_sigma * nrng.standard_normal(idx.size) + bias_sigma * gm[:, 0]
    n = p_enu[:, 1] + white_sigma * nrng.standard_normal(idx.size) + bias_sigma * gm[:, 1]
    u = nc.antenna_height_m + sigma_up * nrng.standard_normal(idx.size)
    status = np.where(sigma_h < 0.1, STATUS_GBAS_FIX, np.where(sigma_h < 0.5, STATUS_SBAS_FIX, STATUS_FIX))
    lat, lon, alt = (np.asarray(a, dtype=float) for a in
                     pymap3d.enu2geodetic(e, n, u, cfg.datum.lat_deg, cfg.datum.lon_deg, cfg.datum.alt_m))
    pcov = np.zeros((idx.size, 9))
    pcov[:, 0] = pcov[:, 4] = sigma_h**2
    pcov[:, 8] = sigma_up**2
    ctype = np.full(idx.size, COVARIANCE_TYPE_DIAGONAL_KNOWN, dtype=np.int64)
    full = np.flatnonzero(s >= 1.0)
    n_nofix = min(int(nc.no_fix_count), full.size) if degraded_s > 0 else 0
    if n_nofix:
        lost = np.sort(nrng.choice(full, n_nofix, replace=False))
        status[lost] = STATUS_NO_FIX
        lat[lost] = lon[lost] = alt[lost] = np.nan
        pcov[lost] = 0.0
        ctype[lost] = COVARIANCE_TYPE_UNKNOWN
    header, receive = stamps(idx, nc.rate_hz)
    topics[TOPIC_GNSS] = TopicRows(
        TOPIC_GNSS, "sensor_msgs/msg/NavSatFix", header, receive,
        {"status": status.astype(np.int64), "latitude": lat, "longitude": lon, "altitude": alt,
         "position_covariance": pcov, "position_covariance_type": ctype}, frame_id="gnss_link")

    # --- map-based pose in the map frame
    mc = cfg.map_pose
    idx = sample_indices("map_pose", mc.rate_hz)
    mrng = rngs["map_pose"]
    xy = state[idx][:, [S.X, S.Y]] + mrng.normal(0.0, mc.sigma_xy_m, (idx.size, 2))
    yaw = wrap_angle(state[idx, S.PSI] + mrng.normal(0.0, mc.sigma_yaw_rad, idx.size))
    header, receive = stamps(idx, mc.rate_hz)
    topics[TOPIC_MAP_POSE] = TopicRows(
        TOPIC_MAP_POSE, "geometry_msgs/msg/PoseStamped", header, receive,
        {"position": np.column_stack([xy, np.zeros(idx.size)]), "orientation": quaternion_from_yaw(yaw)},
        frame_id="map")

    # --- truth at the output rate
    every = int(round(rate / tc.output_rate_hz))
    keep = np.arange(0, n_steps + 1, every)
    truth = state[keep].copy()
    for rows in topics.values():
        for value in rows.columns.values():
            if isinstance(value, np.ndarray):
                _readonly(value)
    logger.debug("simulated %s: %.1f s, %d steps", run_name(seed, run), n_steps * dt, n_steps)
    return SimRun(
        name=run_name(seed, run), seed=seed, run=run, truth_ns=_readonly(grid_ns[keep]), truth=_readonly(truth),
        topics=topics, T_map_enu=cfg.T_map_enu, datum=cfg.datum, true_radius_right_m=RR, true_radius_left_m=RL,
        gnss_degraded_from_ns=int(epoch_ns + round(t_deg * 1e9)) if degraded_s > 0 else None, config=cfg)


def simulated_log(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
                  robot_config: RobotConfig | None = None,
                  topic_map: TopicMap | str | Path | None = None, duration_s: float | None = None,
                  lap_s: float | None = None) -> Log:
    """The simulated run as a Log, in memory, through the same conversion as a bag read.

    duration_s, lap_s: length of the "long" run and of its laps [s] (only for run "long";
    default one hour of 10-minute laps).

    Equal (to float precision) to ``compare.io.bags.read_log`` on the bags
    ``compare.io.bags.write_simulated_bags`` writes for the same seed and run.
    """
    sim = simulate(seed, run, sim_config, robot_config, duration_s=duration_s, lap_s=lap_s)
    robot = robot_config or _default_robot()
    tmap = resolve_topic_map(topic_map)
    return log_from_rows(sim.name, sim.topics, tmap, robot, where=f"sim:{seed}:{run}",
                         reference=sim.reference, calibration_truth=sim.calibration_truth, metadata=sim.metadata())
