"""The table of how often the calibration verdict fires where calibration helped and where it harmed."""

from __future__ import annotations

from collections.abc import Sequence

from compare.studies.health_check import CLASSES, HARMED_ABOVE, HELPED_BELOW, VerdictCounts


def _cell(n: int, fired: int) -> str:
    return "–" if n == 0 else f"{fired}/{n}"


def verdict_table_markdown(rows: Sequence[VerdictCounts]) -> list[str]:
    """Per log and estimator: "fired / windows" of the verdict and of the half-shift diagnostic, per class
    of the drift ratio cal / off."""
    head = " | ".join(f"{c} fired" for c in CLASSES)
    lines = [f"Windows by drift ratio cal/off: helped < {HELPED_BELOW:g}, harmed > {HARMED_ABOVE:g}. "
             "\"fired\": the verdict said likely harming (against the uncalibrated run); "
             "in brackets the half-shift diagnostic (an estimate moving over 3σ between the run's halves), "
             "which is not the verdict.", "",
             f"| log | estimator | {head} |", "| --- | --- | " + " | ".join("---" for _ in CLASSES) + " |"]
    for r in rows:
        cells = " | ".join(f"{_cell(n, f)} ({_cell(n, h)})" for n, f, h in (r.counts[c] for c in CLASSES))
        lines.append(f"| {r.log} | {r.estimator} | {cells} |")
    return lines
