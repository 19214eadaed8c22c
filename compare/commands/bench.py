"""``locbench bench``: per-tick runtime of every estimator (and a filterpy peer) on one log, in one run."""

from __future__ import annotations

import argparse

from compare.bench import BENCH_CONFIGURATIONS, DEFAULT_BATCH_DURATION_S


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "bench", help="time every estimator per tick on one log and write bench.json",
        description="Measure per-tick time (mean, p50, p99, max) and real-time factor of every estimator on the "
                    "same ticks of one log (default: the simulated log, ~420 s at 60 Hz), in one run on this "
                    "machine, next to the same EKF written with filterpy; writes DIR/bench.json and DIR/bench.txt. "
                    "'ekf' is the offline whole-log path (mean only), 'ekf-online' the per-tick step path.")
    p.add_argument("-o", "--output", metavar="DIR", help="write bench.json and bench.txt here")
    p.add_argument("--log", default="sim", help="log spec (default sim: the simulated log)")
    p.add_argument("--duration", type=float, metavar="S", help="crop the log to its first S seconds (for CI)")
    p.add_argument("--estimators", nargs="+", choices=BENCH_CONFIGURATIONS, metavar="NAME",
                   help=f"configurations to run (default all: {', '.join(BENCH_CONFIGURATIONS)})")
    p.add_argument("--batch-duration", type=float, default=DEFAULT_BATCH_DURATION_S, metavar="S",
                   help=f"run smoother-batch on the first S seconds only (default {DEFAULT_BATCH_DURATION_S:g}; "
                        "0 for the whole log)")
    p.add_argument("--repeats", type=int, default=3, help="runs of the offline EKF path; the median is reported")
    p.add_argument("--robot", metavar="YAML", help="robot config (default configs/robots/yape.yaml)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from compare.bench import bench
    from compare.io.config import load_robot_config

    robot = load_robot_config(args.robot) if args.robot else None
    result = bench(args.log, output_dir=args.output, duration_s=args.duration, estimators=args.estimators,
                   robot_config=robot, batch_duration_s=(args.batch_duration or None), repeats=args.repeats)
    print(f"log {result.log}: {result.duration_s:.1f} s, {result.ticks} ticks at {result.rate_hz:g} Hz, single thread")
    print(result.table())
    for note in result.notes:
        print(f"note: {note}")
    for e in result.entries.values():
        print(f"  {e.name}: {e.what}")
        cb = e.extra.get("callbacks")
        if cb:
            print(f"    time split: Python factor callbacks {100 * cb['callback_share']:.0f} % "
                  f"({cb['callbacks']} calls), inside gtsam update {100 * cb['gtsam_in_update_share']:.0f} %, "
                  f"other Python {100 * cb['python_other_share']:.0f} %")
    if args.output:
        print(f"wrote {args.output}/bench.json and bench.txt")
    return 0
