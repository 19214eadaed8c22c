"""Text/CSV logs read through a column map (``compare.io.csvmap``): files to a ``Log``.

Per source: its parts' columns read (``compare.io.texttable``), scaled to SI,
cleaned, joined on equal stamps, checked (arrival not before the stamp, the
time column's rate and span plausible for its unit), optionally cropped to
the span every file covers, and converted by kind with the bag converters'
own arithmetic; sources ``from_reference`` sub-sampled from the reference.
The format, the roles and the reading rules are ``compare.io.csvmap``'s docstring.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.config import load_robot_config
from compare.io.converters import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_FIX,
    NavSatFixOptions,
    OdometryOptions,
    TopicRows,
    converter_for,
)
from compare.io.csvmap import (
    COVARIANCE_IN_METRES,
    FORMAT,
    FROM_REFERENCE_KINDS,
    ISO8601,
    KIND_ROLES,
    UNITS,
    CsvLogMap,
    CsvSource,
    FromReference,
    TablePart,
    check_roles,
    date_roles,
    is_linear_wheel_speed,
    load_csv_map,
    source_files,
    unit_factor,
)
from compare.io.source_spec import SourceSpec
from compare.io.texttable import Column, clean_rows, read_columns, split_lines
from compare.log import Log, SourceSeries, Trajectory
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LogError

logger = logging.getLogger(__name__)

__all__ = ["FORMAT", "CsvLogMap", "CsvSource", "FromReference", "TablePart", "heading_from_motion", "load_csv_map",
           "part_stamps", "read_csv_log", "read_csv_reference", "resolve_file", "subsample_times"]

#: an arrival earlier than its stamp by more than this [s] is an error (less is float rounding of units)
ARRIVAL_TOLERANCE_S = 1e-6
#: a time column whose rate is this factor off the robot config's rate of its source, or whose span is this
#: factor shorter than the longest table's, is warned about as a probable wrong unit
TIME_SCALE_FACTOR = 20.0
#: at most this many grid times for a from_reference source (a guard against a rate or time unit off by 1e6)
MAX_FROM_REFERENCE_SAMPLES = 1e8
#: the path length [m] over which a position-only reference's direction of travel is taken
HEADING_BASELINE_M = 0.05


# --------------------------------------------------------------------------- from the reference


def subsample_times(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the first sample at or after each time of a rate_hz grid starting at t[0]."""
    if not rate_hz > 0:
        raise LogError(f"pose rate must be positive, got {rate_hz!r}")
    grid = t[0] + np.arange(0.0, t[-1] - t[0] + 1e-9, 1.0 / rate_hz)
    idx = np.unique(np.searchsorted(t, grid - 1e-9, side="left"))
    return idx[idx < t.size]


# --------------------------------------------------------------------------- reading a source's table


def resolve_file(template: str, log_path: Path) -> Path:
    """A part's file: {log} replaced by the log path; a relative result without {log} is relative to the
    log's folder (the log path itself when it is a folder, else its parent)."""
    if "{log}" in template:
        return Path(template.replace("{log}", str(log_path)))
    p = Path(template)
    if p.is_absolute():
        return p
    return (log_path if log_path.is_dir() else log_path.parent) / p


@dataclass
class _Table:
    """A source's samples after parsing, cleaning and joining: t (N,), values by role, variances, arrival."""

    t: np.ndarray
    values: dict[str, np.ndarray]
    variance: dict[str, np.ndarray]
    arrival: np.ndarray | None
    files: list[str]
    dropped: dict[str, int]


def _read_source_table(source: CsvSource, log_path: Path, cache: dict, where: str) -> _Table:
    joined: _Table | None = None
    for k, part in enumerate(source.parts):
        path = resolve_file(part.file, log_path)
        if not path.is_file():
            raise LogError(f"{path}: no such file ({where}{f' part {k}' if len(source.parts) > 1 else ''}; "
                           f"file: {part.file!r})")
        key = (str(path), part.delimiter, part.comment, part.header)
        if key not in cache:
            cache[key] = split_lines(path, part.delimiter, part.comment, part.header)
        wanted: list[tuple[str, Column]] = [("time", part.time)]
        wanted += [(r, c) for r, c in part.columns.items()]
        wanted += [(f"{r} covariance", c) for r, c in part.covariance.items()]
        if part.arrival is not None:
            wanted.append(("arrival", part.arrival))
        label = f"{path}" + (f" ({part.line_type} lines)" if part.line_type else "")
        data = read_columns(cache[key], wanted, part.line_type, part.fields, part.delimiter, where,
                            date_roles(source))
        names = tuple(n for n, _ in wanted)
        data, dropped = clean_rows(data, label, names)
        t = _scaled(data[:, 0], unit_factor(source, "time"))
        cols = {n: data[:, j] for j, n in enumerate(names)}
        values = {r: _scaled(cols[r], unit_factor(source, r)) for r in part.columns}
        variance = {}
        for r in part.covariance:
            c = cols[f"{r} covariance"]
            scale = 1.0 if r in COVARIANCE_IN_METRES else unit_factor(source, r)
            c = c * c if source.covariance_is == "sigma" else c
            variance[r] = _scaled(c, scale * scale)
        arrival = None if part.arrival is None else _scaled(cols["arrival"], unit_factor(source, "arrival"))
        if arrival is not None:
            _check_arrival(t, arrival, part, f"{label} ({where})")
        table = _Table(t, values, variance, arrival, [str(path)], dropped)
        joined = table if joined is None else _join(joined, table, where)
    assert joined is not None
    return joined


def _column_text(col: Column) -> str:
    return f"column {col}" if isinstance(col, int) else f"column {col!r}"


def _check_arrival(t: np.ndarray, arrival: np.ndarray, part: TablePart, where: str) -> None:
    """An arrival before its stamp (beyond float rounding) is a LogError: the column or its unit is wrong."""
    early = arrival < t - ARRIVAL_TOLERANCE_S
    if np.any(early):
        i = int(np.argmax(early))
        raise LogError(f"{where}: {_column_text(part.arrival or 0)} (arrival): {int(np.count_nonzero(early))} of "
                       f"{t.size} rows arrive before their stamp ({_column_text(part.time)}), the first stamped "
                       f"{t[i]:.6f} s arriving {arrival[i]:.6f} s ({t[i] - arrival[i]:.6g} s early); a sample "
                       "cannot arrive before it was measured: is it the right column, in the right unit "
                       "(units.arrival, default units.time)?")


def part_stamps(source: CsvSource, part: TablePart, log_path: str | Path) -> tuple[Path, np.ndarray]:
    """(file, stamps [s] of the part's lines in file order, before any cleaning): what ``locbench inspect``
    reports per part."""
    path = resolve_file(part.file, Path(log_path))
    if not path.is_file():
        raise LogError(f"{path}: no such file (file: {part.file!r})")
    lines = split_lines(path, part.delimiter, part.comment, part.header)
    t = read_columns(lines, [("time", part.time)], part.line_type, dates=date_roles(source))[:, 0]
    return path, _scaled(t, unit_factor(source, "time"))


def _scaled(x: np.ndarray, factor: float) -> np.ndarray:
    return x if factor == 1.0 else x * factor


def _join(a: _Table, b: _Table, where: str) -> _Table:
    """Rows of a and b with equal stamps; the unmatched rows of either are dropped and counted."""
    common, ia, ib = np.intersect1d(a.t, b.t, assume_unique=True, return_indices=True)
    dropped = dict(a.dropped)
    for k, v in b.dropped.items():
        dropped[k] = dropped.get(k, 0) + v
    unmatched = (a.t.size - common.size) + (b.t.size - common.size)
    if unmatched:
        logger.warning("%s: %d rows without a row of equal stamp in the other part(s) (%s); dropped", where,
                       unmatched, ", ".join(b.files))
        dropped["no matching stamp in another part"] = unmatched
    if common.size == 0:
        raise LogError(f"{where}: its parts ({', '.join(a.files + b.files)}) share no stamp")
    arrival = a.arrival[ia] if a.arrival is not None else (None if b.arrival is None else b.arrival[ib])
    return _Table(common, {r: v[ia] for r, v in a.values.items()} | {r: v[ib] for r, v in b.values.items()},
                  {r: v[ia] for r, v in a.variance.items()} | {r: v[ib] for r, v in b.variance.items()},
                  arrival, a.files + b.files, dropped)


def _period_s(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(np.median(dt)) if dt.size else float("nan")


def _better_time_unit(source: CsvSource, off_by: float) -> str | None:
    """The time unit that brings ``off_by`` (how many times too fast, or too short, the column reads in its
    declared unit) nearest to 1, if it beats the declared unit by more than TIME_SCALE_FACTOR."""
    declared = unit_factor(source, "time")
    best, best_err = None, abs(math.log(off_by))
    for unit, factor in UNITS["time"].items():
        if unit == ISO8601:
            continue
        err = abs(math.log(off_by * declared / factor))
        if err < best_err - math.log(TIME_SCALE_FACTOR):
            best, best_err = unit, err
    return best


def _times(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def _rate_ratio(name: str, table: _Table, robot: RobotConfig) -> float | None:
    """The table's median rate over the rate the robot config gives its source (None: no configured rate)."""
    period = _period_s(table.t)
    rate = robot.sources[name].rate_hz if name in robot.sources else None
    return None if rate is None or not math.isfinite(period) else (1.0 / period) / rate


def _check_time_scales(tables: Mapping[str, tuple[CsvSource, _Table]], robot: RobotConfig, where: str) -> None:
    """Warn about a time column whose median period is far off its source's configured rate, or (for a table
    without a rate to check) whose span is far from the others' while another time unit would fit: the unit of
    a time column is the likeliest mistake of a map."""
    spans = {n: float(tb.t[-1] - tb.t[0]) for n, (_, tb) in tables.items() if tb.t.size > 1}
    ratios = {n: _rate_ratio(n, tables[n][1], robot) for n in spans}
    trusted = [n for n, r in ratios.items() if r is not None and 1.0 / TIME_SCALE_FACTOR <= r <= TIME_SCALE_FACTOR]
    for name in spans:
        source, table = tables[name]
        if name in trusted:
            continue
        problems, off = [], None
        ratio = ratios[name]
        if ratio is not None:
            period = _period_s(table.t)
            problems.append(f"a median period of {period:.6g} s ({1.0 / period:.6g} Hz), {_times(ratio)} times the "
                            f"{robot.sources[name].rate_hz:g} Hz robot {robot.name} configures for {name}")
            off = ratio
        others = [n for n in (trusted or spans) if n != name]
        if others and spans[name] > 0:
            base = max(others, key=lambda n: spans[n])
            span_ratio = spans[name] / spans[base]
            if not 1.0 / TIME_SCALE_FACTOR <= span_ratio <= TIME_SCALE_FACTOR:
                how = (f"{_times(1.0 / span_ratio)} times shorter" if span_ratio < 1
                       else f"{_times(span_ratio)} times longer")
                problems.append(f"a span of {spans[name]:.6g} s, {how} than the {spans[base]:.6g} s of "
                                f"{', '.join(tables[base][1].files)}")
                off = 1.0 / span_ratio if off is None else off
        if off is None:
            continue
        better = _better_time_unit(source, off)
        if ratio is None and better is None:
            continue  # only a span unlike the others', and no unit would fit: a source that ran briefly
        unit = source.units.get("time")
        declared = f"declared in {unit!r}" if unit else "in 's' (the default)"
        label = f"{where}: {'reference' if name == 'reference' else 'sources.' + name} ({', '.join(table.files)})"
        hint = f"; in {better!r} it would fit" if better else ""
        logger.warning("%s: its time column, %s, gives %s%s: is units.time right?", label, declared,
                       " and ".join(problems), hint)


def _crop_table(table: _Table, t0: float, t1: float) -> _Table:
    keep = (table.t >= t0) & (table.t <= t1)
    return _Table(table.t[keep], {r: v[keep] for r, v in table.values.items()},
                  {r: v[keep] for r, v in table.variance.items()},
                  None if table.arrival is None else table.arrival[keep], table.files, table.dropped)


# --------------------------------------------------------------------------- conversion by kind


def _converter_rows(table: _Table, msgtype: str, columns: dict[str, Any], topic: str) -> TopicRows:
    zeros = np.zeros(table.t.size, dtype=np.int64)
    return TopicRows(topic, msgtype, zeros, zeros, columns)


def _convert(name: str, kind: str, roles: tuple[str, ...], source: CsvSource, table: _Table, robot: RobotConfig,
             where: str) -> tuple[np.ndarray, np.ndarray | None, dict[str, int]]:
    """(z, cov or None, notes) of one source from its table, in SI units and the working frame."""
    n = table.t.size
    v, var = table.values, table.variance
    has_cov = bool(var)
    topic = ", ".join(table.files)
    if has_cov and set(var) != set(roles):
        raise ConfigError(f"{where}.covariance: give the variance of every role ({', '.join(roles)}) or none")

    def diag_cov(order: Sequence[str]) -> np.ndarray | None:
        if not has_cov:
            return None
        cov = np.zeros((n, len(order), len(order)))
        for j, r in enumerate(order):
            cov[:, j, j] = var[r]
        return cov

    if roles == ("v", "w"):  # a body twist: the nav_msgs/Odometry converter's arithmetic
        zero = np.zeros(n)
        tc = np.zeros((n, 36))
        if has_cov:
            tc[:, 0], tc[:, 35] = var["v"], var["w"]
        rows = _converter_rows(table, "nav_msgs/msg/Odometry", {
            "linear": np.column_stack([v["v"], zero, zero]), "angular": np.column_stack([zero, zero, v["w"]]),
            "twist_covariance": tc}, topic)
        spec = SourceSpec(name, topic, "nav_msgs/msg/Odometry", "header", OdometryOptions(source.track_width_m, has_cov))
        out = converter_for(spec.msgtype).convert(rows, spec.options, spec, robot, where)
        return np.asarray(out.z), out.cov, dict(out.notes)
    if roles[:2] == ("lat", "lon"):  # geodetic: the NavSatFix converter's geodesy and frames
        pc = np.zeros((n, 9))
        if has_cov:
            pc[:, 0], pc[:, 4] = var["lon"], var["lat"]  # ENU: east, north
        ctype = COVARIANCE_TYPE_DIAGONAL_KNOWN if has_cov else COVARIANCE_TYPE_UNKNOWN
        rows = _converter_rows(table, "sensor_msgs/msg/NavSatFix", {
            "status": np.full(n, STATUS_FIX, dtype=np.int64), "latitude": v["lat"], "longitude": v["lon"],
            "altitude": v.get("alt", np.zeros(n)), "position_covariance": pc,
            "position_covariance_type": np.full(n, ctype, dtype=np.int64)}, topic)
        opts = NavSatFixOptions(source.datum, has_cov, STATUS_FIX)
        spec = SourceSpec(name, topic, "sensor_msgs/msg/NavSatFix", "header", opts)
        out = converter_for(spec.msgtype).convert(rows, opts, spec, robot, where)
        return np.asarray(out.z), out.cov, dict(out.notes)
    if kind == "gnss":  # already local x, y
        z = np.column_stack([v["x"], v["y"]])
        cov = diag_cov(("x", "y"))
        if source.frame == "enu":
            T = robot.T_work_enu
            z = T.apply(z)
            if cov is not None:
                cov = np.einsum("ij,njk,lk->nil", T.rotation, cov, T.rotation)
        return z, cov, {}
    if kind == "pose":
        yaw = (v["yaw"] + math.pi) % (2 * math.pi) - math.pi
        return np.column_stack([v["x"], v["y"], yaw]), diag_cov(("x", "y", "yaw")), {}
    if kind == "encoders":  # right/left wheel speeds; linear ones [m/s] through the nominal radii [rad/s]
        g = robot.geometry
        radius = {"right": g.wheel_radius_right_m, "left": g.wheel_radius_left_m}
        scale = {r: 1.0 / radius[r] if is_linear_wheel_speed(source, r) else 1.0 for r in roles}
        z = np.column_stack([v[r] * scale[r] for r in roles])
        cov = diag_cov(roles)
        if cov is not None:
            cov = cov * np.outer([scale[r] for r in roles], [scale[r] for r in roles])
        return z, cov, {}
    # a gyro's yaw rate: the values as they are
    return np.column_stack([v[r] for r in roles]), diag_cov(roles), {}


def _from_reference(name: str, kind: str, spec: FromReference, ref: _Table, where: str) -> SourceSeries:
    grid = (ref.t[-1] - ref.t[0]) * spec.rate_hz
    if grid > MAX_FROM_REFERENCE_SAMPLES:
        raise LogError(f"{where}.from_reference: rate_hz {spec.rate_hz:g} over the reference's "
                       f"{ref.t[-1] - ref.t[0]:.6g} s makes {grid:.3g} grid times, more than "
                       f"{MAX_FROM_REFERENCE_SAMPLES:.0e}: lower the rate (or check the reference's time unit)")
    idx = subsample_times(ref.t, spec.rate_hz)
    ref_rate = 1.0 / _period_s(ref.t) if ref.t.size > 1 else float("inf")
    if spec.rate_hz > 1.5 * ref_rate:
        logger.warning("%s.from_reference: rate_hz %g is above the reference's own %.3g Hz: %d samples, one per "
                       "reference sample at most", where, spec.rate_hz, ref_rate, idx.size)
    rng = np.random.default_rng(spec.seed)
    columns = ["x", "y", "yaw"] if kind == "pose" else ["x", "y"]
    truth = np.column_stack([ref.values[c] for c in columns])
    sigma = np.array([spec.sigma_xy_m, spec.sigma_xy_m, spec.sigma_yaw_rad])[:len(columns)]
    z = truth[idx] + rng.standard_normal((idx.size, sigma.size)) * sigma
    if kind == "pose":
        z[:, 2] = (z[:, 2] + math.pi) % (2 * math.pi) - math.pi
    cov = None
    if np.all(sigma > 0):
        cov = np.broadcast_to(np.diag(sigma**2), (idx.size, sigma.size, sigma.size)).copy()
    return SourceSeries(name, kind, ref.t[idx], z, cov)


def heading_from_motion(xy: np.ndarray, baseline_m: float = HEADING_BASELINE_M) -> np.ndarray:
    """(N,) the direction of travel [rad] along a path (N, 2): the chord from baseline_m/2 of path behind each
    point to baseline_m/2 ahead (shorter at the ends), so a stop takes the direction it was passed in; zero
    on a path that never moves."""
    n = xy.shape[0]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    back = np.clip(np.searchsorted(s, s - baseline_m / 2, side="right") - 1, 0, n - 1)
    ahead = np.clip(np.searchsorted(s, s + baseline_m / 2, side="left"), 0, n - 1)
    d = xy[ahead] - xy[back]
    return np.where(s[ahead] > s[back], np.arctan2(d[:, 1], d[:, 0]), 0.0)


# --------------------------------------------------------------------------- the reader


def _trajectory(ref: _Table) -> Trajectory:
    xy = np.column_stack([ref.values["x"], ref.values["y"]])
    if "yaw" in ref.values:
        return Trajectory(ref.t, xy, ref.values["yaw"])
    # position only: scored on position; the direction of travel only for what needs a yaw to draw
    return Trajectory(ref.t, xy, heading_from_motion(xy), yaw_known=False)


def read_csv_reference(log_path: str | Path, column_map: CsvLogMap) -> tuple[Trajectory, dict[str, int]]:
    """(the map's reference alone, uncropped; its drops by reason): what ``locbench inspect`` checks."""
    if column_map.reference is None:
        raise ConfigError(f"{column_map.path or 'column map'}: no reference")
    ref = _read_source_table(column_map.reference, Path(log_path), {}, f"{column_map.path or 'column map'}: reference")
    return _trajectory(ref), dict(ref.dropped)


def _used_sources(cmap: CsvLogMap, robot: RobotConfig, where_map: str) -> dict[str, tuple[str, tuple[str, ...]]]:
    """{source: (kind, roles)} of the map's sources the robot config has (roles () when from_reference); the
    others skipped with a warning; a kind the map's roles cannot feed is a ConfigError."""
    used: dict[str, tuple[str, tuple[str, ...]]] = {}
    for src_name, src in cmap.sources.items():
        if src_name not in robot.sources:
            logger.warning("%s: column-map source %s (%s) is not configured for robot %s (its sources: %s); "
                           "skipped", where_map, src_name, source_files(src), robot.name, ", ".join(robot.sources))
            continue
        kind = robot.sources[src_name].kind
        w = f"{where_map}: sources.{src_name}"
        if src.from_reference is not None:
            if kind not in FROM_REFERENCE_KINDS:
                raise ConfigError(f"{w}.from_reference makes a pose or gnss source; {src_name} is of kind {kind!r}")
            if kind == "pose" and cmap.reference is not None and "yaw" not in cmap.reference.roles:
                raise ConfigError(f"{w}.from_reference: a pose source needs a reference with yaw; the reference "
                                  f"gives {', '.join(cmap.reference.roles)} (make {src_name} a gnss source, or add "
                                  "the reference's yaw)")
            used[src_name] = (kind, ())
        elif kind not in KIND_ROLES:
            raise ConfigError(f"{w}: a column map cannot feed a {kind!r} source (kinds: {', '.join(KIND_ROLES)})")
        else:
            used[src_name] = (kind, check_roles(src, KIND_ROLES[kind], w))
    if not used:
        raise ConfigError(f"{where_map}: none of its sources ({', '.join(cmap.sources)}) is configured for robot "
                          f"{robot.name} ({', '.join(robot.sources)})")
    return used


def _crop_all(tables: dict[str, _Table], ref: _Table | None) -> tuple[dict[str, _Table], _Table | None]:
    """The tables and reference cropped to the span every one of them covers (crop: true)."""
    every = [*tables.values(), *([ref] if ref is not None else [])]
    t0, t1 = max(t.t[0] for t in every), min(t.t[-1] for t in every)
    if not t1 > t0:
        files = sorted({f for t in every for f in t.files})
        raise LogError(f"{', '.join(files)}: their time spans do not overlap (crop: true)")
    return {n: _crop_table(t, t0, t1) for n, t in tables.items()}, None if ref is None else _crop_table(ref, t0, t1)


def read_csv_log(log_path: str | Path, column_map: CsvLogMap | str | Path, robot_config: RobotConfig | None = None,
                 name: str | None = None) -> Log:
    """A Log from text/CSV files through a column map (see the module docstring).

    log_path: what ``{log}`` in the map's file templates stands for (a stem
    such as ".../Lecture_Hall", a folder, or a file); name: the log's name
    (default the last component of log_path). robot_config: default the
    built-in yape. The map's sources the robot config lacks are skipped; a
    source whose kind the map's roles cannot feed is a ConfigError.
    """
    cmap = column_map if isinstance(column_map, CsvLogMap) else load_csv_map(column_map)
    robot = robot_config if robot_config is not None else load_robot_config()
    log_path = Path(log_path)
    where_map = cmap.path or "column map"
    used = _used_sources(cmap, robot, where_map)
    cache: dict = {}
    tables = {n: _read_source_table(cmap.sources[n], log_path, cache, f"{where_map}: sources.{n}")
              for n, (kind, roles) in used.items() if roles}
    ref = None if cmap.reference is None else _read_source_table(cmap.reference, log_path, cache,
                                                                  f"{where_map}: reference")
    _check_time_scales({n: (cmap.sources[n], t) for n, t in tables.items()}
                       | ({"reference": (cmap.reference, ref)} if cmap.reference is not None and ref is not None
                          else {}), robot, where_map)
    if cmap.crop:
        tables, ref = _crop_all(tables, ref)
    sources: dict[str, SourceSeries] = {}
    dropped: dict[str, dict[str, int]] = {}
    for src_name, (kind, roles) in used.items():
        src = cmap.sources[src_name]
        w = f"{where_map}: sources.{src_name}"
        if src.from_reference is not None:
            assert ref is not None
            sources[src_name] = _from_reference(src_name, kind, src.from_reference, ref, w)
            continue
        table = tables[src_name]
        if table.t.size == 0:
            raise LogError(f"{', '.join(table.files)} ({w}): no samples inside the span every file covers")
        z, cov, notes = _convert(src_name, kind, roles, src, table, robot, w)
        sources[src_name] = SourceSeries(src_name, kind, table.t, z, cov, table.arrival)
        if table.dropped or notes:
            dropped[src_name] = dict(table.dropped) | dict(notes)
    reference = None
    if ref is not None:
        reference = _trajectory(ref)
        if ref.dropped:
            dropped["reference"] = dict(ref.dropped)
    metadata: dict[str, Any] = {
        "source": FORMAT, "path": str(log_path), "column_map": cmap.path,
        "files": {n: t.files for n, t in tables.items()} | ({"reference": ref.files} if ref is not None else {}),
    }
    for src_name in used:
        fr = cmap.sources[src_name].from_reference
        if fr is not None:
            metadata.setdefault("from_reference", {})[src_name] = dataclasses.asdict(fr)
    if dropped:
        metadata["dropped"] = dropped
    return Log(name or log_path.name, sources, reference, None, metadata)
