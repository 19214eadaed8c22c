"""``locbench run LOG --estimator NAME [--no-calibration] [--outage SOURCE:T0:T1 ...] -o OUT``."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from fusion.config import RobotConfig
from fusion.errors import ConfigError

from ..config import load_robot_config
from ..estimate_io import write_run_outputs
from ..estimators import ESTIMATOR_NAMES, make_estimator
from ..harness.time_offsets import apply_time_offsets
from ..log import Log
from ..logio import open_log
from ..metrics import score_run
from ..runner import RunResult, run_estimator, tick_schedule
from ..scenarios import Outage, Scenario, builtin_scenario, load_scenario
from ._progress import progress_bar


@dataclass(frozen=True)
class OutageSpec:
    """One ``SOURCE:T0:T1`` option: source out from T0 to T1 seconds after the log start."""

    source: str
    t0_s: float
    t1_s: float

    @classmethod
    def parse(cls, text: str) -> OutageSpec:
        parts = text.split(":")
        if len(parts) != 3:
            raise ConfigError(f"--outage {text!r}: expected SOURCE:T0:T1 (seconds from the log start)")
        try:
            t0, t1 = float(parts[1]), float(parts[2])
        except ValueError:
            raise ConfigError(f"--outage {text!r}: T0 and T1 must be numbers of seconds") from None
        if not 0 <= t0 < t1:
            raise ConfigError(f"--outage {text!r}: need 0 <= T0 < T1")
        return cls(parts[0], t0, t1)


def outage_scenario(outages: list[OutageSpec], base: Scenario | None = None) -> Scenario:
    """A scenario (base's operations, then one Outage per option)."""
    operations = list(base.operations) if base else []
    operations += [Outage(sources=(o.source,), start_s=o.t0_s, duration_s=o.t1_s - o.t0_s) for o in outages]
    name = base.name if base else ("outage" if outages else "nominal")
    return Scenario(name=name, operations=tuple(operations), withheld=base.withheld if base else (),
                    experiment=base.experiment if base else None)


def run_log(log: Log, estimator: str, robot: RobotConfig, scenario: Scenario, progress=None,
            **estimator_options) -> tuple[RunResult, dict]:
    """Apply the source time offsets and the scenario, run one estimator at the robot's rate, and score it
    when a reference exists."""
    log = apply_time_offsets(log, robot)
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
        base = load_scenario(args.scenario) if Path(args.scenario).exists() else builtin_scenario(args.scenario)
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
        print(f"  position RMSE {metrics['position_rmse_m']:.3f} m, final {metrics['position_final_m']:.3f} m; "
              f"yaw RMSE {metrics['yaw_rmse_deg']:.2f} deg")
        for w in metrics.get("outage", []):
            print(f"  outage {w['t0']:.0f}-{w['t1']:.0f} s: {w['distance_m']:.1f} m travelled, "
                  f"drift {w['drift_m']:.3f} m, yaw drift {w['yaw_drift_deg']:.2f} deg")
    return 0
