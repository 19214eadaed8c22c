"""``locbench inspect``: what a log holds and which sources a topic map would produce."""

from __future__ import annotations

import argparse
import json
import sys

from compare.cli.options import add_log, add_robot, add_topics, command_parser


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "inspect", "topics, types, counts, rates, span, gaps and stamp order of a log",
        "List a bag's (or an MRCLAM text robot's) topics with message types, counts, rates, time span, "
        "gaps longer than 3 sample periods and stamps out of order; with --topics, which sources that "
        "topic map would produce (converted with --robot, default configs/robots/<map name>.yaml). A column map "
        "(format: csv) lists each file's parts and reads each source on its own. Exit status 2 when a source "
        "of the map cannot be read.")
    add_log(p, help="a ROS 1 .bag, a ROS 2 bag folder, an MRCLAM stem (.../D6_R1), or a text/CSV log with its "
                     "column map (--topics)")
    add_topics(p, help="topic map YAML of a bag (e.g. configs/sources/husky.yaml), or column map of a text/CSV "
                       "log: also list the sources it would produce")
    add_robot(p, help="robot config to convert the sources with (default configs/robots/<map name>.yaml)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from compare.io.bag_summary import format_inspection, inspect_log
    from compare.io.config import load_robot_config

    robot = load_robot_config(args.robot) if args.robot else None
    ins = inspect_log(args.log, args.topics, robot)
    if args.json:
        print(json.dumps(ins.to_dict(), indent=2, default=str))
    else:
        print(format_inspection(ins))
    bad = ins.unreadable
    if bad:  # the listing above says why for each; the exit code says it to scripts
        more = f" (and {len(bad) - 1} more: {', '.join(s.name for s in bad[1:])})" if len(bad) > 1 else ""
        first = "; ".join(line.strip() for line in bad[0].detail.splitlines() if line.strip()) or bad[0].status
        print(f"locbench inspect: error: {args.log}: source {bad[0].name} cannot be read: {first}{more}",
              file=sys.stderr)
        return 2
    return 0
