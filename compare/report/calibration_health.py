"""The calibration-health section of a comparison report (``compare.metrics.calibration_health``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from compare.metrics.calibration_health import STATE_UNITS, in_unit


def health_markdown(rows: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Report lines: a table of final calibration estimates with 3 sigma, bounds and range, one unit per row,
    and the warnings. rows: (run label, health dict)."""
    if not rows:
        return []
    settled = rows[0][1]["settled_after_s"]
    lines = ["### Calibration health", "",
             "Final estimate of each calibrated state with its 3σ, its physical bounds (radii ±20 % of nominal, "
             "track within 2x nominal, |b| < 10 mrad/s) and the range the estimate took after the first "
             f"{settled:g} s, all in the row's unit. `inside bounds all run`: yes when that whole range lies "
             "inside the bounds; NO when the estimate left them at some time (its final value may be back "
             "inside). Max step: the largest 10-s move of an estimate in its own sigmas. A warning's NIS is "
             "over the same part of the run, gated records left out (the NIS table above: the whole run).", "",
             f"| run | state | final | 3σ | bounds | range after {settled:g} s | inside bounds all run | "
             "max step [σ] |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, h in rows:
        for name, st in h["states"].items():
            step = st["max_step_sigma"]
            lo, hi = st["bounds"]
            span = st["range"]
            span_text = "–" if span is None else f"{_bare(name, span[0])} to {in_unit(name, span[1])}"
            inside = "yes" if st["stayed_inside"] else "NO (left them)"
            lines.append(f"| {label} | {name} | {in_unit(name, st['final'])} | {in_unit(name, st['three_sigma'], 3)} "
                         f"| {_bare(name, lo)} to {in_unit(name, hi)} | {span_text} | {inside} | "
                         f"{'–' if step is None else f'{step:.1f}'} |")
    lines.append("")
    for label, h in rows:
        if h["likely_harming"]:
            lines.append(f"- **Warning, {label}: calibration is likely harming here.** " + "; ".join(h["warnings"]))
    if any(h["likely_harming"] for _, h in rows):
        lines.append("")
    return lines


def _bare(name: str, value: float) -> str:
    """value in the state's display unit without the unit (the first of a range)."""
    return f"{value * STATE_UNITS[name][0]:.4g}"
