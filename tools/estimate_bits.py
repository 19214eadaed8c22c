#!/usr/bin/env python
"""Bit-for-bit comparison of the EKF's estimates between two checkouts (a refactoring must not move a bit).

    python tools/estimate_bits.py dump OUT.npz [--duration S]   # with the checkout's own interpreter
    python tools/estimate_bits.py compare BEFORE.npz AFTER.npz

``dump`` runs a few simulated cases (the default robot; the track calibrated, so the 9-state layout; late
GNSS and map poses replayed from the history; huber and cauchy losses with a gate; two seeds) on both
paths of the compiled EKF (``Ekf.run_ticks`` and ``Ekf.step`` per tick) and writes every tick's x and P.
Run it in each checkout (cwd the checkout, so its own code is imported), then ``compare`` reports, per
array, whether the two files agree bit for bit (NaN and the sign of zero included) and, where not, how
many entries differ and by how much. Nothing here is a test: the bits belong to this machine.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

CASES = ("default", "track", "replay", "robust")
SEEDS = (0, 1)


def _configs() -> dict[str, tuple[object, str | None]]:
    """Per case: the robot config and the scenario file (None: nominal)."""
    from compare.io.config import load_robot_config
    from fusion.config import RobustLoss

    base = load_robot_config()
    replay = replace(base, estimator=replace(base.estimator, late_measurements="replay"))
    losses = {"gnss": RobustLoss("huber"), "map_pose": RobustLoss("cauchy")}
    robust_sources = {name: replace(src, robust=losses[name], gate_probability=None) if name in losses
                      else replace(src, gate_probability=0.999, robust=RobustLoss()) for name, src in base.sources.items()}
    return {
        "default": (base, None),
        "track": (base.with_calibration((*base.calibrate, "track")), None),
        "replay": (replay, "configs/scenarios/late_absolute.yaml"),
        "robust": (replace(base, sources=robust_sources), "configs/scenarios/multipath.yaml"),
    }


def dump(path: Path, duration_s: float) -> None:
    from compare.harness.case import prepare_case
    from compare.log import crop_log
    from compare.open_log import open_log
    from compare.scenarios.scenario import NOMINAL, load_scenario
    from fusion.ekf import Ekf

    arrays: dict[str, np.ndarray] = {}
    for case, (config, scenario_file) in _configs().items():
        scenario = load_scenario(scenario_file) if scenario_file else NOMINAL
        for seed in SEEDS:
            ticks = [(tk.t, list(tk.measurements))
                     for tk in prepare_case(crop_log(open_log(f"sim:{seed}"), duration_s), config, scenario).ticks]
            offline, online = Ekf(config), Ekf(config)
            if offline.backend != "compiled":
                raise SystemExit(f"{case}: the EKF runs its {offline.backend} backend, not the compiled kernels")
            run = offline.run_ticks(ticks)
            steps = [online.step(t, ms) for t, ms in ticks]
            key = f"{case}/seed{seed}"
            arrays |= {f"{key}/offline/x": run.x, f"{key}/offline/P": run.P, f"{key}/offline/nis": run.innovations.nis,
                       f"{key}/online/x": np.array([e.x for e in steps]), f"{key}/online/P": np.array([e.P for e in steps])}
            print(f"{case} seed {seed}: {len(ticks)} ticks, {run.x.shape[1]} states, {run.innovations.nis.size} "
                  "innovation records", file=sys.stderr)
    np.savez(path, **arrays)


def compare(before: Path, after: Path) -> int:
    a, b = np.load(before), np.load(after)
    differing = 0
    for key in sorted(set(a.files) | set(b.files)):
        if key not in a.files or key not in b.files:
            print(f"{key}: only in {'after' if key not in a.files else 'before'}")
            differing += 1
            continue
        u, v = a[key], b[key]
        if u.shape != v.shape:
            print(f"{key}: shapes {u.shape} and {v.shape}")
            differing += 1
            continue
        bits_u, bits_v = u.view(np.uint64), v.view(np.uint64)
        n_diff = int(np.count_nonzero(bits_u != bits_v))
        if n_diff:
            differing += 1
            print(f"{key}: {n_diff} of {u.size} entries differ, largest |difference| {np.nanmax(np.abs(u - v)):.3g}")
        else:
            print(f"{key}: {u.size} entries identical bit for bit")
    print(f"{differing} of {len(set(a.files) | set(b.files))} arrays differ")
    return 1 if differing else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump", help="run the cases with this checkout's code and write their estimates")
    d.add_argument("out", type=Path)
    d.add_argument("--duration", type=float, default=60.0, help="seconds of each simulated log (default 60)")
    c = sub.add_parser("compare", help="compare two dumps bit for bit")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    args = parser.parse_args(argv)
    if args.command == "dump":
        dump(args.out, args.duration)
        return 0
    return compare(args.before, args.after)


if __name__ == "__main__":
    sys.exit(main())
