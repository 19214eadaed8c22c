"""``locbench run``: one estimator on one log, its trajectory (TUM) and full estimate (CSV) written.

Runs ``compare.harness.case.run_log`` (the one ``run_case``): the robot config
restricted to the sources present in the scenario-applied log, scored against
the primary reference (ground truth, else a withheld source, GNSS first).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from compare.cli.options import (
    SCENARIO_YAML,
    DeprecatedFlag,
    add_calibrate,
    add_force,
    add_log,
    add_output,
    add_rate,
    add_robot,
    add_topics,
    command_parser,
    positive_int,
    seconds,
)
from compare.cli.progress import progress_bar
from compare.estimators import RUNNABLE_NAMES, estimator_entry
from fusion.config import LATE_POLICIES
from fusion.types import HasDropCounts


def add_parser(subparsers) -> None:
    p = command_parser(subparsers, "run", "run one estimator on a log and write its trajectory",
                       "Run one estimator on one log (after --scenario and --outage) and write DIR/<estimator>.tum "
                       "(its trajectory, for evo) and DIR/<estimator>.csv (the full estimate with its covariance); "
                       "print the errors against the log's reference.")
    add_log(p)
    p.add_argument("--estimator", default="ekf", choices=RUNNABLE_NAMES, metavar="NAME",
                   help=f"the estimator to run (one of {', '.join(RUNNABLE_NAMES)})")
    add_calibrate(p)
    p.add_argument("--no-calibration", action=DeprecatedFlag, replacement="--calibrate none", help=argparse.SUPPRESS)
    p.add_argument("--outage", action="append", default=[], metavar="SOURCE:T0:T1",
                   help="drop SOURCE from T0 to T1 s after the log start (repeatable)")
    p.add_argument("--scenario", metavar=SCENARIO_YAML,
                   help="scenario YAML file or built-in name, applied before --outage (default: none)")
    add_robot(p)
    add_topics(p)
    add_rate(p)
    p.add_argument("--late", choices=LATE_POLICIES, metavar="POLICY",
                   help="what to do with a measurement that arrives after its stamp: apply (fuse at arrival as if "
                        "current), drop (discard, counted) or replay (roll back to its stamp; the smoother attaches "
                        "it at its stamp); sets estimator.late_measurements (default: the robot config's, else "
                        "each estimator's own: replay)")
    p.add_argument("--lag", type=seconds("--lag", positive=True), metavar="S", help="smoother lag [s] (default: the smoother's, 2)")
    p.add_argument("--every", type=positive_int("--every"), metavar="N",
                   help="smoother: one state every N ticks (default 1)")
    add_output(p, metavar="DIR", help="output folder", required=True, old=("--out",))
    add_force(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from compare.harness.case import run_log
    from compare.io.config import load_robot_config
    from compare.open_log import open_log
    from compare.report.run_outputs import check_run_outputs, write_run_outputs
    from compare.scenarios.scenario import OutageSpec, check_outages, outage_scenario, resolve_scenario
    from compare.studies.differences import with_late_policy
    from fusion.errors import ConfigError
    from fusion.state import parse_calibrate

    check_run_outputs(Path(args.output), args.estimator, args.force)  # before the run, not after it
    robot = load_robot_config(args.robot)
    if args.late is not None:
        robot = with_late_policy(robot, args.late)
    if args.rate is not None:
        robot = robot.with_rate(args.rate)
    base = resolve_scenario(args.scenario) if args.scenario else None
    outages = [OutageSpec.parse(o) for o in args.outage]
    scenario = outage_scenario(outages, base)
    log = open_log(args.log, robot, args.topics)
    check_outages(outages, log)
    options = {}
    if args.lag is not None:
        options["lag_s"] = args.lag
    if args.every is not None:
        options["every_n_ticks"] = args.every
    if options and not set(options) <= estimator_entry(args.estimator).capabilities.options:
        raise ConfigError("--lag and --every apply to the smoother only")
    groups = parse_calibrate(args.calibrate)
    if args.no_calibration:
        if groups:
            raise ConfigError(f"--no-calibration and --calibrate {args.calibrate} contradict each other")
        groups = ()
    if not estimator_entry(args.estimator).can_calibrate:
        if groups:
            raise ConfigError(f"{args.estimator} cannot calibrate: drop --calibrate {args.calibrate}")
        groups = ()
    calibration = robot.calibrate if groups is None else groups
    with progress_bar(args.estimator, args.quiet, unit="tick") as progress:
        done = run_log(log, args.estimator, robot, scenario, calibration=calibration, options=options,
                       progress=progress)
    run, m = done.run, done.metrics
    paths = write_run_outputs(Path(args.output), run, force=args.force)
    print(f"{run.estimator} on {log.name}: {run.t.size} ticks, {run.duration_s:.1f} s of log "
          f"in {run.wall_s:.2f} s ({run.duration_s / max(run.wall_s, 1e-9):.0f}x real time)")
    for kind, path in paths.items():
        print(f"  {kind}: {path}")
    dropped = done.built.dropped if isinstance(done.built, HasDropCounts) else None
    if dropped:
        print("  not fused: " + ", ".join(f"{k} {v}" for k, v in sorted(dropped.items())))
    if m is not None and m.reference is not None:
        def num(value, digits):  # a metric may be None (no yaw reference, no overlap with the reference)
            return "-" if value is None else f"{value:.{digits}f}"

        print(f"  against {m.reference}: position RMSE {num(m.position_rmse_m, 3)} m, "
              f"final {num(m.position_final_m, 3)} m; yaw RMSE {num(m.yaw_rmse_deg, 2)} deg")
        for w in m.outage:
            print(f"  outage {w.t0:.0f}-{w.t1:.0f} s: {num(w.distance_m, 1)} m travelled, "
                  f"drift {num(w.drift_m, 3)} m, yaw drift {num(w.yaw_drift_deg, 2)} deg")
    return 0
