"""``locbench align``: estimate the frame transform between two absolute sources (paper Section II).

    locbench align LOG --source gnss --target map_pose [-o alignment.yaml]
                   [--robot ROBOT_YAML] [--topics TOPICMAP_YAML]

Opens the log with GNSS left in raw ENU (the robot config's ``T_work_enu``
replaced by the identity), associates the two sources in time, keeps the
samples where both are reliable and fits Horn's closed-form rigid transform
(``fusion.alignment``). Prints the transform and residuals; with ``-o`` writes
an includable YAML ``frames: {T_work_enu: {x_m, y_m, yaw_rad}}``.

``align_log`` is the library function behind the command; only ``run`` prints.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from fusion.alignment import AlignmentResult, align_sources
from fusion.config import RobotConfig, Transform2D
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel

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
    if all(hasattr(value, k) for k in ("x_m", "y_m", "yaw_rad")):
        return Transform2D(float(value.x_m), float(value.y_m), float(value.yaw_rad))
    raise LogError(f"true_T_work_enu in the log's metadata is not a transform: {value!r}")


def _gnss_lever_arm(robot: RobotConfig | None, gnss_name: str) -> tuple[float, float] | None:
    if robot is None or gnss_name not in robot.sources:
        return None
    model = robot.sources[gnss_name].model
    if not isinstance(model, GnssModel) or model.lever_arm_d_m == 0.0:
        return None
    return (float(model.lever_arm_d_m), float(model.lever_arm_alpha_rad))


def align_log(log: Any, source: str = "gnss", target: str = "map_pose", robot: RobotConfig | None = None, *,
              max_gap_s: float = 0.2, max_sigma_m: float = 0.1, min_segment_s: float = 0.0,
              weighted: bool = False, lever_arm: tuple[float, float] | None = None) -> LogAlignment:
    """Align ``source`` to ``target`` in a ``compare.log.Log`` whose GNSS is in raw ENU.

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
    kinds = (getattr(src, "kind", ""), getattr(tgt, "kind", ""))
    src_lever = tgt_lever = None
    T_work_enu_from: str | None = None
    if kinds == (GNSS_KIND, POSE_KIND):
        tgt_lever = lever_arm if lever_arm is not None else _gnss_lever_arm(robot, source)
        T_work_enu_from = "forward"
    elif kinds == (POSE_KIND, GNSS_KIND):
        src_lever = lever_arm if lever_arm is not None else _gnss_lever_arm(robot, target)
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
    metadata = getattr(log, "metadata", None) or {}
    truth = as_transform2d(metadata.get("true_T_work_enu"))
    return LogAlignment(source, target, result, T_work_enu, src_lever or tgt_lever, truth)


def format_alignment(found: LogAlignment) -> str:
    """Human-readable summary of a LogAlignment (what ``locbench align`` prints)."""
    r = found.result
    T = r.transform
    a, s = r.association, r.selection
    lines = [
        f"T_{found.target}_{found.source} (p_{found.target} = R p_{found.source} + t):",
        f"  x_m: {T.x_m:.4f}  y_m: {T.y_m:.4f}  yaw: {T.yaw_rad:.6f} rad ({math.degrees(T.yaw_rad):.4f} deg)",
        f"residuals: rms {r.residuals.rms_m:.4f} m  max {r.residuals.max_m:.4f} m  count {r.residuals.count}",
        f"pairs: {a.n_source} {found.source} / {a.n_target} {found.target} samples, {len(a)} associated "
        f"({a.n_dropped} dropped), {s.n_kept} reliable ({s.n_high_sigma} high sigma, {s.n_short} in short "
        f"segments), {len(s.segments)} segment(s)",
        f"compared: {r.compared}",
    ]
    if found.T_work_enu is not None and found.T_work_enu is not T:
        W = found.T_work_enu
        lines.append(f"T_work_enu: x_m: {W.x_m:.4f}  y_m: {W.y_m:.4f}  yaw: {W.yaw_rad:.6f} rad "
                     f"({math.degrees(W.yaw_rad):.4f} deg)")
    err = found.error_vs_truth()
    if err is not None:
        lines.append(f"vs true T_work_enu: position error {err[0]:.4f} m, yaw error {math.degrees(err[1]):.4f} deg")
    return "\n".join(lines)


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "align", help="estimate the frame transform between two absolute sources (Horn)",
        description=__doc__.splitlines()[0])
    parser.add_argument("log", metavar="LOG", help="a bag path, or sim:SEED:mapping for the simulated mapping run")
    parser.add_argument("--source", default="gnss", help="source whose frame is mapped (default: gnss)")
    parser.add_argument("--target", default="map_pose", help="source whose frame is mapped into (default: map_pose)")
    parser.add_argument("-o", "--output", metavar="YAML", help="write frames: {T_work_enu: ...} for `include:`")
    parser.add_argument("--robot", metavar="ROBOT_YAML", help="robot config (default: built-in Yape)")
    parser.add_argument("--topics", metavar="TOPICMAP_YAML", help="topic map for bag logs")
    parser.add_argument("--max-gap", type=float, default=0.2, metavar="S",
                        help="max distance in time to the interpolation neighbours [s] (default 0.2)")
    parser.add_argument("--max-sigma", type=float, default=0.1, metavar="M",
                        help="max horizontal position sigma of a reliable sample [m] (default 0.1)")
    parser.add_argument("--min-segment", type=float, default=0.0, metavar="S",
                        help="min duration of a reliable segment [s] (default 0: keep all)")
    parser.add_argument("--weighted", action="store_true", help="weight pairs by their inverse horizontal variance")
    parser.set_defaults(func=run)
    return parser


def open_raw_enu_log(spec: str, robot: RobotConfig, topics: str | None):
    """Open a log through ``compare.io.open_log.open_log`` with T_work_enu = identity (GNSS stays in raw ENU)."""
    from compare.io.open_log import open_log

    raw_robot = dataclasses.replace(robot, T_work_enu=Transform2D())
    return open_log(spec, raw_robot, topics)


def run(args: argparse.Namespace) -> int:
    from compare.io.alignment_yaml import write_alignment_yaml
    from compare.io.config import load_robot_config

    robot = load_robot_config(args.robot)
    log = open_raw_enu_log(args.log, robot, args.topics)
    found = align_log(log, args.source, args.target, robot, max_gap_s=args.max_gap, max_sigma_m=args.max_sigma,
                      min_segment_s=args.min_segment, weighted=args.weighted)
    print(format_alignment(found))
    if args.output:
        if found.T_work_enu is None:
            raise ConfigError(f"-o writes frames.T_work_enu, which needs one GNSS and one pose source; "
                              f"{args.source!r} and {args.target!r} are not")
        r = found.result
        path = write_alignment_yaml(args.output, found.T_work_enu, comments=[
            f"locbench align {args.log} --source {args.source} --target {args.target}",
            f"residuals: rms {r.residuals.rms_m:.4f} m, max {r.residuals.max_m:.4f} m, count {r.residuals.count}",
            f"compared: {r.compared}",
        ])
        print(f"wrote {path}")
    return 0
