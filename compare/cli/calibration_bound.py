"""``locbench calibration-bound``: the hindsight bound on what constant calibration could buy on a log.

Parses the grid and prints the points of ``compare.studies.calibration_bound``
best first; the best point is chosen on the scored windows, so it is a bound
for a calibration target, never a value for a config.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from compare.cli.options import (
    add_log,
    add_output,
    add_robot,
    add_topics,
    add_workers,
    command_parser,
    positive_int,
    seconds,
)
from compare.cli.progress import progress_bar
from compare.studies.calibration_bound import BoundGrid
from compare.studies.windows import DEFAULT_TUNING_END_S

NEGATIVE_LISTS = "A list that starts with a minus sign takes the = form: --asymmetries=-0.01,0,0.01."


def _floats(scale: float = 1.0):
    """An argparse type: a comma list of numbers, each times ``scale``."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            return tuple(float(v) * scale for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a comma list of numbers, got {text!r}") from None
    return parse


def add_parser(subparsers) -> argparse.ArgumentParser:
    default = BoundGrid()
    p = command_parser(
        subparsers, "calibration-bound", "the hindsight bound on what constant calibration could buy on a log",
        "Run the EKF with calibration off on the log's sliding outage windows, once per point of a grid of "
        "constant nominal values (gyro-bias offset, radius scale, right/left asymmetry, track scale), and print "
        "each point's median drift ratio to the committed nominal: over all windows, inside the tuning data and "
        "after it. The best point is chosen with hindsight on the scored windows: a bound for a calibration "
        "target, never a value for a config.", epilog=NEGATIVE_LISTS)
    add_log(p)
    add_robot(p, required=True, help="robot config YAML whose nominal geometry the grid varies")
    add_topics(p)
    p.add_argument("--windows", default="130:20", metavar="DURATION:STEP",
                   help="the sliding outages: DURATION s long, one starting every STEP s (default 130:20)")
    p.add_argument("--tuning-end", type=seconds("--tuning-end"), default=DEFAULT_TUNING_END_S, metavar="S",
                   help="end of the tuning data [s from the log start]")
    p.add_argument("--bias-offsets-mrad", type=_floats(1e-3), default=default.bias_offsets_rad_s,
                   metavar="MRAD_S,...", help="gyro-bias offsets [mrad/s], a comma list holding 0 (default "
                                              f"{','.join(f'{v * 1e3:g}' for v in default.bias_offsets_rad_s)})")
    p.add_argument("--radius-scales", type=_floats(), default=default.radius_scales, metavar="SCALE,...",
                   help="common wheel-radius scales, a comma list holding 1")
    p.add_argument("--asymmetries", type=_floats(), default=default.radius_asymmetries, metavar="A,...",
                   help="right radius x (1 + a), left x (1 - a): a comma list holding 0")
    p.add_argument("--track-scales", type=_floats(), default=default.track_scales, metavar="SCALE,...",
                   help="track-width scales, a comma list holding 1")
    add_workers(p, 2)
    p.add_argument("--top", type=positive_int("--top"), default=15, metavar="N", help="grid points printed, best first")
    add_output(p, metavar="FILE.json", help="write every point as JSON here")
    p.set_defaults(func=run)
    return p


def _fmt(v: float | None) -> str:
    return "   -" if v is None else f"{v:4.2f}"


def run(args: argparse.Namespace) -> int:
    from compare.io.config import load_robot_config
    from compare.io.files import make_dir, write_json
    from compare.io.output_files import check_output_file, output_file
    from compare.studies.calibration_bound import calibration_bound
    from compare.studies.windows import WindowSpec

    spec = WindowSpec.parse(args.windows, tuning_end_s=args.tuning_end)
    grid = BoundGrid(args.bias_offsets_mrad, args.radius_scales, args.asymmetries, args.track_scales)
    robot = load_robot_config(args.robot)
    if args.output:
        make_dir(Path(args.output).parent)  # before the long run, not after it
        check_output_file(args.output)
    with progress_bar("calibration bound", args.quiet, unit="point") as progress:
        bound = calibration_bound(args.log, robot, spec, grid, topic_map=args.topics, workers=args.workers,
                                  progress=progress)
    scored = [d for d in bound.nominal_drift_m if d is not None]
    nominal = f"{statistics.median(scored):.2f} m" if scored else "- (no window scored)"
    print(f"{bound.log}: {len(bound.starts_s)} outages of {spec.duration_s:g} s (one every {spec.step_s:g} s), "
          f"EKF with calibration off; nominal median drift {nominal}")
    print("median drift ratio to the nominal, best first (all / inside tuning / after tuning):")
    ranked = sorted((q for q in bound.points if q.ratio_median is not None), key=lambda q: q.ratio_median or 0.0)
    for q in ranked[: args.top]:
        print(f"  bias {q.bias_offset_rad_s * 1e3:+6.2f} mrad/s  radii x{q.radius_scale:.3f}  "
              f"asym {q.asymmetry:+.3f}  track x{q.track_scale:.3f}   "
              f"{_fmt(q.ratio_median)} / {_fmt(q.ratio_inside_tuning)} / {_fmt(q.ratio_after_tuning)}")
    if args.output:
        with output_file(args.output) as staged:  # the old file or the new one, whatever happens
            write_json(staged, bound.to_dict())
        print(f"wrote {args.output}")
    return 0
