"""Scores of a smoother's smoothed trajectory, with the same metric functions as the causal estimate.

``score_smoothed`` scores a ``fusion.types.SmoothedTrajectory`` (each state's
estimate as it left the fixed-lag window, or the whole-log optimum) against
the same reference, warm-up and outage windows as the run's causal estimate,
through ``pose_errors`` and ``outage_drift`` (``compare.metrics.accuracy``):
only the estimate differs, so the two are directly comparable.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from compare.log import Trajectory
from compare.metrics.accuracy import ReferenceLike, gnss_lever_arm, outage_drift, pose_errors
from compare.metrics.result import SmoothedScores, relative_outage
from compare.metrics.stats import json_float
from fusion.config import RobotConfig
from fusion.state import S
from fusion.types import SmoothedTrajectory


def smoothed_lag_s(smoothed: SmoothedTrajectory) -> float:
    """How much later data the smoothed states had at most [s]: a smoother's ``lag_s`` (inf: the whole log),
    NaN when the trajectory does not say."""
    return float(smoothed.lag_s)


def smoothed_estimate(smoothed: SmoothedTrajectory) -> Trajectory:
    """The smoothed states' poses as a Trajectory (t, [X, Y], psi); states at one time keep the last."""
    t = np.asarray(smoothed.t, dtype=float)
    x = np.asarray(smoothed.x, dtype=float).reshape(t.size, -1)
    # a Trajectory needs strictly increasing stamps: keep the last state of any repeated time
    keep = np.append(np.diff(t) > 0, True) if t.size else np.zeros(0, dtype=bool)
    return Trajectory(t[keep], x[keep][:, [S.X, S.Y]], x[keep][:, S.PSI])


def score_smoothed(smoothed: SmoothedTrajectory, reference: ReferenceLike,
                   outage_windows: Iterable[tuple[float, float]] = (), robot_config: RobotConfig | None = None, *,
                   t_min: float | None = None, t_origin: float = 0.0, offline: bool = False) -> SmoothedScores:
    """position/yaw RMSE, final position error and outage drift of a smoothed trajectory.

    reference, outage_windows (absolute [s]), robot_config (the GNSS lever
    arm) and t_min (warm-up end, absolute [s]) as for the causal score;
    t_origin: origin of the stored outage times (the log start). offline:
    the trajectory is the whole-log optimum (``lag_s`` is then infinite).
    """
    est = smoothed_estimate(smoothed)
    lever = gnss_lever_arm(reference, robot_config)
    errors = pose_errors(est, reference, lever_arm=lever, t_min=t_min)
    yaw = errors.yaw_deg
    drift = outage_drift(est, reference, outage_windows, lever_arm=lever) if len(est.t) else []
    return SmoothedScores(
        position_rmse_m=json_float(errors.position.rmse), yaw_rmse_deg=None if yaw is None else json_float(yaw.rmse),
        position_final_m=json_float(errors.final_position_m),
        outage=tuple(relative_outage(d, t_origin) for d in drift),
        lag_s=smoothed_lag_s(smoothed), states=len(smoothed), offline=bool(offline),
        position=errors.position, yaw_deg=yaw)
