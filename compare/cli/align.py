"""``locbench align``: the frame transform between two absolute sources (paper Section II).

Opens the log with GNSS left in raw ENU, fits Horn's closed-form rigid
transform (``compare.studies.alignment.align_log``), prints the transform and
residuals; with ``-o`` writes an includable YAML
``frames: {T_work_enu: {x_m, y_m, yaw_rad}}``.
"""

from __future__ import annotations

import argparse
import math

from compare.cli.options import add_log, add_output, add_robot, add_topics, command_parser
from compare.studies.alignment import LogAlignment, align_log, open_raw_enu_log
from fusion.errors import ConfigError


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
    parser = command_parser(subparsers, "align", "estimate the frame transform between two absolute sources (Horn)",
                            "Fit Horn's closed-form rigid transform between the frames of two absolute sources of "
                            "one log (paper Section II; GNSS left in raw ENU) and print it with its residuals; with "
                            "-o, write an includable YAML frames: {T_work_enu: {x_m, y_m, yaw_rad}}.")
    add_log(parser)
    parser.add_argument("--source", default="gnss", metavar="SOURCE", help="source whose frame is mapped (default: gnss)")
    parser.add_argument("--target", default="map_pose", metavar="SOURCE",
                        help="source whose frame is mapped into (default: map_pose)")
    add_output(parser, metavar="YAML", help="write frames: {T_work_enu: ...} here, for a robot config's include:")
    add_robot(parser)
    add_topics(parser)
    parser.add_argument("--max-gap", type=float, default=0.2, metavar="S",
                        help="max distance in time to the interpolation neighbours [s] (default 0.2)")
    parser.add_argument("--max-sigma", type=float, default=0.1, metavar="M",
                        help="max horizontal position sigma of a reliable sample [m] (default 0.1)")
    parser.add_argument("--min-segment", type=float, default=0.0, metavar="S",
                        help="min duration of a reliable segment [s] (default 0: keep all)")
    parser.add_argument("--weighted", action="store_true", help="weight pairs by their inverse horizontal variance")
    parser.set_defaults(func=run)
    return parser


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
