"""The sliding-window section of a comparison report: a table per log, a row per estimator, calibration and subset."""

from __future__ import annotations

from compare.report.markdown import calibration_groups_sentence
from compare.studies.windows import SUBSETS, SlidingWindows, WindowSummary


def _f(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"


def window_counts_line(summary: WindowSummary) -> str:
    """How many windows of one estimator were scored, which failed (with their errors) and how many were
    dropped because they start before its initialization, e.g. "ekf: 88 of 90 windows scored; 2 failed: ..."."""
    line = f"{summary.estimator}: {summary.scored_windows} of {len(summary.starts_s)} windows scored"
    if summary.failed:
        runs = "; ".join(f"window at {d.start_s:g} s, calibration {d.calibration}: {d.error}" for d in summary.failed)
        line += f"; {len({d.start_s for d in summary.failed})} failed ({runs})"
    if summary.dropped_starts_s:
        starts = ", ".join(f"{s:g}" for s in summary.dropped_starts_s)
        line += (f"; {len(summary.dropped_starts_s)} dropped, starting before the estimator was initialized "
                 f"(starts {starts} s)")
    return line + "."


def sliding_markdown(sliding: SlidingWindows) -> list[str]:
    """Report lines of ``sliding``: what was withheld and when, then one table per log."""
    spec = sliding.spec
    lines = [f"## Sliding outage windows ({spec.duration_s:g} s, one every {spec.step_s:g} s)", "",
             "Every absolute source withheld on each window; drift at the window's end. Windows starting at or "
             f"after {spec.tuning_end_s:g} s lie outside the tuning data and are reported separately. "
             "Ratio: drift(calibrated) / drift(off) on the same window. Drift is scored against the withheld "
             "absolute source's own samples at the window's end (ground truth when the log has it). A window "
             "that starts before an estimator knew its pose is dropped; a run that failed on a window is listed "
             "with its error.", "",
             calibration_groups_sentence(sliding.calibrate, sliding.config_calibrate), ""]
    for log in dict.fromkeys(s.log for s in sliding.summaries):
        lines += [f"### {log}", ""]
        lines += [f"- {window_counts_line(s)}" for s in sliding.summaries if s.log == log]
        lines += ["",
                  "| estimator | calibration | windows | median drift [m] | IQR [m] | range [m] | "
                  "median ratio | ratio IQR |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for summary in (s for s in sliding.summaries if s.log == log):
            for subset in SUBSETS:
                block = summary.subsets[subset]
                if not block.windows:
                    continue
                for label, st in block.drift_m.items():
                    r = block.ratio_to_off.get(label)
                    ratio = _f(r.median) if r else "–"
                    ratio_iqr = f"{_f(r.p25)}–{_f(r.p75)}" if r and r.n else "–"
                    lines.append(f"| {summary.estimator} | {label} ({subset.replace('_', ' ')}) | {st.n} | "
                                 f"{_f(st.median)} | {_f(st.p25)}–{_f(st.p75)} | {_f(st.min)}–{_f(st.max)} | "
                                 f"{ratio} | {ratio_iqr} |")
        lines.append("")
    return lines
