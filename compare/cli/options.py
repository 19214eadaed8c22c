"""The one vocabulary of the ``locbench`` commands, and the deprecated spellings it still accepts.

- ``-o/--output``: where a command writes (every command that writes);
- ``-q/--quiet``: no progress output on stderr (progress bars, per-run status
  lines); results and errors are still printed (every command);
- ``--estimators a,b``: the estimators of a command that runs several
  (compare, paper, bench, soak); ``run`` takes one ``--estimator NAME``;
- ``--duration S``: use the first S seconds of the log (bench; soak, whose
  simulated log is that long).

Old spellings keep working for one release, each with a warning on stderr
(``locbench: --out is deprecated; use -o/--output ...``, logged after the
command line is parsed): ``--out``, a repeated ``--estimator NAME`` where
``--estimators`` is meant, and space-separated lists (``--estimators a b``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

#: What --duration means, for every command that has it.
DURATION_HELP = "use the first S seconds of the log (seconds of log, not of wall time)"
QUIET_HELP = "no progress output on stderr (progress bars, per-run status lines)"
DEPRECATED_IN = "it is removed in the next release"


def note_deprecated(namespace: argparse.Namespace, message: str) -> None:
    """Record a deprecated spelling on the parsed namespace (``main`` logs the notes after parsing)."""
    namespace.deprecations = (*vars(namespace).get("deprecations", ()), message)


class _DeprecatedStore(argparse.Action):
    """An old option name for a new option: stores into the new option's dest and notes the deprecation."""

    def __init__(self, option_strings, dest, replacement: str, **kwargs):
        self.replacement = replacement
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        note_deprecated(namespace, f"{option_string} is deprecated; use {self.replacement} ({DEPRECATED_IN})")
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


def command_parser(subparsers, name: str, help: str, description: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand's parser with the options every command takes (``-q/--quiet``)."""
    p = subparsers.add_parser(name, help=help, description=description, **kwargs)
    p.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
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
        group.add_argument(spelling, dest="output", metavar=metavar, action=_DeprecatedStore,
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
    p.add_argument("--duration", type=float, default=default, metavar="S", help=DURATION_HELP + suffix)
