"""Sliding outage windows: the drift distribution behind a claim about calibration on a real log.

One fixed outage window is a fragile statistic (issue 13: one setting moves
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
the data a config was tuned on).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.harness.calibration_runs import calibration_label
from compare.log import Log
from compare.scenarios.operations import Outage
from compare.scenarios.scenario import Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError

ABSOLUTE_KINDS = ("gnss", "pose")
#: the withheld source must have a sample this close before the start and after the end [s]
DEFAULT_MARGIN_S = 5.0
#: default end of the tuning data [s from the log start] (issue 13: configs are tuned on [0, 220) s)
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


def window_scenario(start_s: float, spec: WindowSpec, sources: Sequence[str]) -> Scenario:
    """The outage scenario of one window (every absolute source out)."""
    return Scenario(name=f"slide_{start_s:g}s", operations=(
        Outage(sources=tuple(sources), start_s=float(start_s), duration_s=float(spec.duration_s)),),
        description=f"{', '.join(sources)} out from t={start_s:g} s for {spec.duration_s:g} s")


@dataclass(frozen=True)
class WindowDrift:
    """One run on one window: start [s from the log start], estimator, calibration label, drift [m] (None when
    the run failed or was not scored), distance travelled in the window [m]."""

    log: str
    start_s: float
    estimator: str
    calibration: str
    drift_m: float | None
    distance_m: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "start_s": self.start_s, "estimator": self.estimator,
                "calibration": self.calibration, "drift_m": self.drift_m, "distance_m": self.distance_m}


def sliding_window_drift(log: str | Log, robot: RobotConfig, estimators: Sequence[str], calibration: Sequence,
                         spec: WindowSpec, *, topic_map=None, workers: int = 1, progress=None) -> list[WindowDrift]:
    """Run every estimator x calibration on every window of ``log`` (see the module docstring)."""
    from compare.harness.comparison import GroupSpec, RunSpec, open_group_log, run_groups
    from compare.harness.time_offsets import apply_time_offsets

    opened = apply_time_offsets(open_group_log(log, robot, topic_map), robot)
    starts = window_starts(opened, spec)
    sources = absolute_source_names(opened)
    runs = tuple(RunSpec(e, c) for e in estimators for c in calibration)
    groups = [GroupSpec(opened, window_scenario(s, spec, sources), runs) for s in starts]
    results = run_groups(groups, robot, topic_map, workers=workers, progress=progress)
    out = []
    for start, group in zip(starts, results, strict=True):
        for case in group.cases:
            drift = distance = None
            if case.metrics is not None and case.metrics.outage:
                w = case.metrics.outage[0]
                drift, distance = w.drift_m, w.distance_m
            out.append(WindowDrift(group.log_name, start, case.estimator, calibration_label(case.calibration),
                                   None if drift is None else float(drift),
                                   None if distance is None else float(distance)))
    return out


def _stats(values: Sequence[float]) -> dict[str, Any]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "p25": None, "p75": None, "min": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p25": float(np.percentile(v, 25)),
            "p75": float(np.percentile(v, 75)), "min": float(v.min()), "max": float(v.max())}


def summarize_windows(drifts: Sequence[WindowDrift], tuning_end_s: float = DEFAULT_TUNING_END_S
                      ) -> dict[str, Any]:
    """Per log and estimator: for each calibration label the drift statistics, and for each calibrated label
    the statistics of drift(label) / drift(off) on the same windows; for "all" windows, those starting
    before ``tuning_end_s`` ("inside_tuning") and at or after it ("after_tuning")."""
    out: dict[str, Any] = {}
    keys = sorted({(d.log, d.estimator) for d in drifts})
    subsets = {"all": lambda s: True, "inside_tuning": lambda s: s < tuning_end_s,
               "after_tuning": lambda s: s >= tuning_end_s}
    for log, est in keys:
        rows = [d for d in drifts if d.log == log and d.estimator == est]
        labels = sorted({d.calibration for d in rows}, key=lambda c: (c != "off", c))
        by = {(d.calibration, d.start_s): d.drift_m for d in rows}
        starts = sorted({d.start_s for d in rows})
        entry: dict[str, Any] = {"starts_s": starts}
        for subset, keep in subsets.items():
            chosen = [s for s in starts if keep(s)]
            block: dict[str, Any] = {"windows": len(chosen), "drift_m": {}, "ratio_to_off": {}}
            for label in labels:
                block["drift_m"][label] = _stats([by.get((label, s)) for s in chosen])
                if label != "off" and "off" in labels:
                    ratios = [by[(label, s)] / by[("off", s)] for s in chosen
                              if by.get((label, s)) is not None and by.get(("off", s)) not in (None, 0.0)]
                    block["ratio_to_off"][label] = _stats(ratios)
            entry[subset] = block
        out.setdefault(log, {})[est] = entry
    return out


def sliding_markdown(summary: dict[str, Any], spec: WindowSpec) -> list[str]:
    """Report lines: one table per log, a row per estimator, calibration and subset."""
    def f(v, fmt="{:.2f}"):
        return "–" if v is None else fmt.format(v)

    lines = [f"## Sliding outage windows ({spec.duration_s:g} s, one every {spec.step_s:g} s)", "",
             "Every absolute source withheld on each window; drift at the window's end. Windows starting at or "
             f"after {spec.tuning_end_s:g} s lie outside the tuning data and are reported separately. "
             "Ratio: drift(calibrated) / drift(off) on the same window.", ""]
    for log, per_est in summary.items():
        lines += [f"### {log}", "",
                  "| estimator | calibration | windows | median drift [m] | IQR [m] | range [m] | "
                  "median ratio | ratio IQR |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for est, entry in per_est.items():
            for subset in ("all", "inside_tuning", "after_tuning"):
                block = entry[subset]
                if not block["windows"]:
                    continue
                for label, st in block["drift_m"].items():
                    r = block["ratio_to_off"].get(label)
                    ratio = f(r["median"]) if r else "–"
                    riqr = f"{f(r['p25'])}–{f(r['p75'])}" if r and r["n"] else "–"
                    lines.append(f"| {est} | {label} ({subset.replace('_', ' ')}) | {st['n']} | {f(st['median'])} | "
                                 f"{f(st['p25'])}–{f(st['p75'])} | {f(st['min'])}–{f(st['max'])} | {ratio} | "
                                 f"{riqr} |")
        lines.append("")
    return lines
