"""``locbench tune LOG --robot R [--topics T] --window T0:T1 [-o tuned.yaml]``: time offsets and noise by ML."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import yaml

from compare.cli.options import add_output, command_parser


def add_parser(subparsers) -> None:
    p = command_parser(
        subparsers, "tune", "identify source time offsets and noise on a log window; write an includable YAML",
        "Estimate each source's time offset (yaw-rate cross-correlation against a pose source or the "
                    "gyro), then the measurement sigmas and the wheel-speed noise (and, when named in --params, the "
                    "calibration random walks) by maximum likelihood of the EKF's innovations on the window "
                    "(compare.studies.tune). Tune on data BEFORE any window you score.")
    p.add_argument("log", help="bag path, MRCLAM or text log, or sim / sim:SEED")
    p.add_argument("--robot", type=Path, help="robot config YAML (default: built-in yape)")
    p.add_argument("--topics", type=Path, help="topic map YAML for bags")
    p.add_argument("--window", required=True, metavar="T0:T1", help="seconds from the log start, e.g. 0:220")
    p.add_argument("--params", help="comma list of parameters (SOURCE.FIELD, q_wheel, q_radii, q_bias, q_track), or "
                                    "none (keep the configured noise); default: every source sigma and q_wheel (the "
                                    "calibration random walks only when named)")
    p.add_argument("--calibrate", help="calibration groups during tuning (radii,bias | all | none; default: the "
                                       "robot config's)")
    p.add_argument("--no-offsets", action="store_true", help="keep the configured time offsets")
    p.add_argument("--max-lag", type=float, default=1.0, help="time-offset search range [s] (default 1)")
    p.add_argument("--evaluations", type=int, default=300, help="likelihood evaluations at most (default 300)")
    p.add_argument("--select-calibration", metavar="DURATION:STEP",
                   help="also choose the calibration groups by held-out outages inside the window: every absolute "
                        "source withheld for DURATION s from starts every STEP s, the EKF run with every subset of "
                        "the groups, the subset with the lowest median drift ratio to none kept if it gains at least "
                        "5 %% (compare.studies.calibration_selection), e.g. 60:10")
    p.add_argument("--calibration-output", type=Path, metavar="YAML",
                   help="with --select-calibration: write the includable estimator.calibrate YAML here "
                        "(default: print it)")
    add_output(p, metavar="YAML", help="write the includable YAML here (default: print it)")
    p.add_argument("--report", type=Path, help="also write the tuning report (JSON) here")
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
    from compare.studies.tune import parse_window, tune
    from fusion.errors import ConfigError
    from fusion.state import parse_calibrate

    robot = load_robot_config(args.robot)
    groups = parse_calibrate(args.calibrate)
    if groups is not None:
        robot = robot.with_calibration(groups)
    window = parse_window(args.window)
    log = open_log(args.log, robot, args.topics)
    params = [p.strip() for p in args.params.split(",") if p.strip()] if args.params else None
    if params == ["none"]:
        params = []
    if args.calibration_output and not args.select_calibration:
        raise ConfigError("--calibration-output needs --select-calibration DURATION:STEP")
    for path in (args.output, args.report, args.calibration_output):
        if path:
            check_output_file(path)  # before tuning, not after it
    result = tune(log, robot, window, parameters=params, estimate_offsets=not args.no_offsets,
                  max_lag_s=args.max_lag, max_evaluations=args.evaluations)
    command = tune_command(args)
    if args.select_calibration:
        _select_calibration(args, log, result.robot, window, command)
    if params == [] and args.no_offsets and not args.output:
        return 0  # nothing tuned but the calibration groups: no noise YAML to print
    header = (f"# Produced by: {command}\n"
              f"# Tuned on [{window[0]:g}, {window[1]:g}) s of {log.name}: time offsets by yaw-rate cross-correlation,\n"
              f"# noise by maximum likelihood of the EKF innovations ({result.evaluations} evaluations).\n"
              f"# Include it from a robot config that holds name, geometry and estimator: include: <this file>\n")
    text = header + yaml.safe_dump(result.includable(), sort_keys=False, default_flow_style=None)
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
    if args.output:
        args.output = Path(args.output)
        write_output_text(args.output, text)
        print(f"wrote {args.output}", file=sys.stderr)
    else:
        print(text, end="")
    if args.report:
        write_output_text(args.report, json.dumps(result.summary(), indent=1, default=float))
    return 0


def _select_calibration(args: argparse.Namespace, log, robot, window: tuple[float, float], command: str) -> None:
    """--select-calibration: choose the groups on held-out outages of the window, print the table, write the YAML."""
    from compare.studies.calibration_selection import select_calibration
    from compare.studies.windows import WindowSpec

    spec = WindowSpec.parse(args.select_calibration)
    sel = select_calibration(log, robot, window, spec, topic_map=args.topics)
    print(f"calibration groups by {sel.windows} held-out {spec.duration_s:g} s outages (one every {spec.step_s:g} s) "
          f"in [{window[0]:g}, {window[1]:g}) s; median drift with none {sel.drift_off_median_m:.3g} m:",
          file=sys.stderr)
    lines = []
    for label, st in sorted(sel.ratios.items(), key=lambda kv: kv[1].median if kv[1].median is not None
                            else float("inf")):
        line = (f"{label:<18} median ratio {st.median:.2f} (quartiles {st.p25:.2f}-{st.p75:.2f})"
                if st.median is not None else f"{label:<18} no scored window")
        print("  " + line, file=sys.stderr)
        lines.append(line)
    verdict = (f"chose {sel.chosen_label}" if sel.chosen else
               f"chose none: no subset beats calibration off by {100 * sel.margin:.0f} % on these windows")
    print("  " + verdict, file=sys.stderr)
    header = (f"# Produced by: {command}\n"
              f"# Calibration groups chosen on {sel.windows} held-out {spec.duration_s:g} s outages of every absolute\n"
              f"# source (one every {spec.step_s:g} s) inside [{window[0]:g}, {window[1]:g}) s of {log.name}, EKF with every\n"
              f"# subset; median drift ratio to none calibrated (compare.studies.calibration_selection):\n"
              + "".join(f"#   {line}\n" for line in lines) + f"# {verdict}.\n"
              "# Include it from the robot config (whose estimator section must not set calibration or calibrate).\n")
    text = header + yaml.safe_dump({"estimator": {"calibrate": list(sel.chosen)}}, sort_keys=False,
                                   default_flow_style=None)
    if args.calibration_output:
        out = Path(args.calibration_output)
        write_output_text(out, text)
        print(f"wrote {out}", file=sys.stderr)
    else:
        print(text, end="")


def write_output_text(path: Path, text: str) -> None:
    """Write one output file the user named (staged, then renamed into place: the old file or the new one)."""
    from compare.io.files import write_text
    from compare.io.output_files import output_file

    with output_file(path) as staged:
        write_text(staged, text)
