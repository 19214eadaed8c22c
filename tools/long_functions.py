#!/usr/bin/env python
"""Functions longer than the project's limit (80 lines, ``def`` to last line), found with ast.

The style rule holds for fusion/, baselines/ and compare/; this lists the offenders so they can be split
into named steps. Folders default to those the rule is checked on by tests/unit/test_function_length.py.

    python tools/long_functions.py [--max-lines 80] [FOLDER ...]
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MAX_LINES = 80
#: the folders checked: every package the rule holds for
FOLDERS = ("baselines", "fusion", "compare")
#: files left out, each with why (remove an entry once its file is split); none since the EKF's kernels were
#: split into their stages (fusion/_ekf_kernels/)
EXCLUDED: dict[str, str] = {}
EXCLUDED_PREFIXES = tuple(EXCLUDED)


def long_functions(folders=FOLDERS, max_lines: int = MAX_LINES, repo: Path = REPO) -> list[tuple[str, int, str, int]]:
    """(file, line, function name, length in lines) of every function (methods and nested ones too) longer
    than max_lines under the folders, files in EXCLUDED_PREFIXES left out."""
    found = []
    for folder in folders:
        for path in sorted((repo / folder).rglob("*.py")):
            rel = path.relative_to(repo).as_posix()
            if rel.startswith(EXCLUDED_PREFIXES):
                continue
            for node in ast.walk(ast.parse(path.read_text(), rel)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = (node.end_lineno or node.lineno) - node.lineno + 1
                    if length > max_lines:
                        found.append((rel, node.lineno, node.name, length))
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", default=list(FOLDERS))
    parser.add_argument("--max-lines", type=int, default=MAX_LINES)
    args = parser.parse_args(argv)
    found = long_functions(args.folders, args.max_lines)
    for rel, line, name, length in found:
        print(f"{rel}:{line}: {name} has {length} lines")
    print(f"{len(found)} function(s) over {args.max_lines} lines")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
