"""``locbench run LOG --estimator NAME [--no-calibration] [--outage SOURCE:T0:T1 ...] -o OUT``."""

from __future__ import annotations

import argparse
from pathlib import Path

from compare.commands._progress import progress_bar
from compare.estimate_io import write_run_outputs
from compare.estimators import ESTIMATOR_NAMES, make_estimator
from compare.io.config import load_robot_config
from compare.io.open_log import open_log
from compare.log import Log
from compare.metrics import score_run
from compare.runner import RunResult, run_estimator, tick_schedule
from compare.scenarios.scenario import OutageSpec, Scenario, outage_scenario, resolve_scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError


def run_log(log: Log, estimator: str, robot: RobotConfig, scenario: Scenario, progress=None,
            **estimator_options) -> tuple[RunResult, dict]:
    """Apply the scenario, run one estimator at the robot's rate, and score it when a reference exists."""
    inputs = scenario.apply(log)
    ticks = tick_schedule(inputs, robot.estimator.rate_hz)
    run = run_estimator(make_estimator(estimator, robot, **estimator_options), inputs, ticks, progress=progress)
    reference = log.reference
    if reference is None and scenario.withheld:
        reference = log.sources[scenario.withheld[0]]
    metrics = score_run(run, inputs, reference, scenario.outage_windows(log), robot) if reference is not None else {}
    return run, metrics


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("run", help="run one estimator on a log and write its trajectory",
                              description=__doc__.splitlines()[0])
    p.add_argument("log", help="bag path, or sim / sim:SEED for the built-in simulated robot")
    p.add_argument("--estimator", default="ekf", choices=ESTIMATOR_NAMES)
    p.add_argument("--no-calibration", action="store_true", help="hold radii and bias at nominal (ablation)")
    p.add_argument("--outage", action="append", default=[], metavar="SOURCE:T0:T1",
                   help="drop SOURCE from T0 to T1 s after the log start (repeatable)")
    p.add_argument("--scenario", help="scenario YAML file or built-in name, applied before --outage")
    p.add_argument("--robot", type=Path, help="robot config YAML (default: built-in yape)")
    p.add_argument("--topics", type=Path, help="topic map YAML for bags (default: built-in yape)")
    p.add_argument("--rate", type=float, help="tick rate [Hz] (default: the robot config's)")
    p.add_argument("--lag", type=float, help="smoother lag [s]")
    p.add_argument("--every", type=int, help="smoother: one state every N ticks")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    robot = load_robot_config(args.robot).with_calibration(not args.no_calibration)
    if args.rate is not None:
        robot = robot.with_rate(args.rate)
    base = None
    if args.scenario:
        base = resolve_scenario(args.scenario)
    scenario = outage_scenario([OutageSpec.parse(o) for o in args.outage], base)
    log = open_log(args.log, robot, args.topics)
    options = {}
    if args.lag is not None:
        options["lag_s"] = args.lag
    if args.every is not None:
        options["every_n_ticks"] = args.every
    if options and not args.estimator.startswith("smoother"):
        raise ConfigError("--lag and --every apply to the smoother only")
    total_ticks = int(log.duration_s * robot.estimator.rate_hz)
    with progress_bar(args.estimator, args.quiet, unit="tick") as bar:
        progress = None if bar is None else (lambda k: bar(k, total_ticks, ""))
        run, metrics = run_log(log, args.estimator, robot, scenario, progress=progress, **options)
    paths = write_run_outputs(args.out, run)
    print(f"{run.estimator} on {log.name}: {run.t.size} ticks, {run.duration_s:.1f} s of log "
          f"in {run.wall_s:.2f} s ({run.duration_s / max(run.wall_s, 1e-9):.0f}x real time)")
    for kind, path in paths.items():
        print(f"  {kind}: {path}")
    if metrics:
        def num(value, digits):  # a metric may be None (no yaw reference, no overlap with the reference)
            return "-" if value is None else f"{value:.{digits}f}"

        print(f"  position RMSE {num(metrics['position_rmse_m'], 3)} m, final {num(metrics['position_final_m'], 3)} m; "
              f"yaw RMSE {num(metrics['yaw_rmse_deg'], 2)} deg")
        for w in metrics.get("outage", []):
            print(f"  outage {w['t0']:.0f}-{w['t1']:.0f} s: {num(w['distance_m'], 1)} m travelled, "
                  f"drift {num(w['drift_m'], 3)} m, yaw drift {num(w['yaw_drift_deg'], 2)} deg")
    return 0
