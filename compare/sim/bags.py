"""The simulated runs written as real ROS bags, with their truth files beside them (``locbench simulate``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from compare.io.bags import bag_path, check_format, sidecar_paths, write_bag
from compare.io.converters import TopicRows, normalize_msgtype
from compare.io.files import make_dir
from compare.io.output_sets import output_set
from compare.io.tum import write_calibration_csv, write_tum
from compare.sim.simulator import simulate
from fusion.config import RobotConfig
from fusion.errors import LogError
from fusion.state import S


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    rate_hz: float


@dataclass(frozen=True)
class WrittenRun:
    """What write_simulated_bags wrote for one run."""

    run: str
    name: str
    bag: Path
    tum: Path
    calibration: Path
    fmt: str
    topics: tuple[TopicSummary, ...]
    duration_s: float
    distance_m: float
    true_radius_right_m: float
    true_radius_left_m: float
    true_gyro_bias_rad_s: float
    realism: tuple[str, ...] = ()
    transport: dict = field(default_factory=dict)


def summarize_rows(rows: TopicRows) -> TopicSummary:
    n = len(rows)
    span = (int(rows.header_ns[-1]) - int(rows.header_ns[0])) * 1e-9 if n > 1 else 0.0
    return TopicSummary(rows.topic, normalize_msgtype(rows.msgtype), n, (n - 1) / span if span > 0 else 0.0)


def write_simulated_bags(
    out_dir: str | Path,
    seed: int = 0,
    fmt: str = "ros2",
    runs: Sequence[str] = ("main", "mapping"),
    sim_config=None,
    robot_config: RobotConfig | None = None,
    overwrite: bool = False,
) -> list[WrittenRun]:
    """Simulate the runs and write each as a bag with its .tum and .calibration.csv beside it.

    Layout: out_dir/yape_<run>_seed<seed> (ROS 2 folder) or ...seed<seed>.bag (ROS 1).
    overwrite: replace existing outputs of the same names (otherwise LogError).
    """
    check_format(fmt)
    out_dir = Path(out_dir)
    make_dir(out_dir)
    written = []
    for run in runs:
        sim = simulate(seed, run, sim_config, robot_config)
        bag = bag_path(out_dir, sim.name, fmt)
        tum, calib = sidecar_paths(bag)
        if not overwrite:
            for p in (bag, tum, calib):
                if os.path.lexists(p):
                    raise LogError(f"{p}: exists already (use overwrite / --force to replace it)")
        # the bag and its truth are one output set: the previous ones stay until the new ones are complete
        with output_set(out_dir, sim.name, force=overwrite) as out:
            write_bag(out.path(bag.name), sim.topics.values(), fmt)
            write_tum(out.path(tum.name), sim.reference)
            write_calibration_csv(out.path(calib.name), sim.calibration_truth)
        written.append(WrittenRun(
            run=run, name=sim.name, bag=bag, tum=tum, calibration=calib, fmt=fmt,
            topics=tuple(summarize_rows(r) for r in sim.topics.values()), duration_s=sim.duration_s,
            distance_m=sim.distance_m, true_radius_right_m=sim.true_radius_right_m,
            true_radius_left_m=sim.true_radius_left_m, true_gyro_bias_rad_s=float(sim.truth[0, S.B]),
            realism=sim.config.realism.active,
            transport={k: (v.delay_s, v.jitter_s) for k, v in sim.config.transport.items() if not v.on_time}))
    return written

