"""``locbench compare``: run estimators over logs and scenarios, write results.json, report.md, figures."""

from __future__ import annotations

import argparse
import math
import sys
import time

from compare.cli.options import add_estimators, add_force, add_output, command_parser
from compare.cli.progress import progress_bar
from compare.estimators import RUNNABLE_NAMES


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "compare", "score estimators on logs and scenarios (results.json, report.md, figures)",
        "Run every (log, scenario, estimator, calibration on/off) case with the identical tick list "
        "per log and scenario, score it, and write DIR/results.json, DIR/report.md, DIR/figures/*.png "
        "and the resolved configuration in DIR/config/. An estimator that cannot calibrate (dead-reckoning, "
        "generic-ekf) runs once, with calibration off.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="bag paths, or sim / sim:SEED / sim:SEED:mapping")
    add_estimators(p, RUNNABLE_NAMES, ("ekf", "smoother"))
    p.add_argument("--scenario", action="append", metavar="FILE",
                   help="scenario YAML or built-in name (e.g. e3_total_outage); repeatable (default nominal)")
    p.add_argument("--calibration", choices=("on", "off", "both", "ablation"), default="both",
                   help="model-uncertainty estimation on, off or both (default both); ablation: every subset of "
                        "{radii, bias, track} for the estimators that can calibrate")
    p.add_argument("--calibrate", metavar="GROUPS",
                   help="the groups the calibrated runs estimate: a comma list of radii, bias, track, or all, or "
                        "none (= --calibration off); default: the robot config's estimator.calibrate")
    p.add_argument("--sliding-windows", metavar="DURATION:STEP",
                   help="also withhold every absolute source on windows of DURATION s starting every STEP s "
                        "(e.g. 130:20) and report the drift with and without calibration per estimator; windows "
                        "starting at or after --tuning-end are reported separately")
    p.add_argument("--tuning-end", type=float, default=220.0, metavar="S",
                   help="end of the data the robot config was tuned on [s from the log start] (default 220)")
    p.add_argument("--robot", metavar="ROBOT_YAML", help="robot config (default configs/robots/yape.yaml)")
    p.add_argument("--topics", metavar="TOPICMAP_YAML", help="topic map for bags (default configs/sources/yape.yaml)")
    p.add_argument("--rate", type=float, metavar="HZ", help="tick rate (default: the robot config's, 60 Hz)")
    p.add_argument("--lags", type=parse_lags, metavar="S,S,...",
                   help="run every fixed-lag smoother once per window [s], e.g. 0.5,1,2,5,10, and draw "
                        "figures/lag_tradeoff.png (RMSE causal and smoothed, real-time factor, against lag)")
    p.add_argument("--differences", type=lambda text: tuple(w for w in text.split(",") if w), default=(),
                   metavar="late,multipath,heading",
                   help="add EKF-against-smoother tables per log, each on the whole log with its own built-in "
                        "scenario: late (late_absolute: EKF apply/drop/replay and the smoother against on time), "
                        "multipath (multipath_rtk: max error and gate rejections), heading (unknown_heading: "
                        "time to converge, first 30 s)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: up to 2)")
    add_output(p, metavar="DIR", help="output folder", required=True)
    add_force(p)
    p.add_argument("--no-figures", action="store_true", help="do not draw figures")
    p.set_defaults(func=run)
    return p


def parse_lags(text: str) -> tuple[float, ...]:
    """'0.5,1,2' -> (0.5, 1.0, 2.0); an argparse error naming the bad entry otherwise."""
    out = []
    for part in text.split(","):
        try:
            lag = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--lags: {part!r} is not a number of seconds") from None
        if not (math.isfinite(lag) and lag > 0):
            raise argparse.ArgumentTypeError(f"--lags: {part!r} is not a positive number of seconds")
        out.append(lag)
    return tuple(out)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from compare.harness.executors import default_workers
    from compare.io.output_sets import check_output_set, output_set
    from compare.report.comparison import write_comparison
    from compare.studies.compare_logs import run_comparison
    from compare.studies.windows import WindowSpec
    from fusion.errors import ConfigError
    from fusion.state import calibration_label, parse_calibrate

    groups = parse_calibrate(args.calibrate)
    calibration = args.calibration
    if groups == ():
        if calibration not in ("off", "both"):
            raise ConfigError(f"--calibrate none and --calibration {calibration} contradict each other")
        calibration, groups = "off", None
    elif groups is not None and calibration == "ablation":
        raise ConfigError("--calibration ablation runs every subset of the groups: drop --calibrate")
    sliding = WindowSpec.parse(args.sliding_windows, args.tuning_end) if args.sliding_windows else None
    check_output_set(args.output, "compare", ["results.json", "report.md"], args.force)  # before the runs
    t0 = time.perf_counter()
    with progress_bar("compare", quiet=args.quiet) as progress:
        comparison = run_comparison(args.logs, args.estimators, args.scenario or ["nominal"], calibration,
                                    robot_config=args.robot, topic_map=args.topics, rate_hz=args.rate,
                                    workers=args.workers or default_workers(), progress=progress,
                                    calibrate=groups, sliding_windows=sliding,
                                    lags=args.lags, differences=args.differences)
    # results.json, report.md, figures/ and config/ are one output set: all in place together, or none
    with output_set(args.output, "compare", force=args.force) as out:
        staged = write_comparison(comparison, out.staging, figures=not args.no_figures)
    written = replace(staged, results=out.final(staged.results), report=out.final(staged.report),
                      figures=[out.final(f) for f in staged.figures], config=[out.final(c) for c in staged.config])
    for c in comparison.cases:
        if c.metrics is None:
            print(f"FAILED {c.log} / {c.scenario} / {c.estimator} cal={calibration_label(c.calibration)}: {c.error}",
                  file=sys.stderr)
            continue
        m = c.metrics
        drift = m.last_outage_drift_m
        drift_text = "" if drift is None else f", outage drift {drift:.3f} m"
        rmse, step = m.position_rmse_m, m.step_time_us.mean
        name = c.estimator if c.lag_s is None else f"{c.estimator}@{c.lag_s:g}s"
        print(f"{c.log_name:<22} {c.scenario:<18} {name:<14} cal={c.calibration_text:<3} "
              f"pos RMSE {rmse if rmse is None else f'{rmse:.3f}'} m{drift_text}, "
              f"step {'-' if step is None else f'{step:.0f}'} us")
    if comparison.sliding_windows is not None:
        for summary in comparison.sliding_windows.summaries:
            for subset in ("all", "after_tuning"):
                for label, st in summary.subsets[subset].ratio_to_off.items():
                    if st.n and st.median is not None:
                        print(f"sliding windows {summary.log} {summary.estimator} {label} "
                              f"({subset.replace('_', ' ')}, {st.n} windows): median drift ratio with/without "
                              f"{st.median:.2f}")
    print(f"wrote {written.results}, {written.report}, {len(written.figures)} figures, config in "
          f"{written.results.parent / 'config'} ({time.perf_counter() - t0:.1f} s)")
    return 1 if comparison.failures else 0
