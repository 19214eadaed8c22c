"""The ``locbench`` command: argument parsing and printing only, over library functions.

Each subcommand lives in ``compare/cli/<module>.py`` (``COMMANDS`` names
them; ``module_of`` gives the module) with ``add_parser(subparsers)``
registering it and setting ``func(args) -> int``; every command module must
import (a broken command module is an error, never a silently missing
subcommand). The shared vocabulary (-o/--output, -q/--quiet, --estimators
a,b, --duration) and the deprecated spellings are in ``compare.cli.options``.
Only this layer prints and chooses exit codes:

- 0: success;
- 1: the command ran to the end but part of its work failed (a failed case of
  ``compare`` or ``paper``, a failed cell of ``sweep``, a failed check of
  ``soak``); the outputs are written and name the failures;
- 2: an error stopped the command: a library error (``LocbenchError``: bad
  config, log or option), printed as one line ``locbench CMD: error: ...``,
  or a usage error from argparse;
- 130: interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from fusion.errors import LocbenchError

COMMANDS = ("simulate", "run", "align", "compare", "paper", "inspect", "convert", "bench", "sweep", "soak", "tune")
#: Command modules whose name differs from the command's (``inspect`` would read as the stdlib module).
_MODULES = {"inspect": "inspect_log"}

logger = logging.getLogger("locbench")


def module_of(command: str) -> str:
    """The module that implements a command."""
    return f"compare.cli.{_MODULES.get(command, command)}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locbench", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(module_of(name)).add_parser(sub)
    return parser


class _OncePerMessage(logging.Filter):
    """Show each distinct warning once (the same log opened for many runs repeats its warnings)."""

    def __init__(self) -> None:
        super().__init__()
        self._seen: set[tuple[str, str]] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        key = (record.name, record.getMessage())
        if key in self._seen:
            return False
        self._seen.add(key)
        return True


#: dask's distributed logs its scheduler's and workers' life at INFO (about 30 lines a cluster); dask reads
#: this from the environment, in the driver and in the worker processes it starts
DASK_LOG_LEVEL_ENV = "DASK_LOGGING__DISTRIBUTED"


def quiet_dask_logging(verbose: bool) -> None:
    """Without -v, distributed logs warnings and errors only (a level the user set in the environment wins)."""
    if verbose:
        return
    os.environ.setdefault(DASK_LOG_LEVEL_ENV, "warning")
    if "distributed" in sys.modules:  # imported already: its loggers were configured from the old setting
        logging.getLogger("distributed").setLevel(os.environ[DASK_LOG_LEVEL_ENV].upper())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not args.verbose:
        for handler in logging.getLogger().handlers:
            handler.addFilter(_OncePerMessage())
    quiet_dask_logging(args.verbose)
    for message in args.deprecations:
        logger.warning(message)
    try:
        return int(args.func(args) or 0)
    except LocbenchError as exc:
        # one line, whatever the message holds: scripts grep it and the traceback is noise here
        message = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"locbench {args.command}: error: {message or type(exc).__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
