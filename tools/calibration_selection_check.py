#!/usr/bin/env python
"""Does ``tune --select-calibration`` generalize? The chosen subset against the best one after the tuning data.

Per log: the selection (``compare.studies.calibration_selection``) on held-out
outages inside the tuning window, by the fold rule and by the earlier
all-windows rule (``choose_groups``); then every subset on sliding windows
at or after the tuning end, and each rule's pick against the subset with the
lowest after-tuning median ratio to "none" (a pick within ``--within`` of
it counts as a good one).

    python tools/calibration_selection_check.py LOG@ROBOT[@TOPICS] ... [--real] [--window 0:220]
        [--select 60:10] [--after 130:40] [--groups radii,track] [--workers 2] [-o check.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from compare.io.config import load_robot_config  # noqa: E402
from compare.open_log import open_log  # noqa: E402
from compare.studies.calibration_selection import choose_groups, select_calibration  # noqa: E402
from compare.studies.windows import WindowSpec, sliding_window_drift, summarize_windows  # noqa: E402
from fusion.errors import LocbenchError  # noqa: E402
from fusion.state import ablation, calibration_label  # noqa: E402
from tools.calibration_verdict_table import real_logs  # noqa: E402


def check_log(item: str, window: tuple[float, float], select: WindowSpec, after: WindowSpec, groups, within: float,
              workers: int) -> dict:
    spec, robot_path, *topics = item.split("@")
    robot = load_robot_config(robot_path)
    topic_map = topics[0] if topics else None
    log = open_log(spec, robot, topic_map)
    sel = select_calibration(log, robot, window, select, topic_map=topic_map, groups=groups, workers=workers)
    earlier = choose_groups(sel.ratios, sel.margin)
    drifts = sliding_window_drift(log, robot, ["ekf"], ablation(groups) if groups else ablation(), after,
                                  topic_map=topic_map, workers=workers)
    (summary,) = summarize_windows(drifts, tuning_end_s=after.tuning_end_s)
    block = summary.subsets["after_tuning"]
    medians = {"off": 1.0} | {k: v.median for k, v in block.ratio_to_off.items() if v.median is not None}
    best = min(medians, key=lambda k: medians[k])
    picks = {"folds": calibration_label(sel.chosen), "all_windows": calibration_label(earlier)}
    return {"log": log.name, "tuning_windows": sel.windows, "after_windows": block.windows,
            "after_median_ratio": medians, "best": best, "picks": picks,
            "good": {rule: medians[p] <= medians[best] + within for rule, p in picks.items()},
            "fold_scores": {k: v.to_dict() for k, v in sel.scores.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="*", help="LOG@ROBOT[@TOPICS]")
    p.add_argument("--real", action="store_true", help="add the real logs of $LOCBENCH_DATA or ../shared/data")
    p.add_argument("--window", default="0:220", help="tuning window T0:T1 [s] (default 0:220)")
    p.add_argument("--select", default="60:10", help="DURATION:STEP of the selection's outages (default 60:10)")
    p.add_argument("--after", default="130:40", help="DURATION:STEP of the scored outages (default 130:40)")
    p.add_argument("--groups", help="comma list of the groups to select among (default all)")
    p.add_argument("--within", type=float, default=0.1, help="a pick this close to the best ratio is good")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("-o", "--output")
    args = p.parse_args(argv)
    items = list(args.logs) + (real_logs(Path(os.environ.get("LOCBENCH_DATA", REPO.parent / "shared" / "data")))
                               if args.real else [])
    logging.basicConfig(level=logging.ERROR)
    rows = []
    try:
        t0, t1 = (float(v) for v in args.window.split(":"))
        select = WindowSpec.parse(args.select, tuning_end_s=t1)
        after = WindowSpec.parse(args.after, tuning_end_s=t1)
        groups = tuple(args.groups.split(",")) if args.groups else None
        for item in items:
            row = check_log(item, (t0, t1), select, after, groups, args.within, args.workers)
            rows.append(row)
            ratios = ", ".join(f"{k} {v:.2f}" for k, v in sorted(row["after_median_ratio"].items(), key=lambda kv: kv[1]))
            print(f"{row['log']}: {row['tuning_windows']} tuning / {row['after_windows']} scored windows; after-tuning "
                  f"median ratio: {ratios}; best {row['best']}; folds pick {row['picks']['folds']} "
                  f"({'good' if row['good']['folds'] else 'NOT within'}), all-windows pick "
                  f"{row['picks']['all_windows']} ({'good' if row['good']['all_windows'] else 'NOT within'})",
                  flush=True)
    except (LocbenchError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for rule in ("folds", "all_windows"):
        print(f"{rule}: {sum(r['good'][rule] for r in rows)} of {len(rows)} picks within {args.within:g} of the best")
    if args.output:
        Path(args.output).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
