"""``locbench compare``: estimators scored on logs and scenarios, into results.json, report.md and figures."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

from compare.cli.options import (
    SCENARIO_YAML,
    DeprecatedChoice,
    add_calibrate,
    add_estimators,
    add_force,
    add_log,
    add_output,
    add_rate,
    add_robot,
    add_topics,
    add_workers,
    command_parser,
    seconds,
)
from compare.cli.progress import progress_bar
from compare.estimators import RUNNABLE_NAMES
from compare.studies.windows import DEFAULT_TUNING_END_S

logger = logging.getLogger("locbench")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "compare", "score estimators on logs and scenarios (results.json, report.md, figures)",
        "Run every (log, scenario, estimator, calibration) case with the identical tick list per log and "
        "scenario, score it, and write DIR/results.json, DIR/report.md, DIR/figures/*.png and the resolved "
        "configuration in DIR/config/. Each estimator that can calibrate runs calibrated (--calibrate) and "
        "uncalibrated; one that cannot (dead-reckoning, generic-ekf) runs once, uncalibrated.")
    add_log(p, nargs="+")
    add_estimators(p, RUNNABLE_NAMES, ("ekf", "smoother"))
    p.add_argument("--scenario", action="append", metavar=SCENARIO_YAML,
                   help="scenario YAML or built-in name (e.g. e3_total_outage); repeatable (default nominal)")
    add_calibrate(p, help="the groups the calibrated runs estimate: a comma list of radii, bias, track, or all; "
                          "none: uncalibrated runs only; ablation: one run per subset of the three groups (default: "
                          "the robot config's estimator.calibrate; each estimator that can calibrate also runs "
                          "uncalibrated)")
    p.add_argument("--calibrated-only", action="store_true",
                   help="leave out the uncalibrated runs of the estimators that can calibrate")
    p.add_argument("--calibration", action=DeprecatedChoice, default=None, help=argparse.SUPPRESS,
                   replacements={"on": "--calibrated-only", "off": "--calibrate none",
                                 "both": "the default (no option)", "ablation": "--calibrate ablation"})
    p.add_argument("--sliding-windows", metavar="DURATION:STEP",
                   help="also withhold every absolute source on windows of DURATION s starting every STEP s "
                        "(e.g. 130:20) and report the drift with and without calibration per estimator; windows "
                        "starting at or after --tuning-end are reported separately")
    p.add_argument("--tuning-end", type=seconds("--tuning-end"), default=None, metavar="S",
                   help=f"with --sliding-windows: end of the data the robot config was tuned on [s from the log "
                        f"start] (default {DEFAULT_TUNING_END_S:g})")
    add_robot(p)
    add_topics(p)
    add_rate(p)
    p.add_argument("--lags", type=parse_lags, metavar="S,S,...",
                   help="run every fixed-lag smoother once per window [s], e.g. 0.5,1,2,5,10, and draw "
                        "figures/lag_tradeoff.png (RMSE causal and smoothed, real-time factor, against lag)")
    p.add_argument("--differences", type=lambda text: tuple(w for w in text.split(",") if w), default=(),
                   metavar="late,multipath,heading",
                   help="add EKF-against-smoother tables per log, each on the whole log with its own built-in "
                        "scenario: late (late_absolute: EKF apply/drop/replay and the smoother against on time), "
                        "multipath (multipath_rtk: max error and gate rejections), heading (unknown_heading: "
                        "time to converge, first 30 s)")
    add_workers(p, None)
    add_output(p, metavar="DIR", help="output folder", required=True)
    add_force(p)
    p.add_argument("--no-figures", action="store_true", help="write results.json and report.md only, no figures")
    p.set_defaults(func=run)
    return p


def calibration_plan(calibrate: str | None, calibrated_only: bool, old: str | None
                     ) -> tuple[str, tuple[str, ...] | None]:
    """The runs ``--calibrate``, ``--calibrated-only`` and the deprecated ``--calibration`` ask for, as
    ``run_comparison``'s (calibration mode, groups of the calibrated runs or None for the config's)."""
    from fusion.errors import ConfigError
    from fusion.state import parse_calibrate

    if old == "on":
        calibrated_only = True
    if calibrate == "ablation" or old == "ablation":
        if calibrate not in (None, "ablation"):
            raise ConfigError(f"--calibration ablation runs every subset of the groups: drop --calibrate {calibrate}")
        if calibrated_only or old not in (None, "ablation"):
            raise ConfigError("--calibrate ablation runs every subset, the uncalibrated one included: drop "
                              "--calibrated-only and --calibration")
        return "ablation", None
    groups = parse_calibrate(calibrate)
    if groups == () or old == "off":
        if groups:
            raise ConfigError(f"--calibration off and --calibrate {calibrate} contradict each other")
        if calibrated_only:
            raise ConfigError("--calibrate none and --calibrated-only contradict each other")
        return "off", None
    return ("on" if calibrated_only else "both"), groups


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
    from fusion.state import calibration_label

    calibration, groups = calibration_plan(args.calibrate, args.calibrated_only, args.calibration)
    if args.tuning_end is not None and not args.sliding_windows:
        logger.warning("--tuning-end applies to --sliding-windows only; it is ignored here")
    tuning_end = DEFAULT_TUNING_END_S if args.tuning_end is None else args.tuning_end
    sliding = WindowSpec.parse(args.sliding_windows, tuning_end) if args.sliding_windows else None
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
