"""Does the calibration-health verdict discriminate? Counted on sliding outage windows of real logs.

On every window (``compare.studies.windows``) each estimator runs with and
without calibration; the drift ratio cal / off says whether calibration
helped (below ``helped_below``) or harmed (above ``harmed_above``) there,
measured against the log's reference or withheld source. The verdict of the
calibrated run (``compare.metrics.calibration_verdict``) never sees that
reference; this study counts how often it says "likely harming" in each
class: the verdict as a comparison gives it (against the uncalibrated run of
the same window), and, to show why it is not the verdict, the half-shift
diagnostic (any calibrated estimate moving more than ``shift_sigma`` between
the run's halves).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from compare.log import Log
from compare.metrics.calibration_verdict import VerdictThresholds
from compare.studies.windows import WindowDrift, WindowSpec, sliding_window_groups
from fusion.config import RobotConfig

#: drift ratio cal / off below which calibration helped, above which it harmed (the brief of issue 32)
HELPED_BELOW = 0.9
HARMED_ABOVE = 1.1
CLASSES = ("helped", "neutral", "harmed")


@dataclass(frozen=True)
class WindowVerdict:
    """One calibrated run on one window: drift_ratio cal / off (None when either was not scored), the
    verdict against the uncalibrated run (likely_harming, its basis and return_ratio), and whether the half-shift
    diagnostic fired."""

    log: str
    estimator: str
    start_s: float
    drift_ratio: float | None
    likely_harming: bool
    basis: str
    return_ratio: float | None
    half_shift_fired: bool

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "estimator": self.estimator, "start_s": self.start_s,
                "drift_ratio": self.drift_ratio, "likely_harming": self.likely_harming, "basis": self.basis,
                "return_ratio": self.return_ratio, "half_shift_fired": self.half_shift_fired}


def window_verdicts(log: str | Log, robot: RobotConfig, spec: WindowSpec, estimators: Sequence[str] = ("ekf",), *,
                    topic_map=None, workers: int = 1, progress=None,
                    shift_sigma: float = VerdictThresholds().shift_sigma) -> list[WindowVerdict]:
    """Every estimator with the robot's calibration ("cal on", as ``locbench compare`` runs it) and without, on
    every window of ``log``; one ``WindowVerdict`` per calibrated run."""
    starts, groups = sliding_window_groups(log, robot, estimators, (True, False), spec, topic_map=topic_map,
                                           workers=workers, progress=progress)
    out = []
    for start, group in zip(starts, groups, strict=True):
        off = {c.estimator: WindowDrift.of_case(group.log_name, start, c).drift_m for c in group.cases
               if not c.calibrate}
        for case in group.cases:
            if not case.calibrate or case.health is None:
                continue
            drift, base = WindowDrift.of_case(group.log_name, start, case).drift_m, off.get(case.estimator)
            ratio = drift / base if drift is not None and base else None
            verdict = case.health["verdict"]
            shifts = [st["half_shift_sigma"] for st in case.health["states"].values()]
            out.append(WindowVerdict(group.log_name, case.estimator, start, ratio, bool(verdict["likely_harming"]),
                                     str(verdict["basis"]), verdict["return_ratio"],
                                     any(v is not None and v > shift_sigma for v in shifts)))
    return out


def ratio_class(ratio: float | None, helped_below: float = HELPED_BELOW, harmed_above: float = HARMED_ABOVE
                ) -> str | None:
    if ratio is None:
        return None
    return "helped" if ratio < helped_below else "harmed" if ratio > harmed_above else "neutral"


@dataclass(frozen=True)
class VerdictCounts:
    """Per log and estimator, per class of ``CLASSES``: (windows, verdict fired, half-shift diagnostic fired)."""

    log: str
    estimator: str
    counts: dict[str, tuple[int, int, int]]

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "estimator": self.estimator,
                "counts": {k: {"windows": n, "fired": f, "half_shift_fired": h} for k, (n, f, h) in self.counts.items()}}


def verdict_counts(verdicts: Sequence[WindowVerdict], helped_below: float = HELPED_BELOW,
                   harmed_above: float = HARMED_ABOVE) -> list[VerdictCounts]:
    """The table of the module docstring, per (log, estimator) in sorted order, then one row "all"."""
    keys = sorted({(v.log, v.estimator) for v in verdicts})
    rows = [_count(log, est, [v for v in verdicts if (v.log, v.estimator) == (log, est)], helped_below,
                   harmed_above) for log, est in keys]
    if len(keys) > 1:
        rows.append(_count("all", "all", verdicts, helped_below, harmed_above))
    return rows


def _count(log: str, estimator: str, verdicts: Sequence[WindowVerdict], helped_below: float,
           harmed_above: float) -> VerdictCounts:
    counts = {}
    for cls in CLASSES:
        chosen = [v for v in verdicts if ratio_class(v.drift_ratio, helped_below, harmed_above) == cls]
        counts[cls] = (len(chosen), sum(v.likely_harming for v in chosen), sum(v.half_shift_fired for v in chosen))
    return VerdictCounts(log, estimator, counts)
