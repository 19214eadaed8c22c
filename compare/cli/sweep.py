"""``locbench sweep``: a grid of runs from a sweep YAML, resumable, on local processes or a Dask cluster.

Runs the grid of a sweep YAML (``compare.studies.sweep``), resuming from DIR/cells,
and writes DIR/results.json, DIR/results.deterministic.json, DIR/summary.md
and DIR/figures/. Exit code 1 when any cell failed (the others still ran).
"""

from __future__ import annotations

import sys
from pathlib import Path

from compare.cli.options import add_executor, add_force, add_output, command_parser
from compare.cli.progress import progress_bar


def add_parser(subparsers) -> None:
    p = command_parser(subparsers, "sweep", "run a grid of runs from a sweep YAML and summarise it",
                       "Run every cell of a sweep YAML (logs x scenarios x estimators x calibration x seeds x "
                       "parameters), resuming from DIR/cells, and write DIR/results.json, "
                       "DIR/results.deterministic.json, DIR/summary.md and DIR/figures/. Exit code 1 when a cell "
                       "failed (the others still ran).")
    p.add_argument("file", type=Path, metavar="SWEEP_YAML",
                   help="sweep YAML (see compare/studies/sweep.py; examples in configs/sweeps/)")
    add_output(p, metavar="DIR", help="output folder (default: sweeps/<name>)", old=("--out",))
    add_force(p)
    add_executor(p, "cells")
    p.add_argument("--no-retry-failed", action="store_true", help="keep stored failed cells instead of rerunning")
    p.add_argument("--no-figures", action="store_true", help="write the results and summary only, no figures")
    p.add_argument("--list", action="store_true", help="only list the cells (id and label)")
    p.set_defaults(func=run)


def run(args) -> int:
    from compare.harness.executors import make_executor
    from compare.report.sweep import check_sweep_outputs, write_sweep_results
    from compare.studies.sweep import expand, load_sweep, run_sweep

    spec = load_sweep(args.file)
    if args.list:
        for cell in expand(spec):
            print(f"{cell.index:4d} {cell.id} {cell.label}")
        return 0
    executor = make_executor(args.executor, args.workers, args.scheduler)
    out = Path(args.output) if args.output else Path("sweeps") / spec.name
    check_sweep_outputs(out, args.force)  # before the cells run, not after them
    with progress_bar(f"sweep {spec.name}", args.quiet) as progress:
        result = run_sweep(spec, out, executor, retry_failed=not args.no_retry_failed, progress=progress)
    write_sweep_results(result, figures=not args.no_figures, force=args.force)
    print(f"{len(result.cells)} cells ({len(result.computed)} computed, "
          f"{len(result.cells) - len(result.computed)} resumed) in {result.metadata['elapsed_s']:.1f} s; "
          f"results in {out}/results.json, summary in {out}/summary.md")
    for r in result.failures:
        print(f"FAILED {r['cell_id']} {r['log']} / {r['scenario']} / {r['estimator']}: "
              f"{r['error']['type']}: {r['error']['message']}", file=sys.stderr)
    return 1 if result.failures else 0
