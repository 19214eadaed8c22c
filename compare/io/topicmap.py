"""Topic maps: which bag topic is which source, parsed strictly and written back.

A topic map (``configs/sources/*.yaml``) names one entry per source::

    sources:
      encoders: {topic: /joint_states, type: sensor_msgs/msg/JointState,
                 right_joint: right_wheel_joint, left_joint: left_wheel_joint}
      gyro:     {topic: /imu/data, type: sensor_msgs/msg/Imu}
      gnss:     {topic: /gnss/fix, type: sensor_msgs/msg/NavSatFix,
                 datum: {lat_deg: 40.45, lon_deg: -3.727, alt_m: 680.0}}
      map_pose: {topic: /map_pose, type: geometry_msgs/msg/PoseStamped}
    stamp: header            # or receive (the bag's record time); per-source override allowed

Every source's ``type`` selects a converter (``compare.io.converters``,
where a new message type is added), which parses the entry's options. This
module holds the map (``TopicMap`` of ``SourceSpec`` entries, loaded and
written back as a mapping), the loader that also accepts a column map of
text files (``format: csv``, ``compare.io.csvmap``), and the check of a map
against a robot config. Turning a topic's rows into a series and a ``Log``
is ``compare.io.assemble``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.io.config import builtin_config, load_yaml_with_includes, plain
from compare.io.converters import (
    ImuOptions,
    NavSatFixOptions,
    converter_for,
    non_empty_str,
    normalize_msgtype,
)
from compare.io.csvmap import FORMAT as CSV_FORMAT
from compare.io.csvmap import CsvLogMap
from compare.io.source_spec import STAMP_MODES, SourceSpec
from fusion.config import RobotConfig, as_mapping, check_keys
from fusion.errors import ConfigError

logger = logging.getLogger(__name__)

# --------------------------------------------------------------------------- topic map model


@dataclass(frozen=True)
class TopicMap:
    """The sources of a bag, by source name (the robot config's source names)."""

    sources: Mapping[str, SourceSpec]
    stamp: str = "header"
    path: str = ""

    def to_mapping(self) -> dict[str, Any]:
        """The map in the configs/sources/*.yaml layout (loadable again with ``from_mapping``)."""
        sources = {}
        for name, spec in self.sources.items():
            d: dict[str, Any] = {"topic": spec.topic, "type": spec.msgtype, "stamp": spec.stamp}
            o = spec.options
            if isinstance(o, ImuOptions):
                d["mounting"] = dict(zip(("roll_rad", "pitch_rad", "yaw_rad"), (float(v) for v in o.mounting_rpy_rad)))
                d["use_covariance"] = o.use_covariance
            elif isinstance(o, NavSatFixOptions):
                if o.datum is not None:
                    d["datum"] = {k: float(v) for k, v in dataclasses.asdict(o.datum).items()}
                d.update(use_covariance=o.use_covariance, min_status=int(o.min_status))
            else:  # flat options (JointState, PoseWithCovarianceStamped, Odometry): the YAML keys are the field names
                d.update({f.name: getattr(o, f.name) for f in dataclasses.fields(o) if getattr(o, f.name) is not None})
            sources[name] = d
        return plain({"sources": sources, "stamp": self.stamp})

    @classmethod
    def from_mapping(cls, data: Any, where: str = "topic map") -> TopicMap:
        data = as_mapping(data, where)
        check_keys(data, {"sources", "stamp"}, {"sources"}, where)
        stamp = data.get("stamp", "header")
        if stamp not in STAMP_MODES:
            raise ConfigError(f"{where}: stamp must be one of {', '.join(STAMP_MODES)}, got {stamp!r}")
        sources_map = as_mapping(data["sources"], f"{where}: sources")
        if not sources_map:
            raise ConfigError(f"{where}: sources must name at least one source")
        sources: dict[str, SourceSpec] = {}
        topics: dict[str, str] = {}
        for name, spec in sources_map.items():
            w = f"{where}: sources.{name}"
            spec = as_mapping(spec, w)
            missing = sorted({"topic", "type"} - set(spec))
            if missing:
                raise ConfigError(f"{w}: missing required key(s) {', '.join(missing)}")
            topic = non_empty_str(spec["topic"], f"{w}.topic")
            msgtype = normalize_msgtype(non_empty_str(spec["type"], f"{w}.type"))
            conv = converter_for(msgtype, f"{w}.type")
            src_stamp = spec.get("stamp", stamp)
            if src_stamp not in STAMP_MODES:
                raise ConfigError(f"{w}.stamp must be one of {', '.join(STAMP_MODES)}, got {src_stamp!r}")
            rest = {k: v for k, v in spec.items() if k not in ("topic", "type", "stamp")}
            try:
                options = conv.parse_options(rest, w)
            except ConfigError as exc:
                msg = str(exc)
                if "unknown key" in msg:
                    msg += ", topic, type, stamp"
                raise ConfigError(msg) from None
            if topic in topics:
                raise ConfigError(f"{w}.topic: {topic} is already the topic of source {topics[topic]}")
            topics[topic] = str(name)
            sources[str(name)] = SourceSpec(str(name), topic, msgtype, src_stamp, options)
        return cls(sources, stamp, where)


def load_topic_map(path: str | Path | None = None) -> TopicMap | CsvLogMap:
    """Load a topic map (default: the built-in configs/sources/yape.yaml); one with ``format: csv``
    is a column map of text/CSV files (``compare.io.csvlog.CsvLogMap``)."""
    path = Path(path) if path is not None else builtin_config("sources", "yape.yaml")
    return topic_map_from_mapping(load_yaml_with_includes(path), where=str(path))


def topic_map_from_mapping(data: Any, where: str = "topic map") -> TopicMap | CsvLogMap:
    """A bag's topic map, or with ``format: csv`` a column map (``compare.io.csvlog``)."""
    if isinstance(data, Mapping) and "format" in data:
        if data["format"] == CSV_FORMAT:
            return CsvLogMap.from_mapping(data, where=where)
        raise ConfigError(f"{where}: format must be {CSV_FORMAT!r} (a column map of text files), or absent for a "
                          f"bag's topic map; got {data['format']!r}")
    return TopicMap.from_mapping(data, where=where)


def resolve_topic_map(topic_map: TopicMap | CsvLogMap | str | Path | None) -> TopicMap | CsvLogMap:
    if isinstance(topic_map, TopicMap | CsvLogMap):
        return topic_map
    return load_topic_map(topic_map)


def resolve_bag_topic_map(topic_map: TopicMap | CsvLogMap | str | Path | None, where: str) -> TopicMap:
    """The topic map of a bag or a simulated run (a column map of text files has no topics)."""
    tmap = resolve_topic_map(topic_map)
    if isinstance(tmap, CsvLogMap):
        raise ConfigError(f"{where}: {tmap.path or 'the given map'} is a column map of text files (format: csv), "
                          "not a bag's topic map")
    return tmap


def check_topic_map(topic_map: TopicMap, robot: RobotConfig, where: str = "") -> list[SourceSpec]:
    """The topic-map sources the robot config knows (others are skipped), kinds checked."""
    used = []
    for name, spec in topic_map.sources.items():
        if name not in robot.sources:
            logger.warning("%s: topic-map source %s (topic %s) is not configured for robot %s (its sources: %s); "
                           "skipped", where or topic_map.path, name, spec.topic, robot.name, ", ".join(robot.sources))
            continue
        kind = robot.sources[name].kind
        kinds = converter_for(spec.msgtype).kinds
        if kind not in kinds:
            raise ConfigError(f"{topic_map.path}: sources.{name}: a {spec.msgtype} cannot feed a {kind!r} source "
                              f"(it gives {', '.join(kinds)})")
        used.append(spec)
    if not used:
        raise ConfigError(f"{topic_map.path}: none of its sources ({', '.join(topic_map.sources)}) is configured "
                          f"for robot {robot.name} ({', '.join(robot.sources)})")
    return used
