"""``locbench tune``: source time offsets and noise identified on a log window, as an includable YAML."""

from __future__ import annotations

import argparse
import shlex
import sys

from compare.cli.options import (
    add_calibrate,
    add_log,
    add_output,
    add_robot,
    add_topics,
    command_parser,
    positive_int,
    seconds,
)


def add_parser(subparsers) -> None:
    p = command_parser(
        subparsers, "tune", "identify source time offsets and noise on a log window; write an includable YAML",
        "Estimate each source's time offset (yaw-rate cross-correlation against a pose source or the "
        "gyro), then the measurement sigmas and the wheel-speed noise (and, when named in --params, the "
        "calibration random walks) by maximum likelihood of the EKF's innovations on the window "
        "(compare.studies.tune). Tune on data BEFORE any window you score.")
    add_log(p)
    add_robot(p)
    add_topics(p)
    p.add_argument("--window", required=True, metavar="T0:T1",
                   help="the data to tune on, seconds from the log start, e.g. 0:220 (at least 30 s: 20 s for the "
                        "filter to settle, then 10 s scored)")
    p.add_argument("--params", metavar="NAME[,NAME...]",
                   help="comma list of parameters (SOURCE.FIELD, q_wheel, q_radii, q_bias, q_track), or none (keep "
                        "the configured noise); default: every source sigma and q_wheel (the calibration random "
                        "walks only when named)")
    add_calibrate(p, help="calibration groups estimated during tuning: a comma list of radii, bias, track, or all, "
                          "or none; default: the robot config's estimator.calibrate")
    p.add_argument("--no-offsets", action="store_true", help="keep the configured time offsets")
    p.add_argument("--max-lag", type=seconds("--max-lag", positive=True), default=1.0, metavar="S",
                   help="time-offset search range [s] (default 1)")
    p.add_argument("--evaluations", type=positive_int("--evaluations"), default=300, metavar="N",
                   help="likelihood evaluations at most (default 300)")
    p.add_argument("--select-calibration", metavar="DURATION:STEP",
                   help="also choose the calibration groups by held-out outages inside the window: every absolute "
                        "source withheld for DURATION s from starts every STEP s, the EKF run with every subset of "
                        "the groups, the subset with the lowest median drift ratio to none kept if it gains at least "
                        "5 %% (compare.studies.calibration_selection), e.g. 60:10")
    p.add_argument("--calibration-output", metavar="YAML",
                   help="with --select-calibration: write the includable estimator.calibrate YAML here "
                        "(default: print it)")
    add_output(p, metavar="YAML", help="write the includable YAML here (default: print it)")
    p.add_argument("--report", metavar="FILE.json", help="also write the tuning report (JSON) here")
    p.set_defaults(func=main)


def tune_command(args: argparse.Namespace) -> str:
    """The command line that reproduces this tuning (for the YAML's header)."""
    parts = ["locbench tune", str(args.log)]
    for flag, value in (("--robot", args.robot), ("--topics", args.topics), ("--window", args.window),
                        ("--params", args.params), ("--calibrate", args.calibrate),
                        ("--select-calibration", args.select_calibration),
                        ("--calibration-output", args.calibration_output)):
        if value is not None:
            parts += [flag, str(value)]
    if args.no_offsets:
        parts.append("--no-offsets")
    if args.max_lag != 1.0:
        parts += ["--max-lag", f"{args.max_lag:g}"]
    parts += ["--evaluations", str(args.evaluations)]
    if args.output:
        parts += ["-o", str(args.output)]
    return " ".join(shlex.quote(p) if p != "locbench tune" else p for p in parts)


def main(args: argparse.Namespace) -> int:
    from compare.io.config import load_robot_config
    from compare.io.output_files import check_output_file
    from compare.open_log import open_log
    from compare.report.tune import tune_yaml, write_tune_report, write_tune_yaml
    from compare.studies.tune import parse_window, tune
    from fusion.errors import ConfigError
    from fusion.state import parse_calibrate

    robot = load_robot_config(args.robot)
    groups = parse_calibrate(args.calibrate)
    if groups is not None:
        robot = robot.with_calibration(groups)
    window = parse_window(args.window)
    if args.calibration_output and not args.select_calibration:
        raise ConfigError("--calibration-output needs --select-calibration DURATION:STEP")
    log = open_log(args.log, robot, args.topics)
    params = [p.strip() for p in args.params.split(",") if p.strip()] if args.params else None
    if params == ["none"]:
        params = []
    for path in (args.output, args.report, args.calibration_output):
        if path:
            check_output_file(path)  # before tuning, not after it
    result = tune(log, robot, window, parameters=params, estimate_offsets=not args.no_offsets,
                  max_lag_s=args.max_lag, max_evaluations=args.evaluations)
    command = tune_command(args)
    if args.select_calibration:
        _select_calibration(args, log, result.robot, result.window_s, command)
    if params == [] and args.no_offsets and not args.output:
        return 0  # nothing tuned but the calibration groups: no noise YAML to print
    _print_tuning(result)
    if args.output:
        print(f"wrote {write_tune_yaml(args.output, result, command, log.name)}", file=sys.stderr)
    else:
        print(tune_yaml(result, command, log.name), end="")
    if args.report:
        write_tune_report(args.report, result)
    return 0


def _print_tuning(result) -> None:
    """What tuning found, on stderr: offsets, each parameter before and after, the likelihood, the NIS."""
    for o in result.offsets:
        print(f"time offset {o.source:<10} vs {o.anchor:<10} {o.offset_s:+.3f} s  (yaw-rate corr {o.corr_zero:.3f} "
              f"at 0 s -> {o.corr_peak:.3f}; {o.anchor}/{o.source} yaw-rate scale {o.scale:.3f})", file=sys.stderr)
    for name, before in result.values_before.items():
        print(f"{name:<24} {before:.4g} -> {result.values_after[name]:.4g}", file=sys.stderr)
    print(f"negative log-likelihood {result.nll_before:.1f} -> {result.nll_after:.1f}", file=sys.stderr)
    for name, nis in result.nis_after.items():
        b = result.nis_before.get(name)
        was = f"{b.mean_per_dof:.2f} ({100 * b.outside_95:.0f} % outside) -> " if b else ""
        print(f"NIS/dof {name:<10} {was}{nis.mean_per_dof:.2f} ({100 * nis.outside_95:.0f} % outside the 95 % band)",
              file=sys.stderr)
    if result.log_covariance:
        print(f"note: {', '.join(result.log_covariance)} carried per-sample covariances in the log; the tuned sigmas "
              f"apply when the topic map sets use_covariance: false", file=sys.stderr)


def _select_calibration(args: argparse.Namespace, log, robot, window: tuple[float, float], command: str) -> None:
    """--select-calibration: choose the groups on held-out outages of the window, print the table, write the YAML."""
    from compare.report.tune import calibration_yaml, selection_lines, selection_verdict, write_calibration_yaml
    from compare.studies.calibration_selection import select_calibration
    from compare.studies.windows import WindowSpec

    spec = WindowSpec.parse(args.select_calibration)
    sel = select_calibration(log, robot, window, spec, topic_map=args.topics)
    print(f"calibration groups by {sel.windows} held-out {spec.duration_s:g} s outages (one every {spec.step_s:g} s) "
          f"in [{window[0]:g}, {window[1]:g}) s; median drift with none "
          f"{'-' if sel.drift_off_median_m is None else f'{sel.drift_off_median_m:.3g}'} m:",
          file=sys.stderr)
    for line in (*selection_lines(sel), selection_verdict(sel)):
        print("  " + line, file=sys.stderr)
    if args.calibration_output:
        print(f"wrote {write_calibration_yaml(args.calibration_output, sel, command, log.name)}", file=sys.stderr)
    else:
        print(calibration_yaml(sel, command, log.name), end="")
