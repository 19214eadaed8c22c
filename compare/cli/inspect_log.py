"""``locbench inspect``: what a log holds and which sources a topic map would produce."""

from __future__ import annotations

import argparse
import json

from compare.cli.options import add_log, add_robot, add_topics, command_parser


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "inspect", "topics, types, counts, rates, span, gaps and stamp order of a log",
        "List a bag's (or an MRCLAM text robot's) topics with message types, counts, rates, time span, "
        "gaps longer than 3 sample periods and stamps out of order; with --topics, which sources that "
        "topic map would produce (converted with --robot, default configs/robots/<map name>.yaml).")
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
    return 0
