"""The ``locbench`` command: thin wrappers over library functions.

Each subcommand lives in ``compare/commands/<name>.py`` with
``add_parser(subparsers)`` registering it and setting ``func(args) -> int``.
Only this layer prints and chooses exit codes; library errors
(``LocbenchError``) become one-line messages and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from fusion.errors import LocbenchError

COMMANDS = ("simulate", "run", "align", "compare", "paper", "inspect", "convert", "bench", "sweep", "soak")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locbench", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"compare.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"compare.commands.{name}":
                continue  # command not built yet
            raise
        module.add_parser(sub)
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not args.verbose:
        for handler in logging.getLogger().handlers:
            handler.addFilter(_OncePerMessage())
    try:
        return int(args.func(args) or 0)
    except LocbenchError as exc:
        print(f"locbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
