"""Recompute the real-log regression figures and rewrite tests/regression/real_logs.yaml.

    python tests/update_baselines.py [--check] [GROUP ...]

GROUPs are the names of tests/real_log_figures.py.GROUPS (default: all). For every figure of
the recomputed groups the value is replaced; what it is comes from the code; its tolerance
and direction (reviewed in the file) are kept, a new figure gets the code's defaults. Figures
a recomputed group no longer produces are removed; other groups' entries stay. Prints every
figure with its old and new value and the verdict the test would give. ``--check`` only
prints (exit 1 if a figure regressed beyond its tolerance). Needs the real logs (exit 2
without them).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: the tests package and its helpers

import pytest  # noqa: E402 - data_paths.require skips (raises pytest's Skipped) when a log is missing

from tests.real_log_figures import GROUPS  # noqa: E402
from tests.regression_baseline import BASELINE_FILE, Entry, load_baseline, render, rounded  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="*", metavar="GROUP", help=f"default all: {', '.join(GROUPS)}")
    parser.add_argument("--check", action="store_true", help="compare only, do not write")
    parser.add_argument("--file", type=Path, default=BASELINE_FILE, help=f"default {BASELINE_FILE}")
    args = parser.parse_args(argv)
    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown:
        parser.error(f"unknown group(s) {', '.join(unknown)}; known: {', '.join(GROUPS)}")
    logging.basicConfig(level=logging.ERROR)

    old = load_baseline(args.file) if args.file.exists() else {}
    new = {name: e for name, e in old.items() if e.group not in (args.groups or GROUPS)}
    regressions = 0
    for group in args.groups or GROUPS:
        try:
            figures = GROUPS[group]()
        except pytest.skip.Exception as exc:
            print(f"{group}: {exc}", file=sys.stderr)
            return 2
        for name, fig in figures.items():
            before = old.get(name)
            entry = Entry(name, fig.what, group, rounded(fig.value),
                          before.tolerance if before else fig.default_tolerance(),
                          before.better if before else fig.better)
            new[name] = entry
            if before is None:
                print(f"{name:48s} {'(new)':>12s} -> {entry.value:<12.6g}")
                continue
            verdict = before.check(fig.value)
            regressions += verdict.kind == "regression"
            print(f"{name:48s} {before.value:>12.6g} -> {entry.value:<12.6g} {verdict.kind}")
        for name in sorted(n for n, e in old.items() if e.group == group and n not in figures):
            print(f"{name:48s} removed (group {group} no longer computes it)")
    if args.check:
        return 1 if regressions else 0
    args.file.parent.mkdir(parents=True, exist_ok=True)
    args.file.write_text(render(new))
    print(f"wrote {args.file} ({len(new)} figures); review the diff before committing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
