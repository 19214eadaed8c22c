"""``locbench simulate``: write the simulated Yape runs as ROS bags with their truth."""

from __future__ import annotations

import argparse

from compare.cli.options import add_output, add_robot, command_parser
from compare.io.bags import FORMATS
from compare.sim.bags import write_simulated_bags
from compare.sim.config import PRESETS


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = command_parser(
        subparsers, "simulate", "write the simulated Yape runs (main and mapping) as ROS bags",
        "Simulate the Yape-like robot and write DIR/yape_main_seedN and DIR/yape_mapping_seedN "
        "(ROS 2 folders, or .bag for ROS 1), each with <name>.tum and <name>.calibration.csv beside it.")
    p.add_argument("--seed", type=int, default=0, metavar="SEED", help="random seed (default 0)")
    add_output(p, metavar="DIR", help="output folder", required=True)
    p.add_argument("--format", choices=FORMATS, default="ros2",
                   help="ros2 (sqlite3, default), mcap (ROS 2 with mcap storage) or ros1")
    p.add_argument("--run", choices=("main", "mapping", "both"), default="both", help="which runs (default both)")
    world = p.add_mutually_exclusive_group()
    world.add_argument("--preset", choices=tuple(PRESETS), default=None,
                       help="built-in world: ideal (configs/sim/yape.yaml, the estimators' own model; default) or "
                            "realistic (configs/sim/realistic.yaml: slip, effective track varying with turn rate, "
                            "varying radii, gyro scale factor, correlated GNSS errors, GNSS transport latency)")
    world.add_argument("--sim-config", metavar="SIM_YAML", help="simulator config file (default configs/sim/yape.yaml)")
    add_robot(p)
    p.add_argument("--force", action="store_true", help="replace existing outputs of the same names")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from compare.io.config import load_robot_config
    from compare.sim.config import load_sim_config, preset_config

    sim_config = load_sim_config(args.sim_config) if args.sim_config else preset_config(args.preset or "ideal")
    robot = load_robot_config(args.robot) if args.robot else None
    runs = ("main", "mapping") if args.run == "both" else (args.run,)
    written = write_simulated_bags(args.output, seed=args.seed, fmt=args.format, runs=runs,
                                   sim_config=sim_config, robot_config=robot, overwrite=args.force)
    for w in written:
        print(f"{w.bag}  ({w.fmt}, {w.run} run, seed {args.seed})")
        if w.realism:
            print(f"  world departs from the model: {', '.join(w.realism)}")
        for sensor, (delay, jitter) in w.transport.items():
            print(f"  transport delay {sensor}: {delay * 1e3:.0f} ms + up to {jitter * 1e3:.0f} ms (stamps true)")
        print(f"  duration {w.duration_s:.1f} s, distance travelled {w.distance_m:.1f} m")
        print(f"  true radii RR {w.true_radius_right_m:.6f} m, RL {w.true_radius_left_m:.6f} m, "
              f"initial gyro bias {w.true_gyro_bias_rad_s:+.6f} rad/s")
        for t in w.topics:
            print(f"  {t.topic:<14} {t.msgtype:<32} {t.count:>7} msgs  {t.rate_hz:7.2f} Hz")
        print(f"  truth: {w.tum.name}, {w.calibration.name}")
    return 0
