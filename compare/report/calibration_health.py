"""The calibration-health section of a comparison report (``compare.metrics.calibration_health``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def health_markdown(rows: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Report lines: a table of final calibration estimates with 3 sigma and bounds, NIS per source, and the
    warnings. rows: (run label, health dict)."""
    if not rows:
        return []
    lines = ["### Calibration health", "",
             "Final estimates with 3σ; bounds: radii ±20 % of nominal, track within 2x nominal, |b| < 10 mrad/s. "
             "Max step: the largest 10-s move of an estimate in its own sigmas.", "",
             "| run | state | final | 3σ | inside bounds | max step [σ] |", "| --- | --- | --- | --- | --- | --- |"]
    for label, h in rows:
        for name, st in h["states"].items():
            scale, unit = (1e3, "mm") if name in ("RR", "RL") else (1e3, "mrad/s") if name == "b" else (1.0, "m")
            step = st["max_step_sigma"]
            lines.append(f"| {label} | {name} | {st['final'] * scale:.4g} {unit} | {st['three_sigma'] * scale:.3g} | "
                         f"{'yes' if st['stayed_inside'] else 'NO'} | {'–' if step is None else f'{step:.1f}'} |")
    lines += ["", "| run | source | NIS mean / dof | outside 95 % |", "| --- | --- | --- | --- |"]
    for label, h in rows:
        for src, d in h["nis"].items():
            lines.append(f"| {label} | {src} | {d['mean_per_dof']:.2f} | {100 * d['outside_95']:.0f} % |")
    lines.append("")
    for label, h in rows:
        if h["likely_harming"]:
            lines.append(f"- **Warning, {label}: calibration is likely harming here.** " + "; ".join(h["warnings"]))
    if any(h["likely_harming"] for _, h in rows):
        lines.append("")
    return lines
