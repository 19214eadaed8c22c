"""Benchmark suites: every listed real log, every estimator, three calibration settings, sliding windows.

A suite file (YAML, validated; errors name the file and key)::

    name: real                              # required
    description: the shared real logs
    estimators: [ekf, smoother, dead-reckoning, generic-ekf]   # optional (this default)
    calibrations: [none, selected, paper]   # optional (this default)
    windows: {duration_s: 130, step_s: 20, tuning_end_s: 220, margin_s: 5, max_windows: 10}  # defaults for logs
    logs:
      - name: husky                         # required, unique
        log: husky_test1.bag                # required: in the data folder ($LOCBENCH_DATA, else ../shared/data
                                            # beside the checkout), or absolute, or a sim spec
        robot: ../robots/husky.yaml         # required, relative to the suite file
        topics: ../sources/husky.yaml       # optional topic map or column map
        scenario: nominal                   # optional: a built-in name, or a YAML file relative to the suite
        windows: {step_s: 20}               # optional, over the suite's windows
        duration_s: 300                     # optional: crop the log to its first 300 s
        estimators: [ekf]                   # optional, instead of the suite's (e.g. no smoother on a long log)
        get: "robot_localization's test/test1.bag (see the data folder's README.md)"   # where to get it

Calibration settings: ``none`` (radii and bias fixed at nominal), ``selected``
(the robot config's committed ``estimator.calibrate``, chosen by ``locbench
tune --select-calibration``) and ``paper`` (radii and bias, the paper's); an
estimator that cannot calibrate runs with ``none`` only. Per log the cells
are a nominal run (its RMSE from the estimator's initialization on) and one
run per sliding window (``compare.studies.windows``: every absolute source
withheld, drift at the window's end; the log cropped a margin after the
window's end, since nothing later enters the drift). A fixed-lag smoother is
scored twice: its causal estimate and its smoothed one.

Cells run through the sweep machinery (``compare.studies.sweep.run_cells``):
each is stored under DIR/cells as it finishes, a rerun resumes, and any
executor (local processes, Dask) runs them. A log missing from the data
folder is skipped with a line saying where to get it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from compare.estimators import ESTIMATOR_NAMES, estimator_entry
from compare.harness.comparison import run_metadata
from compare.harness.runner import Progress
from compare.metrics.accuracy import DEFAULT_WARMUP_S
from compare.metrics.result import RunMetrics
from compare.studies.sweep import CELL_FORMAT, Cell, canonical_json, cell_id, run_cells
from compare.studies.windows import (
    Spread,
    WindowDrift,
    WindowSpec,
    WindowSummary,
    absolute_source_names,
    summarize_windows,
    window_scenario,
    window_starts,
)
from fusion.errors import ConfigError, LocbenchError
from fusion.state import DEFAULT_CALIBRATION, calibration_label

logger = logging.getLogger(__name__)

SUITE_KEYS = {"name", "description", "estimators", "calibrations", "windows", "logs"}
LOG_KEYS = {"name", "log", "robot", "topics", "scenario", "windows", "duration_s", "get", "estimators"}
WINDOW_KEYS = {"duration_s", "step_s", "tuning_end_s", "margin_s", "max_windows"}
CALIBRATIONS = ("none", "selected", "paper")
DEFAULT_ESTIMATORS = ("ekf", "smoother", "dead-reckoning", "generic-ekf")
#: the estimator whose calibration verdict a log gets (the paper's EKF)
VERDICT_ESTIMATOR = "ekf"


# --------------------------------------------------------------------------- the suite file


@dataclass(frozen=True)
class SuiteWindows:
    """Sliding windows of one log: the spec, and at most max_windows of them (None: all), evenly spread."""

    spec: WindowSpec
    max_windows: int | None = None


@dataclass(frozen=True)
class SuiteLog:
    """One log of a suite (paths resolved against the suite file; ``log`` as written)."""

    name: str
    log: str
    robot: Path
    windows: SuiteWindows
    topics: Path | None = None
    scenario: str = "nominal"
    duration_s: float | None = None
    get: str = ""
    estimators: tuple[str, ...] | None = None


@dataclass(frozen=True)
class BenchmarkSuite:
    """A validated suite file (see the module docstring)."""

    name: str
    logs: tuple[SuiteLog, ...]
    estimators: tuple[str, ...] = DEFAULT_ESTIMATORS
    calibrations: tuple[str, ...] = CALIBRATIONS
    description: str = ""
    source: str = "suite"

    @classmethod
    def from_mapping(cls, data: Any, where: str = "suite", base_dir: str | Path = ".") -> BenchmarkSuite:
        base = Path(base_dir)
        _check_keys(data, SUITE_KEYS, {"name", "logs"}, where)
        name = data["name"]
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ConfigError(f"{where}: name must be letters, digits, '_', '.', '-'; got {name!r}")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise ConfigError(f"{where}: description must be a string, got {description!r}")
        estimators = _names(data.get("estimators", list(DEFAULT_ESTIMATORS)), ESTIMATOR_NAMES, f"{where}: estimators")
        calibrations = _names(data.get("calibrations", list(CALIBRATIONS)), CALIBRATIONS, f"{where}: calibrations")
        defaults = data.get("windows", {}) or {}
        _check_keys(defaults, WINDOW_KEYS, set(), f"{where}: windows")
        logs = data["logs"]
        if not isinstance(logs, list) or not logs:
            raise ConfigError(f"{where}: logs must be a non-empty list of log entries")
        entries = tuple(_suite_log(item, defaults, f"{where}: logs[{i}]", base) for i, item in enumerate(logs))
        names = [e.name for e in entries]
        if len(set(names)) != len(names):
            raise ConfigError(f"{where}: logs: a name is given twice: {names!r}")
        return cls(name, entries, estimators, calibrations, description, where)


def with_max_windows(suite: BenchmarkSuite, max_windows: int) -> BenchmarkSuite:
    """The suite with at most max_windows sliding windows per log (ConfigError unless a positive integer)."""
    if isinstance(max_windows, bool) or not isinstance(max_windows, int) or max_windows < 1:
        raise ConfigError(f"--max-windows must be a positive integer, got {max_windows!r}")
    logs = tuple(replace(e, windows=replace(e.windows, max_windows=max_windows)) for e in suite.logs)
    return replace(suite, logs=logs)


def load_suite(path: str | Path) -> BenchmarkSuite:
    """Load and validate a suite file (paths inside are relative to the file)."""
    from compare.io.config import load_yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such benchmark suite file")
    return BenchmarkSuite.from_mapping(load_yaml(path), where=str(path), base_dir=path.parent)


def _check_keys(data: Any, allowed: set[str], required: set[str], where: str) -> None:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: must be a mapping, got {type(data).__name__}")
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(data))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")


def _names(value: Any, known: Sequence[str], where: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items or not all(isinstance(v, str) for v in items):
        raise ConfigError(f"{where} must be a non-empty list of names, got {value!r}")
    unknown = [v for v in items if v not in known]
    if unknown:
        raise ConfigError(f"{where}: unknown {', '.join(map(repr, unknown))}; known: {', '.join(known)}")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} lists a name twice: {items!r}")
    return tuple(items)


def _positive(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{where} must be a positive number, got {value!r}")
    return float(value)


def _string(item: Mapping, key: str, where: str, default: str | None = None) -> str | None:
    value = item.get(key, default)
    if value is not None and (not isinstance(value, str) or not value):
        raise ConfigError(f"{where}.{key} must be a non-empty string, got {value!r}")
    return value


def _windows(values: Mapping, where: str) -> SuiteWindows:
    _check_keys(values, WINDOW_KEYS, set(), where)
    kwargs = {}
    for key in ("duration_s", "step_s", "margin_s"):
        if key in values:
            kwargs[key] = _positive(values[key], f"{where}.{key}")
    if "tuning_end_s" in values:
        v = values["tuning_end_s"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
            raise ConfigError(f"{where}.tuning_end_s must be a non-negative number of seconds, got {v!r}")
        kwargs["tuning_end_s"] = float(v)
    limit = values.get("max_windows")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ConfigError(f"{where}.max_windows must be a positive integer, got {limit!r}")
    return SuiteWindows(WindowSpec(**kwargs), limit)


def _suite_log(item: Any, defaults: Mapping, where: str, base: Path) -> SuiteLog:
    _check_keys(item, LOG_KEYS, {"name", "log", "robot"}, where)
    name = _string(item, "name", where)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", str(name)):
        raise ConfigError(f"{where}.name must be letters, digits, '_', '.', '-'; got {name!r}")
    log = _string(item, "log", where)
    robot = base / str(_string(item, "robot", where))
    if not robot.is_file():
        raise ConfigError(f"{where}.robot: no such robot config {robot}")
    topics = _string(item, "topics", where)
    topics_path = None if topics is None else base / topics
    if topics_path is not None and not topics_path.is_file():
        raise ConfigError(f"{where}.topics: no such topic or column map {topics_path}")
    own = item.get("windows", {}) or {}
    _check_keys(own, WINDOW_KEYS, set(), f"{where}.windows")
    windows = _windows({**defaults, **own}, f"{where}.windows")
    duration = item.get("duration_s")
    estimators = None if "estimators" not in item else _names(item["estimators"], ESTIMATOR_NAMES,
                                                              f"{where}.estimators")
    return SuiteLog(str(name), str(log), robot, windows, topics_path, _scenario(item, where, base),
                    None if duration is None else _positive(duration, f"{where}.duration_s"),
                    _string(item, "get", where) or "", estimators)


def _scenario(item: Mapping, where: str, base: Path) -> str:
    """The log's scenario: a built-in name as written, or a YAML file resolved against the suite file."""
    from compare.scenarios.scenario import builtin_scenario_names

    value = str(_string(item, "scenario", where, "nominal"))
    if Path(value).suffix in (".yaml", ".yml"):
        path = base / value
        if not path.is_file():
            raise ConfigError(f"{where}.scenario: no such scenario file {path}")
        return str(path)
    names = builtin_scenario_names()
    if value not in names:
        raise ConfigError(f"{where}.scenario: {value!r} is neither a YAML file nor a built-in scenario "
                          f"({', '.join(names)})")
    return value


# --------------------------------------------------------------------------- where the logs are


def data_folder(data_dir: str | Path | None = None) -> Path:
    """The real logs' folder: data_dir, else $LOCBENCH_DATA, else ../shared/data beside the checkout."""
    if data_dir is not None:
        return Path(data_dir)
    override = os.environ.get("LOCBENCH_DATA")
    return Path(override) if override else Path(__file__).resolve().parents[2].parent / "shared" / "data"


def log_path(entry: SuiteLog, data_dir: Path) -> str | None:
    """The log's spec to open (a sim spec as written, a path in the data folder), or None when it is missing
    (a stem like mrclam/D6_R1 or tuc_slam/Lecture_Hall exists when files named STEM_* do)."""
    from compare.open_log import parse_sim_spec

    try:
        if parse_sim_spec(entry.log) is not None:
            return entry.log
    except LocbenchError:
        return entry.log  # a malformed sim spec: its cell says so
    path = Path(entry.log)
    path = path if path.is_absolute() else data_dir / path
    if path.exists() or any(path.parent.glob(f"{path.name}_*")):
        return str(path)
    return None


@dataclass(frozen=True)
class SkippedLog:
    """A suite log that was not run: its name, where it was looked for, and where to get it."""

    name: str
    looked_for: str
    get: str

    @property
    def message(self) -> str:
        where = f" ({self.get})" if self.get else ""
        return (f"{self.name}: skipped, {self.looked_for} not found; put the log there or set LOCBENCH_DATA to "
                f"the folder holding it (the data folder's README.md says where each log comes from){where}")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "looked_for": self.looked_for, "get": self.get, "message": self.message}


# --------------------------------------------------------------------------- cells


@dataclass(frozen=True)
class SuiteCell:
    """One cell of a suite: the sweep cell, its log's suite name, estimator, the calibration settings it
    stands for (``none`` and ``selected`` share a cell when the committed selection is none) and the start of
    its sliding window [s from the log start] (None: the nominal run)."""

    cell: Cell
    log: str
    estimator: str
    calibrations: tuple[str, ...]
    window_start_s: float | None


@dataclass(frozen=True)
class PreparedLog:
    """What the cells of one log were built from: its path, the committed calibration groups, the window
    starts run, and how many starts the windows allowed before max_windows."""

    entry: SuiteLog
    path: str
    selected: tuple[str, ...]
    starts_s: tuple[float, ...]
    possible_windows: int


def calibration_groups(setting: str, selected: Sequence[str]) -> tuple[str, ...]:
    """The groups a calibration setting (``CALIBRATIONS``) estimates, given the robot config's committed ones."""
    if setting == "none":
        return ()
    if setting == "selected":
        return tuple(selected)
    return tuple(DEFAULT_CALIBRATION)


def spread_starts(starts: Sequence[float], limit: int | None) -> list[float]:
    """At most ``limit`` of the starts, evenly spread over them (the first and the last kept)."""
    if limit is None or len(starts) <= limit:
        return list(starts)
    picks = np.unique(np.round(np.linspace(0, len(starts) - 1, limit)).astype(int))
    return [starts[i] for i in picks]


def suite_cells(suite: BenchmarkSuite, data_dir: Path) -> tuple[list[SuiteCell], list[PreparedLog], list[SkippedLog]]:
    """Every cell of the suite in order (log, window, estimator, calibration), the logs they come from, and the
    logs skipped because they are not in the data folder. ConfigError naming the suite entry when a robot
    config, topic map or scenario cannot be read."""
    cells: list[SuiteCell] = []
    prepared: list[PreparedLog] = []
    skipped: list[SkippedLog] = []
    by_id: dict[str, int] = {}
    for i, entry in enumerate(suite.logs):
        path = log_path(entry, data_dir)
        if path is None:
            skipped.append(SkippedLog(entry.name, str(data_dir / entry.log), entry.get))
            logger.warning(skipped[-1].message)
            continue
        try:
            log_cells, log_info = _log_cells(suite, entry, path)
        except LocbenchError as exc:
            raise ConfigError(f"{suite.source}: logs[{i}] ({entry.name}): {exc}") from None
        prepared.append(log_info)
        for sc in log_cells:
            if sc.cell.id in by_id:  # the same run under another calibration name
                k = by_id[sc.cell.id]
                cells[k] = replace(cells[k], calibrations=cells[k].calibrations + sc.calibrations)
                continue
            by_id[sc.cell.id] = len(cells)
            cells.append(replace(sc, cell=Cell(len(cells), sc.cell.id, sc.cell.description)))
    return cells, prepared, skipped


def _log_cells(suite: BenchmarkSuite, entry: SuiteLog, path: str) -> tuple[list[SuiteCell], PreparedLog]:
    from compare.harness.time_offsets import apply_time_offsets
    from compare.io.config import load_robot_config, robot_config_mapping
    from compare.io.topicmap import resolve_topic_map
    from compare.log import crop_log
    from compare.open_log import open_log
    from compare.scenarios.scenario import resolve_scenario

    robot = load_robot_config(entry.robot)
    topic_map = None if entry.topics is None else resolve_topic_map(entry.topics)
    opened = open_log(path, robot_config=robot, topic_map=topic_map)
    if entry.duration_s is not None:
        opened = crop_log(opened, entry.duration_s)
    opened = apply_time_offsets(opened, robot)
    base = resolve_scenario(entry.scenario)
    spec = entry.windows.spec
    possible = window_starts(opened, spec)
    starts = spread_starts(possible, entry.windows.max_windows)
    sources = absolute_source_names(opened)
    common = {"format": CELL_FORMAT, "sweep": f"benchmark:{suite.name}", "log": path, "log_template": entry.name,
              "seed": None, "options": {}, "parameters": {}, "rate_hz": robot.estimator.rate_hz,
              "warmup_s": DEFAULT_WARMUP_S, "robot": robot_config_mapping(robot),
              "topic_map": None if topic_map is None else topic_map.to_mapping()}
    runs: list[tuple[float | None, dict[str, Any], float | None]] = [(None, base.to_mapping(), entry.duration_s)]
    for start in starts:
        window = window_scenario(start, spec, sources)
        scenario = replace(base, name=window.name, operations=base.operations + window.operations,
                           description=window.description)
        # nothing after the window's end (and the margin its reference samples lie in) enters the drift
        crop = start + spec.duration_s + spec.margin_s
        runs.append((start, scenario.to_mapping(), crop if entry.duration_s is None else min(crop, entry.duration_s)))
    out = []
    for window_start, scenario_map, duration in runs:
        for estimator in entry.estimators or suite.estimators:
            settings = suite.calibrations if estimator_entry(estimator).can_calibrate else ("none",)
            for setting in settings:
                description = {**common, "scenario": scenario_map, "estimator": estimator, "duration_s": duration,
                               "calibration": list(calibration_groups(setting, robot.calibrate))}
                description = json.loads(canonical_json(description))
                out.append(SuiteCell(Cell(0, cell_id(description), description), entry.name, estimator,
                                     (setting,), window_start))
    return out, PreparedLog(entry, path, tuple(robot.calibrate), tuple(starts), len(possible))


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class NominalScore:
    """The nominal run of one estimator and calibration: when it initialized [s from the log start], its
    position RMSE from then on [m] against ``reference`` (``independent``: not a fused source), or its error."""

    initialized_after_s: float | None
    rmse_m: float | None
    reference: str | None
    independent: bool | None
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"initialized_after_s": self.initialized_after_s, "rmse_m": self.rmse_m, "reference": self.reference,
                "reference_independent": self.independent, "error": self.error}


@dataclass(frozen=True)
class BenchmarkRow:
    """One log, estimator (its smoothed estimate as "NAME (smoothed)") and calibration setting: the nominal
    run's score, and over the sliding windows the drift [m], the ratio drift / drift(none) on the same
    windows and the fraction of those windows where the ratio is below 1."""

    log: str
    estimator: str
    calibration: str
    groups: tuple[str, ...]
    nominal: NominalScore | None
    drift_m: Spread
    ratio_to_none: Spread | None
    better_fraction: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "estimator": self.estimator, "calibration": self.calibration,
                "groups": list(self.groups), "nominal": None if self.nominal is None else self.nominal.to_dict(),
                "drift_m": self.drift_m.to_dict(),
                "ratio_to_none": None if self.ratio_to_none is None else self.ratio_to_none.to_dict(),
                "better_fraction": self.better_fraction}


@dataclass(frozen=True)
class LogResult:
    """One log of the suite: where it was read, its committed calibration groups, its windows (the starts run
    of the possible ones), the rows, the window summaries (failures, drops), the calibration verdict and every
    run on every window (its drift, error or drop), for a check by hand."""

    name: str
    path: str
    selected: tuple[str, ...]
    spec: WindowSpec
    starts_s: tuple[float, ...]
    possible_windows: int
    rows: tuple[BenchmarkRow, ...]
    summaries: tuple[WindowSummary, ...]
    verdict: str
    windows: tuple[WindowDrift, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "path": self.path, "selected_calibration": list(self.selected),
                "windows": {"duration_s": self.spec.duration_s, "step_s": self.spec.step_s,
                            "margin_s": self.spec.margin_s, "starts_s": list(self.starts_s),
                            "possible": self.possible_windows},
                "rows": [r.to_dict() for r in self.rows],
                "window_summaries": {s.estimator: s.to_dict() for s in self.summaries}, "verdict": self.verdict,
                "window_runs": [d.to_dict() for d in self.windows]}


@dataclass(frozen=True)
class BenchmarkResult:
    """A suite's outcome: its logs' results, the skipped logs, the cells (computed now / resumed) and metadata."""

    suite: BenchmarkSuite
    logs: tuple[LogResult, ...]
    skipped: tuple[SkippedLog, ...]
    cells: int
    computed: int
    failed_cells: int
    metadata: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"suite": self.suite.name, "description": self.suite.description, "metadata": self.metadata,
                "cells": self.cells, "computed": self.computed, "failed_cells": self.failed_cells,
                "skipped": [s.to_dict() for s in self.skipped], "logs": [r.to_dict() for r in self.logs]}


def calibration_text(setting: str, groups: Sequence[str]) -> str:
    """A calibration setting with its groups, e.g. "selected (radii+bias)", "selected (none)" for a committed
    selection of no group; "none" is "off" in window ratios."""
    if setting == "none":
        return "off"
    return f"{setting} ({calibration_label(groups) if groups else 'none'})"


def _record_error(record: Mapping[str, Any]) -> str | None:
    error = record.get("error")
    return None if not error else f"{error['type']}: {error['message']}"


def _record_metrics(record: Mapping[str, Any]) -> RunMetrics | None:
    return None if record.get("error") or not record.get("metrics") else RunMetrics.from_dict(record["metrics"])


def _views(estimator: str, metrics: RunMetrics | None) -> list[tuple[str, bool]]:
    """(row name, smoothed) of a run: its causal estimate, and its smoothed one when it keeps one."""
    views = [(estimator, False)]
    if estimator.startswith("smoother") and (metrics is None or metrics.smoothed is not None):
        views.append((f"{estimator} (smoothed)", True))
    return views


def _nominal_score(metrics: RunMetrics | None, error: str | None, smoothed: bool) -> NominalScore:
    if metrics is None:
        return NominalScore(None, None, None, None, error or "not scored")
    rmse = metrics.position_rmse_m if not smoothed else None if metrics.smoothed is None \
        else metrics.smoothed.position_rmse_m
    return NominalScore(metrics.initialized_after_s, rmse, metrics.reference, metrics.reference_independent)


def _better_fraction(drifts: Sequence[WindowDrift], estimator: str, label: str) -> float | None:
    """The share of windows where ``label``'s drift is below the drift without calibration (None: no pair)."""
    by = {(d.calibration, d.start_s): d.drift_m for d in drifts if d.estimator == estimator}
    better = []
    for (calibration, start), drift in by.items():
        off = by.get(("off", start))
        if calibration == label and drift is not None and off is not None and off > 0:
            better.append(drift < off)
    return None if not better else sum(better) / len(better)


def log_result(info: PreparedLog, cells: Sequence[SuiteCell], records: Mapping[str, Mapping[str, Any]]) -> LogResult:
    """The rows, window summaries and verdict of one log from its cells' records (by cell ID)."""
    groups = {s: calibration_groups(s, info.selected) for s in CALIBRATIONS}
    drifts: list[WindowDrift] = []
    nominal: dict[tuple[str, str], NominalScore] = {}
    order: dict[tuple[str, str], None] = {}
    for sc in cells:
        record = records[sc.cell.id]
        metrics, error = _record_metrics(record), _record_error(record)
        for name, smoothed in _views(sc.estimator, metrics):
            for setting in sc.calibrations:
                order[(name, setting)] = None
                label = calibration_text(setting, groups[setting])
                if sc.window_start_s is None:
                    nominal[(name, setting)] = _nominal_score(metrics, error, smoothed)
                else:
                    drifts.append(WindowDrift.of_metrics(info.entry.name, sc.window_start_s, name, label, metrics,
                                                         error, smoothed=smoothed))
    summaries = {s.estimator: s for s in summarize_windows(drifts, info.entry.windows.spec.tuning_end_s)}
    rows = []
    for name, setting in order:
        label = calibration_text(setting, groups[setting])
        block = summaries[name].subsets["all"] if name in summaries else None
        drift = block.drift_m.get(label, Spread.of([])) if block else Spread.of([])
        # a setting of no group runs the off cells: a ratio of 1 by construction says nothing
        ratio = block.ratio_to_off.get(label) if block and groups[setting] else None
        better = _better_fraction(drifts, name, label) if groups[setting] else None
        rows.append(BenchmarkRow(info.entry.name, name, setting, groups[setting], nominal.get((name, setting)), drift,
                                 ratio, better))
    return LogResult(info.entry.name, info.path, info.selected, info.entry.windows.spec, info.starts_s,
                     info.possible_windows, tuple(rows), tuple(summaries.values()), verdict(rows, info.selected),
                     tuple(drifts))


def verdict(rows: Sequence[BenchmarkRow], selected: Sequence[str]) -> str:
    """One line on whether calibration helps the EKF on this log: the committed selection's median ratio to no
    calibration over the windows and the share of windows it is better in (the paper's radii+bias when the
    selection is none or not run)."""
    ekf = {r.calibration: r for r in rows if r.estimator == VERDICT_ESTIMATOR}
    setting = "selected" if selected and "selected" in ekf else "paper"
    row = ekf.get(setting)
    if row is None or row.ratio_to_none is None or row.ratio_to_none.median is None or row.better_fraction is None:
        return f"no verdict: no window scored for the {VERDICT_ESTIMATOR} with and without calibration"
    what = (f"{row.ratio_to_none.median:.2f}, better in {100 * row.better_fraction:.0f} % of "
            f"{row.ratio_to_none.n} windows ({VERDICT_ESTIMATOR}, {calibration_text(setting, row.groups)} / off)")
    helps = row.ratio_to_none.median < 1.0 and row.better_fraction > 0.5
    return f"calibration helps here: {what}" if helps else f"calibration does not help here: {what}"


def run_benchmark(suite: BenchmarkSuite | str | Path, out_dir: str | Path, executor=None, *,
                  data_dir: str | Path | None = None, retry_failed: bool = True,
                  progress: Progress | None = None) -> BenchmarkResult:
    """Run every cell of the suite not yet stored under out_dir/cells, and summarise (see the module docstring).

    data_dir: the real logs' folder (``data_folder``). ``compare.report.benchmark.write_benchmark`` writes
    the report. Failing cells are rows with their errors, never an exception.
    """
    if not isinstance(suite, BenchmarkSuite):
        suite = load_suite(suite)
    folder = data_folder(data_dir)
    cells, prepared, skipped = suite_cells(suite, folder)
    t0 = time.perf_counter()
    records, computed = run_cells([sc.cell for sc in cells], out_dir, executor, retry_failed=retry_failed,
                                  progress=progress)
    by_id = {sc.cell.id: r for sc, r in zip(cells, records, strict=True)}
    logs = tuple(log_result(info, [sc for sc in cells if sc.log == info.entry.name], by_id) for info in prepared)
    meta = run_metadata()
    meta.update(suite=suite.name, source=suite.source, data_dir=str(folder), elapsed_s=time.perf_counter() - t0)
    if executor is not None:
        meta.update(executor.describe())
    return BenchmarkResult(suite, logs, tuple(skipped), len(cells), len(computed),
                           sum(1 for r in records if r.get("error")), meta)
