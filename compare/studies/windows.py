"""Sliding outage windows: the drift distribution behind a claim about calibration on a real log.

One fixed outage window is a fragile statistic (one setting moves
the Husky's drift without calibration from 7.8 m to 0.63 m). Here every
absolute source (GNSS, pose) is withheld for ``duration_s`` from starts every
``step_s`` seconds, wherever the withheld source has samples shortly before
and after the window (so the drift is scored against it, or against ground
truth when the log has one), and every estimator runs with and without
calibration on each window, with the same config. ``sliding_window_drift``
runs them (through the comparison harness: one group per window, one tick
list per group) and ``summarize_windows`` gives, per estimator and
calibration, the median and spread of the drift and of the ratio
drift(calibrated) / drift(not), for all windows and separately for the
windows starting before and at or after ``tuning_end_s`` (those lie outside
the data a config was tuned on). A window that starts before the run's
estimator was initialized (its pose still the prior's) is dropped, and a run
that failed on a window is kept with its error: both are counted in the
summary, not silently left out.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from compare.log import Log
from compare.scenarios.operations import Outage
from compare.scenarios.scenario import Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.state import calibration_label

if TYPE_CHECKING:
    from compare.harness.comparison import CaseResult
    from compare.metrics.result import RunMetrics

logger = logging.getLogger(__name__)

ABSOLUTE_KINDS = ("gnss", "pose")
#: the withheld source must have a sample this close before the start and after the end [s]
DEFAULT_MARGIN_S = 5.0
#: default end of the tuning data [s from the log start] (the committed configs are tuned on [0, 220) s)
DEFAULT_TUNING_END_S = 220.0


@dataclass(frozen=True)
class WindowSpec:
    """duration_s of each outage, step_s between starts, tuning_end_s splitting the report [s]."""

    duration_s: float = 130.0
    step_s: float = 20.0
    tuning_end_s: float = DEFAULT_TUNING_END_S
    margin_s: float = DEFAULT_MARGIN_S

    def __post_init__(self) -> None:
        for name in ("duration_s", "step_s", "margin_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"sliding windows: {name} must be a positive number of seconds, got {v!r}")
        if not (math.isfinite(self.tuning_end_s) and self.tuning_end_s >= 0):
            raise ConfigError(f"--tuning-end must be a number of seconds from the log start, 0 or more, "
                              f"got {self.tuning_end_s!r}")

    @classmethod
    def parse(cls, text: str, tuning_end_s: float = DEFAULT_TUNING_END_S) -> WindowSpec:
        """``DURATION:STEP`` (seconds), e.g. ``130:20``."""
        parts = str(text).split(":")
        try:
            duration, step = (float(p) for p in parts)
        except ValueError:
            raise ConfigError(f"--sliding-windows {text!r}: expected DURATION:STEP in seconds, e.g. 130:20") from None
        return cls(duration, step, tuning_end_s)


def absolute_source_names(log: Log) -> list[str]:
    """The log's non-empty absolute sources (what a window withholds)."""
    return [n for n, s in log.sources.items() if s.kind in ABSOLUTE_KINDS and len(s)]


def window_starts(log: Log, spec: WindowSpec) -> list[float]:
    """Starts [s from the log start], multiples of step_s, where every absolute source has a sample within
    margin_s before the start and within margin_s after the end (and the start is not the log's first
    sample: the estimators need absolute data to converge)."""
    names = absolute_source_names(log)
    if not names:
        raise ConfigError(f"log {log.name!r}: sliding windows need an absolute source (gnss or pose); it has none")
    t0 = log.t_start
    starts = []
    k = 1
    while k * spec.step_s + spec.duration_s <= log.duration_s:
        a = t0 + k * spec.step_s
        b = a + spec.duration_s
        ok = True
        for n in names:
            t = log.sources[n].t
            before = t[(t < a) & (t >= a - spec.margin_s)]
            after = t[(t > b) & (t <= b + spec.margin_s)]
            ok &= before.size > 0 and after.size > 0
        if ok:
            starts.append(round(k * spec.step_s, 9))
        k += 1
    return starts


def no_windows_message(log: Log, spec: WindowSpec, sources: Sequence[str]) -> str:
    """Why ``window_starts`` found no window on a log: too short, or no absolute data around any window."""
    head = f"sliding windows {spec.duration_s:g}:{spec.step_s:g}: no window on log {log.name!r}"
    needed = spec.step_s + spec.duration_s
    if needed > log.duration_s:
        return (f"{head}: it spans {log.duration_s:.1f} s, and the first window (from {spec.step_s:g} s, "
                f"{spec.duration_s:g} s long) would end at {needed:g} s; use shorter windows or steps")
    return (f"{head}: no start where every absolute source ({', '.join(sources)}) has a sample within "
            f"{spec.margin_s:g} s before the window and after it")


def window_scenario(start_s: float, spec: WindowSpec, sources: Sequence[str]) -> Scenario:
    """The outage scenario of one window (every absolute source out)."""
    return Scenario(name=f"slide_{start_s:g}s", operations=(
        Outage(sources=tuple(sources), start_s=float(start_s), duration_s=float(spec.duration_s)),),
        description=f"{', '.join(sources)} out from t={start_s:g} s for {spec.duration_s:g} s")


#: how close [s] an outage's start must be to a window's start to be that window's outage
WINDOW_MATCH_S = 1e-3
#: what became of one run on one window
WINDOW_STATUSES = ("scored", "failed", "before_initialization")


@dataclass(frozen=True)
class WindowDrift:
    """One run on one window: start [s from the log start], estimator, calibration label, drift [m] (None when
    the run failed or was not scored), distance travelled in the window [m]; status (``WINDOW_STATUSES``):
    "failed" with the run's error, "before_initialization" when the window starts before the estimator knew
    its pose (at initialized_after_s [s from the log start]; the window is dropped)."""

    log: str
    start_s: float
    estimator: str
    calibration: str
    drift_m: float | None
    distance_m: float | None
    status: str = "scored"
    error: str | None = None
    initialized_after_s: float | None = None

    def __post_init__(self) -> None:
        if self.status not in WINDOW_STATUSES:
            raise ValueError(f"window status must be one of {', '.join(WINDOW_STATUSES)}, got {self.status!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "start_s": self.start_s, "estimator": self.estimator,
                "calibration": self.calibration, "drift_m": self.drift_m, "distance_m": self.distance_m,
                "status": self.status, "error": self.error, "initialized_after_s": self.initialized_after_s}

    @classmethod
    def of_case(cls, log: str, start_s: float, case: CaseResult) -> WindowDrift:
        """The window's row of one run (``CaseResult``): its outage drift, its error, or dropped when the
        window starts before the run's initialization."""
        return cls.of_metrics(log, start_s, case.estimator, calibration_label(case.calibration), case.metrics,
                              case.error)

    @classmethod
    def of_metrics(cls, log: str, start_s: float, estimator: str, calibration: str, metrics: RunMetrics | None,
                   error: str | None = None, smoothed: bool = False) -> WindowDrift:
        """The window's row of one run's metrics (None: the run failed with ``error``); smoothed: the drift of
        its smoothed estimate (``RunMetrics.smoothed``) instead of its causal one."""
        m = metrics
        if m is None:
            return cls(log, start_s, estimator, calibration, None, None, "failed", error or "not scored")
        init = m.initialized_after_s
        if init is None or init > start_s:
            return cls(log, start_s, estimator, calibration, None, None, "before_initialization",
                       initialized_after_s=init)
        outage = m.outage if not smoothed else () if m.smoothed is None else m.smoothed.outage
        # the window's own outage: a base scenario may add others (e.g. no absolute source at the start)
        mine = [o for o in outage if abs(o.t0 - start_s) <= WINDOW_MATCH_S]
        if outage and not mine:
            return cls(log, start_s, estimator, calibration, None, None, "failed",
                       f"no outage starts at the window's start {start_s:g} s (outages start at "
                       f"{', '.join(f'{o.t0:g}' for o in outage)} s)", initialized_after_s=init)
        drift = distance = None
        if mine:
            drift, distance = mine[-1].drift_m, mine[-1].distance_m
        return cls(log, start_s, estimator, calibration, None if drift is None or not math.isfinite(drift)
                   else float(drift), None if distance is None else float(distance), initialized_after_s=init)


def sliding_window_groups(log: str | Log, robot: RobotConfig, estimators: Sequence[str], calibration: Sequence,
                          spec: WindowSpec, *, topic_map=None, workers: int = 1, progress=None
                          ) -> tuple[list[float], list[Any]]:
    """The window starts [s from the log start] of ``log`` and, per start, the comparison harness's
    ``GroupResult`` of every estimator x calibration on that window."""
    from compare.harness.comparison import GroupSpec, RunSpec, run_groups

    opened, starts, sources = window_plan(log, robot, spec, topic_map)
    runs = tuple(RunSpec(e, c) for e in estimators for c in calibration)
    groups = [GroupSpec(opened, window_scenario(s, spec, sources), runs) for s in starts]
    return starts, run_groups(groups, robot, topic_map, workers=workers, progress=progress)


def window_plan(log: str | Log, robot: RobotConfig, spec: WindowSpec, topic_map=None
                ) -> tuple[Log, list[float], list[str]]:
    """The log opened as the windows see it (time offsets applied), the window starts and the sources they
    withhold; ConfigError when no window fits (``no_windows_message``), so a caller can check before long runs."""
    from compare.harness.comparison import open_group_log
    from compare.harness.time_offsets import apply_time_offsets

    opened = apply_time_offsets(open_group_log(log, robot, topic_map), robot)
    starts = window_starts(opened, spec)
    sources = absolute_source_names(opened)
    if not starts:
        raise ConfigError(no_windows_message(opened, spec, sources))
    if starts[-1] < spec.tuning_end_s:
        logger.warning("sliding windows %g:%g: every window of log %r starts before --tuning-end %g s (the last at "
                       "%g s), so none is scored after the tuning data; give an earlier --tuning-end or a longer log",
                       spec.duration_s, spec.step_s, opened.name, spec.tuning_end_s, starts[-1])
    return opened, starts, sources


def sliding_window_drift(log: str | Log, robot: RobotConfig, estimators: Sequence[str], calibration: Sequence,
                         spec: WindowSpec, *, topic_map=None, workers: int = 1, progress=None) -> list[WindowDrift]:
    """Run every estimator x calibration on every window of ``log`` (see the module docstring)."""
    from compare.harness.comparison import GroupSpec, RunSpec, run_groups

    opened, starts, sources = window_plan(log, robot, spec, topic_map)
    runs = tuple(RunSpec(e, c) for e in estimators for c in calibration)
    groups = [GroupSpec(opened, window_scenario(s, spec, sources), runs) for s in starts]
    results = run_groups(groups, robot, topic_map, workers=workers, progress=progress)
    return [WindowDrift.of_case(group.log_name, start, case)
            for start, group in zip(starts, results, strict=True) for case in group.cases]


@dataclass(frozen=True)
class Spread:
    """Median and spread of a set of values (drifts [m] or ratios [-]); None fields when n == 0."""

    n: int
    median: float | None
    p25: float | None
    p75: float | None
    min: float | None
    max: float | None

    @classmethod
    def of(cls, values: Sequence[float | None]) -> Spread:
        """Over the finite values (None and NaN left out)."""
        v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
        if v.size == 0:
            return cls(0, None, None, None, None, None)
        return cls(int(v.size), float(np.median(v)), float(np.percentile(v, 25)), float(np.percentile(v, 75)),
                   float(v.min()), float(v.max()))

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "median": self.median, "p25": self.p25, "p75": self.p75, "min": self.min,
                "max": self.max}


@dataclass(frozen=True)
class WindowSubset:
    """The windows of one subset (all, inside the tuning data, after it): their count, per calibration label
    the drift spread [m], and per calibrated label the spread of drift(label) / drift(off) on the same windows."""

    windows: int
    drift_m: dict[str, Spread]
    ratio_to_off: dict[str, Spread]

    def to_dict(self) -> dict[str, Any]:
        return {"windows": self.windows, "drift_m": {k: v.to_dict() for k, v in self.drift_m.items()},
                "ratio_to_off": {k: v.to_dict() for k, v in self.ratio_to_off.items()}}


#: the subsets a summary splits windows into, by start [s from the log start] against the tuning end
SUBSETS = ("all", "inside_tuning", "after_tuning")


@dataclass(frozen=True)
class WindowSummary:
    """One log and estimator over its windows: starts_s [s from the log start], one ``WindowSubset``
    per name of ``SUBSETS``, the runs that failed (with their errors) and the starts dropped because they
    lie before the estimator's initialization (``WindowDrift.status``)."""

    log: str
    estimator: str
    starts_s: tuple[float, ...]
    subsets: dict[str, WindowSubset]
    failed: tuple[WindowDrift, ...] = ()
    dropped_starts_s: tuple[float, ...] = ()

    @property
    def scored_windows(self) -> int:
        """Windows on which every run of this estimator was scored (none failed, none dropped)."""
        bad = {d.start_s for d in self.failed} | set(self.dropped_starts_s)
        return sum(1 for s in self.starts_s if s not in bad)

    def to_dict(self) -> dict[str, Any]:
        return ({"starts_s": list(self.starts_s), "scored_windows": self.scored_windows,
                 "failed": [d.to_dict() for d in self.failed], "dropped_before_initialization_s":
                 list(self.dropped_starts_s)} | {k: v.to_dict() for k, v in self.subsets.items()})


def summarize_windows(drifts: Sequence[WindowDrift], tuning_end_s: float = DEFAULT_TUNING_END_S
                      ) -> list[WindowSummary]:
    """Per log and estimator (in sorted order): for each calibration label the drift statistics, and for each
    calibrated label the statistics of drift(label) / drift(off) on the same windows; for "all" windows,
    those starting before ``tuning_end_s`` ("inside_tuning") and at or after it ("after_tuning")."""
    out = []
    keys = sorted({(d.log, d.estimator) for d in drifts})
    keep = {"all": lambda s: True, "inside_tuning": lambda s: s < tuning_end_s,
            "after_tuning": lambda s: s >= tuning_end_s}
    for log, est in keys:
        rows = [d for d in drifts if d.log == log and d.estimator == est]
        labels = sorted({d.calibration for d in rows}, key=lambda c: (c != "off", c))
        by = {(d.calibration, d.start_s): d.drift_m for d in rows}
        starts = sorted({d.start_s for d in rows})
        subsets = {}
        for subset in SUBSETS:
            chosen = [s for s in starts if keep[subset](s)]
            drift = {label: Spread.of([by.get((label, s)) for s in chosen]) for label in labels}
            ratio = {}
            if "off" in labels:
                for label in labels[1:]:
                    ratio[label] = Spread.of([_ratio(by.get((label, s)), by.get(("off", s))) for s in chosen])
            subsets[subset] = WindowSubset(len(chosen), drift, ratio)
        failed = tuple(d for d in rows if d.status == "failed")
        dropped = tuple(sorted({d.start_s for d in rows if d.status == "before_initialization"}))
        out.append(WindowSummary(log, est, tuple(starts), subsets, failed, dropped))
    return out


def _ratio(drift_m: float | None, off_m: float | None) -> float | None:
    """drift / drift without calibration on one window; None when either is missing or the latter is zero."""
    return None if drift_m is None or off_m is None or off_m == 0.0 else drift_m / off_m


@dataclass(frozen=True)
class SlidingWindows:
    """The sliding-window study of one comparison: its spec, the calibration groups "cal on" estimated,
    every run on every window, the summaries (``summarize_windows``) and the robot config's own groups."""

    spec: WindowSpec
    calibrate: tuple[str, ...]
    windows: tuple[WindowDrift, ...]
    summaries: tuple[WindowSummary, ...]
    #: the robot config's own groups (estimator.calibrate; empty: "cal on" ran the paper's radii and bias)
    config_calibrate: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        summary: dict[str, dict[str, Any]] = {}
        for s in self.summaries:
            summary.setdefault(s.log, {})[s.estimator] = s.to_dict()
        return {"spec": dataclasses.asdict(self.spec), "calibrate": list(self.calibrate),
                "config_calibrate": list(self.config_calibrate),
                "windows": [d.to_dict() for d in self.windows], "summary": summary}
