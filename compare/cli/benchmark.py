"""``locbench benchmark SUITE.yaml -o DIR [--data DIR] [--max-windows N] [--workers N] [--executor local|dask]``.

Runs a benchmark suite (``compare.studies.benchmark``: real logs, each with its robot config, topic or
column map, scenario and sliding windows) through the sweep machinery, resuming from DIR/cells, and
writes DIR/benchmark.md and DIR/benchmark.json. A log missing from the data folder is skipped with a
line saying where to get it. Exit code 1 when any run failed (the others still ran and are reported).
"""

from __future__ import annotations

import sys
from pathlib import Path

from compare.cli.options import add_executor, add_force, add_output, command_parser, positive_int
from compare.cli.progress import progress_bar


def add_parser(subparsers) -> None:
    p = command_parser(subparsers, "benchmark", "run a benchmark suite of real logs and write its verdicts",
                       "Run a suite of real logs (each with its robot config, topic or column map, scenario and sliding "
                       "windows) through the sweep machinery, resuming from DIR/cells, and write DIR/benchmark.md and "
                       "DIR/benchmark.json with a calibration verdict per log. A log missing from the data folder is "
                       "skipped with a line saying where to get it. Exit status 1 when any run failed.")
    p.add_argument("file", type=Path, metavar="SUITE_YAML",
                   help="suite YAML (see compare/studies/benchmark.py; e.g. configs/benchmarks/real.yaml)")
    add_output(p, metavar="DIR", help="output folder (default: benchmarks/<name>)")
    p.add_argument("--data", type=Path, metavar="DIR",
                   help="folder of the real logs (default: $LOCBENCH_DATA, else ../shared/data beside the checkout)")
    p.add_argument("--max-windows", type=positive_int("--max-windows"), metavar="N",
                   help="run at most N sliding windows per log, evenly spread (overrides the suite's max_windows)")
    add_executor(p, "runs")
    add_force(p)
    p.add_argument("--no-retry-failed", action="store_true", help="keep stored failed runs instead of rerunning")
    p.set_defaults(func=run)


def run(args) -> int:
    from compare.harness.executors import make_executor
    from compare.report.benchmark import check_benchmark_outputs, write_benchmark
    from compare.studies.benchmark import load_suite, run_benchmark, with_max_windows

    suite = load_suite(args.file)
    if args.max_windows is not None:
        suite = with_max_windows(suite, args.max_windows)
    executor = make_executor(args.executor, args.workers, args.scheduler)
    out = Path(args.output) if args.output else Path("benchmarks") / suite.name
    check_benchmark_outputs(out, args.force)  # before the runs, not after them
    with progress_bar(f"benchmark {suite.name}", args.quiet) as progress:
        result = run_benchmark(suite, out, executor, data_dir=args.data, retry_failed=not args.no_retry_failed,
                               progress=progress)
    paths = write_benchmark(result, out, force=args.force)
    for skipped in result.skipped:
        print(skipped.message, file=sys.stderr)
    print(f"{result.cells} runs ({result.computed} computed, {result.cells - result.computed} resumed, "
          f"{result.failed_cells} failed); report in {paths[0]}, {paths[1]}")
    for log in result.logs:
        print(f"{log.name}: {log.verdict}")
    return 1 if result.failed_cells else 0
