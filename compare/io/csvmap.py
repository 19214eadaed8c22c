"""Column maps: how text/CSV files hold a log (a topic map with ``format: csv``), parsed strictly.

A column map says, per source of the robot config, which file, which lines,
which columns and which units hold its samples::

    format: csv
    crop: true                         # keep the time span every file covers (default false)
    sources:
      encoders:
        file: "{log}_Input.txt"        # {log}: the log path as given; a relative path without it
                                       # is relative to the log's folder
        line_type: odom2               # optional: only the lines whose first field is this tag
        time: 2                        # column of the stamp: from 1 (the tag is column 1), or a
                                       # header name when header: true
        columns: {v: 3, w: 5}          # the kind's value roles (below)
        units: {time: s, v: m/s, w: rad/s}   # optional; SI by default; time: s, ms, us, ns, or iso8601
                                       # (date-times, "2024-05-01 12:00:00.25", UTC without an offset)
        covariance: {v: 6, w: 8}       # optional: columns of the roles' variances (covariance_is: sigma
                                       # for standard deviations), in the roles' units squared
      map_pose:
        from_reference: {rate_hz: 5.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02, seed: 0}
    reference:                         # optional ground truth: roles x, y, yaw (or x, y: below)
      file: "{log}_GT.txt"
      parts:                           # lines of several types joined on their (equal) stamps
        - {line_type: point2, time: 2, columns: {x: 3, y: 4}}
        - {line_type: angle, time: 2, columns: {yaw: 3}}

Per source or part, besides: ``delimiter`` (``whitespace``, the default, or
one character such as ``","``; the top level may set it, and ``comment`` (default
``#``) and ``header`` (default false), for every file), ``fields`` (the exact
number of fields a line must have), and ``arrival`` (a column of arrival
times, in ``units.arrival``, default the time unit: the samples'
``t_arrival_s``; an arrival before its stamp is an error). ``parts`` lists
parts whose keys default to the source's own.

Roles by kind (one set per source):

- ``encoders``: ``right, left`` wheel speeds [rad/s, deg/s, rpm], or the
  wheels' linear speeds [m/s, cm/s, mm/s, km/h] divided by the robot config's
  nominal radii into the rates the encoders measured (so the EKF's radius
  states calibrate them as any encoder's); or ``v, w``,
  a body twist [m/s, cm/s, mm/s, km/h; rad/s, deg/s], turned into nominal wheel
  speeds with ``DiffDriveModel.wheel_speeds_from_body`` (the nav_msgs/Odometry
  converter's own arithmetic; option ``track_width_m``, default the robot's),
  covariance propagated;
- ``gyro``: ``w``, the yaw rate [rad/s, deg/s];
- ``gnss``: ``x, y`` already local [m, cm, mm], in the ENU frame (``frame: enu``,
  the default: the robot config's ``T_work_enu`` applies, as for NavSatFix) or in
  the working frame (``frame: work``); or ``lat, lon`` [deg] with optional ``alt``
  [m], through the NavSatFix converter's geodesy (option ``datum:
  {lat_deg, lon_deg, alt_m}``, default the first fix); the covariance roles of
  lat/lon are their variances in m^2 (north, east);
- ``pose``: ``x, y`` [m, cm, mm], ``yaw`` [rad, deg] (wrapped to [-pi, pi));
- a ``pose`` or ``gnss`` source can instead be made from the reference with
  ``from_reference: {rate_hz, sigma_xy_m, sigma_yaw_rad, seed}``: the first
  reference sample at or after each time of a rate_hz grid, plus seeded
  Gaussian noise (``numpy.random.default_rng(seed)``), its covariance that noise
  (rate_hz at most 1 kHz).

A reference of ``x, y`` only (a total station, an RTK track) is scored on
position only, as a GNSS reference is: no yaw error, RPE or pose NEES. Its
``Trajectory`` has ``yaw_known`` false and, for drawing, the direction of
travel as yaw (``heading_from_motion``); a pose made ``from_reference`` needs
the reference's yaw (a gnss one does not).

Reading rules, as for bags: rows are sorted by stamp; a non-finite row, an
exact duplicate and a repeated stamp with another value (the first row is
kept) are dropped with a warning and counted in ``Log.metadata["dropped"]``;
a missing or empty file, a delimiter that does not split the file, a short
line, a field that is not a number or an unknown unit is an error naming the
file, the line and the column (``compare.io.texttable``). A time column whose
median period is 20 times off the robot config's rate of its source, or
(without a rate to check, as for the reference) whose span is 20 times off the
others' while another time unit would fit, is warned about with the numbers
(the likeliest mistake: ``units.time``). Robot-config sources the map
does not name are absent; map sources the robot config lacks are skipped with
a warning. The reader is ``compare.io.csvlog``; the MRCLAM reader
(``compare.io.textlog``) is a column map built in code.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compare.io.config import load_yaml, plain
from compare.io.converters import Datum, _parse_navsatfix
from compare.io.texttable import WHITESPACE, Column
from fusion.config import as_bool, as_float, as_mapping, check_keys
from fusion.errors import ConfigError

FORMAT = "csv"
#: the time "unit" of a column of ISO 8601 date-times ("2024-05-01 12:00:00.25"; UTC without an offset)
ISO8601 = "iso8601"

# --------------------------------------------------------------------------- units and roles

UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, ISO8601: 1.0},  # iso8601: date-times, read as Unix s
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "speed": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3, "km/h": 1.0 / 3.6},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "rate": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0},
    "degrees": {"deg": 1.0},
}
#: the quantities a role may be given in (its unit says which): wheel speeds as angular rates, or as the
#: wheels' linear speeds, divided by the robot's nominal radii (so its radius states act on them)
ROLE_QUANTITIES: dict[str, tuple[str, ...]] = {
    "time": ("time",), "arrival": ("time",), "right": ("rate", "speed"), "left": ("rate", "speed"),
    "v": ("speed",), "w": ("rate",), "x": ("length",), "y": ("length",), "alt": ("length",), "yaw": ("angle",),
    "lat": ("degrees",), "lon": ("degrees",)}
#: value roles per kind: the sets a source may give (in this order in z)
KIND_ROLES: dict[str, tuple[tuple[str, ...], ...]] = {
    "encoders": (("right", "left"), ("v", "w")),
    "gyro": (("w",),),
    "gnss": (("x", "y"), ("lat", "lon"), ("lat", "lon", "alt")),
    "pose": (("x", "y", "yaw"),),
}
#: the reference's role sets: a pose, or a position only (scored on position; see ``heading_from_motion``)
REFERENCE_ROLES: tuple[tuple[str, ...], ...] = (("x", "y", "yaw"), ("x", "y"))
FROM_REFERENCE_KINDS = ("pose", "gnss")
#: the covariance of lat/lon is given in metres (m^2), not in the roles' unit
COVARIANCE_IN_METRES = ("lat", "lon")
#: a from_reference source above this rate [Hz] is a config error (no pose or fix source runs faster)
MAX_FROM_REFERENCE_RATE_HZ = 1000.0


# --------------------------------------------------------------------------- the map


@dataclass(frozen=True)
class TablePart:
    """Where one table of samples is: file template, line filter, stamp/value/covariance/arrival columns."""

    file: str
    time: Column
    columns: Mapping[str, Column]
    covariance: Mapping[str, Column] = field(default_factory=dict)
    arrival: Column | None = None
    line_type: str | None = None
    fields: int | None = None
    delimiter: str = WHITESPACE
    comment: str = "#"
    header: bool = False

    def to_mapping(self) -> dict[str, Any]:
        d: dict[str, Any] = {"file": self.file, "time": self.time, "columns": dict(self.columns)}
        for key in ("line_type", "fields", "arrival"):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        if self.covariance:
            d["covariance"] = dict(self.covariance)
        d.update(delimiter=self.delimiter, comment=self.comment, header=self.header)
        return d


@dataclass(frozen=True)
class FromReference:
    """A source made by sub-sampling the reference at rate_hz [Hz] plus seeded noise [m, rad]."""

    rate_hz: float = 5.0
    sigma_xy_m: float = 0.05
    sigma_yaw_rad: float = 0.02
    seed: int = 0


@dataclass(frozen=True)
class CsvSource:
    """One source (or the reference) of a column map: its parts (joined on stamps), units, options."""

    name: str
    parts: tuple[TablePart, ...] = ()
    units: Mapping[str, str] = field(default_factory=dict)
    covariance_is: str = "variance"
    track_width_m: float | None = None
    frame: str = "enu"
    datum: Datum | None = None
    from_reference: FromReference | None = None

    @property
    def roles(self) -> tuple[str, ...]:
        return tuple(r for p in self.parts for r in p.columns)

    def to_mapping(self) -> dict[str, Any]:
        if self.from_reference is not None:
            return {"from_reference": dataclasses.asdict(self.from_reference)}
        d: dict[str, Any] = {"parts": [p.to_mapping() for p in self.parts]}
        if self.units:
            d["units"] = dict(self.units)
        d["covariance_is"] = self.covariance_is
        if self.track_width_m is not None:
            d["track_width_m"] = self.track_width_m
        if "x" in self.roles:
            d["frame"] = self.frame
        if self.datum is not None:
            d["datum"] = dataclasses.asdict(self.datum)
        return d


@dataclass(frozen=True)
class CsvLogMap:
    """A column map: the sources (by robot-config name), the optional reference, cropping."""

    sources: Mapping[str, CsvSource]
    reference: CsvSource | None = None
    crop: bool = False
    path: str = ""

    def to_mapping(self) -> dict[str, Any]:
        """The map in the YAML layout (loadable again with ``from_mapping``; parts spelled out)."""
        d: dict[str, Any] = {"format": FORMAT, "crop": self.crop,
                             "sources": {n: s.to_mapping() for n, s in self.sources.items()}}
        if self.reference is not None:
            d["reference"] = self.reference.to_mapping()
        return plain(d)

    @classmethod
    def from_mapping(cls, data: Any, where: str = "column map") -> CsvLogMap:
        data = as_mapping(data, where)
        check_keys(data, {"format", "sources", "reference", "crop", "delimiter", "comment", "header"},
                   {"format", "sources"}, where)
        if data["format"] != FORMAT:
            raise ConfigError(f"{where}: format must be {FORMAT!r} for a column map, got {data['format']!r}")
        defaults = {k: data[k] for k in ("delimiter", "comment", "header") if k in data}
        sources_map = as_mapping(data["sources"], f"{where}: sources")
        if not sources_map:
            raise ConfigError(f"{where}: sources must name at least one source")
        sources = {str(n): _parse_source(str(n), s, defaults, f"{where}: sources.{n}") for n, s in sources_map.items()}
        reference = None
        if data.get("reference") is not None:
            reference = _parse_source("reference", data["reference"], defaults, f"{where}: reference")
            if reference.from_reference is not None:
                raise ConfigError(f"{where}: reference.from_reference: the reference cannot be made from itself")
            check_roles(reference, REFERENCE_ROLES, f"{where}: reference")
        for name, s in sources.items():
            if s.from_reference is not None and reference is None:
                raise ConfigError(f"{where}: sources.{name}.from_reference needs a reference")
        crop = as_bool(data["crop"], f"{where}: crop") if "crop" in data else False
        return cls(sources, reference, crop, where)


_PART_KEYS = {"file", "time", "columns", "covariance", "arrival", "line_type", "fields", "delimiter", "comment",
              "header"}
_SOURCE_KEYS = _PART_KEYS | {"parts", "units", "covariance_is", "track_width_m", "frame", "datum", "from_reference"}


def _parse_column(value: Any, where: str, header: bool) -> Column:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ConfigError(f"{where} must be a column number (from 1) or a header name, got {value!r}")
    if isinstance(value, int):
        if value < 1:
            raise ConfigError(f"{where}: columns count from 1, got {value}")
        return value
    if not header:
        raise ConfigError(f"{where}: column {value!r} by name needs header: true (else give its number, from 1)")
    return value


def _parse_part(data: Mapping[str, Any], where: str) -> TablePart:
    check_keys(data, _PART_KEYS, {"file", "time", "columns"}, where)
    header = as_bool(data.get("header", False), f"{where}.header")
    file = data["file"]
    if not isinstance(file, str) or not file:
        raise ConfigError(f"{where}.file must be a non-empty path template, got {file!r}")
    delimiter = data.get("delimiter", WHITESPACE)
    if not (delimiter == WHITESPACE or (isinstance(delimiter, str) and len(delimiter) == 1)):
        raise ConfigError(f"{where}.delimiter must be {WHITESPACE!r} or one character, got {delimiter!r}")
    comment = data.get("comment", "#")
    if not isinstance(comment, str):
        raise ConfigError(f"{where}.comment must be a string (the prefix of comment lines), got {comment!r}")
    columns_map = as_mapping(data["columns"], f"{where}.columns")
    if not columns_map:
        raise ConfigError(f"{where}.columns must name at least one value column")
    columns = {str(r): _parse_column(c, f"{where}.columns.{r}", header) for r, c in columns_map.items()}
    cov_map = as_mapping(data.get("covariance") or {}, f"{where}.covariance")
    covariance = {}
    for role, col in cov_map.items():
        if role not in columns:
            raise ConfigError(f"{where}.covariance.{role}: not a value role of this part ({', '.join(columns)})")
        covariance[str(role)] = _parse_column(col, f"{where}.covariance.{role}", header)
    arrival = None if data.get("arrival") is None else _parse_column(data["arrival"], f"{where}.arrival", header)
    line_type = data.get("line_type")
    if line_type is not None and (not isinstance(line_type, str) or not line_type):
        raise ConfigError(f"{where}.line_type must be a non-empty string (a line's first field), got {line_type!r}")
    fields = data.get("fields")
    if fields is not None and (isinstance(fields, bool) or not isinstance(fields, int) or fields < 1):
        raise ConfigError(f"{where}.fields must be a positive integer, got {fields!r}")
    return TablePart(file, _parse_column(data["time"], f"{where}.time", header), columns, covariance, arrival,
                     line_type, fields, delimiter, comment, header)


def _parse_source(name: str, data: Any, defaults: Mapping[str, Any], where: str) -> CsvSource:
    data = as_mapping(data, where)
    check_keys(data, _SOURCE_KEYS, set(), where)
    if "from_reference" in data:
        others = sorted(set(data) - {"from_reference"})
        if others:
            raise ConfigError(f"{where}: from_reference takes no other keys (got {', '.join(others)})")
        fr = as_mapping(data["from_reference"], f"{where}.from_reference")
        check_keys(fr, {"rate_hz", "sigma_xy_m", "sigma_yaw_rad", "seed"}, set(), f"{where}.from_reference")
        values: dict[str, Any] = {}
        for key in ("rate_hz", "sigma_xy_m", "sigma_yaw_rad"):
            if key in fr:
                v = as_float(fr[key], f"{where}.from_reference.{key}")
                if not (math.isfinite(v) and (v > 0 if key == "rate_hz" else v >= 0)):
                    raise ConfigError(f"{where}.from_reference.{key} must be a {'positive' if key == 'rate_hz' else 'non-negative'} "
                                      f"number, got {v!r}")
                if key == "rate_hz" and v > MAX_FROM_REFERENCE_RATE_HZ:
                    raise ConfigError(f"{where}.from_reference.rate_hz {v:g} Hz is above "
                                      f"{MAX_FROM_REFERENCE_RATE_HZ:g} Hz (a pose or fix source sub-sampled from "
                                      "the reference runs at most that fast)")
                values[key] = v
        if "seed" in fr:
            if isinstance(fr["seed"], bool) or not isinstance(fr["seed"], int) or fr["seed"] < 0:
                raise ConfigError(f"{where}.from_reference.seed must be a non-negative integer, got {fr['seed']!r}")
            values["seed"] = fr["seed"]
        return CsvSource(name, from_reference=FromReference(**values))
    own = {k: v for k, v in data.items() if k in _PART_KEYS}
    base = dict(defaults) | own
    if "parts" in data:
        items = data["parts"]
        if not isinstance(items, list) or not items:
            raise ConfigError(f"{where}.parts must be a non-empty list of parts")
        parts = tuple(_parse_part(base | dict(as_mapping(p, f"{where}.parts[{i}]")), f"{where}.parts[{i}]")
                      for i, p in enumerate(items))
    else:
        parts = (_parse_part(base, where),)
    seen: dict[str, int] = {}
    for i, p in enumerate(parts):
        for role in p.columns:
            if role in seen:
                raise ConfigError(f"{where}: role {role!r} is given by two parts ({seen[role]} and {i})")
            seen[role] = i
    units = {str(k): v for k, v in as_mapping(data.get("units") or {}, f"{where}.units").items()}
    roles_here = ["time", *seen] + (["arrival"] if any(p.arrival is not None for p in parts) else [])
    for role, unit in units.items():
        quantities = ROLE_QUANTITIES.get(role)
        if quantities is None or role not in roles_here:
            by_column = [r for p in parts for r, c in [("time", p.time), *p.columns.items(), ("arrival", p.arrival)]
                         if c == role]
            hint = (f"; units are keyed by role, and {role!r} is the column of role {by_column[0]}" if by_column
                    else "")
            raise ConfigError(f"{where}.units.{role}: not a role of this source ({', '.join(roles_here)}){hint}")
        if not any(unit in UNITS[q] for q in quantities):
            known = "; ".join(f"{q} units{' (through the robot config wheel radii)' if q == 'speed' and len(quantities) > 1 else ''}: "
                              f"{', '.join(UNITS[q])}" for q in quantities)
            raise ConfigError(f"{where}.units.{role}: unknown unit {unit!r}; {known}")
    covariance_is = data.get("covariance_is", "variance")
    if covariance_is not in ("variance", "sigma"):
        raise ConfigError(f"{where}.covariance_is must be variance or sigma, got {covariance_is!r}")
    track = None
    if data.get("track_width_m") is not None:
        track = as_float(data["track_width_m"], f"{where}.track_width_m")
        if not (math.isfinite(track) and track > 0):
            raise ConfigError(f"{where}.track_width_m must be a positive number of metres, got {track!r}")
    frame = data.get("frame", "enu")
    if frame not in ("enu", "work"):
        raise ConfigError(f"{where}.frame must be enu or work, got {frame!r}")
    datum = _parse_navsatfix({"datum": data["datum"]}, where).datum if data.get("datum") is not None else None
    return CsvSource(name, parts, units, covariance_is, track, frame, datum)


def source_files(source: CsvSource) -> str:
    return "from the reference" if source.from_reference is not None else ", ".join(p.file for p in source.parts)


def check_roles(source: CsvSource, allowed: Sequence[tuple[str, ...]], where: str) -> tuple[str, ...]:
    roles = set(source.roles)
    for option in allowed:
        if roles == set(option):
            return option
    raise ConfigError(f"{where}.columns: roles {', '.join(sorted(roles))} do not make a source of this kind; "
                      f"give one of: {'; '.join(', '.join(o) for o in allowed)}")


def load_csv_map(path: str | Path) -> CsvLogMap:
    return CsvLogMap.from_mapping(load_yaml(path), where=str(path))


def unit_factor(source: CsvSource, role: str) -> float:
    """The factor to SI of a role's unit (SI by default, degrees for lat/lon; arrival defaults to time's)."""
    unit = source.units.get(role)
    if unit is None and role == "arrival":
        unit = source.units.get("time")
    if unit is None:
        return 1.0
    return next(UNITS[q][unit] for q in ROLE_QUANTITIES[role] if unit in UNITS[q])


def date_roles(source: CsvSource) -> frozenset[str]:
    """The time roles (time, arrival) of a source given as ISO 8601 date-times."""
    unit = source.units.get("time")
    arrival = source.units.get("arrival", unit)
    return frozenset(r for r, u in (("time", unit), ("arrival", arrival)) if u == ISO8601)


def is_linear_wheel_speed(source: CsvSource, role: str) -> bool:
    """A wheel-speed role given as the wheel's linear speed (a speed unit such as m/s) rather than a rate."""
    return role in ("right", "left") and source.units.get(role) in UNITS["speed"]
