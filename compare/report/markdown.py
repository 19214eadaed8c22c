"""Markdown tables of runs: accuracy, accuracy against each absolute source, runtime (shared by every report)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from compare.estimators import REGISTRY
from compare.harness.comparison import CaseResult
from compare.metrics.result import RunMetrics


def estimator_label(name: str) -> str:
    """An estimator's name for a table, marked when it is the offline optimum (not causal)."""
    entry = REGISTRY.get(name)
    return entry.display_name if entry is not None else name


def run_name(case: CaseResult) -> str:
    """A run's estimator for a table: its label, with its window when it was given one (``--lags``)."""
    lag = case.lag_s
    return estimator_label(case.estimator) + ("" if lag is None else f" (lag {lag:g} s)")


def fmt(value: Any, digits: int = 3) -> str:
    """A number for a table: fixed digits, '-' for None/NaN."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        if not math.isfinite(float(value)):
            return "-"
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table (cells converted with ``str``; a '|' in a header is escaped,
    one in a cell becomes '/')."""
    lines = ["| " + " | ".join(h.replace("|", "\\|") for h in headers) + " |",
             "| " + " | ".join("---" for _ in headers) + " |"]
    for row in rows:
        lines.append("| " + " | ".join(str(c).replace("|", "/").replace("\n", " ") for c in row) + " |")
    return "\n".join(lines)


def _outage_cells(m: RunMetrics) -> tuple[str, str, str]:
    w = m.last_outage
    if w is None:
        return "-", "-", "-"
    return fmt(w.distance_m, 1), fmt(m.last_outage_drift_m), fmt(w.yaw_drift_deg, 2)


def initialized_cell(m: RunMetrics) -> str:
    """When the run's estimator knew its pose [s from the log start] ("never" when it did not): where its
    accuracy statistics start (with the scoring warm-up, when that ends later)."""
    if m.initialized_after_s is None:
        return "never" if m.reference is not None and m.scored_from_s is None else "-"
    return fmt(m.initialized_after_s, 1)


def accuracy_table(cases: Sequence[CaseResult]) -> str:
    """Accuracy against the primary reference, one row per run, scored from the estimator's initialization."""
    rows = []
    for c in cases:
        m = c.metrics
        if m is None:
            rows.append([run_name(c), c.calibration_text, "FAILED: " + (c.error or "")] + ["-"] * 9)
            continue
        d, drift, yaw_drift = _outage_cells(m)
        rows.append([run_name(c), c.calibration_text, m.reference or "-", initialized_cell(m),
                     fmt(m.position_rmse_m), fmt(m.position_final_m), fmt(m.yaw_rmse_deg, 2),
                     fmt(m.yaw_final_deg, 2), fmt(m.nees_mean, 2), d, drift, yaw_drift])
    return markdown_table(["estimator", "calibration", "reference", "initialized at [s]", "pos RMSE [m]",
                           "pos final [m]", "yaw RMSE [deg]", "yaw final [deg]", "NEES mean (dof 3)",
                           "outage dist [m]", "outage drift [m]", "outage yaw drift [deg]"], rows)


def lag_label(lag_s: float | None, offline: bool = False) -> str:
    """A smoothed estimate's lag for a table: seconds, or 'whole log' for the offline optimum."""
    if offline or (lag_s is not None and math.isinf(lag_s)):
        return "whole log"
    return fmt(lag_s, 1)


def smoothed_table(cases: Sequence[CaseResult]) -> str | None:
    """Causal against smoothed accuracy, one row per run: every estimator's causal column, and for a
    smoother (``metrics.smoothed``) its estimate at its lag; None when no run has a smoothed estimate."""
    if not any(c.metrics is not None and c.metrics.smoothed is not None for c in cases):
        return None
    rows = []
    for c in cases:
        m = c.metrics
        if m is None:
            continue
        sm = m.smoothed
        rows.append([run_name(c), c.calibration_text, fmt(m.position_rmse_m, 4),
                     "-" if sm is None else fmt(sm.position_rmse_m, 4), fmt(m.yaw_rmse_deg, 2),
                     "-" if sm is None else fmt(sm.yaw_rmse_deg, 2), fmt(m.last_outage_drift_m),
                     "-" if sm is None or not sm.outage else fmt(sm.outage[-1].drift_m),
                     "-" if sm is None else lag_label(sm.lag_s, sm.offline)])
    return markdown_table(["estimator", "calibration", "causal pos RMSE [m]", "smoothed pos RMSE [m]",
                           "causal yaw RMSE [deg]", "smoothed yaw RMSE [deg]", "causal outage drift [m]",
                           "smoothed outage drift [m]", "smoothed at lag [s]"], rows)


def source_table(cases: Sequence[CaseResult]) -> str | None:
    """Accuracy against every absolute source (``vs_<source>``), one row per run and source."""
    rows = []
    for c in cases:
        if c.metrics is None:
            continue
        for name, v in c.metrics.vs.items():
            pos, yaw = v.position, v.yaw_deg
            rows.append([c.estimator, c.calibration_text, name, fmt(None if pos is None else pos.median),
                         fmt(None if pos is None else pos.p95), fmt(v.position_rmse_m),
                         fmt(None if yaw is None else yaw.median, 2), fmt(v.yaw_rmse_deg, 2)])
    if not rows:
        return None
    return markdown_table(["estimator", "calibration", "against", "pos median [m]", "pos p95 [m]",
                           "pos RMSE [m]", "yaw median [deg]", "yaw RMSE [deg]"], rows)


def nis_table(cases: Sequence[CaseResult]) -> str | None:
    """Innovation consistency per run and source, for every run that reported innovations (any estimator,
    calibrated or not): mean NIS over its mean dof (1 when consistent) and the fraction inside the 95 % band."""
    rows = []
    for c in cases:
        if c.metrics is None:
            continue
        for source, st in c.metrics.nis.items():
            per_dof = st.mean_nis / st.mean_dof if st.count and st.mean_dof > 0 else None
            rows.append([run_name(c), c.calibration_text, source, st.count, st.gated, fmt(per_dof, 2),
                         fmt(None if not st.count else 100 * st.fraction_in_band, 0)])
    if not rows:
        return None
    return markdown_table(["estimator", "calibration", "source", "innovations", "gated", "NIS mean / dof",
                           "inside 95 % band [%]"], rows)


#: how the tables name a run with calibration on
ON = 'Calibration on ("cal on", "on", "yes" in the tables)'


def calibration_groups_sentence(estimated: Sequence[str], config_groups: Sequence[str]) -> str:
    """What "cal on" estimated, in words: the groups, and why when the robot config names none."""
    groups = "+".join(estimated) or "nothing"
    if config_groups:
        return f'{ON} estimated {groups} online (the robot config\'s estimator.calibrate, or --calibrate).'
    return (f'{ON} estimated {groups} online, the paper\'s groups: the robot config calibrates nothing '
            '(estimator.calibrate: []), so its own setting is calibration off ("cal off", "off", "no"), which '
            'holds every calibration state at its fixed nominal value.')


def runtime_table(cases: Sequence[CaseResult]) -> str:
    """Step time (mean, p50, p99, max) and real-time factor per run."""
    rows = []
    for c in cases:
        m = c.metrics
        if m is None:
            continue
        st = m.step_time_us
        rows.append([c.log_name, c.scenario, run_name(c), c.calibration_text, fmt(st.mean, 1), fmt(st.p50, 1),
                     fmt(st.p99, 1), fmt(st.max, 0), fmt(m.realtime_factor, 0), m.ticks, fmt(m.warmup_s, 3)])
    return markdown_table(["log", "scenario", "estimator", "calibration", "step mean [us]", "p50 [us]",
                           "p99 [us]", "max [us]", "real-time factor", "ticks", "warm-up [s]"], rows)


def runtime_summary_table(cases: Sequence[CaseResult]) -> str:
    """Step times pooled per estimator (over all its measured runs: a relabelled identical run counts once)."""
    import numpy as np

    by: dict[str, list] = {}
    dur: dict[str, float] = {}
    warm: dict[str, list[float]] = {}
    for c in cases:
        if c.metrics is None or not c.step_ns.size or not c.measured:
            continue
        by.setdefault(c.estimator, []).append(c.step_ns)
        if c.metrics.warmup_s is not None:
            warm.setdefault(c.estimator, []).append(c.metrics.warmup_s)
        dur[c.estimator] = dur.get(c.estimator, 0.0) + float(c.t[-1] - c.t[0])
    rows = []
    for name, arrays in by.items():
        us = np.concatenate(arrays) / 1e3
        rows.append([name, len(arrays), fmt(float(np.mean(us)), 1), fmt(float(np.percentile(us, 50)), 1),
                     fmt(float(np.percentile(us, 99)), 1), fmt(float(np.max(us)), 0),
                     fmt(dur[name] / (float(np.sum(us)) / 1e6), 0),
                     fmt(float(np.median(warm[name])) if warm.get(name) else None, 3)])
    return markdown_table(["estimator", "runs", "step mean [us]", "p50 [us]", "p99 [us]", "max [us]",
                           "real-time factor", "warm-up [s] (median)"], rows)


