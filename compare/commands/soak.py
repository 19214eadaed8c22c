"""``locbench soak [--duration S] [--window S] [--estimator NAME ...] [-o FILE.json]``.

Runs ``compare.soak.soak``: the simulated "long" run (default one hour)
through every estimator, each in its own process, and prints the table
(non-finite ticks, SPD failures, peak RSS, RSS growth, first/last-window
step times). Exit code 1 when a check fails.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    from compare.soak import BATCH_DURATION_S, SOAK_ESTIMATORS

    p = subparsers.add_parser("soak", help="soak every estimator on a long simulated log",
                              description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3600.0, help="log length [s] (default 3600)")
    p.add_argument("--window", type=float, default=600.0, help="first/last window compared [s] (default 600)")
    p.add_argument("--estimator", action="append", choices=SOAK_ESTIMATORS,
                   help="estimator to soak (repeatable; default all)")
    p.add_argument("--batch-duration", type=float, default=BATCH_DURATION_S,
                   help=f"log length for smoother-batch [s] (default {BATCH_DURATION_S:g}; 0: the full duration)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="estimators soaked at a time (default 1)")
    p.add_argument("-o", "--out", type=Path, help="write the results as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from compare.soak import SOAK_ESTIMATORS, soak, soak_table

    def report(r) -> None:
        status = "ok" if r["ok"] else "FAIL " + ",".join(k for k, v in r["checks"].items() if not v)
        print(f"{r['estimator']}: {status} ({r['wall_s']:.0f} s)", file=sys.stderr, flush=True)

    results = soak(tuple(args.estimator or SOAK_ESTIMATORS), args.duration, args.window, seed=args.seed,
                   workers=args.workers, batch_duration_s=args.batch_duration or None, on_result=report)
    print(soak_table(results))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))
    return 0 if all(r["ok"] for r in results) else 1
