"""``locbench bench``: per-tick runtime of every estimator (and a filterpy peer) on one log, in one run."""

from __future__ import annotations

import argparse

from compare.cli.options import (
    add_duration,
    add_estimators,
    add_force,
    add_output,
    add_robot,
    command_parser,
    positive_int,
    seconds,
)
from compare.cli.progress import progress_bar
from compare.studies.bench import BENCH_CONFIGURATIONS, DEFAULT_BATCH_DURATION_S


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "bench", "time every estimator per tick on one log and write bench.json",
        "Measure per-tick time (mean, p50, p99, max) and real-time factor of every estimator on the "
        "same ticks of one log (default: the simulated log, ~420 s at 60 Hz), in one run on this "
        "machine, next to the same EKF written with filterpy; writes DIR/bench.json and DIR/bench.txt. "
        "'ekf' is the offline whole-log path (mean only), 'ekf-online' the per-tick step path.")
    add_output(p, metavar="DIR", help="write bench.json and bench.txt here")
    add_force(p)
    p.add_argument("--log", default="sim", metavar="LOG",
                   help="the log to time on: a bag, a text/CSV log or sim:SEED (default sim: the simulated log)")
    add_duration(p)
    add_estimators(p, tuple(BENCH_CONFIGURATIONS), tuple(BENCH_CONFIGURATIONS), old_spaced=True,
                   help="comma list of configurations")
    p.add_argument("--batch-duration", type=seconds("--batch-duration"), default=DEFAULT_BATCH_DURATION_S, metavar="S",
                   help=f"run smoother-batch on the first S seconds only (default {DEFAULT_BATCH_DURATION_S:g}; "
                        "0 for the whole log)")
    p.add_argument("--repeats", type=positive_int("--repeats"), default=3, metavar="N",
                   help="runs of every configuration but smoother-batch (default 3); the median run is reported")
    add_robot(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from compare.io.config import load_robot_config
    from compare.report.runtime import bench_table, check_bench_outputs, write_bench
    from compare.studies.bench import bench

    if args.output:
        check_bench_outputs(args.output, args.force)  # before the runs, not after them
    robot = load_robot_config(args.robot) if args.robot else None
    with progress_bar("bench", args.quiet, unit="configuration") as progress:
        result = bench(args.log, duration_s=args.duration, estimators=args.estimators, robot_config=robot,
                       batch_duration_s=(args.batch_duration or None), repeats=args.repeats, progress=progress)
    print(f"log {result.log}: {result.duration_s:.1f} s, {result.ticks} ticks at {result.rate_hz:g} Hz, single thread")
    print(bench_table(result))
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
        json_path, txt_path = write_bench(result, args.output, force=args.force)
        print(f"wrote {json_path} and {txt_path.name}")
    return 0
