"""The ``locbench`` command: argument parsing, printing and exit codes, over library functions.

Each subcommand is ``compare/cli/<module>.py`` with ``add_parser(subparsers)``; a module that
fails to import is an error, never a missing subcommand. Exit codes (see EPILOG): 0 success, 1 part
of the work failed, 2 an error stopped it (one line), 130 SIGINT, 143 SIGTERM (staged outputs dropped).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
import threading

from compare.cli.options import VERBOSE_HELP, CommandParser
from fusion.errors import LocbenchError

COMMANDS = ("simulate", "run", "align", "compare", "paper", "inspect", "convert", "bench", "sweep", "soak", "tune",
            "calibration-bound", "benchmark")
#: Command modules whose name differs from the command's (``inspect`` would read as the stdlib module).
_MODULES = {"inspect": "inspect_log", "calibration-bound": "calibration_bound"}

logger = logging.getLogger("locbench")


def module_of(command: str) -> str:
    """The module that implements a command."""
    return f"compare.cli.{_MODULES.get(command, command)}"


DESCRIPTION = ("Benchmark robot localization estimators (the paper's vehicle-aware EKF, a GTSAM fixed-lag smoother, "
               "references) on the same logs: bags, text and CSV logs, or the built-in simulated robot.")
EPILOG = ("Exit codes: 0 success; 1 the command finished but part of its work failed (named in its output); "
          "2 an error stopped it (bad option, config or log), printed on one line; 130 interrupted (Ctrl-C), "
          "143 terminated (SIGTERM), both leaving the output folder as it was. "
          "'locbench COMMAND --help' describes a command.")


def version() -> str:
    """The installed package's version (package metadata), or 'unknown' from a bare checkout."""
    from importlib import metadata

    try:
        return metadata.version("locbench")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locbench", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("-v", "--verbose", action="store_true", help=VERBOSE_HELP)
    parser.add_argument("--version", action="version", version=f"locbench {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=CommandParser)
    for name in COMMANDS:
        importlib.import_module(module_of(name)).add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt, so the same clean-up runs."""


def _terminate(signum, frame) -> None:
    raise Terminated()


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


def configure_logging(verbose: bool) -> None:
    """Log to stderr: debug with -v, else warnings only, each distinct one once.

    The level is set on the handler as well as the root logger: a library may
    raise its own loggers' level (distributed sets ``distributed.*`` to INFO
    when imported, some 30 lines per Dask run) and their records reach this
    handler; without -v they stop here.
    """
    level = logging.DEBUG if verbose else logging.WARNING
    root = logging.getLogger()
    before = list(root.handlers)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for handler in root.handlers:
        if handler not in before:
            handler.setLevel(level)
    if not verbose:
        for handler in root.handlers:
            handler.addFilter(_OncePerMessage())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose)
    quiet_dask_logging(args.verbose)
    for message in args.deprecations:
        logger.warning(message)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        return int(args.func(args) or 0)
    except LocbenchError as exc:
        # one line, whatever the message holds: scripts grep it and the traceback is noise here
        message = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"locbench {args.command}: error: {message or type(exc).__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        terminated = isinstance(exc, Terminated)
        print("terminated" if terminated else "interrupted", file=sys.stderr)
        return 128 + int(signal.SIGTERM if terminated else signal.SIGINT)
    finally:
        if in_main_thread and previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
