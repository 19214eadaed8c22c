"""The outputs of a comparison: ``write_comparison(comparison, out_dir)`` writes

- ``out_dir/results.json``: ``{"metadata": {...}, "runs": [...]}``, one entry
  per (log, scenario, estimator, calibration) run (``CaseResult.entry``);
- ``out_dir/report.md``: markdown tables (accuracy, outage drift, runtime);
- ``out_dir/figures/*.png`` (unless ``figures=False``);
- ``out_dir/config/``: the resolved robot config, topic map and scenarios.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compare.harness.comparison import parallel_note
from compare.io.files import make_dir, write_json, write_text
from compare.report.calibration_health import health_markdown
from compare.report.lags import lag_table
from compare.report.markdown import (
    accuracy_table,
    calibration_groups_sentence,
    fmt,
    nis_table,
    runtime_summary_table,
    runtime_table,
    smoothed_table,
    source_table,
)
from compare.report.resolved_config import write_resolved_config
from compare.report.results import results_document
from compare.report.windows import sliding_markdown
from compare.studies.compare_logs import Comparison


def comparison_markdown(comparison: Comparison, figures: Sequence[Path] = (), root: Path | None = None) -> str:
    """report.md of a comparison."""
    meta = comparison.metadata
    v = meta.get("versions", {})
    lines = ["# locbench comparison", "",
             f"Logs: {', '.join(map(str, meta.get('logs', [])))}; scenarios: {', '.join(meta.get('scenarios', []))}; "
             f"estimators: {', '.join(meta.get('estimators', []))}; tick rate {fmt(meta.get('rate_hz'), 1)} Hz; "
             f"statistics start at each run's initialization (`initialized at`: its pose known) or "
             f"{fmt(meta.get('warmup_s'), 1)} s after the log start, whichever is later.", "",
             f"locbench {v.get('locbench')}, numpy {v.get('numpy')}, gtsam {v.get('gtsam')}; "
             f"elapsed {fmt(meta.get('elapsed_s'), 1)} s.", "",
             "Errors are causal (the estimate a robot would use at each tick). `calibration` says whether the "
             "calibration groups were estimated online (yes: the robot config's, by default the wheel radii and "
             "the gyro bias; or the groups named, e.g. radii+track) or held at their nominal values (no). "
             "Outage drift is read at the end of the last window in which all absolute sources are out.", ""]
    estimated = tuple(dict.fromkeys(c.calibrate for c in comparison.cases if c.calibration is True and c.calibrate))
    if estimated:
        lines += [" ".join(calibration_groups_sentence(groups, comparison.robot_config.calibrate)
                           for groups in estimated), ""]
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
        smoothed = smoothed_table(g.cases)
        if smoothed:
            lines += ["Causal against smoothed: the causal estimate is what each estimator knew at each tick; a "
                      "smoother's smoothed estimate is each state as it left its window, with up to its lag of "
                      "later data (the offline optimum: with the whole log).", "", smoothed, ""]
        lags = lag_table(g.cases)
        if lags:
            lines += ["Lag trade-off (`--lags`): each fixed-lag smoother once per window; the estimators without "
                      "a window as reference. The causal estimate does not depend on the lag; the smoothed one "
                      "uses up to the lag of later data. Figure: figures/lag_tradeoff.png (first group).", "",
                      lags, ""]
        nis = nis_table(g.cases)
        if nis:
            lines += ["Innovation consistency (NIS) of every run that reports innovations (the smoother records "
                      "them with record_innovations, which adds to its step time):", "", nis, ""]
        lines += health_markdown([(c.label, c.health) for c in g.cases if c.health is not None])
        st = source_table(g.cases)
        if st:
            lines += ["Against the log's absolute sources (a fused source is not an independent reference):", "",
                      st, ""]
    if comparison.sliding_windows is not None:
        lines += sliding_markdown(comparison.sliding_windows)
    lines += _difference_lines(comparison)
    lines += ["## Runtime", "", runtime_table(comparison.cases), "", "Pooled per estimator:", "",
              runtime_summary_table(comparison.cases), "", parallel_note(comparison.metadata), ""]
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


def _difference_lines(comparison: Comparison) -> list[str]:
    from compare.report.differences import heading_table, late_table, multipath_table

    # per table: its title and its markdown (the rows are the studies' LateRow, MultipathRow, HeadingRow)
    titles: dict[str, tuple[str, Callable[[list[Any]], str]]] = {
        "late": ("Late measurements (`late_absolute`)", late_table),
        "multipath": ("Multipath at RTK sigma (`multipath_rtk`, gates on)", multipath_table),
        "heading": ("Unknown heading (`unknown_heading`)", heading_table)}
    lines: list[str] = []
    for log, tables in comparison.differences.items():
        for name, rows in tables.items():
            title, table = titles[name]
            lines += [f"## EKF against smoother on {log}: {title}", "", table(rows), ""]
    return lines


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
        from compare.report.figures import comparison_figures

        figs = comparison_figures(comparison.groups, out / "figures")
    document = results_document(comparison.groups, comparison.metadata)
    if comparison.sliding_windows is not None:
        document["sliding_windows"] = comparison.sliding_windows.to_dict()
    if comparison.differences:
        from compare.report.differences import rows_document

        document["ekf_vs_smoother"] = {log: {name: rows_document(rows) for name, rows in tables.items()}
                                       for log, tables in comparison.differences.items()}
    results = write_json(out / "results.json", document)
    report = write_text(out / "report.md", comparison_markdown(comparison, figs, out))
    return WrittenReport(results, report, figs, config)
