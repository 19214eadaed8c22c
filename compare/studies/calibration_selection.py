"""Which calibration groups pay on a robot: chosen by held-out outages inside the tuning data.

The one-step likelihood ``compare.studies.tune`` maximizes cannot say whether
estimating a calibration group helps an outage: a state that tracks what the
model misses improves the likelihood and then freezes a wrong value for the
whole loss (on the Husky, estimating the bias doubles its drift). So the groups are
chosen by the quantity they are for. Inside the tuning window only (data
before any scored window), every absolute source is withheld on sliding
windows (``compare.studies.windows``), the EKF runs with every subset of the
calibration groups, and each subset is scored by the median over windows of
drift(subset) / drift(nothing calibrated).

Rule, as a model selection: the windows are split in time into ``folds``
contiguous folds; each subset's score is the mean over folds of its median
ratio in the fold, its spread the standard deviation of those fold medians,
and it is ranked by the pessimistic score + spread (a subset whose gain
shows in one fold only ranks behind a steady one). "Nothing calibrated"
takes part at 1 with no spread. Every subset ranked within ``margin`` of the
best ties with it, and the tie with the fewest groups wins (then the lower
rank): more groups are calibrated only when their gain over fewer exceeds
the spread of the ratios from fold to fold, plus the margin. When "nothing"
wins the report says so: on that robot the data do not support the
calibration states. ``choose_groups`` is the earlier rule on all windows at
once (the lowest median below 1 - margin; fewer groups within ``tie`` of it
win).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from compare.log import Log
from compare.studies.windows import Spread, WindowDrift, WindowSpec, sliding_window_drift, summarize_windows
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.state import ablation, calibration_label

logger = logging.getLogger(__name__)

#: the best subset must beat "nothing calibrated" by this fraction of the drift (median ratio < 1 - margin)
DEFAULT_MARGIN = 0.05
#: a subset with fewer groups whose median ratio is within this of the best one is preferred
DEFAULT_TIE = 0.02
#: contiguous folds of the tuning windows the selection is scored on
DEFAULT_FOLDS = 3


@dataclass(frozen=True)
class SubsetScore:
    """One subset over the folds: its median ratio drift(subset) / drift(off) per fold (None for a fold without a
    scored window), score (their mean) and spread (their standard deviation; None below two scored folds)."""

    groups: tuple[str, ...]
    fold_medians: tuple[float | None, ...]

    @property
    def _scored(self) -> list[float]:
        return [m for m in self.fold_medians if m is not None]

    @property
    def score(self) -> float | None:
        return float(np.mean(self._scored)) if self._scored else None

    @property
    def spread(self) -> float | None:
        return float(np.std(self._scored, ddof=1)) if len(self._scored) >= 2 else None

    def to_dict(self) -> dict[str, Any]:
        return {"groups": list(self.groups), "fold_medians": list(self.fold_medians), "score": self.score,
                "spread": self.spread}


def fold_scores(drifts: Sequence[WindowDrift], folds: int = DEFAULT_FOLDS) -> dict[str, SubsetScore]:
    """{subset label: SubsetScore} of one log and estimator's window drifts, the windows split by start into
    ``folds`` contiguous folds (as equal as they divide)."""
    if folds < 1:
        raise ConfigError(f"calibration selection: folds must be at least 1, got {folds!r}")
    by = {(d.calibration, d.start_s): d.drift_m for d in drifts}
    starts = sorted({d.start_s for d in drifts})
    blocks = [list(b) for b in np.array_split(np.array(starts, dtype=float), min(folds, max(len(starts), 1)))]
    out = {}
    for label in sorted({d.calibration for d in drifts} - {"off"}):
        medians = []
        for block in blocks:
            ratios = []
            for s in block:
                cal, off = by.get((label, s)), by.get(("off", s))
                if cal is not None and off:  # an unscored run or a zero drift off: no ratio
                    ratios.append(cal / off)
            medians.append(Spread.of(ratios).median)
        out[label] = SubsetScore(tuple(label.split("+")), tuple(medians))
    return out


def choose_groups_by_folds(scores: dict[str, SubsetScore], margin: float = DEFAULT_MARGIN) -> tuple[str, ...]:
    """The rule of the module docstring on {subset label: SubsetScore}; () when nothing calibrated wins."""
    ranked = [(1.0, ())] + [(sc.score + sc.spread, sc.groups) for sc in scores.values()
                            if sc.score is not None and sc.spread is not None]  # no spread measured: no evidence
    best = min(rank for rank, _ in ranked)
    return min((len(groups), rank, groups) for rank, groups in ranked if rank <= best + margin)[2]


@dataclass(frozen=True)
class CalibrationSelection:
    """The groups chosen, and per subset label the ratio statistics they were chosen on.

    window_s: the tuning window [s from the log start]; windows: the sliding
    outages inside it (``WindowSpec``) and how many there were; ratios:
    {label: Spread} of drift(subset) / drift(off); drift_off_median_m: the
    median drift with nothing calibrated; scores: {label: SubsetScore} over the
    folds the choice was made on; drifts: every run on every window.
    """

    chosen: tuple[str, ...]
    window_s: tuple[float, float]
    spec: WindowSpec
    windows: int
    ratios: dict[str, Spread]
    drift_off_median_m: float | None
    margin: float
    estimator: str
    folds: int = DEFAULT_FOLDS
    scores: dict[str, SubsetScore] = field(default_factory=dict)
    drifts: tuple[WindowDrift, ...] = ()

    @property
    def chosen_label(self) -> str:
        return calibration_label(self.chosen)

    def to_dict(self) -> dict[str, Any]:
        return {"chosen": list(self.chosen), "window_s": list(self.window_s), "estimator": self.estimator,
                "outage_s": self.spec.duration_s, "step_s": self.spec.step_s, "windows": self.windows,
                "margin": self.margin, "drift_off_median_m": self.drift_off_median_m,
                "ratio_to_off": {k: v.to_dict() for k, v in self.ratios.items()}, "folds": self.folds,
                "fold_scores": {k: v.to_dict() for k, v in self.scores.items()}}


def choose_groups(ratios: dict[str, Spread], margin: float = DEFAULT_MARGIN,
                  tie: float = DEFAULT_TIE) -> tuple[str, ...]:
    """The rule of the module docstring on {subset label: ratio statistics}; () when no subset gains."""
    scored = [(tuple(label.split("+")), st.median) for label, st in ratios.items()
              if label != "off" and st.median is not None]
    if not scored:
        return ()
    best = min(m for _, m in scored)
    if not best < 1.0 - margin:
        return ()
    near = [(len(groups), m, groups) for groups, m in scored if m <= best + tie]
    return min(near)[2]


def select_calibration(log: Log, robot: RobotConfig, window_s: tuple[float, float], spec: WindowSpec, *,
                       topic_map=None, estimator: str = "ekf", groups: Sequence[str] | None = None,
                       margin: float = DEFAULT_MARGIN, folds: int = DEFAULT_FOLDS, workers: int = 1,
                       progress=None) -> CalibrationSelection:
    """Run the held-out outages of the module docstring on ``window_s`` of ``log`` (as read: the robot's
    time offsets are applied here) and choose the calibration groups."""
    from compare.studies.tune import window_log

    if not 0.0 <= margin < 1.0:
        raise ConfigError(f"calibration selection: margin must be in [0, 1), got {margin!r}")
    window = window_log(log, *window_s)
    if log.reference is not None:  # ground truth inside the window scores the drift (else the withheld source)
        ref = log.reference
        keep = (ref.t >= log.t_start + window_s[0]) & (ref.t < log.t_start + window_s[1])
        if keep.any():
            window = replace(window, reference=replace(ref, t=ref.t[keep], xy=ref.xy[keep], yaw=ref.yaw[keep]))
    subsets = ablation(groups) if groups is not None else ablation()
    drifts = sliding_window_drift(window, robot, [estimator], subsets, spec, topic_map=topic_map,
                                  workers=workers, progress=progress)
    if not drifts:
        raise ConfigError(f"calibration selection: no {spec.duration_s:g} s outage window (one every "
                          f"{spec.step_s:g} s) fits in [{window_s[0]:g}, {window_s[1]:g}) s of {log.name} with the "
                          "absolute sources present before and after it; use shorter windows")
    (summary,) = summarize_windows(drifts, tuning_end_s=float("inf"))
    block = summary.subsets["all"]
    ratios = dict(block.ratio_to_off)
    scores = fold_scores(drifts, folds)
    chosen = choose_groups_by_folds(scores, margin)
    logger.info("calibration selection on %s [%g, %g) s: %d windows in %d folds, chose %s", log.name, *window_s,
                block.windows, folds, calibration_label(chosen))
    return CalibrationSelection(chosen, (float(window_s[0]), float(window_s[1])), spec, block.windows, ratios,
                                block.drift_m["off"].median, margin, estimator, folds, scores, tuple(drifts))
