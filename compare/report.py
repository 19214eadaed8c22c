"""results.json and report.md of a comparison (and helpers the paper report shares).

``write_comparison(comparison, out_dir)`` writes

- ``out_dir/results.json``: ``{"metadata": {...}, "runs": [...]}``, one entry
  per (log, scenario, estimator, calibration) run (``CaseResult.entry``);
- ``out_dir/report.md``: markdown tables (accuracy, outage drift, runtime);
- ``out_dir/figures/*.png`` (unless ``figures=False``);
- ``out_dir/config/``: the resolved robot config, topic map and scenarios.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compare.io.files import make_dir, write_text
from compare.pipeline import CaseResult, Comparison, results_document, write_resolved_config
from fusion.errors import LogError

logger = logging.getLogger(__name__)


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


def write_json(path: str | Path, document: Any) -> Path:
    """Write a JSON document atomically (compare.io.files.write_text); NaN is refused."""
    path = Path(path)
    try:
        text = json.dumps(document, indent=1, allow_nan=False)
    except ValueError as exc:
        raise LogError(f"{path}: results are not JSON-serialisable ({exc})") from None
    return write_text(path, text)


def _outage_cells(m: dict[str, Any]) -> tuple[str, str, str]:
    if not m.get("outage"):
        return "-", "-", "-"
    w = m["outage"][-1]
    return fmt(w["distance_m"], 1), fmt(w["drift_m"]), fmt(w["yaw_drift_deg"], 2)


def accuracy_table(cases: Sequence[CaseResult]) -> str:
    """Accuracy against the primary reference, one row per run."""
    rows = []
    for c in cases:
        m = c.metrics
        if m is None:
            rows.append([c.estimator, fmt(c.calibration), "FAILED: " + (c.error or "")] + ["-"] * 8)
            continue
        d, drift, yaw_drift = _outage_cells(m)
        rows.append([c.estimator, fmt(c.calibration), m.get("reference") or "-", fmt(m["position_rmse_m"]),
                     fmt(m["position_final_m"]), fmt(m["yaw_rmse_deg"], 2), fmt(m["yaw_final_deg"], 2),
                     fmt(m.get("nees_mean"), 2), d, drift, yaw_drift])
    return markdown_table(["estimator", "calibration", "reference", "pos RMSE [m]", "pos final [m]",
                           "yaw RMSE [deg]", "yaw final [deg]", "NEES mean (dof 3)", "outage dist [m]",
                           "outage drift [m]", "outage yaw drift [deg]"], rows)


def source_table(cases: Sequence[CaseResult]) -> str | None:
    """Accuracy against every absolute source (``vs_<source>``), one row per run and source."""
    rows = []
    for c in cases:
        if c.metrics is None:
            continue
        for key, v in c.metrics.items():
            if key.startswith("vs_") and isinstance(v, dict):
                pos, yaw = v.get("position") or {}, v.get("yaw_deg") or {}
                rows.append([c.estimator, fmt(c.calibration), key[3:], fmt(pos.get("median")), fmt(pos.get("p95")),
                             fmt(v["position_rmse_m"]), fmt(yaw.get("median"), 2), fmt(v["yaw_rmse_deg"], 2)])
    if not rows:
        return None
    return markdown_table(["estimator", "calibration", "against", "pos median [m]", "pos p95 [m]",
                           "pos RMSE [m]", "yaw median [deg]", "yaw RMSE [deg]"], rows)


def runtime_table(cases: Sequence[CaseResult]) -> str:
    """Step time (mean, p50, p99, max) and real-time factor per run."""
    rows = []
    for c in cases:
        m = c.metrics
        if m is None:
            continue
        st = m["step_time_us"]
        rows.append([c.log_name, c.scenario, c.estimator, fmt(c.calibration), fmt(st["mean"], 1), fmt(st["p50"], 1),
                     fmt(st["p99"], 1), fmt(st["max"], 0), fmt(m["realtime_factor"], 0), m.get("ticks", "-")])
    return markdown_table(["log", "scenario", "estimator", "calibration", "step mean [us]", "p50 [us]",
                           "p99 [us]", "max [us]", "real-time factor", "ticks"], rows)


def runtime_summary_table(cases: Sequence[CaseResult]) -> str:
    """Step times pooled per estimator (over all its runs)."""
    import numpy as np

    by: dict[str, list] = {}
    dur: dict[str, float] = {}
    for c in cases:
        if c.metrics is None or not c.step_ns.size:
            continue
        by.setdefault(c.estimator, []).append(c.step_ns)
        dur[c.estimator] = dur.get(c.estimator, 0.0) + float(c.t[-1] - c.t[0])
    rows = []
    for name, arrays in by.items():
        us = np.concatenate(arrays) / 1e3
        rows.append([name, len(arrays), fmt(float(np.mean(us)), 1), fmt(float(np.percentile(us, 50)), 1),
                     fmt(float(np.percentile(us, 99)), 1), fmt(float(np.max(us)), 0),
                     fmt(dur[name] / (float(np.sum(us)) / 1e6), 0)])
    return markdown_table(["estimator", "runs", "step mean [us]", "p50 [us]", "p99 [us]", "max [us]",
                           "real-time factor"], rows)


def comparison_markdown(comparison: Comparison, figures: Sequence[Path] = (), root: Path | None = None) -> str:
    """report.md of a comparison."""
    meta = comparison.metadata
    v = meta.get("versions", {})
    lines = ["# locbench comparison", "",
             f"Logs: {', '.join(map(str, meta.get('logs', [])))}; scenarios: {', '.join(meta.get('scenarios', []))}; "
             f"estimators: {', '.join(meta.get('estimators', []))}; tick rate {fmt(meta.get('rate_hz'), 1)} Hz; "
             f"warm-up excluded from statistics: {fmt(meta.get('warmup_s'), 1)} s.", "",
             f"locbench {v.get('locbench')}, numpy {v.get('numpy')}, gtsam {v.get('gtsam')}; "
             f"elapsed {fmt(meta.get('elapsed_s'), 1)} s.", "",
             "Errors are causal (the estimate a robot would use at each tick). `calibration` says whether the "
             "wheel radii and gyro bias were estimated online (yes) or held at their nominal values (no). "
             "Outage drift is read at the end of the last window in which all absolute sources are out.", ""]
    for g in comparison.groups:
        lines += [f"## {g.log_name} / scenario `{g.scenario.name}`", ""]
        if g.scenario.description:
            lines += [g.scenario.description, ""]
        fused = g.cases[0].fused if g.cases else ()
        lines += [f"Fused sources: {', '.join(fused)}; {g.ticks} ticks (tick list sha1 {g.ticks_sha1[:12]}, "
                  "identical for every estimator below).", ""]
        if g.outage_windows:
            lines += ["All absolute sources out: " + ", ".join(
                f"{a - g.t_origin:.1f}-{b - g.t_origin:.1f} s" for a, b in g.outage_windows) + ".", ""]
        lines += [accuracy_table(g.cases), ""]
        st = source_table(g.cases)
        if st:
            lines += ["Against the log's absolute sources (a fused source is not an independent reference):", "",
                      st, ""]
    lines += ["## Runtime", "", runtime_table(comparison.cases), "", "Pooled per estimator:", "",
              runtime_summary_table(comparison.cases), ""]
    if comparison.failures:
        lines += ["## Failed runs", ""]
        lines += [f"- {c.log} / {c.scenario} / {c.estimator} calibration={c.calibration}: {c.error}"
                  for c in comparison.failures]
        lines.append("")
    if figures:
        lines += ["## Figures", ""]
        for p in figures:
            rel = p.relative_to(root) if root is not None else p
            lines.append(f"- [{p.name}]({rel.as_posix()})")
        lines.append("")
    return "\n".join(lines)


@dataclass
class WrittenReport:
    """Paths written by ``write_comparison``."""

    results: Path
    report: Path
    figures: list[Path] = field(default_factory=list)
    config: list[Path] = field(default_factory=list)


def write_comparison(comparison: Comparison, out_dir: str | Path, figures: bool = True) -> WrittenReport:
    """Write results.json, report.md, figures/*.png and config/ of a comparison into out_dir."""
    out = Path(out_dir)
    make_dir(out)
    config = write_resolved_config(out / "config", comparison.robot_config, comparison.topic_map,
                                   [g.scenario for g in comparison.groups],
                                   {k: comparison.metadata.get(k) for k in
                                    ("logs", "scenarios", "estimators", "calibration", "rate_hz", "warmup_s")})
    figs: list[Path] = []
    if figures:
        from compare.figures import comparison_figures

        figs = comparison_figures(comparison.groups, out / "figures")
    results = write_json(out / "results.json", results_document(comparison.groups, comparison.metadata))
    report = out / "report.md"
    write_text(report, comparison_markdown(comparison, figs, out))
    return WrittenReport(results, report, figs, config)
