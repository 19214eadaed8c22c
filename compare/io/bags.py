"""ROS bags through ``rosbags`` (no ROS installation): writing and reading.

Formats: ``ros2`` (rosbag2 folder, sqlite3 storage), ``mcap`` (rosbag2
folder, mcap storage) and ``ros1`` (a ``.bag`` file). Messages are standard
types (sensor_msgs/JointState, Imu, NavSatFix, geometry_msgs/PoseStamped);
header stamps are the sensor time, the bag's record time is the header
stamp plus a latency.

Truth files sit beside a bag: ``<bagname>.tum`` (ground truth in the map
frame, TUM format) and ``<bagname>.calibration.csv`` (t,RR,RL,b).

``read_log(path, topic_map, robot_config)`` turns any of the three into a
``compare.log.Log`` through the topic map (``compare.io.topicmap``) and row
assembly (``compare.io.assemble``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.assemble import log_from_rows
from compare.io.config import load_robot_config
from compare.io.converters import CONVERTERS, TopicRows, normalize_msgtype, rows_from_messages
from compare.io.csvlog import CsvLogMap
from compare.io.topicmap import TopicMap, check_topic_map, resolve_bag_topic_map
from compare.io.tum import read_calibration_csv, read_tum
from compare.log import Log
from fusion.config import RobotConfig
from fusion.errors import LogError

logger = logging.getLogger(__name__)

FORMATS = ("ros2", "mcap", "ros1")


def _typestore(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


# --------------------------------------------------------------------------- paths


def bag_path(out_dir: str | Path, name: str, fmt: str) -> Path:
    """Where a bag called name is written in out_dir (a folder for ROS 2, name.bag for ROS 1)."""
    check_format(fmt)
    return Path(out_dir) / (f"{name}.bag" if fmt == "ros1" else name)


def bag_root(path: str | Path) -> Path:
    """The bag itself: a ROS 1 .bag file or a ROS 2 folder (a .db3/.mcap/metadata.yaml inside it maps to the folder)."""
    path = Path(path)
    if path.is_file() and path.suffix in (".db3", ".mcap", ".yaml"):
        return path.parent
    return path


def sidecar_paths(path: str | Path) -> tuple[Path, Path]:
    """(<bag>.tum, <bag>.calibration.csv) beside a bag."""
    root = bag_root(path)
    stem = root.name[:-4] if root.name.endswith(".bag") else root.name
    return root.parent / f"{stem}.tum", root.parent / f"{stem}.calibration.csv"


def check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise LogError(f"unknown bag format {fmt!r}; formats: {', '.join(FORMATS)}")


# --------------------------------------------------------------------------- writing


def _header(types, ros1: bool, stamp_ns: int, frame_id: str, seq: int):
    stamp = types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                 nanosec=int(stamp_ns % 1_000_000_000))
    Header = types["std_msgs/msg/Header"]
    return Header(seq=seq, stamp=stamp, frame_id=frame_id) if ros1 else Header(stamp=stamp, frame_id=frame_id)


def _build_joint_state(types, header, cols, i):
    return types["sensor_msgs/msg/JointState"](
        header=header, name=list(cols["name"][i]), position=np.asarray(cols["position"][i], dtype=np.float64),
        velocity=np.asarray(cols["velocity"][i], dtype=np.float64), effort=np.zeros(0, dtype=np.float64))


def _build_imu(types, header, cols, i):
    V3, Q = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    w = cols["angular_velocity"][i]
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0  # "no orientation estimate"
    no_accel = np.zeros(9)
    no_accel[0] = -1.0  # the simulated IMU reports no accelerometer
    return types["sensor_msgs/msg/Imu"](
        header=header, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=no_orientation,
        angular_velocity=V3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
        angular_velocity_covariance=np.asarray(cols["angular_velocity_covariance"][i], dtype=np.float64),
        linear_acceleration=V3(x=0.0, y=0.0, z=0.0), linear_acceleration_covariance=no_accel)


def _build_navsatfix(types, header, cols, i):
    status = types["sensor_msgs/msg/NavSatStatus"](status=int(cols["status"][i]), service=1)  # SERVICE_GPS
    return types["sensor_msgs/msg/NavSatFix"](
        header=header, status=status, latitude=float(cols["latitude"][i]), longitude=float(cols["longitude"][i]),
        altitude=float(cols["altitude"][i]),
        position_covariance=np.asarray(cols["position_covariance"][i], dtype=np.float64),
        position_covariance_type=int(cols["position_covariance_type"][i]))


def _build_pose_stamped(types, header, cols, i):
    p, q = cols["position"][i], cols["orientation"][i]
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=types["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
    return types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)


def _pose_msg(types, cols, i):
    p, q = cols["position"][i], cols["orientation"][i]
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=types["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _build_pose_with_covariance(types, header, cols, i):
    pwc = types["geometry_msgs/msg/PoseWithCovariance"](
        pose=_pose_msg(types, cols, i), covariance=np.asarray(cols["pose_covariance"][i], dtype=np.float64))
    return types["geometry_msgs/msg/PoseWithCovarianceStamped"](header=header, pose=pwc)


def _build_odometry(types, header, cols, i):
    V3 = types["geometry_msgs/msg/Vector3"]
    lin, ang = cols["linear"][i], cols["angular"][i]
    pwc = types["geometry_msgs/msg/PoseWithCovariance"](
        pose=_pose_msg(types, cols, i), covariance=np.asarray(cols["pose_covariance"][i], dtype=np.float64))
    twist = types["geometry_msgs/msg/Twist"](linear=V3(x=float(lin[0]), y=float(lin[1]), z=float(lin[2])),
                                             angular=V3(x=float(ang[0]), y=float(ang[1]), z=float(ang[2])))
    twc = types["geometry_msgs/msg/TwistWithCovariance"](
        twist=twist, covariance=np.asarray(cols["twist_covariance"][i], dtype=np.float64))
    return types["nav_msgs/msg/Odometry"](header=header, child_frame_id="base_link", pose=pwc, twist=twc)


_BUILDERS = {
    "geometry_msgs/msg/PoseWithCovarianceStamped": _build_pose_with_covariance,
    "nav_msgs/msg/Odometry": _build_odometry,
    "sensor_msgs/msg/JointState": _build_joint_state,
    "sensor_msgs/msg/Imu": _build_imu,
    "sensor_msgs/msg/NavSatFix": _build_navsatfix,
    "geometry_msgs/msg/PoseStamped": _build_pose_stamped,
}


def write_bag(path: str | Path, topics: Iterable[TopicRows], fmt: str = "ros2") -> Path:
    """Write TopicRows as a bag (fmt: ros2 | mcap | ros1). The path must not exist yet."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    check_format(fmt)
    path = Path(path)
    if path.exists():
        raise LogError(f"{path}: exists already, not overwriting")
    ros1 = fmt == "ros1"
    store = _typestore(ros1)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    writer: Writer1 | Writer2
    if ros1:
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=9,
                         storage_plugin=StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3)
    topics = list(topics)
    try:
        with writer:
            records: list[tuple[int, int, Any, bytes]] = []
            for k, rows in enumerate(topics):
                msgtype = normalize_msgtype(rows.msgtype)
                try:
                    build = _BUILDERS[msgtype]
                except KeyError:
                    raise LogError(f"cannot write {msgtype} messages (topic {rows.topic})") from None
                conn = writer.add_connection(rows.topic, msgtype, typestore=store)
                for i in range(len(rows)):
                    header = _header(store.types, ros1, int(rows.header_ns[i]), rows.frame_id, i)
                    msg = build(store.types, header, rows.columns, i)
                    records.append((int(rows.receive_ns[i]), k, conn, serialize(msg, msgtype)))
            records.sort(key=lambda r: (r[0], r[1]))
            for recv_ns, _k, conn, data in records:
                writer.write(conn, recv_ns, data)
    except LogError:
        raise
    except Exception as exc:  # rosbags' writer errors, OSError
        raise LogError(f"{path}: cannot write bag ({exc})") from exc
    logger.debug("wrote %s (%s, %d topics)", path, fmt, len(topics))
    return path


# --------------------------------------------------------------------------- reading


def bag_format(path: str | Path) -> tuple[str, str]:
    """(ros1|ros2, bag|sqlite3|mcap) of a bag path."""
    root = bag_root(path)
    if root.is_file() and root.suffix == ".bag":
        return "ros1", "bag"
    if root.is_dir():
        if not (root / "metadata.yaml").is_file():
            raise LogError(f"{root / 'metadata.yaml'}: no such file; a ROS 2 bag folder holds its metadata.yaml "
                           f"beside its .db3/.mcap files (is {root} a bag folder?)")
        if any(root.glob("*.mcap")):
            return "ros2", "mcap"
        return "ros2", "sqlite3"
    raise LogError(f"{root}: not a ROS 1 .bag file or a ROS 2 bag folder")


def read_topic_rows(path: str | Path, wanted: Mapping[str, str] | None = None,
                    where_names: Mapping[str, str] | None = None) -> dict[str, TopicRows]:
    """Read the topics of a bag as TopicRows.

    wanted: {topic: expected message type} (None: every topic with a known
    converter). where_names: {topic: source name} for error messages.
    Missing topic or wrong type -> LogError naming them.
    """
    from rosbags.highlevel import AnyReader

    root = bag_root(path)
    if not root.exists():
        raise LogError(f"{root}: no such bag")
    kind, _storage = bag_format(root)
    names = dict(where_names or {})
    try:
        reader = AnyReader([root], default_typestore=_typestore(kind == "ros1"))
        with reader:
            available = {topic: info.msgtype for topic, info in reader.topics.items()}
            if wanted is None:
                wanted = {t: m for t, m in available.items() if m in CONVERTERS}
            for topic, expected in wanted.items():
                src = f" (source {names[topic]})" if topic in names else ""
                if topic not in available:
                    has = (f"the bag has {', '.join(sorted(available))}" if available
                           else "the bag is empty: it has no topics at all")
                    raise LogError(f"{root}: no topic {topic}{src}; {has}")
                found = available[topic]
                if normalize_msgtype(found or "") != normalize_msgtype(expected):
                    raise LogError(f"{root}: topic {topic}{src}: expected {normalize_msgtype(expected)}, "
                                   f"found {found}")
            items: dict[str, list] = {t: [] for t in wanted}
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, recv_ns, raw in reader.messages(connections=conns):
                items[conn.topic].append((recv_ns, reader.deserialize(raw, conn.msgtype)))
    except LogError:
        raise
    except Exception as exc:  # AnyReaderError, deserialization errors, OSError
        raise LogError(f"{root}: cannot read bag ({exc})") from exc
    out = {}
    for topic, msgs in items.items():
        if not msgs:
            src = f" (source {names[topic]})" if topic in names else ""
            raise LogError(f"{root}: topic {topic}{src} has no messages")
        # the bag's type of the topic, checked above to be the wanted one
        out[topic] = rows_from_messages(topic, normalize_msgtype(wanted[topic]), msgs)
    return out


def read_log(path: str | Path, topic_map: TopicMap | CsvLogMap | str | Path | None = None,
             robot_config: RobotConfig | None = None) -> Log:
    """Read a ROS 1 or ROS 2 (sqlite3/mcap) bag into a Log through a topic map.

    Defaults: the built-in configs/sources/yape.yaml topic map and the
    built-in yape robot config. The reference (<bag>.tum) and calibration
    truth (<bag>.calibration.csv) beside the bag are read when present.
    """
    root = bag_root(path)
    tmap = resolve_bag_topic_map(topic_map, str(root))
    robot = robot_config if robot_config is not None else load_robot_config()
    specs = check_topic_map(tmap, robot, str(root))
    rows = read_topic_rows(root, {s.topic: s.msgtype for s in specs}, {s.topic: s.name for s in specs})
    tum, calib = sidecar_paths(root)
    reference = read_tum(tum) if tum.is_file() else None
    calibration = read_calibration_csv(calib) if calib.is_file() else None
    kind, storage = bag_format(root)
    stem = root.name[:-4] if root.name.endswith(".bag") else root.name
    metadata = {"source": "bag", "path": str(root), "format": kind, "storage": storage,
                "topics": {s.topic: s.msgtype for s in specs}}
    return log_from_rows(stem, rows, tmap, robot, str(root), reference, calibration, metadata)
