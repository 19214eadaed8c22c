"""The calibration-health section of a comparison report (``compare.metrics.calibration_health``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from compare.metrics.calibration_health import STATE_UNITS, in_unit


def health_markdown(rows: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Report lines: a table of final calibration estimates with 3 sigma, bounds and range, one unit per row,
    NIS per source, the verdict (likely harming or not, and on what evidence) and the diagnostics. rows: (run
    label, health dict)."""
    if not rows:
        return []
    settled = rows[0][1]["settled_after_s"]
    lines = ["### Calibration health", "",
             "Final estimate of each calibrated state with its 3σ, its physical bounds (radii ±20 % of nominal, "
             "track within 2x nominal, |b| < 10 mrad/s) and the range the estimate took after the first "
             f"{settled:g} s, all in the row's unit. `inside bounds all run`: yes when that whole range lies "
             "inside the bounds; NO when the estimate left them at some time (its final value may be back "
             "inside). Max step: the largest 10-s move of an estimate in its own sigmas; half shift: the move "
             "between the run's two halves in its final sigma.", "",
             f"| run | state | final | 3σ | bounds | range after {settled:g} s | inside bounds all run | "
             "max step [σ] | half shift [σ] |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, h in rows:
        for name, st in h["states"].items():
            step, shift = st["max_step_sigma"], st["half_shift_sigma"]
            lo, hi = st["bounds"]
            span = st["range"]
            span_text = "–" if span is None else f"{_bare(name, span[0])} to {in_unit(name, span[1])}"
            inside = "yes" if st["stayed_inside"] else "NO (left them)"
            lines.append(f"| {label} | {name} | {in_unit(name, st['final'])} | {in_unit(name, st['three_sigma'], 3)} "
                         f"| {_bare(name, lo)} to {in_unit(name, hi)} | {span_text} | {inside} | "
                         f"{'–' if step is None else f'{step:.1f}'} | {'–' if shift is None else f'{shift:.1f}'} |")
    lines.append("")
    lines += _verdict_lines(rows)
    return lines


_BASIS = {"outage_returns": "the position error where the absolute sources return after a gap, against the "
                            "uncalibrated run",
          "none": ""}


def _verdict_lines(rows: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    lines = []
    for label, h in rows:
        basis = _BASIS[h["verdict"]["basis"]]
        if h["likely_harming"]:
            lines.append(f"- **Warning, {label}: calibration is likely harming here** (from {basis}): "
                         + "; ".join(h["warnings"]))
        elif h["verdict"]["basis"] == "none":
            lines.append(f"- {label}: not judged: no gap of the absolute sources with an uncalibrated run to compare "
                         "against (`--sliding-windows` gives one per window).")
        else:
            lines.append(f"- {label}: no sign that calibration harms (from {basis}).")
        if h["diagnostics"]:
            lines.append("  Diagnostics (information, not the verdict): " + "; ".join(h["diagnostics"]))
    return lines + [""]
def _bare(name: str, value: float) -> str:
    """value in the state's display unit without the unit (the first of a range)."""
    return f"{value * STATE_UNITS[name][0]:.4g}"
