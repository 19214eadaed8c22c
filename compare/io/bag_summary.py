"""What is in a log: topics, types, counts, rates, time span, gaps, stamp order, and
which sources a topic map would produce from it (``locbench inspect``).

``inspect_log(path, topic_map=None, robot_config=None)`` returns an ``Inspection``;
``format_inspection`` renders it as text. Bags (ROS 1, ROS 2 sqlite3/mcap),
MRCLAM text robots (``compare.io.textlog``) and text/CSV files through a column
map (``compare.io.csvlog``: each part, a file's lines of one type, is a "topic")
are understood.

Per topic: message count, header-stamp span and mean rate (receive time for
messages without a header), gaps longer than ``GAP_FACTOR`` median sample
periods, stamps out of order (a header stamp earlier than an earlier message's
in bag order) and repeated stamps. With a topic map, per source: its topic and
type, whether the log has them, and -- when the robot config is known (given,
or configs/robots/<topic-map name>.yaml) -- the samples it would give and what
would be dropped, or the error reading it would raise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.assemble import series_from_rows_with_report
from compare.io.bags import _typestore, bag_format, bag_root
from compare.io.config import configs_dir, load_robot_config
from compare.io.converters import converter_for, normalize_msgtype, ns_to_s, rows_from_messages
from compare.io.csvlog import CsvLogMap, part_stamps, read_csv_log, read_csv_reference
from compare.io.textlog import is_mrclam, mrclam_paths
from compare.io.texttable import read_table
from compare.io.topicmap import TopicMap, resolve_topic_map
from compare.log import Log
from fusion.config import RobotConfig
from fusion.errors import LocbenchError, LogError

#: A gap is longer than this many median sample periods.
GAP_FACTOR = 3.0
#: At most this many gaps are listed per topic (all are counted).
MAX_GAPS_LISTED = 5


@dataclass(frozen=True)
class TopicInfo:
    """One topic. t_first/t_last [s] (header stamps, or receive time: ``stamp``); rate_hz the mean
    rate; period_s the median period; gaps (t_start [s], length [s]) longer than GAP_FACTOR periods."""

    topic: str
    msgtype: str
    count: int
    stamp: str
    t_first: float
    t_last: float
    rate_hz: float
    period_s: float
    gap_count: int
    gaps: tuple[tuple[float, float], ...]
    out_of_order: int
    repeated_stamps: int
    max_backward_s: float


@dataclass(frozen=True)
class SourcePlan:
    """What one topic-map source would give: status ``ok`` | ``missing topic`` | ``wrong type`` |
    ``error`` | ``not checked`` (no robot config) | ``not in robot config``."""

    name: str
    topic: str
    msgtype: str
    status: str
    kind: str | None = None
    samples: int | None = None
    dropped: dict[str, int] = field(default_factory=dict)
    detail: str = ""


#: source statuses that mean the source cannot be read (``locbench inspect`` then exits 2)
UNREADABLE = ("missing topic", "wrong type", "error")


@dataclass(frozen=True)
class Inspection:
    path: str
    format: str
    t_start: float
    t_end: float
    topics: tuple[TopicInfo, ...]
    sources: tuple[SourcePlan, ...] = ()
    topic_map: str | None = None

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def unreadable(self) -> tuple[SourcePlan, ...]:
        """The sources (and reference) of the map that cannot be read from this log."""
        return tuple(s for s in self.sources if s.status in UNREADABLE)

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self) | {"duration_s": self.duration_s}


def _header_stamp_ns(msg: Any) -> int | None:
    """The header stamp of a deserialized message [ns], or None for a message type without a header."""
    try:
        stamp = msg.header.stamp
    except AttributeError:
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def topic_info(topic: str, msgtype: str, stamps_ns: np.ndarray, stamp: str) -> TopicInfo:
    """Statistics of one topic from its stamps in bag (arrival) order."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    n = stamps_ns.size
    running = np.maximum.accumulate(stamps_ns)
    back = (running - stamps_ns) * 1e-9
    out_of_order = int(np.count_nonzero(back > 0))
    t = ns_to_s(np.sort(stamps_ns))
    dt = np.diff(t)
    repeated = int(np.count_nonzero(dt == 0))
    period = float(np.median(dt[dt > 0])) if np.any(dt > 0) else float("nan")
    span = float(t[-1] - t[0]) if n else 0.0
    rate = (n - 1) / span if span > 0 else 0.0
    gaps: list[tuple[float, float]] = []
    gap_count = 0
    if np.isfinite(period):
        idx = np.flatnonzero(dt > GAP_FACTOR * period)
        gap_count = int(idx.size)
        gaps = [(float(t[i]), float(dt[i])) for i in idx[:MAX_GAPS_LISTED]]
    return TopicInfo(topic, msgtype, n, stamp, float(t[0]) if n else float("nan"),
                     float(t[-1]) if n else float("nan"), rate, period, gap_count, tuple(gaps), out_of_order,
                     repeated, float(back.max()) if n else 0.0)


def _read_bag(path: Path) -> tuple[str, dict[str, str], dict[str, list], dict[str, np.ndarray], dict[str, str]]:
    from rosbags.highlevel import AnyReader

    root = bag_root(path)
    kind, storage = bag_format(root)
    types: dict[str, str] = {}
    items: dict[str, list] = {}
    stamps: dict[str, list[int]] = {}
    stamp_kind: dict[str, str] = {}
    try:
        with AnyReader([root], default_typestore=_typestore(kind == "ros1")) as reader:
            for t, info in reader.topics.items():
                types[t] = normalize_msgtype(info.msgtype or "?")
                items[t], stamps[t] = [], []
            for conn, recv_ns, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                stamp_ns = _header_stamp_ns(msg)
                if stamp_ns is not None:
                    stamps[conn.topic].append(stamp_ns)
                    stamp_kind.setdefault(conn.topic, "header")
                else:
                    stamps[conn.topic].append(int(recv_ns))
                    stamp_kind.setdefault(conn.topic, "receive")
                items[conn.topic].append((recv_ns, msg))
    except Exception as exc:  # rosbags reader errors, deserialization errors, OSError
        raise LogError(f"{root}: cannot read bag ({exc})") from exc
    fmt = f"{kind} ({storage})"
    return fmt, types, items, {k: np.asarray(v, dtype=np.int64) for k, v in stamps.items()}, stamp_kind


def _default_robot(topic_map_path: str | Path | None) -> RobotConfig | None:
    if topic_map_path is None:
        return None
    candidate = configs_dir() / "robots" / Path(topic_map_path).name
    if candidate.is_file():
        return load_robot_config(candidate)
    return None


def inspect_log(path: str | Path, topic_map: TopicMap | str | Path | None = None,
                robot_config: RobotConfig | None = None) -> Inspection:
    """Inspect a bag or an MRCLAM text robot (see the module docstring)."""
    path = Path(path)
    if topic_map is not None and not isinstance(topic_map, TopicMap):
        tmap = resolve_topic_map(topic_map)
        if isinstance(tmap, CsvLogMap):
            robot = robot_config if robot_config is not None else _default_robot(
                topic_map if not isinstance(topic_map, CsvLogMap) else None)
            return _inspect_csv(path, tmap, robot)
    if is_mrclam(path):
        return _inspect_mrclam(path)
    if not bag_root(path).exists():
        raise LogError(f"{path}: no such log")
    fmt, types, items, stamps, stamp_kind = _read_bag(path)
    topics = tuple(topic_info(t, types[t], stamps[t], stamp_kind.get(t, "header"))
                   for t in sorted(types) if stamps[t].size)
    empty = tuple(TopicInfo(t, types[t], 0, "-", float("nan"), float("nan"), 0.0, float("nan"), 0, (), 0, 0, 0.0)
                  for t in sorted(types) if not stamps[t].size)
    firsts = [ti.t_first for ti in topics]
    lasts = [ti.t_last for ti in topics]
    t_start = min(firsts) if firsts else float("nan")
    t_end = max(lasts) if lasts else float("nan")
    plans: tuple[SourcePlan, ...] = ()
    map_label = None
    if topic_map is not None:
        tmap = resolve_topic_map(topic_map)
        map_label = tmap.path or str(topic_map)
        robot = robot_config if robot_config is not None else _default_robot(
            topic_map if not isinstance(topic_map, TopicMap) else None)
        plans = tuple(_plan(spec, types, items, robot, str(path)) for spec in tmap.sources.values())
    return Inspection(str(path), fmt, t_start, t_end, topics + empty, plans, map_label)


def _plan(spec, types, items, robot: RobotConfig | None, where: str) -> SourcePlan:
    if spec.topic not in types:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "missing topic",
                          detail=f"the log has {', '.join(sorted(types)) or 'no topics'}")
    if types[spec.topic] != spec.msgtype:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "wrong type", detail=f"found {types[spec.topic]}")
    if not items[spec.topic]:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "error", detail="no messages")
    if robot is None:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "not checked",
                          detail="no robot config (give --robot) to convert it")
    if spec.name not in robot.sources:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "not in robot config",
                          detail=f"robot {robot.name} configures {', '.join(robot.sources)}")
    kind = robot.sources[spec.name].kind
    try:
        if kind not in converter_for(spec.msgtype).kinds:
            raise LogError(f"a {spec.msgtype} cannot feed a {kind!r} source")
        rows = rows_from_messages(spec.topic, spec.msgtype, items[spec.topic])
        series, report = series_from_rows_with_report(rows, spec, robot, where)
    except LocbenchError as exc:
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "error", kind, detail=str(exc))
    except Exception as exc:  # a message the converter cannot read (missing field, ...)
        return SourcePlan(spec.name, spec.topic, spec.msgtype, "error", kind,
                          detail=f"cannot convert ({type(exc).__name__}: {exc})")
    return SourcePlan(spec.name, spec.topic, spec.msgtype, "ok", kind, len(series), dict(report.dropped))


def _inspect_mrclam(path: Path) -> Inspection:
    odo, gt = mrclam_paths(path)
    topics = []
    for p, cols, names in ((odo, 3, ("time", "v", "w")), (gt, 4, ("time", "x", "y", "yaw"))):
        data = read_table(p, cols, names)
        ns = np.round(data[:, 0] * 1e9).astype(np.int64)
        topics.append(topic_info(p.name, "text: " + " ".join(names), ns, "time column"))
    return Inspection(str(path), "MRCLAM text", min(t.t_first for t in topics), max(t.t_last for t in topics),
                      tuple(topics))


def _inspect_csv(path: Path, cmap: CsvLogMap, robot: RobotConfig | None) -> Inspection:
    topics = []
    labels: dict[str, str] = {}
    part_errors: dict[str, str] = {}
    entries = [*cmap.sources.items()] + ([("reference", cmap.reference)] if cmap.reference is not None else [])
    for name, src in entries:
        if src.from_reference is not None:
            labels[name] = "from reference"
            continue
        for part in src.parts:
            label = Path(part.file).name + (f" [{part.line_type}]" if part.line_type else "")
            try:
                file, t = part_stamps(src, part, path)
            except LocbenchError as exc:
                labels.setdefault(name, label)
                part_errors.setdefault(name, str(exc))
                continue
            label = file.name + (f" [{part.line_type}]" if part.line_type else "")
            labels.setdefault(name, label)
            topics.append(topic_info(label, f"text: {name} ({', '.join(part.columns)})",
                                     np.round(t * 1e9).astype(np.int64), "time column"))
    plans = _csv_plans(path, cmap, robot, labels, part_errors)
    firsts = [ti.t_first for ti in topics]
    lasts = [ti.t_last for ti in topics]
    return Inspection(str(path), "text (column map)", min(firsts) if firsts else float("nan"),
                      max(lasts) if lasts else float("nan"), tuple(topics), plans, cmap.path)


def _csv_plans(path: Path, cmap: CsvLogMap, robot: RobotConfig | None, labels: Mapping[str, str],
               part_errors: Mapping[str, str]) -> tuple[SourcePlan, ...]:
    """The map's sources (and reference) as the whole map reads them; if it cannot, each source read on
    its own, so that an error is reported against the source it belongs to."""
    names = [*cmap.sources] + (["reference"] if cmap.reference is not None else [])
    if robot is None:
        return tuple(SourcePlan(n, labels[n], "text", "error", detail=part_errors[n]) if n in part_errors else
                     SourcePlan(n, labels[n], "text", "not checked", detail="no robot config (give --robot)")
                     for n in names)
    whole_error = None
    if not part_errors:
        try:
            log = read_csv_log(path, cmap, robot)
        except LocbenchError as exc:
            whole_error = str(exc)
        else:
            return tuple(_plan_from_log(n, labels[n], log, robot) for n in names)
    plans = [_csv_plan_alone(n, labels[n], path, cmap, robot, part_errors) for n in names]
    if whole_error is not None and all(p.status != "error" for p in plans):  # an error of the map as a whole
        plans = [replace(p, status="error", detail=whole_error) if p.status == "ok" else p for p in plans]
    return tuple(plans)


def _plan_from_log(name: str, label: str, log: Log, robot: RobotConfig) -> SourcePlan:
    dropped = dict(log.metadata.get("dropped", {}).get(name, {}))
    if name == "reference":
        assert log.reference is not None  # the map has a reference, and the log was read from it
        what = "x, y, yaw" if log.reference.yaw_known else "x, y only: scored on position"
        return SourcePlan(name, label, "text", "ok", "reference", len(log.reference), dropped, what)
    if name not in log.sources:
        return SourcePlan(name, label, "text", "not in robot config",
                          detail=f"robot {robot.name} configures {', '.join(robot.sources)}")
    return SourcePlan(name, label, "text", "ok", log.sources[name].kind, len(log.sources[name]), dropped)


def _csv_plan_alone(name: str, label: str, path: Path, cmap: CsvLogMap, robot: RobotConfig,
                    part_errors: Mapping[str, str]) -> SourcePlan:
    """One source (or the reference) read on its own, uncropped."""
    kind = "reference" if name == "reference" else robot.sources[name].kind if name in robot.sources else None
    if name in part_errors:
        return SourcePlan(name, label, "text", "error", kind, detail=part_errors[name])
    try:
        if name == "reference":
            ref, dropped = read_csv_reference(path, cmap)
            what = "x, y, yaw" if ref.yaw_known else "x, y only: scored on position"
            return SourcePlan(name, label, "text", "ok", kind, len(ref), dropped, what)
        if kind is None:
            return SourcePlan(name, label, "text", "not in robot config",
                              detail=f"robot {robot.name} configures {', '.join(robot.sources)}")
        src = cmap.sources[name]
        alone = replace(cmap, sources={name: src}, crop=False,
                        reference=cmap.reference if src.from_reference is not None else None)
        log = read_csv_log(path, alone, robot)
    except LocbenchError as exc:
        return SourcePlan(name, label, "text", "error", kind, detail=str(exc))
    return _plan_from_log(name, label, log, robot)


def format_inspection(ins: Inspection) -> str:
    """Human-readable text of an Inspection (what ``locbench inspect`` prints)."""
    lines = [f"{ins.path}: {ins.format}"]
    if np.isfinite(ins.t_start):
        lines.append(f"  time span  {ins.t_start:.3f} .. {ins.t_end:.3f}  ({ins.duration_s:.1f} s)")
    else:
        lines.append("  no messages")
    lines.append("")
    header = f"  {'topic':<34} {'type':<36} {'count':>7} {'rate Hz':>8} {'span s':>8} {'gaps':>5} {'unordered':>9} {'repeated':>8}"
    lines.append(header)
    for t in ins.topics:
        span = t.t_last - t.t_first if t.count else 0.0
        lines.append(f"  {t.topic:<34} {t.msgtype:<36} {t.count:>7} {t.rate_hz:>8.2f} {span:>8.1f} "
                     f"{t.gap_count:>5} {t.out_of_order:>9} {t.repeated_stamps:>8}")
    notes = []
    for t in ins.topics:
        for t0, dt in t.gaps:
            notes.append(f"  gap      {t.topic}: {dt:.3f} s (> {GAP_FACTOR:g} x {t.period_s:.3f} s) at "
                         f"+{t0 - ins.t_start:.3f} s")
        if t.gap_count > len(t.gaps):
            notes.append(f"  gap      {t.topic}: ... {t.gap_count - len(t.gaps)} more")
        if t.out_of_order:
            notes.append(f"  order    {t.topic}: {t.out_of_order} stamps earlier than an earlier message's "
                         f"({t.stamp} stamps; largest step back {t.max_backward_s:.3f} s)")
        if t.repeated_stamps:
            notes.append(f"  repeated {t.topic}: {t.repeated_stamps} stamps occur more than once")
        if t.count == 0:
            notes.append(f"  empty    {t.topic}: no messages")
    if notes:
        lines.append("")
        lines.extend(notes)
    if ins.topic_map is not None:
        lines.append("")
        lines.append(f"  sources of {ins.topic_map}:")
        for s in ins.sources:
            what = f"{s.samples} samples" if s.samples is not None else s.status
            kind = f" ({s.kind})" if s.kind else ""
            line = f"    {s.name:<10}{kind:<11} <- {s.topic} [{s.msgtype}]: {what}"
            if s.dropped:
                line += "; dropped " + ", ".join(f"{k}: {v}" for k, v in s.dropped.items())
            if s.detail:
                line += f" -- {s.detail}"
            lines.append(line)
    return "\n".join(lines)
