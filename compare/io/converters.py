"""ROS message converters: how one message type becomes measurements of one source kind.

Every topic-map source's ``type`` selects a ``Converter`` from ``CONVERTERS``.
A converter parses its own options (strictly), ``extract``s message-level
columns from each message (``TopicRows``), and ``convert``s those columns into
the values of one measurement kind (``z`` in SI units and the working frame,
optional per-sample covariance). The simulator produces the very same
``TopicRows`` directly, so a simulated log held in memory and the same log
written to a bag and read back go through one conversion.

Adding a message type is adding one ``Converter`` here (options, extract,
convert) and registering it in ``CONVERTERS``; the topic map
(``compare.io.topicmap``) and the bag reader need no change.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pymap3d

from compare.io.source_spec import SourceSpec
from fusion.config import RobotConfig, as_bool, as_float, as_mapping, check_keys
from fusion.errors import ConfigError, LogError
from fusion.model import DiffDriveModel

logger = logging.getLogger(__name__)

# sensor_msgs/NavSatStatus and NavSatFix constants (identical in ROS 1 and ROS 2)
STATUS_NO_FIX, STATUS_FIX, STATUS_SBAS_FIX, STATUS_GBAS_FIX = -1, 0, 1, 2
COVARIANCE_TYPE_UNKNOWN, COVARIANCE_TYPE_APPROXIMATED, COVARIANCE_TYPE_DIAGONAL_KNOWN, COVARIANCE_TYPE_KNOWN = 0, 1, 2, 3


def normalize_msgtype(msgtype: str) -> str:
    """``sensor_msgs/JointState`` -> ``sensor_msgs/msg/JointState`` (rosbags' spelling for ROS 1 and 2)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype.strip()


def ns_to_s(ns) -> np.ndarray:
    """Integer nanoseconds (array) -> float seconds, the one conversion every path uses."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // 1_000_000_000).astype(float) + (ns % 1_000_000_000).astype(float) * 1e-9


def stamp_ns(sec: int, nanosec: int) -> int:
    return int(sec) * 1_000_000_000 + int(nanosec)


def yaw_from_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """Yaw [rad] of (N, 4) quaternions [x, y, z, w] (ZYX convention)."""
    q = np.asarray(q_xyzw, dtype=float).reshape(-1, 4)
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw_rad) -> np.ndarray:
    """(N, 4) quaternions [x, y, z, w] of planar rotations by yaw_rad."""
    yaw = np.atleast_1d(np.asarray(yaw_rad, dtype=float))
    return np.column_stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(0.5 * yaw), np.cos(0.5 * yaw)])


def rotation_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), (3, 3)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


# --------------------------------------------------------------------------- rows


@dataclass(frozen=True)
class TopicRows:
    """Message-level values of one topic, one row per message, in bag order.

    header_ns, receive_ns: (N,) int64 header stamp and bag record time [ns];
    columns: the fields the topic's converter reads (see each converter's
    ``columns``); frame_id: the header frame of the messages.
    """

    topic: str
    msgtype: str
    header_ns: np.ndarray
    receive_ns: np.ndarray
    columns: Mapping[str, Any]
    frame_id: str = ""

    def __len__(self) -> int:
        return int(np.asarray(self.header_ns).shape[0])

    def take(self, order: np.ndarray) -> TopicRows:
        """Rows reordered/selected by an index array."""
        cols = {}
        for key, value in self.columns.items():
            if isinstance(value, np.ndarray):
                cols[key] = value[order]
            else:
                cols[key] = [value[i] for i in order]
        return TopicRows(self.topic, self.msgtype, np.asarray(self.header_ns)[order],
                         np.asarray(self.receive_ns)[order], cols, self.frame_id)


# --------------------------------------------------------------------------- options


def non_empty_str(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where} must be a non-empty string, got {value!r}")
    return value


def _as_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where} must be an integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class NoOptions:
    pass


@dataclass(frozen=True)
class JointStateOptions:
    right_joint: str
    left_joint: str


@dataclass(frozen=True)
class ImuOptions:
    """mounting: rotation body <- IMU as roll, pitch, yaw [rad]; use_covariance: take
    angular_velocity_covariance[z, z] from the messages instead of the configured sigma."""

    mounting_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    use_covariance: bool = False

    @property
    def rotation(self) -> np.ndarray:
        return rotation_rpy(*self.mounting_rpy_rad)


@dataclass(frozen=True)
class Datum:
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True)
class NavSatFixOptions:
    """datum: ENU origin (None: the first valid fix); use_covariance: take the
    horizontal block of position_covariance when its type is known; min_status:
    fixes with a lower NavSatStatus are skipped (default 0: skip NO_FIX)."""

    datum: Datum | None = None
    use_covariance: bool = True
    min_status: int = STATUS_FIX


def _parse_no_options(data: Mapping[str, Any], where: str) -> NoOptions:
    check_keys(data, set(), set(), where)
    return NoOptions()


def _parse_joint_state(data: Mapping[str, Any], where: str) -> JointStateOptions:
    check_keys(data, {"right_joint", "left_joint"}, {"right_joint", "left_joint"}, where)
    return JointStateOptions(non_empty_str(data["right_joint"], f"{where}.right_joint"),
                             non_empty_str(data["left_joint"], f"{where}.left_joint"))


def _parse_imu(data: Mapping[str, Any], where: str) -> ImuOptions:
    check_keys(data, {"mounting", "use_covariance"}, set(), where)
    rpy = (0.0, 0.0, 0.0)
    if "mounting" in data:
        m = as_mapping(data["mounting"], f"{where}.mounting")
        check_keys(m, {"roll_rad", "pitch_rad", "yaw_rad"}, set(), f"{where}.mounting")
        roll, pitch, yaw = (as_float(m.get(k, 0.0), f"{where}.mounting.{k}") for k in ("roll_rad", "pitch_rad", "yaw_rad"))
        rpy = (roll, pitch, yaw)
        for k, v in zip(("roll_rad", "pitch_rad", "yaw_rad"), rpy):
            if not math.isfinite(v):
                raise ConfigError(f"{where}.mounting.{k} must be finite, got {v!r}")
    use_cov = as_bool(data["use_covariance"], f"{where}.use_covariance") if "use_covariance" in data else False
    return ImuOptions(rpy, use_cov)


def _parse_navsatfix(data: Mapping[str, Any], where: str) -> NavSatFixOptions:
    check_keys(data, {"datum", "use_covariance", "min_status"}, set(), where)
    datum = None
    if "datum" in data and data["datum"] is not None:
        d = as_mapping(data["datum"], f"{where}.datum")
        check_keys(d, {"lat_deg", "lon_deg", "alt_m"}, {"lat_deg", "lon_deg"}, f"{where}.datum")
        lat = as_float(d["lat_deg"], f"{where}.datum.lat_deg")
        lon = as_float(d["lon_deg"], f"{where}.datum.lon_deg")
        alt = as_float(d.get("alt_m", 0.0), f"{where}.datum.alt_m")
        if not -90.0 <= lat <= 90.0:
            raise ConfigError(f"{where}.datum.lat_deg must lie in [-90, 90], got {lat!r}")
        if not -180.0 <= lon <= 360.0:
            raise ConfigError(f"{where}.datum.lon_deg must lie in [-180, 360], got {lon!r}")
        datum = Datum(lat, lon, alt)
    use_cov = as_bool(data["use_covariance"], f"{where}.use_covariance") if "use_covariance" in data else True
    min_status = _as_int(data["min_status"], f"{where}.min_status") if "min_status" in data else STATUS_FIX
    if not STATUS_NO_FIX <= min_status <= STATUS_GBAS_FIX:
        raise ConfigError(f"{where}.min_status must lie in [-1, 2], got {min_status!r}")
    return NavSatFixOptions(datum, use_cov, min_status)


# --------------------------------------------------------------------------- extraction (message -> row)


def _stamp_of(msg) -> int:
    return stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)


def _extract_joint_state(msg) -> dict[str, Any]:
    return {"name": tuple(msg.name), "position": np.asarray(msg.position, dtype=float),
            "velocity": np.asarray(msg.velocity, dtype=float)}


def _extract_imu(msg) -> dict[str, Any]:
    w = msg.angular_velocity
    return {"angular_velocity": (w.x, w.y, w.z),
            "angular_velocity_covariance": np.asarray(msg.angular_velocity_covariance, dtype=float)}


def _extract_navsatfix(msg) -> dict[str, Any]:
    return {"status": int(msg.status.status), "latitude": float(msg.latitude), "longitude": float(msg.longitude),
            "altitude": float(msg.altitude), "position_covariance": np.asarray(msg.position_covariance, dtype=float),
            "position_covariance_type": int(msg.position_covariance_type)}


def _extract_pose_stamped(msg) -> dict[str, Any]:
    p, q = msg.pose.position, msg.pose.orientation
    return {"position": (p.x, p.y, p.z), "orientation": (q.x, q.y, q.z, q.w)}


def rows_from_messages(topic: str, msgtype: str, items: Sequence[tuple[int, Any]]) -> TopicRows:
    """Build TopicRows from (receive_ns, deserialized message) pairs of one topic."""
    conv = converter_for(msgtype)
    header, receive, frame_id = [], [], ""
    per_col: dict[str, list] = {c: [] for c in conv.columns}
    for recv_ns, msg in items:
        header.append(_stamp_of(msg))
        receive.append(int(recv_ns))
        row = conv.extract(msg)
        for c in conv.columns:
            per_col[c].append(row[c])
        if not frame_id:
            frame_id = msg.header.frame_id
    cols: dict[str, Any] = {}
    for c in conv.columns:
        if c in conv.ragged:
            cols[c] = per_col[c]
        else:
            cols[c] = np.asarray(per_col[c], dtype=float if c not in conv.integer_columns else np.int64)
            if cols[c].ndim == 1 and c not in conv.scalar_columns:
                cols[c] = cols[c].reshape(len(items), -1)
    return TopicRows(topic, msgtype, np.asarray(header, dtype=np.int64), np.asarray(receive, dtype=np.int64),
                     cols, frame_id)


# --------------------------------------------------------------------------- conversion (rows -> z, cov)


@dataclass(frozen=True)
class Converted:
    """keep: (N,) bool mask of rows that give a measurement; z: (K, m); cov: (K, m, m) or None."""


    keep: np.ndarray
    z: np.ndarray
    cov: np.ndarray | None
    #: counts of what the converter skipped or replaced, by reason (reported in Log.metadata["dropped"])
    notes: Mapping[str, int] = field(default_factory=dict)


def _convert_joint_state(rows: TopicRows, opts: JointStateOptions, spec: SourceSpec, robot: RobotConfig,
                         where: str) -> Converted:
    names = rows.columns["name"]
    vel = rows.columns["velocity"]
    n = len(rows)
    z = np.empty((n, 2))
    cache: dict[tuple, tuple[int, int]] = {}
    for i in range(n):
        key = names[i]
        idx = cache.get(key)
        if idx is None:
            try:
                idx = (key.index(opts.right_joint), key.index(opts.left_joint))
            except ValueError:
                missing = [j for j in (opts.right_joint, opts.left_joint) if j not in key]
                raise LogError(f"{where}: topic {rows.topic} (source {spec.name}), field name: joint(s) "
                               f"{', '.join(missing)} not in message {i}; it has {', '.join(key) or 'no joints'} "
                               f"(topic-map keys right_joint / left_joint)") from None
            cache[key] = idx
        v = vel[i]
        if len(v) != len(key):
            raise LogError(f"{where}: topic {rows.topic} (source {spec.name}), field velocity: message {i} has "
                           f"{len(key)} joint names but {len(v)} velocities")
        z[i, 0], z[i, 1] = v[idx[0]], v[idx[1]]
    return Converted(np.ones(n, dtype=bool), z, None)


def _convert_imu(rows: TopicRows, opts: ImuOptions, spec: SourceSpec, robot: RobotConfig, where: str) -> Converted:
    w = np.asarray(rows.columns["angular_velocity"], dtype=float).reshape(-1, 3)
    n = w.shape[0]
    if opts.mounting_rpy_rad == (0.0, 0.0, 0.0):
        z = w[:, 2].copy()
        zz = np.asarray(rows.columns["angular_velocity_covariance"], dtype=float).reshape(-1, 9)[:, 8]
    else:
        R = opts.rotation
        z = w @ R[2]
        C = np.asarray(rows.columns["angular_velocity_covariance"], dtype=float).reshape(-1, 3, 3)
        zz = np.einsum("i,nij,j->n", R[2], C, R[2])
    cov = None
    if opts.use_covariance:
        raw = np.asarray(rows.columns["angular_velocity_covariance"], dtype=float).reshape(-1, 9)
        known = raw[:, 0] >= 0.0  # [0] = -1 means "not provided"
        default = robot.sources[spec.name].model.R[0, 0]
        usable = known & (zz > 0) & np.isfinite(zz)
        cov = np.where(usable, zz, default).reshape(n, 1, 1)
        replaced = int(np.count_nonzero(~usable))
        if replaced:
            logger.warning("%s: topic %s (source %s), field angular_velocity_covariance: %d of %d messages give "
                           "no usable covariance (-1 = not provided, or not positive); the configured sigma is "
                           "used for them", where, rows.topic, spec.name, replaced, n)
            return Converted(np.ones(n, dtype=bool), z.reshape(n, 1), cov, {"covariance not provided": replaced})
    return Converted(np.ones(n, dtype=bool), z.reshape(n, 1), cov)


def _convert_navsatfix(rows: TopicRows, opts: NavSatFixOptions, spec: SourceSpec, robot: RobotConfig,
                       where: str) -> Converted:
    status = np.asarray(rows.columns["status"], dtype=np.int64)
    lat = np.asarray(rows.columns["latitude"], dtype=float)
    lon = np.asarray(rows.columns["longitude"], dtype=float)
    alt = np.asarray(rows.columns["altitude"], dtype=float)
    status_ok = status >= opts.min_status
    finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
    keep = status_ok & finite
    notes: dict[str, int] = {}
    if np.any(~status_ok):
        notes[f"status below {opts.min_status} (no fix)"] = int(np.count_nonzero(~status_ok))
    if np.any(status_ok & ~finite):
        notes["non-finite latitude/longitude/altitude"] = int(np.count_nonzero(status_ok & ~finite))
    no_fix = int(np.count_nonzero(~status_ok))
    if no_fix:  # a receiver without a fix says so by its status: routine (the simulator writes some), not a fault
        logger.info("%s: topic %s (source %s), field status: skipped %d of %d fixes with status below %d (no fix)",
                    where, rows.topic, spec.name, no_fix, len(rows), opts.min_status)
    no_position = int(np.count_nonzero(status_ok & ~finite))
    if no_position:
        logger.warning("%s: topic %s (source %s), field latitude/longitude/altitude: skipped %d of %d fixes "
                       "whose status claims a fix but whose position is not finite", where, rows.topic, spec.name,
                       no_position, len(rows))
    if not np.any(keep):
        raise LogError(f"{where}: topic {rows.topic} (source {spec.name}), field status: no valid fix in "
                       f"{len(rows)} messages (need status >= {opts.min_status} and a finite position)")
    datum = opts.datum
    if datum is None:
        i0 = int(np.argmax(keep))
        datum = Datum(float(lat[i0]), float(lon[i0]), float(alt[i0]))
    e, n_, _u = pymap3d.geodetic2enu(lat[keep], lon[keep], alt[keep], datum.lat_deg, datum.lon_deg, datum.alt_m)
    p_enu = np.column_stack([np.asarray(e, dtype=float), np.asarray(n_, dtype=float)])
    T = robot.T_work_enu
    R = T.rotation
    z = T.apply(p_enu)
    cov = None
    if opts.use_covariance:
        raw = np.asarray(rows.columns["position_covariance"], dtype=float).reshape(-1, 3, 3)[keep]
        ctype = np.asarray(rows.columns["position_covariance_type"], dtype=np.int64)[keep]
        C = raw[:, :2, :2].copy()
        diag_only = ctype == COVARIANCE_TYPE_DIAGONAL_KNOWN
        C[diag_only, 0, 1] = C[diag_only, 1, 0] = 0.0
        known = ctype != COVARIANCE_TYPE_UNKNOWN
        if np.any(known):
            C[~known] = robot.sources[spec.name].model.R
            cov = np.einsum("ij,njk,lk->nil", R, C, R)
    return Converted(keep, z, cov, notes)


def _convert_pose_stamped(rows: TopicRows, opts: NoOptions, spec: SourceSpec, robot: RobotConfig,
                          where: str) -> Converted:
    p = np.asarray(rows.columns["position"], dtype=float).reshape(-1, 3)
    yaw = yaw_from_quaternion(rows.columns["orientation"])
    return Converted(np.ones(p.shape[0], dtype=bool), np.column_stack([p[:, 0], p[:, 1], yaw]), None)


# -- poses with covariance and wheel-odometry twist (nav_msgs/Odometry, PoseWithCovarianceStamped)


@dataclass(frozen=True)
class PoseCovarianceOptions:
    """use_covariance: take the x, y, yaw block of the 6x6 pose covariance (row-major, order
    x, y, z, roll, pitch, yaw) when its diagonal is positive and finite; else the configured sigma."""

    use_covariance: bool = True


@dataclass(frozen=True)
class OdometryOptions:
    """nav_msgs/Odometry feeds a ``pose`` source (its pose, with covariance) or an ``encoders``
    source (its twist turned into wheel speeds through the nominal geometry).

    track_width_m: the track [m] the twist is turned into wheel speeds with,
    wR = (vx + wz T / 2) / RR, wL = (vx - wz T / 2) / RL (default: the robot
    config's geometry.track_width_m, which makes the model's yaw rate equal
    the twist's wz at nominal radii). use_covariance: propagate the twist
    (vx, wz) variances, or take the pose block; off: the configured sigma.
    """

    track_width_m: float | None = None
    use_covariance: bool = False


def _parse_pose_covariance(data: Mapping[str, Any], where: str) -> PoseCovarianceOptions:
    check_keys(data, {"use_covariance"}, set(), where)
    use_cov = as_bool(data["use_covariance"], f"{where}.use_covariance") if "use_covariance" in data else True
    return PoseCovarianceOptions(use_cov)


def _parse_odometry(data: Mapping[str, Any], where: str) -> OdometryOptions:
    check_keys(data, {"track_width_m", "use_covariance"}, set(), where)
    track = None
    if data.get("track_width_m") is not None:
        track = as_float(data["track_width_m"], f"{where}.track_width_m")
        if not (math.isfinite(track) and track > 0):
            raise ConfigError(f"{where}.track_width_m must be a positive number of metres, got {track!r}")
    use_cov = as_bool(data["use_covariance"], f"{where}.use_covariance") if "use_covariance" in data else False
    return OdometryOptions(track, use_cov)


def _extract_pose_with_covariance(msg) -> dict[str, Any]:
    pose = msg.pose.pose
    p, q = pose.position, pose.orientation
    return {"position": (p.x, p.y, p.z), "orientation": (q.x, q.y, q.z, q.w),
            "pose_covariance": np.asarray(msg.pose.covariance, dtype=float)}


def _extract_odometry(msg) -> dict[str, Any]:
    row = _extract_pose_with_covariance(msg)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    row.update(linear=(lin.x, lin.y, lin.z), angular=(ang.x, ang.y, ang.z),
               twist_covariance=np.asarray(msg.twist.covariance, dtype=float))
    return row


_POSE_XY_YAW = np.array([0, 1, 5])  # x, y, yaw in a 6x6 ROS pose/twist covariance


def _pose_covariance_block(rows: TopicRows, use_covariance: bool, spec: SourceSpec, robot: RobotConfig,
                           where: str) -> tuple[np.ndarray | None, dict[str, int]]:
    if not use_covariance:
        return None, {}
    raw = np.asarray(rows.columns["pose_covariance"], dtype=float).reshape(-1, 6, 6)
    C = raw[:, _POSE_XY_YAW][:, :, _POSE_XY_YAW]
    diag = np.diagonal(C, axis1=1, axis2=2)
    usable = np.all(np.isfinite(C), axis=(1, 2)) & np.all(diag > 0, axis=1)
    C = C.copy()
    C[~usable] = robot.sources[spec.name].model.R
    replaced = int(np.count_nonzero(~usable))
    notes = {}
    if replaced:
        logger.warning("%s: topic %s (source %s), field pose.covariance: %d of %d messages give no usable "
                       "x/y/yaw covariance; the configured sigma is used for them", where, rows.topic, spec.name,
                       replaced, len(rows))
        notes["covariance not provided"] = replaced
    return 0.5 * (C + np.transpose(C, (0, 2, 1))), notes


def _pose_z(rows: TopicRows) -> np.ndarray:
    p = np.asarray(rows.columns["position"], dtype=float).reshape(-1, 3)
    yaw = yaw_from_quaternion(rows.columns["orientation"])
    return np.column_stack([p[:, 0], p[:, 1], yaw])


def _convert_pose_with_covariance(rows: TopicRows, opts: PoseCovarianceOptions, spec: SourceSpec,
                                  robot: RobotConfig, where: str) -> Converted:
    z = _pose_z(rows)
    cov, notes = _pose_covariance_block(rows, opts.use_covariance, spec, robot, where)
    return Converted(np.ones(z.shape[0], dtype=bool), z, cov, notes)


def _convert_odometry(rows: TopicRows, opts: OdometryOptions, spec: SourceSpec, robot: RobotConfig,
                      where: str) -> Converted:
    kind = robot.sources[spec.name].kind
    n = len(rows)
    if kind == "pose":
        z = _pose_z(rows)
        cov, notes = _pose_covariance_block(rows, opts.use_covariance, spec, robot, where)
        return Converted(np.ones(n, dtype=bool), z, cov, notes)
    g = robot.geometry
    T = opts.track_width_m if opts.track_width_m is not None else g.track_width_m
    lin = np.asarray(rows.columns["linear"], dtype=float).reshape(-1, 3)
    ang = np.asarray(rows.columns["angular"], dtype=float).reshape(-1, 3)
    vx, wz = lin[:, 0], ang[:, 2]
    RR, RL = g.wheel_radius_right_m, g.wheel_radius_left_m
    # the nominal geometry with the option's track: the shared model's inverse of its body velocity
    z = np.column_stack(DiffDriveModel(replace(g, track_width_m=T)).wheel_speeds_from_body(vx, wz))
    cov = None
    notes = {}
    if opts.use_covariance:
        tc = np.asarray(rows.columns["twist_covariance"], dtype=float).reshape(-1, 36)
        var_v, var_w = tc[:, 0], tc[:, 35]
        usable = np.isfinite(var_v) & np.isfinite(var_w) & (var_v > 0) & (var_w > 0)
        J = np.array([[1.0 / RR, 0.5 * T / RR], [1.0 / RL, -0.5 * T / RL]])
        D = np.zeros((n, 2, 2))
        D[:, 0, 0], D[:, 1, 1] = var_v, var_w
        cov = np.einsum("ij,njk,lk->nil", J, D, J)
        cov[~usable] = robot.sources[spec.name].model.R
        if np.any(~usable):
            notes["covariance not provided"] = int(np.count_nonzero(~usable))
            logger.warning("%s: topic %s (source %s), field twist.covariance: %d of %d messages give no usable "
                           "vx/wz variance; the configured sigma is used", where, rows.topic, spec.name,
                           notes["covariance not provided"], n)
    return Converted(np.ones(n, dtype=bool), z, cov, notes)


@dataclass(frozen=True)
class Converter:
    """How one message type becomes measurements of one of ``kinds``.

    parse_options(mapping, where) -> options; extract(msg) -> {column: value};
    convert(rows, options, spec, robot_config, where) -> Converted.
    """

    msgtype: str
    kinds: tuple[str, ...]
    parse_options: Callable[[Mapping[str, Any], str], Any]
    extract: Callable[[Any], dict[str, Any]]
    convert: Callable[..., Converted]
    columns: tuple[str, ...]
    ragged: frozenset[str] = frozenset()
    integer_columns: frozenset[str] = frozenset()
    scalar_columns: frozenset[str] = frozenset()


CONVERTERS: dict[str, Converter] = {
    c.msgtype: c
    for c in (
        Converter("sensor_msgs/msg/JointState", ("encoders",), _parse_joint_state, _extract_joint_state,
                  _convert_joint_state, ("name", "position", "velocity"),
                  ragged=frozenset({"name", "position", "velocity"})),
        Converter("sensor_msgs/msg/Imu", ("gyro",), _parse_imu, _extract_imu, _convert_imu,
                  ("angular_velocity", "angular_velocity_covariance")),
        Converter("sensor_msgs/msg/NavSatFix", ("gnss",), _parse_navsatfix, _extract_navsatfix, _convert_navsatfix,
                  ("status", "latitude", "longitude", "altitude", "position_covariance", "position_covariance_type"),
                  integer_columns=frozenset({"status", "position_covariance_type"}),
                  scalar_columns=frozenset({"status", "latitude", "longitude", "altitude",
                                            "position_covariance_type"})),
        Converter("geometry_msgs/msg/PoseStamped", ("pose",), _parse_no_options, _extract_pose_stamped,
                  _convert_pose_stamped, ("position", "orientation")),
        Converter("geometry_msgs/msg/PoseWithCovarianceStamped", ("pose",), _parse_pose_covariance,
                  _extract_pose_with_covariance, _convert_pose_with_covariance,
                  ("position", "orientation", "pose_covariance")),
        Converter("nav_msgs/msg/Odometry", ("encoders", "pose"), _parse_odometry, _extract_odometry,
                  _convert_odometry, ("position", "orientation", "pose_covariance", "linear", "angular",
                                      "twist_covariance")),
    )
}


def converter_for(msgtype: str, where: str = "") -> Converter:
    try:
        return CONVERTERS[normalize_msgtype(msgtype)]
    except KeyError:
        raise ConfigError(f"{where + ': ' if where else ''}unsupported message type {msgtype!r}; "
                          f"supported: {', '.join(CONVERTERS)}") from None
