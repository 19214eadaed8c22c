"""Row assembly: one topic's rows into a source's series, and a topic map's topics into a ``Log``.

A bag read and the in-memory simulator both end here: the rows of each topic
(``converters.TopicRows``) go through the range checks (``compare.io.ranges``)
and the entry's converter, then the reading rules of every log (sorting by
stamp, time jumps, non-finite values, duplicate stamps), each drop counted by
reason in ``Log.metadata["dropped"]``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.io.converters import TopicRows, converter_for, normalize_msgtype, ns_to_s
from compare.io.ranges import check_messages, check_values
from compare.io.source_spec import SourceSpec
from compare.io.topicmap import TopicMap, check_topic_map
from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from fusion.config import RobotConfig
from fusion.errors import LogError

logger = logging.getLogger(__name__)

#: A stamp more than this many seconds before an earlier message's stamp (in bag order) is a
#: time jump backwards (a clock reset, a replayed segment), not out-of-order arrival: an error.
MAX_BACKWARD_JUMP_S = 1.0


@dataclass(frozen=True)
class SeriesReport:
    """What reading one source did: messages read, samples kept, reordered stamps, drops by reason."""

    source: str
    topic: str
    messages: int
    samples: int
    reordered: int
    dropped: Mapping[str, int]

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "topic": self.topic, "messages": self.messages, "samples": self.samples,
                "reordered": self.reordered, "dropped": dict(self.dropped)}


def _bad_fields(rows: TopicRows, i: int) -> list[str]:
    """Names of the numeric columns of row i with a non-finite entry."""
    out = []
    for key, value in rows.columns.items():
        try:
            v = np.asarray(value[i], dtype=float)
        except (TypeError, ValueError):
            continue
        if not np.all(np.isfinite(v)):
            out.append(key)
    return out


def series_from_rows_with_report(rows: TopicRows, spec: SourceSpec, robot: RobotConfig, where: str,
                                 record_time_is_arrival: bool = True) -> tuple[SourceSeries, SeriesReport]:
    """Convert one topic's rows into the named source's series, and report what was dropped.

    Stamp and arrival: with ``stamp: header`` the stamp is the header stamp and
    the arrival (``SourceSeries.t_arrival_s``) the bag's record time; with
    ``stamp: receive`` both are the record time (t_arrival_s None).
    ``record_time_is_arrival=False`` ignores record times for arrival (rows
    whose record times are not arrivals: the in-memory simulator log).

    Rules (bag order is arrival order, so out-of-order stamps are normal):

    - values out of physical range (``compare.io.ranges``: stamps far off, latitude,
      longitude, quaternion norm, wheel speed, yaw rate, position) are dropped and
      counted, and a topic mostly out of range is a LogError;
    - stamps (header or receive, per the topic map) are sorted; a stamp more than
      ``MAX_BACKWARD_JUMP_S`` before an earlier one is a time jump -> LogError;
    - messages the converter cannot use (NavSatFix below min_status, ...) are
      skipped by the converter and counted;
    - samples with a non-finite value or covariance (NaN, inf) are dropped
      with a warning naming the fields, and counted;
    - a stamp seen twice with the same value (an exact duplicate message) is
      dropped and counted; with a different value the first is kept and the
      others counted as "conflicting duplicate stamp" (warning);
    - nothing usable left -> LogError.
    """
    if normalize_msgtype(rows.msgtype) != spec.msgtype:
        raise LogError(f"{where}: topic {rows.topic} (source {spec.name}): expected {spec.msgtype}, "
                       f"found {rows.msgtype}")
    n_msgs = len(rows)
    if n_msgs == 0:
        raise LogError(f"{where}: topic {rows.topic} (source {spec.name}) has no messages")
    rows, ranges = check_messages(rows, spec, robot, where)
    rows, stamps, reordered = _sorted_by_stamp(rows, spec, where)
    arrival_ns = (np.asarray(rows.receive_ns, dtype=np.int64)
                  if record_time_is_arrival and spec.stamp == "header" else None)
    out = converter_for(spec.msgtype).convert(rows, spec.options, spec, robot, where)
    keep_idx = np.flatnonzero(out.keep)
    samples = _Samples(keep_idx, stamps[keep_idx], np.asarray(out.z, dtype=float).reshape(keep_idx.size, -1),
                       None if out.cov is None else np.asarray(out.cov, dtype=float),
                       None if arrival_ns is None else arrival_ns[keep_idx])
    in_range = check_values(samples.z, ns_to_s(samples.t_ns), rows, spec, robot, where, ranges)
    if not np.all(in_range):
        samples.keep(in_range)
    dropped: dict[str, int] = {**ranges.dropped, **out.notes}
    _drop_non_finite(samples, rows, spec, where, dropped)
    _drop_duplicate_stamps(samples, rows, spec, where, dropped)
    if samples.t_ns.size == 0:
        raise LogError(f"{where}: topic {rows.topic} (source {spec.name}): none of its {n_msgs} messages is usable "
                       f"({', '.join(f'{k}: {v}' for k, v in dropped.items()) or 'nothing converted'})")
    kind = robot.sources[spec.name].kind
    series = SourceSeries(spec.name, kind, ns_to_s(samples.t_ns), samples.z, samples.cov,
                          None if samples.arrival_ns is None else ns_to_s(samples.arrival_ns))
    return series, SeriesReport(spec.name, rows.topic, n_msgs, len(series), reordered, dropped)


@dataclass
class _Samples:
    """A topic's converted samples while the reading rules drop some: the row each came from, stamp [ns],
    value (k, dim), covariance (k, dim, dim) or None, arrival [ns] or None."""

    row: np.ndarray
    t_ns: np.ndarray
    z: np.ndarray
    cov: np.ndarray | None
    arrival_ns: np.ndarray | None

    def keep(self, mask: np.ndarray) -> None:
        self.row, self.t_ns, self.z = self.row[mask], self.t_ns[mask], self.z[mask]
        self.cov = None if self.cov is None else self.cov[mask]
        self.arrival_ns = None if self.arrival_ns is None else self.arrival_ns[mask]


def _stamp_field(spec: SourceSpec) -> str:
    return "header.stamp" if spec.stamp == "header" else "receive time"


def _sorted_by_stamp(rows: TopicRows, spec: SourceSpec, where: str) -> tuple[TopicRows, np.ndarray, int]:
    """(rows in stamp order, their stamps [ns], how many moved); LogError on a time jump backwards."""
    stamps = np.asarray(rows.header_ns if spec.stamp == "header" else rows.receive_ns, dtype=np.int64)
    running_max = np.maximum.accumulate(stamps)
    back = (running_max - stamps) * 1e-9
    if np.any(back > MAX_BACKWARD_JUMP_S):
        i = int(np.argmax(back > MAX_BACKWARD_JUMP_S))
        raise LogError(f"{where}: topic {rows.topic} (source {spec.name}), field {_stamp_field(spec)}: time jumps "
                       f"back {back[i]:.3f} s at message {i} ({ns_to_s(stamps[i]):.6f} after "
                       f"{ns_to_s(running_max[i]):.6f}); more than {MAX_BACKWARD_JUMP_S} s is not out-of-order "
                       f"arrival (a clock reset or a replayed segment?)")
    order = np.argsort(stamps, kind="stable")
    reordered = int(np.count_nonzero(order != np.arange(order.size)))
    if reordered:
        logger.info("%s: topic %s: %d messages out of stamp order; sorted", where, rows.topic, reordered)
        rows = rows.take(order)
        stamps = stamps[order]
    return rows, stamps, reordered


def _drop_non_finite(samples: _Samples, rows: TopicRows, spec: SourceSpec, where: str,
                     dropped: dict[str, int]) -> None:
    """Drop the samples with a NaN or infinite value or covariance, counted and warned with the fields."""
    finite = np.all(np.isfinite(samples.z), axis=1)
    if samples.cov is not None:
        finite &= np.all(np.isfinite(samples.cov.reshape(samples.cov.shape[0], -1)), axis=1)
    if np.all(finite):
        return
    bad = np.flatnonzero(~finite)
    fields_seen = sorted({f for b in bad[:100] for f in _bad_fields(rows, int(samples.row[b]))}) or ["value"]
    logger.warning("%s: topic %s (source %s), field(s) %s: dropped %d of %d samples with NaN or infinite "
                   "values (first at %.6f)", where, rows.topic, spec.name, ", ".join(fields_seen), bad.size,
                   samples.row.size, ns_to_s(samples.t_ns[bad[0]]))
    dropped["non-finite " + "/".join(fields_seen)] = int(bad.size)
    samples.keep(finite)


def _drop_duplicate_stamps(samples: _Samples, rows: TopicRows, spec: SourceSpec, where: str,
                           dropped: dict[str, int]) -> None:
    """Keep the first sample of each stamp; count exact duplicates and conflicting ones (warned) apart."""
    t_ns, z, cov = samples.t_ns, samples.z, samples.cov
    if t_ns.size <= 1:
        return
    same = np.concatenate([[False], np.diff(t_ns) == 0])
    if not np.any(same):
        return
    first = np.flatnonzero(~same)
    group = np.cumsum(~same) - 1  # index into first of each sample's stamp group
    ref = first[group]
    equal = np.all(z == z[ref], axis=1)
    if cov is not None:
        equal &= np.all((cov == cov[ref]).reshape(cov.shape[0], -1), axis=1)
    exact = same & equal
    conflict = same & ~equal
    field_name = _stamp_field(spec)
    if np.any(exact):
        dropped["duplicate message"] = int(np.count_nonzero(exact))
        logger.warning("%s: topic %s (source %s), field %s: dropped %d exact duplicate messages",
                       where, rows.topic, spec.name, field_name, int(np.count_nonzero(exact)))
    if np.any(conflict):
        dropped["conflicting duplicate stamp"] = int(np.count_nonzero(conflict))
        i = int(np.argmax(conflict))
        logger.warning("%s: topic %s (source %s), field %s: %d messages repeat an earlier stamp with a "
                       "different value (first at %.6f); the first message of each stamp is kept",
                       where, rows.topic, spec.name, field_name, int(np.count_nonzero(conflict)),
                       ns_to_s(t_ns[i]))
    samples.keep(~same)


def series_from_rows(rows: TopicRows, spec: SourceSpec, robot: RobotConfig, where: str,
                     record_time_is_arrival: bool = True) -> SourceSeries:
    """Convert one topic's rows into the named source's series (see ``series_from_rows_with_report``)."""
    return series_from_rows_with_report(rows, spec, robot, where, record_time_is_arrival)[0]


def log_from_rows(
    name: str,
    rows_by_topic: Mapping[str, TopicRows],
    topic_map: TopicMap,
    robot: RobotConfig,
    where: str,
    reference: Trajectory | None = None,
    calibration_truth: CalibrationTruth | None = None,
    metadata: Mapping[str, Any] | None = None,
    record_time_is_arrival: bool = True,
) -> Log:
    """Assemble a Log from per-topic rows (from a bag or from the simulator).

    Sources whose reading dropped samples list the counts, by reason, in
    ``metadata["dropped"]`` ({source: {reason: count}}; absent when nothing was dropped).
    record_time_is_arrival: see ``series_from_rows_with_report``.
    """
    sources: dict[str, SourceSeries] = {}
    dropped: dict[str, dict[str, int]] = {}
    for spec in check_topic_map(topic_map, robot, where):
        rows = rows_by_topic.get(spec.topic)
        if rows is None:
            raise LogError(f"{where}: no topic {spec.topic} (source {spec.name}); it has "
                           f"{', '.join(sorted(rows_by_topic)) or 'no topics'}")
        series, report = series_from_rows_with_report(rows, spec, robot, where, record_time_is_arrival)
        sources[spec.name] = series
        if report.dropped:
            dropped[spec.name] = dict(report.dropped)
    meta = dict(metadata or {})
    if dropped:  # only when something was dropped: {source: {reason: count}}
        meta["dropped"] = dropped
    return Log(name, sources, reference, calibration_truth, meta)
