"""The one vocabulary of the ``locbench`` commands and the deprecated spellings it still accepts.

Shared options (-o/--output, -q/--quiet, --estimators a,b, --duration, --workers N, --calibrate
GROUPS, LOG, --robot ROBOT_YAML, --topics TOPIC_MAP_YAML), their argparse types and help formatter.
An old spelling (--out, a repeated --estimator, space-separated lists) still works for one release,
with a warning on stderr naming the new one.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any

#: The metavars of one kind of argument, the same in every command.
ROBOT_YAML, TOPIC_MAP_YAML, SCENARIO_YAML = "ROBOT_YAML", "TOPIC_MAP_YAML", "SCENARIO"
#: What a LOG argument may be, for every command that opens logs by spec (``compare.open_log``).
LOG_HELP = ("a ROS 1 .bag, a ROS 2 bag folder (sqlite3 or mcap), a text or CSV log read through a column map "
            "(--topics; MRCLAM: the D6_R1 stem), or sim / sim:SEED / sim:SEED:mapping / sim:SEED:main:realistic "
            "for the built-in simulator")
#: What --duration means, for every command that has it.
DURATION_HELP = "use the first S seconds of the log (seconds of log, not of wall time)"
QUIET_HELP = "no progress output on stderr (progress bars, per-run status lines)"
VERBOSE_HELP = "log debug and info messages too (a Dask cluster's among them); before or after the command"
DEPRECATED_IN = "it is removed in the next release"


def note_deprecated(namespace: argparse.Namespace, message: str) -> None:
    """Record a deprecated spelling on the parsed namespace (``main`` logs the notes after parsing)."""
    namespace.deprecations = (*vars(namespace).get("deprecations", ()), message)


class DeprecatedStore(argparse.Action):
    """An old option name for a new option: stores into the new option's dest and notes the deprecation."""

    def __init__(self, option_strings, dest, replacement: str, **kwargs):
        self.replacement = replacement
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        note_deprecated(namespace, f"{option_string} is deprecated; use {self.replacement} ({DEPRECATED_IN})")
        setattr(namespace, self.dest, values)


class DeprecatedFlag(argparse.Action):
    """An old flag (no value) that another option's value now spells: stores True and notes the deprecation."""

    def __init__(self, option_strings, dest, replacement: str, **kwargs):
        self.replacement = replacement
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        note_deprecated(namespace, f"{option_string} is deprecated; use {self.replacement} ({DEPRECATED_IN})")
        setattr(namespace, self.dest, True)


class DeprecatedChoice(argparse.Action):
    """An old option with choices that another option now spells: stores the value and notes the deprecation,
    naming the new spelling of the value given (``replacements``: value -> new spelling)."""

    def __init__(self, option_strings, dest, replacements: dict[str, str], **kwargs):
        self.replacements = replacements
        super().__init__(option_strings, dest, choices=tuple(replacements), **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        note_deprecated(namespace, f"{option_string} {values} is deprecated; use {self.replacements[values]} "
                                   f"({DEPRECATED_IN})")
        setattr(namespace, self.dest, values)


class DeprecatedPositional(argparse.Action):
    """An old positional argument (``nargs="?"``) that is now an option: stores it and notes the deprecation."""

    def __init__(self, option_strings, dest, replacement: str, **kwargs):
        self.replacement = replacement
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if values is not None and values != self.default:
            note_deprecated(namespace, f"{self.metavar or self.dest} as a positional argument is deprecated; "
                                       f"use {self.replacement} ({DEPRECATED_IN})")
        setattr(namespace, self.dest, values)


class _NameList(argparse.Action):
    """``--estimators a,b`` (and, where a command took a space-separated list, deprecated ``--estimators a b``):
    a tuple of names from ``choices_list``."""

    def __init__(self, option_strings, dest, choices_list: Sequence[str], spaced: bool = False, **kwargs):
        self.choices_list = tuple(choices_list)
        # one value unless the old spelling was a space-separated list (a positional after it would be eaten)
        super().__init__(option_strings, dest, nargs="+" if spaced else None, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if isinstance(values, str):
            values = [values]
        if len(values) > 1:
            note_deprecated(namespace, f"{option_string} {' '.join(values)} is deprecated; use {option_string} "
                                       f"{','.join(values)} ({DEPRECATED_IN})")
        names = tuple(n.strip() for v in values for n in v.split(",") if n.strip())
        for name in names:
            if name not in self.choices_list:
                parser.error(f"argument {option_string}: invalid choice: {name!r} "
                             f"(choose from {', '.join(self.choices_list)})")
        if not names:
            parser.error(f"argument {option_string}: give at least one name")
        setattr(namespace, self.dest, names)


class _AppendDeprecated(argparse.Action):
    """A repeated ``--estimator NAME`` where ``--estimators a,b`` is meant (deprecated)."""

    def __init__(self, option_strings, dest, choices_list: Sequence[str], replacement: str, **kwargs):
        self.choices_list = tuple(choices_list)
        self.replacement = replacement
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if values not in self.choices_list:
            parser.error(f"argument {option_string}: invalid choice: {values!r} "
                         f"(choose from {', '.join(self.choices_list)})")
        if not vars(namespace).get("_appended_" + self.dest, False):
            note_deprecated(namespace, f"{option_string} NAME is deprecated; use {self.replacement} ({DEPRECATED_IN})")
            setattr(namespace, self.dest, ())
            setattr(namespace, "_appended_" + self.dest, True)
        setattr(namespace, self.dest, (*getattr(namespace, self.dest), values))


class HelpFormatter(argparse.HelpFormatter):
    """Shows each option's default after its help, unless the help already states it (or it has none)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (not action.option_strings or "default" in text or default in (None, False, (), [], argparse.SUPPRESS)
                or text == argparse.SUPPRESS):
            return text
        values = default if isinstance(default, (tuple, list)) else (default,)
        shown = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)
        return f"{text} (default {shown.replace('%', '%%')})"


class CommandParser(argparse.ArgumentParser):
    """A subcommand's parser: an unknown option is its own usage error (argparse would hand it back to the
    top-level parser, which prints the top-level usage)."""

    def parse_known_args(self, args=None, namespace=None):
        parsed, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed, extras


def command_parser(subparsers, name: str, help: str, description: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand's parser with the options every command takes (``-q/--quiet``, ``-v/--verbose``)."""
    p = subparsers.add_parser(name, help=help, description=description, formatter_class=HelpFormatter, **kwargs)
    p.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
    # SUPPRESS: a -v given before the command is kept when none follows it
    p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=VERBOSE_HELP)
    p.set_defaults(deprecations=())
    return p


def add_output(p: argparse.ArgumentParser, *, metavar: str, help: str, required: bool = False,
               old: Sequence[str] = ()) -> None:
    """``-o/--output`` (dest ``output``), with old names (e.g. ``--out``) as deprecated aliases."""
    if not old:
        p.add_argument("-o", "--output", metavar=metavar, help=help, required=required)
        return
    group = p.add_mutually_exclusive_group(required=required)
    group.add_argument("-o", "--output", metavar=metavar, help=help)
    for spelling in old:
        group.add_argument(spelling, dest="output", metavar=metavar, action=DeprecatedStore,
                           replacement="-o/--output", help=argparse.SUPPRESS)


FORCE_HELP = ("replace files in the output folder that no earlier run of this command wrote (by default such a "
              "file is an error, and the outputs of earlier runs are replaced as a set)")


def add_force(p: argparse.ArgumentParser, help: str = FORCE_HELP) -> None:
    """``--force``: the permission to replace files locbench did not write (dest ``force``)."""
    p.add_argument("--force", action="store_true", help=help)


def add_estimators(p: argparse.ArgumentParser, choices: Sequence[str], default: Sequence[str], *,
                   old_repeated: str | None = None, old_spaced: bool = False, help: str | None = None) -> None:
    """``--estimators a,b`` (dest ``estimators``, a tuple) from ``choices``; old_repeated: a deprecated
    repeatable one-name option (e.g. ``--estimator``) appending to the same list; old_spaced: the command
    took ``--estimators a b`` before (still accepted, deprecated)."""
    p.add_argument("--estimators", action=_NameList, choices_list=choices, spaced=old_spaced, default=tuple(default),
                   metavar="NAME[,NAME...]",
                   help=(help or "comma list of estimators") + f" (default {','.join(default)}; "
                        f"known: {', '.join(choices)})")
    if old_repeated:
        p.add_argument(old_repeated, dest="estimators", action=_AppendDeprecated, choices_list=choices,
                       replacement="--estimators a,b", help=argparse.SUPPRESS)


def add_duration(p: argparse.ArgumentParser, default: float | None = None) -> None:
    """``--duration S`` with its one meaning (``DURATION_HELP``)."""
    suffix = "" if default is None else f" (default {default:g})"
    p.add_argument("--duration", type=seconds("--duration", positive=True), default=default, metavar="S",
                   help=DURATION_HELP + suffix)


def positive_int(option: str):
    """An argparse type: an integer of 1 or more, the error naming ``option``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be a positive integer, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{option} must be a positive integer, got {text!r}")
        return value
    return parse


def hertz(option: str):
    """An argparse type: a finite rate above 0 Hz, the error naming ``option``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{option} must be a finite rate above 0 Hz, got {text!r}")
        return value
    return parse


def add_rate(p: argparse.ArgumentParser) -> None:
    """``--rate HZ``: the tick rate (dest ``rate``; None: the robot config's)."""
    p.add_argument("--rate", type=hertz("--rate"), metavar="HZ",
                   help="tick rate [Hz] (default: the robot config's estimator.rate_hz, 60 for the built-in yape)")


def seconds(option: str, *, positive: bool = False):
    """An argparse type: a finite number of seconds, 0 or more (more than 0 with ``positive``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be a number of seconds, got {text!r}") from None
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            bound = "more than 0" if positive else "0 or more"
            raise argparse.ArgumentTypeError(f"{option} must be a finite number of seconds, {bound}, got {text!r}")
        return value
    return parse


def add_workers(p: argparse.ArgumentParser, default: int | None, help: str = "worker processes") -> None:
    """``--workers N`` (a positive integer); default None: the command's own (``default_workers``: up to 2)."""
    suffix = " (default: up to 2, the CPUs this process may use)" if default is None else ""
    p.add_argument("--workers", type=positive_int("--workers"), default=default, metavar="N", help=help + suffix)


def add_executor(p: argparse.ArgumentParser, what: str) -> None:
    """``--workers N``, ``--executor local|dask`` and ``--scheduler ADDRESS`` of a command that runs its
    ``what`` (cells, runs) through the sweep machinery."""
    add_workers(p, 1, help="worker processes (local) or LocalCluster workers (dask)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help=f"where the {what} run: local processes, or a Dask cluster (--scheduler, else a LocalCluster)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://host:8786 (default: a LocalCluster)")


def add_log(p: argparse.ArgumentParser, nargs: str | None = None, help: str = LOG_HELP) -> None:
    """The LOG positional (dest ``log``, or ``logs`` with nargs) with its one help text."""
    if nargs is None:
        p.add_argument("log", metavar="LOG", help=help)
    else:
        p.add_argument("logs", nargs=nargs, metavar="LOG", help=help)


def add_robot(p: argparse.ArgumentParser, *, required: bool = False, help: str | None = None) -> None:
    """``--robot ROBOT_YAML``."""
    p.add_argument("--robot", metavar=ROBOT_YAML, required=required,
                   help=help or "robot config YAML (default configs/robots/yape.yaml)")


def add_topics(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--topics TOPIC_MAP_YAML``: the topic map of bags, or the column map of text/CSV logs."""
    p.add_argument("--topics", metavar=TOPIC_MAP_YAML,
                   help=help or "topic map YAML of a bag, or column map of a text/CSV log "
                                "(default configs/sources/yape.yaml for bags)")


def add_calibrate(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--calibrate GROUPS``: the one calibration option (``fusion.state.parse_calibrate`` reads it)."""
    p.add_argument("--calibrate", metavar="GROUPS",
                   help=help or "the calibration groups estimated online: a comma list of radii, bias, track, or "
                                "all, or none (everything at nominal, the paper's ablation); default: the robot "
                                "config's estimator.calibrate")
