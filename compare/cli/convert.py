"""``locbench convert``: convert a bag between ROS 1, ROS 2 sqlite3 and ROS 2 mcap."""

from __future__ import annotations

import argparse

from compare.cli.options import DeprecatedPositional, add_output, command_parser
from compare.io.bags import FORMATS


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "convert", "convert a bag between ROS 1, ROS 2 sqlite3 and ROS 2 mcap",
        "Convert IN to OUT (rosbags does the work). The format is --format or follows OUT's name: "
        "*.bag is ROS 1, *.mcap a ROS 2 folder with mcap storage, otherwise a ROS 2 sqlite3 folder. "
        "OUT must not exist.")
    p.add_argument("input", metavar="IN", help="ROS 1 .bag file or ROS 2 bag folder")
    # the old spelling: OUT as a second positional argument
    p.add_argument("positional_output", nargs="?", metavar="OUT", action=DeprecatedPositional,
                   replacement="-o/--output OUT", help=argparse.SUPPRESS)
    add_output(p, metavar="OUT", help="output bag (must not exist)")
    p.add_argument("--format", choices=FORMATS, help="output format (default: from OUT's name)")
    p.add_argument("--topic", action="append", dest="topics", metavar="TOPIC",
                   help="convert only this topic (repeatable; default all)")
    p.set_defaults(func=run)
    return p


def output_of(args: argparse.Namespace) -> str:
    """-o/--output, or the deprecated positional OUT; ConfigError for none or both."""
    from fusion.errors import ConfigError

    if args.positional_output is not None and args.output is not None:
        raise ConfigError("give OUT once: -o/--output OUT (a second positional OUT is the old spelling)")
    if args.output is None and args.positional_output is None:
        raise ConfigError("give the output bag: -o/--output OUT")
    return args.output or args.positional_output


def run(args: argparse.Namespace) -> int:
    from compare.io.convert import convert_bag

    result = convert_bag(args.input, output_of(args), args.format, topics=args.topics)
    print(f"{result.src} ({result.src_format}) -> {result.dst} ({result.fmt})")
    for topic, count in sorted(result.topics.items()):
        print(f"  {topic:<36} {count:>7} msgs")
    return 0
