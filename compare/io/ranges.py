"""Physical range checks of a topic's messages, per message kind (limits: ``fusion.config.LogLimits``).

A value can be finite and still impossible: a latitude of 95 deg, a wheel
turning at 1e6 rad/s, an all-zero quaternion, a header stamp of 0 in a bag
recorded today. Row assembly (``compare.io.assemble``) calls two
checks around a topic's converter:

- ``check_messages`` before conversion, on message-level fields: header stamps
  far off their neighbours' (compared through the bag record time), NavSatFix
  latitude/longitude, and the quaternion norm of poses;
- ``check_values`` after conversion, on the measurement values: wheel speeds
  against a multiple of the robot's stated maximum, yaw rates against the
  gyro's range, positions against the working frame's extent.

Out-of-range samples are dropped and counted by reason (like NaN); when more
than ``limits.max_dropped_fraction`` of a topic is out of range the topic
itself is implausible (wrong units, wrong field) and is rejected with a
``LogError``. Non-finite values are left to the reader's NaN rule.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from compare.io.converters import TopicRows, normalize_msgtype, ns_to_s
from compare.io.source_spec import SourceSpec
from fusion.config import LogLimits, RobotConfig
from fusion.errors import LogError

logger = logging.getLogger(__name__)

#: messages on each side of the window whose median stamp offset a message's offset is compared with
STAMP_WINDOW_HALF = 25

_POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
               "nav_msgs/msg/Odometry")


@dataclass
class RangeReport:
    """What the range checks of one topic dropped: counts by reason (the reason names the limit key)."""

    messages: int
    dropped: dict[str, int] = field(default_factory=dict)

    def add(self, reason: str, count: int) -> None:
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(count)

    @property
    def total(self) -> int:
        return sum(self.dropped.values())


def _describe(rows: TopicRows, spec: SourceSpec, where: str) -> str:
    return f"{where}: topic {rows.topic} (source {spec.name})"


def _reject_if_implausible(report: RangeReport, limits: LogLimits, rows: TopicRows, spec: SourceSpec,
                           where: str) -> None:
    if report.messages and report.total > limits.max_dropped_fraction * report.messages:
        reasons = "; ".join(f"{k}: {v}" for k, v in report.dropped.items())
        raise LogError(f"{_describe(rows, spec, where)}: {report.total} of {report.messages} messages are out of "
                       f"physical range ({reasons}); more than {limits.max_dropped_fraction:g} of a topic is not "
                       f"noise but a wrong topic, unit or field (limits.max_dropped_fraction)")


def _stamp_outliers(rows: TopicRows, limits: LogLimits) -> np.ndarray:
    """(N,) bool: header stamps more than max_stamp_offset_s off the local median offset to the record time.

    Offsets (header - record time) are compared with the median of their
    neighbours in bag order, so a constant or slowly drifting clock offset
    between the robot and the recorder is normal, and an isolated far-off
    stamp stands out whatever the topic's rate.
    """
    header = np.asarray(rows.header_ns, dtype=np.int64)
    receive = np.asarray(rows.receive_ns, dtype=np.int64)
    n = header.size
    if n < 5:  # too few neighbours to tell an outlier from the rest
        return np.zeros(n, dtype=bool)
    reference = receive if np.ptp(receive) > 0 else np.zeros_like(receive)
    offset_s = (header - reference).astype(float) * 1e-9
    local = median_filter(offset_s, size=min(2 * STAMP_WINDOW_HALF + 1, n | 1), mode="mirror")
    return np.abs(offset_s - local) > limits.max_stamp_offset_s


def _navsatfix_out_of_range(rows: TopicRows, spec: SourceSpec) -> tuple[np.ndarray, np.ndarray]:
    lat = np.asarray(rows.columns["latitude"], dtype=float)
    lon = np.asarray(rows.columns["longitude"], dtype=float)
    status_ok = np.asarray(rows.columns["status"], dtype=np.int64) >= spec.options.min_status
    with np.errstate(invalid="ignore"):
        bad_lat = status_ok & np.isfinite(lat) & (np.abs(lat) > 90.0)
        bad_lon = status_ok & np.isfinite(lon) & (np.abs(lon) > 180.0) & ~bad_lat
    return bad_lat, bad_lon


def _quaternion_out_of_range(rows: TopicRows, limits: LogLimits) -> np.ndarray:
    q = np.asarray(rows.columns["orientation"], dtype=float).reshape(-1, 4)
    with np.errstate(invalid="ignore", over="ignore"):
        norm = np.sqrt(np.sum(q * q, axis=1))
        return np.all(np.isfinite(q), axis=1) & ~(np.abs(norm - 1.0) <= limits.quaternion_norm_tolerance)


def check_messages(rows: TopicRows, spec: SourceSpec, robot: RobotConfig,
                   where: str) -> tuple[TopicRows, RangeReport]:
    """Drop the messages of one topic (in bag order) whose stamp or message-level fields are impossible.

    Returns the rows kept (bag order) and the counts. Stamps are checked only
    when the source is stamped by header (a record time is the recorder's own).
    """
    limits = robot.limits
    n = len(rows)
    report = RangeReport(n)
    bad = np.zeros(n, dtype=bool)
    what = _describe(rows, spec, where)
    if spec.stamp == "header":
        far = _stamp_outliers(rows, limits)
        if np.any(far):
            i = int(np.argmax(far))
            logger.warning("%s, field header.stamp: dropped %d of %d messages whose stamp is more than %g s off "
                           "their neighbours' (first: message %d, stamp %.6f, recorded at %.6f; "
                           "limits.max_stamp_offset_s)", what, int(np.count_nonzero(far)), n,
                           limits.max_stamp_offset_s, i, ns_to_s(rows.header_ns[i]), ns_to_s(rows.receive_ns[i]))
            report.add(f"stamp more than {limits.max_stamp_offset_s:g} s off", int(np.count_nonzero(far)))
            bad |= far
    msgtype = normalize_msgtype(rows.msgtype)
    if msgtype == "sensor_msgs/msg/NavSatFix":
        bad_lat, bad_lon = _navsatfix_out_of_range(rows, spec)
        for mask, name, bound in ((bad_lat, "latitude", 90), (bad_lon, "longitude", 180)):
            mask = mask & ~bad
            if np.any(mask):
                logger.warning("%s, field %s: dropped %d of %d fixes beyond +-%d deg (first: message %d)", what,
                               name, int(np.count_nonzero(mask)), n, bound, int(np.argmax(mask)))
                report.add(f"{name} beyond +-{bound} deg", int(np.count_nonzero(mask)))
                bad |= mask
    elif msgtype in _POSE_TYPES and robot.sources[spec.name].kind == "pose":
        mask = _quaternion_out_of_range(rows, limits) & ~bad
        if np.any(mask):
            logger.warning("%s, field orientation: dropped %d of %d poses whose quaternion norm is not within %g of 1 "
                           "(first: message %d; limits.quaternion_norm_tolerance)", what, int(np.count_nonzero(mask)),
                           n, limits.quaternion_norm_tolerance, int(np.argmax(mask)))
            report.add("quaternion norm not 1", int(np.count_nonzero(mask)))
            bad |= mask
    _reject_if_implausible(report, limits, rows, spec, where)
    if np.any(bad):
        rows = rows.take(np.flatnonzero(~bad))
    return rows, report


def _value_limits(kind: str, robot: RobotConfig) -> tuple[slice, float, str, str] | None:
    """(columns of z, bound, field name, limit key) for a measurement kind."""
    limits = robot.limits
    if kind == "encoders":
        return (slice(0, 2), limits.wheel_speed_limit_rad_s(robot.geometry), "wheel speed",
                "limits.wheel_speed_factor x limits.max_wheel_speed_rad_s")
    if kind == "gyro":
        return slice(0, 1), limits.gyro_range_rad_s, "yaw rate", "limits.gyro_range_rad_s"
    if kind in ("gnss", "pose"):
        return slice(0, 2), limits.max_position_m, "position", "limits.max_position_m"
    return None


def check_values(z: np.ndarray, t_s: np.ndarray, rows: TopicRows, spec: SourceSpec, robot: RobotConfig,
                 where: str, report: RangeReport) -> np.ndarray:
    """(K,) bool mask of converted samples (z (K, m), stamps t_s (K,) [s]) within physical range.

    Out-of-range samples are counted into ``report``; too many reject the topic (LogError).
    """
    z = np.asarray(z, dtype=float).reshape(len(t_s), -1)
    kind = robot.sources[spec.name].kind
    rule = _value_limits(kind, robot)
    ok = np.ones(z.shape[0], dtype=bool)
    if rule is None or z.size == 0:
        return ok
    cols, bound, name, key = rule
    v = z[:, cols]
    with np.errstate(invalid="ignore"):
        out = np.any(np.isfinite(v) & (np.abs(v) > bound), axis=1)
    if np.any(out):
        i = int(np.argmax(out))
        logger.warning("%s: dropped %d of %d samples with a %s beyond +-%.6g (first at %.6f: %s; %s)",
                       _describe(rows, spec, where), int(np.count_nonzero(out)), z.shape[0], name, bound,
                       float(t_s[i]), np.array2string(v[i], precision=4), key)
        report.add(f"{name} beyond {bound:.6g}", int(np.count_nonzero(out)))
        ok = ~out
    _reject_if_implausible(report, robot.limits, rows, spec, where)
    return ok
