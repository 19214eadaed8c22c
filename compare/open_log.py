"""Open any log by a short spec: the built-in simulator, a bag, a text/CSV log or an MRCLAM robot.

    open_log("sim")               # the simulated Yape, main run, seed 0, in memory
    open_log("sim:3")             # seed 3
    open_log("sim:3:mapping")     # the shorter mapping run of seed 3
    open_log("sim:3:main:realistic")   # seed 3 in the realistic world (configs/sim/realistic.yaml)
    open_log("runs/yape_main_seed3")       # a ROS 2 bag folder (sqlite3 or mcap)
    open_log("data/husky.bag", robot_config=cfg, topic_map="configs/sources/husky.yaml")
    open_log("data/mrclam/D6_R1")          # an MRCLAM text dataset (stem or either file; no topic map)
    open_log("data/tuc_slam/Lecture_Hall", robot_config=cfg,
             topic_map="configs/sources/tuc_lecture_hall.yaml")   # text/CSV files through a column map

It sits above both the readers (``compare.io``) and the simulator
(``compare.sim``), so that the readers never import the simulator.
"""

from __future__ import annotations

from pathlib import Path

from compare.io.bags import read_log
from compare.io.csvlog import CsvLogMap, read_csv_log
from compare.io.textlog import is_mrclam, read_mrclam
from compare.io.topicmap import TopicMap, resolve_topic_map
from compare.log import Log
from compare.sim.config import PRESETS
from compare.sim.route import RUNS
from compare.sim.simulator import simulated_log
from fusion.config import RobotConfig
from fusion.errors import LogError

SIM_PREFIX = "sim"


def parse_sim_spec(spec: str) -> tuple[int, str] | None:
    """(seed, run) for "sim", "sim:SEED", "sim:SEED:RUN", "sim:SEED:RUN:PRESET"; None if spec is not a sim spec."""
    parts = spec.split(":")
    if parts[0] != SIM_PREFIX:
        return None
    if len(parts) > 4:
        raise LogError(f"bad log spec {spec!r}; use sim, sim:SEED, sim:SEED:RUN or sim:SEED:RUN:PRESET")
    if len(parts) == 4:
        sim_preset(spec)
    seed = 0
    if len(parts) >= 2 and parts[1] != "":
        try:
            seed = int(parts[1])
        except ValueError:
            raise LogError(f"bad log spec {spec!r}: seed {parts[1]!r} is not an integer") from None
        if seed < 0:
            raise LogError(f"bad log spec {spec!r}: seed must be >= 0")
    run = parts[2] if len(parts) >= 3 and parts[2] != "" else "main"
    if run not in RUNS:
        raise LogError(f"bad log spec {spec!r}: unknown run {run!r}; runs: {', '.join(RUNS)}")
    return seed, run


def sim_preset(spec: str) -> str:
    """The simulator preset of a sim spec: its fourth part ("sim:3:main:realistic"), else "ideal"."""
    parts = spec.split(":")
    preset = parts[3] if len(parts) == 4 else "ideal"
    if preset not in PRESETS:
        raise LogError(f"bad log spec {spec!r}: unknown simulator preset {preset!r}; presets: {', '.join(PRESETS)}")
    return preset


def open_log(spec: str | Path, robot_config: RobotConfig | None = None,
             topic_map: TopicMap | CsvLogMap | str | Path | None = None) -> Log:
    """A Log from "sim[:SEED[:RUN]]" (in memory, no bag written), an MRCLAM text dataset, text/CSV
    files through a column map (a topic map with ``format: csv``; spec is what its ``{log}`` stands
    for) or a bag path.

    robot_config: default the built-in yape (compare.io.config.load_robot_config()).
    topic_map: a TopicMap, a CsvLogMap or a YAML path; default configs/sources/yape.yaml.
    """
    if isinstance(spec, str):
        parsed = parse_sim_spec(spec)
        if parsed is not None and not Path(spec).exists():
            seed, run = parsed
            preset = sim_preset(spec)
            return simulated_log(seed, run, robot_config=robot_config, topic_map=topic_map,
                                 preset=None if preset == "ideal" else preset)
    if topic_map is not None:
        topic_map = resolve_topic_map(topic_map)
        if isinstance(topic_map, CsvLogMap):
            return read_csv_log(spec, topic_map, robot_config)
    path = Path(spec)
    if is_mrclam(path):
        return read_mrclam(path, robot_config)
    if not path.exists():
        raise LogError(f"{path}: no such log (a bag path, an MRCLAM stem, or sim, sim:SEED, sim:SEED:mapping)")
    return read_log(path, topic_map=topic_map, robot_config=robot_config)
