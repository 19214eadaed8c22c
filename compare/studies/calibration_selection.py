"""Which calibration groups pay on a robot: chosen by held-out outages inside the tuning data.

The one-step likelihood ``compare.studies.tune`` maximizes cannot say whether
estimating a calibration group helps an outage: a state that tracks what the
model misses improves the likelihood and then freezes a wrong value for the
whole loss (issue 13: the Husky's bias doubles its drift). So the groups are
chosen by the quantity they are for. Inside the tuning window only (data
before any scored window), every absolute source is withheld on sliding
windows (``compare.studies.windows``), the EKF runs with every subset of the
calibration groups, and each subset is scored by the median over windows of
drift(subset) / drift(nothing calibrated).

Rule: the subset with the lowest median ratio, if that is below
1 - ``margin`` (calibration must show a gain, not a tie); a subset with fewer
groups within ``tie`` of the best wins (simpler model). Otherwise nothing is
calibrated, and the report says so: on that robot the data do not support
the calibration states.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from compare.log import Log
from compare.studies.windows import Spread, WindowSpec, sliding_window_drift, summarize_windows
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.state import ablation, calibration_label

logger = logging.getLogger(__name__)

#: the best subset must beat "nothing calibrated" by this fraction of the drift (median ratio < 1 - margin)
DEFAULT_MARGIN = 0.05
#: a subset with fewer groups whose median ratio is within this of the best one is preferred
DEFAULT_TIE = 0.02


@dataclass(frozen=True)
class CalibrationSelection:
    """The groups chosen, and per subset label the ratio statistics they were chosen on.

    window_s: the tuning window [s from the log start]; windows: the sliding
    outages inside it (``WindowSpec``) and how many there were; ratios:
    {label: Spread} of drift(subset) / drift(off); drift_off_median_m: the
    median drift with nothing calibrated.
    """

    chosen: tuple[str, ...]
    window_s: tuple[float, float]
    spec: WindowSpec
    windows: int
    ratios: dict[str, Spread]
    drift_off_median_m: float | None
    margin: float
    estimator: str

    @property
    def chosen_label(self) -> str:
        return calibration_label(self.chosen)

    def to_dict(self) -> dict[str, Any]:
        return {"chosen": list(self.chosen), "window_s": list(self.window_s), "estimator": self.estimator,
                "outage_s": self.spec.duration_s, "step_s": self.spec.step_s, "windows": self.windows,
                "margin": self.margin, "drift_off_median_m": self.drift_off_median_m,
                "ratio_to_off": {k: v.to_dict() for k, v in self.ratios.items()}}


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
                       margin: float = DEFAULT_MARGIN, workers: int = 1, progress=None) -> CalibrationSelection:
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
    chosen = choose_groups(ratios, margin)
    logger.info("calibration selection on %s [%g, %g) s: %d windows, chose %s", log.name, *window_s,
                block.windows, calibration_label(chosen))
    return CalibrationSelection(chosen, (float(window_s[0]), float(window_s[1])), spec, block.windows, ratios,
                                block.drift_m["off"].median, margin, estimator)
