#!/usr/bin/env python
"""The hindsight bound on what constant calibration could buy on a log (``compare.studies.calibration_bound``).

Runs the EKF with calibration off on the log's sliding outage windows, once
per point of a grid of constant nominal values (gyro-bias offset, radius
scale, right/left asymmetry, track scale), and prints each point's median
drift ratio to the committed nominal: over all windows, inside the tuning
data and after it. The best point is chosen on the scored windows, so it is
a bound for a calibration target, never a value for a config.

    python tools/calibration_bound.py LOG --robot R [--topics T] [--windows 130:20] [--tuning-end 220]
        [--bias-offsets-mrad -0.6,...] [--radius-scales 0.99,1,1.01] [--asymmetries -0.005,0,0.005]
        [--track-scales 1] [--workers 2] [--top 15] [-o bound.json]

A list that starts with a minus sign takes the ``=`` form: ``--asymmetries=-0.01,0,0.01``.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compare.cli.progress import progress_bar  # noqa: E402
from compare.io.config import load_robot_config  # noqa: E402
from compare.studies.calibration_bound import BoundGrid, calibration_bound  # noqa: E402
from compare.studies.windows import WindowSpec  # noqa: E402
from fusion.errors import LocbenchError  # noqa: E402


def _floats(text: str, scale: float = 1.0) -> tuple[float, ...]:
    try:
        return tuple(float(v) * scale for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of numbers, got {text!r}") from None


def _fmt(v: float | None) -> str:
    return "   -" if v is None else f"{v:4.2f}"


def main(argv: list[str] | None = None) -> int:
    default = BoundGrid()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                epilog="A list that starts with a minus sign takes the = form: --asymmetries=-0.01,0,0.01")
    p.add_argument("log", help="bag path, MRCLAM or text log, or sim / sim:SEED")
    p.add_argument("--robot", required=True, help="robot config YAML")
    p.add_argument("--topics", help="topic map YAML (bags and text logs)")
    p.add_argument("--windows", default="130:20", help="DURATION:STEP of the sliding outages [s] (default 130:20)")
    p.add_argument("--tuning-end", type=float, default=220.0, help="end of the tuning data [s from the log start]")
    p.add_argument("--bias-offsets-mrad", type=lambda s: _floats(s, 1e-3),
                   default=default.bias_offsets_rad_s, help="gyro-bias offsets [mrad/s], comma list holding 0")
    p.add_argument("--radius-scales", type=_floats, default=default.radius_scales,
                   help="common wheel-radius scales, comma list holding 1")
    p.add_argument("--asymmetries", type=_floats, default=default.radius_asymmetries,
                   help="right radius x (1 + a), left x (1 - a): comma list holding 0")
    p.add_argument("--track-scales", type=_floats, default=default.track_scales,
                   help="track-width scales, comma list holding 1")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--top", type=int, default=15, help="grid points printed, best first (default 15)")
    p.add_argument("-o", "--output", help="write every point as JSON here")
    args = p.parse_args(argv)
    if args.output and not Path(args.output).resolve().parent.is_dir():
        print(f"error: -o {args.output}: its folder does not exist", file=sys.stderr)  # before a long run
        return 2
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        spec = WindowSpec.parse(args.windows, tuning_end_s=args.tuning_end)
        grid = BoundGrid(args.bias_offsets_mrad, args.radius_scales, args.asymmetries, args.track_scales)
        with progress_bar("calibration bound", unit="point") as progress:
            bound = calibration_bound(args.log, load_robot_config(args.robot), spec, grid, topic_map=args.topics,
                                      workers=args.workers, progress=progress)
    except LocbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    scored = [d for d in bound.nominal_drift_m if d is not None]
    nominal = f"{statistics.median(scored):.2f} m" if scored else "- (no window scored)"
    print(f"{bound.log}: {len(bound.starts_s)} outages of {spec.duration_s:g} s (one every {spec.step_s:g} s), "
          f"EKF with calibration off; nominal median drift {nominal}")
    print("median drift ratio to the nominal, best first (all / inside tuning / after tuning):")
    ranked = sorted((q for q in bound.points if q.ratio_median is not None), key=lambda q: q.ratio_median)
    for q in ranked[: args.top]:
        print(f"  bias {q.bias_offset_rad_s * 1e3:+6.2f} mrad/s  radii x{q.radius_scale:.3f}  "
              f"asym {q.asymmetry:+.3f}  track x{q.track_scale:.3f}   "
              f"{_fmt(q.ratio_median)} / {_fmt(q.ratio_inside_tuning)} / {_fmt(q.ratio_after_tuning)}")
    if args.output:
        try:
            Path(args.output).write_text(json.dumps(bound.to_dict(), indent=1))
        except OSError as exc:
            print(f"error: cannot write {args.output}: {exc.strerror or exc}", file=sys.stderr)
            return 2
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
