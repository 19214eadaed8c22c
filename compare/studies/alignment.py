"""Frame alignment of two absolute sources of a log (paper Section II): the library side of ``locbench align``.

``open_raw_enu_log`` opens a log with GNSS left in raw ENU (the robot
config's ``T_work_enu`` replaced by the identity); ``align_log`` associates
two sources in time, keeps the samples where both are reliable and fits
Horn's closed-form rigid transform (``fusion.alignment``), applying the GNSS
antenna lever arm (``compare.metrics.accuracy.gnss_lever_arm``) to the pose
side so antenna positions are compared with antenna positions.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from compare.log import Log
from compare.metrics.accuracy import gnss_lever_arm
from compare.open_log import open_log
from fusion.alignment import AlignmentResult, align_sources
from fusion.config import RobotConfig, Transform2D
from fusion.errors import LogError

GNSS_KIND = "gnss"
POSE_KIND = "pose"


@dataclass(frozen=True)
class LogAlignment:
    """What ``align_log`` found.

    result: the fit, with result.transform = T_target_source;
    T_work_enu: the working(map)-from-ENU transform when one side is GNSS and
    the other a pose source (result.transform or its inverse), else None;
    lever_arm: (d_m, alpha_rad) applied to the pose side, or None;
    truth: the simulator's true T_work_enu (log.metadata["true_T_work_enu"]) if present.
    """

    source: str
    target: str
    result: AlignmentResult
    T_work_enu: Transform2D | None
    lever_arm: tuple[float, float] | None
    truth: Transform2D | None

    def error_vs_truth(self) -> tuple[float, float] | None:
        """(position error [m] at the origin of ENU, |yaw error| [rad]) of T_work_enu vs the truth, or None."""
        if self.truth is None or self.T_work_enu is None:
            return None
        dpos = math.hypot(self.T_work_enu.x_m - self.truth.x_m, self.T_work_enu.y_m - self.truth.y_m)
        dyaw = abs(math.remainder(self.T_work_enu.yaw_rad - self.truth.yaw_rad, 2 * math.pi))
        return dpos, dyaw


def as_transform2d(value: Any) -> Transform2D | None:
    """A Transform2D from a Transform2D, a mapping {x_m, y_m, yaw_rad} or None."""
    if value is None or isinstance(value, Transform2D):
        return value
    if isinstance(value, dict):
        try:
            return Transform2D(float(value.get("x_m", 0.0)), float(value.get("y_m", 0.0)),
                               float(value.get("yaw_rad", 0.0)))
        except (TypeError, ValueError):
            raise LogError(f"true_T_work_enu in the log's metadata is malformed: {value!r}") from None
    raise LogError(f"true_T_work_enu in the log's metadata is not a transform: {value!r}")


def align_log(log: Log, source: str = "gnss", target: str = "map_pose", robot: RobotConfig | None = None, *,
              max_gap_s: float = 0.2, max_sigma_m: float = 0.1, min_segment_s: float = 0.0,
              weighted: bool = False, lever_arm: tuple[float, float] | None = None) -> LogAlignment:
    """Align ``source`` to ``target`` in a Log whose GNSS is in raw ENU.

    The GNSS antenna lever arm (from ``robot.sources[<gnss>]`` unless
    ``lever_arm`` is given) is applied to the pose side with the pose's yaw,
    so antenna positions are compared with antenna positions. T_work_enu is
    returned when exactly one side is GNSS and the other a pose source.
    Raises LogError (missing sources, too few reliable pairs, degenerate data).
    """
    if source == target:
        raise LogError(f"align: source and target are the same source {source!r}")
    src = log.source(source)
    tgt = log.source(target)
    kinds = (src.kind, tgt.kind)
    src_lever = tgt_lever = None
    T_work_enu_from: str | None = None
    if kinds == (GNSS_KIND, POSE_KIND):
        tgt_lever = lever_arm if lever_arm is not None else gnss_lever_arm(src, robot)
        T_work_enu_from = "forward"
    elif kinds == (POSE_KIND, GNSS_KIND):
        src_lever = lever_arm if lever_arm is not None else gnss_lever_arm(tgt, robot)
        T_work_enu_from = "inverse"
    elif lever_arm is not None:
        raise LogError(f"align: a lever arm needs one GNSS and one pose source, got kinds {kinds[0]!r} and {kinds[1]!r}")
    result = align_sources(src, tgt, max_gap_s=max_gap_s, max_sigma_m=max_sigma_m, min_segment_s=min_segment_s,
                           source_lever_arm=src_lever, target_lever_arm=tgt_lever, weighted=weighted)
    T_work_enu = None
    if T_work_enu_from == "forward":
        T_work_enu = result.transform
    elif T_work_enu_from == "inverse":
        T_work_enu = result.transform.inverse()
    metadata = log.metadata or {}
    truth = as_transform2d(metadata.get("true_T_work_enu"))
    return LogAlignment(source, target, result, T_work_enu, src_lever or tgt_lever, truth)


def open_raw_enu_log(spec: str, robot: RobotConfig, topics: str | None):
    """Open a log through ``compare.open_log.open_log`` with T_work_enu = identity (GNSS stays in raw ENU)."""
    raw_robot = dataclasses.replace(robot, T_work_enu=Transform2D())
    return open_log(spec, raw_robot, topics)
