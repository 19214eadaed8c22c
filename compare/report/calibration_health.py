"""The calibration-health section of a comparison report (``compare.metrics.calibration_health``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

_UNITS = {"RR": (1e3, "mm"), "RL": (1e3, "mm"), "b": (1e3, "mrad/s"), "T": (1.0, "m")}


def _value(v: float, name: str, digits: str = ".4g") -> str:
    scale, unit = _UNITS[name]
    return f"{v * scale:{digits}} {unit}"


def _state_row(label: str, name: str, st: dict[str, Any]) -> str:
    lo, hi = st["bounds"]
    step = st["max_step_sigma"]
    shift = st["half_shift_sigma"]
    settled = st["settled_range"]
    span = "–" if settled is None else f"{_value(settled[0], name)} to {_value(settled[1], name)}"
    return (f"| {label} | {name} | {_value(st['final'], name)} | {_value(st['three_sigma'], name, '.3g')} | "
            f"{_value(lo, name)} to {_value(hi, name)} | {span} | {'yes' if st['stayed_inside'] else 'NO'} | "
            f"{'–' if step is None else f'{step:.1f}'} | {'–' if shift is None else f'{shift:.1f}'} |")


def health_markdown(rows: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Report lines: a table of final calibration estimates with 3 sigma, bounds and the settled range, NIS per
    source, the verdict (likely harming or not, and on what evidence) and the diagnostics. rows: (run label,
    health dict)."""
    if not rows:
        return []
    lines = ["### Calibration health", "",
             "Final estimates with 3σ; physical bounds: radii ±20 % of nominal, track within 2x nominal, "
             "|b| < 10 mrad/s. Settled range: the lowest and highest estimate after the first 30 s; \"range within "
             "bounds\" says whether all of it stayed inside the bounds. Max step: the largest 10-s move of an "
             "estimate in its own sigmas; half shift: the move between the run's two halves in its final sigma.",
             "",
             "| run | state | final | 3σ | bounds | settled range | range within bounds | max step [σ] | "
             "half shift [σ] |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, h in rows:
        lines += [_state_row(label, name, st) for name, st in h["states"].items()]
    lines += ["", "| run | source | NIS mean / dof | outside 95 % |", "| --- | --- | --- | --- |"]
    for label, h in rows:
        for src, d in h["nis"].items():
            lines.append(f"| {label} | {src} | {d['mean_per_dof']:.2f} | {100 * d['outside_95']:.0f} % |")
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
