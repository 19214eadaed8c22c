#!/usr/bin/env python
"""How often the calibration-health verdict says "likely harming" where calibration helped and where it harmed.

Runs every estimator with and without calibration on the sliding outage
windows of each log (``compare.studies.health_check``) and prints, per log
and estimator, how many windows fall in each class of the drift ratio
cal / off (helped < 0.9, neutral, harmed > 1.1) and in how many of them the
verdict fired (and the half-shift verdict alone).

    python tools/calibration_verdict_table.py LOG@ROBOT[@TOPICS] ... [--windows 130:20]
        [--estimators ekf] [--workers 2] [-o verdicts.json]
    python tools/calibration_verdict_table.py --real      # the Husky, MRCLAM and TUC logs of ../shared/data
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from compare.cli.progress import progress_bar  # noqa: E402
from compare.io.config import load_robot_config  # noqa: E402
from compare.report.health_check import verdict_table_markdown  # noqa: E402
from compare.studies.health_check import verdict_counts, window_verdicts  # noqa: E402
from compare.studies.windows import WindowSpec  # noqa: E402
from fusion.errors import LocbenchError  # noqa: E402


def real_logs(data: Path) -> list[str]:
    """The committed robots on the shared real logs, as LOG@ROBOT[@TOPICS]."""
    c = REPO / "configs"
    return [f"{data / 'husky_test1.bag'}@{c / 'robots/husky.yaml'}@{c / 'sources/husky.yaml'}",
            f"{data / 'mrclam/D6_R1'}@{c / 'robots/mrclam.yaml'}",
            f"{data / 'tuc_slam/Lecture_Hall'}@{c / 'robots/tuc.yaml'}@{c / 'sources/tuc_lecture_hall.yaml'}"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="*", help="LOG@ROBOT[@TOPICS]: a log spec, its robot config and topic map")
    p.add_argument("--real", action="store_true", help="add the real logs of $LOCBENCH_DATA or ../shared/data")
    p.add_argument("--windows", default="130:20", help="DURATION:STEP of the sliding outages [s] (default 130:20)")
    p.add_argument("--estimators", default="ekf", help="comma list (default ekf)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("-o", "--output", help="write every window's verdict as JSON here")
    args = p.parse_args(argv)
    items = list(args.logs)
    if args.real:
        import os

        items += real_logs(Path(os.environ.get("LOCBENCH_DATA", REPO.parent / "shared" / "data")))
    if not items:
        print("error: give LOG@ROBOT[@TOPICS] or --real", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    verdicts = []
    try:
        spec = WindowSpec.parse(args.windows)
        for item in items:
            log, robot, *topics = item.split("@")
            if len(topics) > 1:
                raise LocbenchError(f"{item!r}: expected LOG@ROBOT[@TOPICS]")
            with progress_bar(f"verdicts {Path(log).name}", unit="window") as progress:
                verdicts += window_verdicts(log, load_robot_config(robot), spec, args.estimators.split(","),
                                            topic_map=topics[0] if topics else None, workers=args.workers,
                                            progress=progress)
    except LocbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = verdict_counts(verdicts)
    print("\n".join(verdict_table_markdown(rows)))
    if args.output:
        Path(args.output).write_text(json.dumps({"windows": [v.to_dict() for v in verdicts],
                                                 "counts": [r.to_dict() for r in rows]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
