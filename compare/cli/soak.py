"""``locbench soak``: every estimator on a long simulated log, checked for NaN, SPD, memory and step time.

Runs ``compare.studies.soak.soak``: the simulated "long" run (default one
hour) through every estimator, each in its own process, and prints the table
(non-finite ticks, SPD failures, peak RSS, RSS growth, first/last-window step
times). Exit code 1 when a check fails.
"""

from __future__ import annotations

import argparse
import sys

from compare.cli.options import (
    DeprecatedStore,
    add_duration,
    add_estimators,
    add_output,
    add_workers,
    command_parser,
    seconds,
)
from compare.studies.soak import BATCH_DURATION_S, SOAK_ESTIMATORS


def add_parser(subparsers) -> None:
    p = command_parser(subparsers, "soak", "soak every estimator on a long simulated log",
                       "Run every estimator, each in its own process, on a long simulated log (laps of the main "
                       "route) and check it: no non-finite estimate, covariance symmetric positive definite, "
                       "memory not growing, the step time of the last stretch of log within 20 % of the first's. "
                       "Exit code 1 when a check fails.")
    add_duration(p, default=3600.0)
    p.add_argument("--edge-window", type=seconds("--edge-window", positive=True), default=600.0, metavar="S",
                   help="length of the first and the last stretch of log whose step times and memory are compared "
                        "[s of log] (default 600)")
    p.add_argument("--window", dest="edge_window", type=seconds("--window", positive=True), action=DeprecatedStore,
                   replacement="--edge-window S", help=argparse.SUPPRESS)
    add_estimators(p, SOAK_ESTIMATORS, SOAK_ESTIMATORS, old_repeated="--estimator")
    p.add_argument("--batch-duration", type=seconds("--batch-duration"), default=BATCH_DURATION_S, metavar="S",
                   help=f"log length for smoother-batch [s] (default {BATCH_DURATION_S:g}; 0: the full duration)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed of the long run (default 0)")
    add_workers(p, 1, help="estimators soaked at a time, each in its own process")
    add_output(p, metavar="FILE.json", help="write the results as JSON", old=("--out",))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from compare.io.files import write_json
    from compare.io.output_files import check_output_file, output_file
    from compare.report.runtime import soak_table
    from compare.studies.soak import soak

    def status(done: int, total: int, label: str) -> None:
        print(label, file=sys.stderr, flush=True)

    if args.output:
        check_output_file(args.output)  # before the hour of soaking, not after it
    results = soak(tuple(args.estimators), args.duration, args.edge_window, seed=args.seed, workers=args.workers,
                   batch_duration_s=args.batch_duration or None, progress=None if args.quiet else status)
    print(soak_table(results))
    if args.output:
        with output_file(args.output) as staged:
            write_json(staged, results)
        print(f"wrote {args.output}")
    return 0 if all(r["ok"] for r in results) else 1
