"""``locbench paper``: reproduce the paper's Section V (E1-E3) and sensitivity analysis (E4) on the simulated Yape."""

from __future__ import annotations

import argparse
import time

from compare.cli.options import add_estimators, add_force, add_output, add_workers, command_parser
from compare.cli.progress import progress_bar
from compare.estimators import ESTIMATOR_NAMES


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "paper", "reproduce the paper's experiments E1-E4 on the simulated robot",
        "Run E1 (loss of one absolute source), E2 (coherency), E3 (loss of all absolute sources "
        "for 130 s from 220 s) and E4 (odometry sensitivity) for every estimator with and without "
        "model-uncertainty estimation; write DIR/results.json, DIR/report.md (our numbers next to the "
        "paper's), DIR/figures/*.png and DIR/config/.")
    add_output(p, metavar="DIR", help="output folder", required=True)
    add_force(p)
    add_estimators(p, ESTIMATOR_NAMES, ("ekf", "smoother"))
    p.add_argument("--seeds", default="0", metavar="SEED,SEED...", help="comma list of simulator seeds (default 0)")
    add_workers(p, None)
    p.add_argument("--quick", action="store_true",
                   help="shorter E1/E2 logs (for tests; E3 and E4 stay complete)")
    p.add_argument("--ekf-vs-smoother", action="store_true",
                   help="add the EKF-against-smoother runs to the report's section of that name: lag trade-off "
                        "(figures/lag_tradeoff.png), late measurements, multipath, unknown heading, on short logs "
                        "(about a minute more on 2 quiet cores; E1-E4 unchanged)")
    p.add_argument("--preset", choices=("ideal", "realistic"), default="ideal",
                   help="realistic: also run E3 in the simulator's realistic world (configs/sim/realistic.yaml: slip, "
                        "skid-steer track, varying radii, gyro scale factor, correlated and late GNSS) for every "
                        "calibration subset, reported next to the ideal world's (E1-E4 unchanged); default ideal")
    p.add_argument("--no-figures", action="store_true", help="write results.json and report.md only, no figures")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from compare.report.paper import check_paper_outputs, write_paper
    from compare.studies.paper import run_paper
    from fusion.errors import ConfigError

    try:
        seeds = tuple(int(s) for s in args.seeds.split(",") if s.strip())
    except ValueError:
        raise ConfigError(f"--seeds must be a comma list of integers, got {args.seeds!r}") from None
    check_paper_outputs(args.output, args.force)  # before the runs, not after them
    t0 = time.perf_counter()
    with progress_bar("paper", quiet=args.quiet) as progress:
        result = run_paper(seeds=seeds, estimators=args.estimators, progress=progress, quick=args.quick,
                           workers=args.workers, ekf_vs_smoother=args.ekf_vs_smoother,
                           presets=("ideal", args.preset))
    written = write_paper(result, args.output, figures=not args.no_figures, force=args.force)
    print("E3, loss of all absolute sources for 130 s from t = 220 s (paper: 0.35 m with vs 5.3 m without):")
    for v in result.summary["E3"].values():
        red = v["reduction_pct"]
        print(f"  {v['log']:<7} {v['estimator']:<10} drift {v['drift_with_m']:.3f} m with estimation, "
              f"{v['drift_without_m']:.2f} m without ({'-' if red is None else f'{red:.1f}'} % less), "
              f"yaw {v['yaw_drift_with_deg']:.2f} vs {v['yaw_drift_without_deg']:.2f} deg "
              f"over {v['distance_m']:.1f} m")
    if "E3_realistic" in result.summary:
        print("E3 in the realistic world (drift; ratio to calibration off):")
        for v in result.summary["E3_realistic"]:
            drift = "FAILED" if v["error"] or v["drift_m"] is None else f"{v['drift_m']:.3f} m"
            ratio = "" if v["ratio_to_off"] is None else f" ({v['ratio_to_off']:.2f})"
            print(f"  {v['estimator']:<10} {v['calibration']:<17} {drift}{ratio}")
    failed = [c for c in result.cases if c.error]
    for c in failed:
        print(f"FAILED {c.scenario} / {c.estimator} cal={'on' if c.calibration else 'off'}: {c.error}")
    print(f"wrote {written.results}, {written.report}, {len(written.figures)} figures "
          f"(elapsed {time.perf_counter() - t0:.1f} s)")
    return 1 if failed else 0
