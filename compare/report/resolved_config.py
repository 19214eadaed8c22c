"""The resolved configuration written next to every result (``DIR/config/``): loadable again as it is."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from compare.io.config import plain, robot_config_mapping
from compare.io.csvlog import CsvLogMap
from compare.io.files import make_dir, write_text
from compare.io.topicmap import TopicMap
from compare.scenarios.scenario import Scenario
from fusion.config import RobotConfig


def write_resolved_config(out_dir: str | Path, robot_config: RobotConfig, topic_map: TopicMap | CsvLogMap | None,
                          scenarios: Iterable[Scenario], extra: dict[str, Any] | None = None) -> list[Path]:
    """Write out_dir/robot.yaml, topic_map.yaml (when known), scenarios/<name>.yaml, run.yaml (extra settings)."""
    out = Path(out_dir)
    make_dir(out / "scenarios")
    written = []

    def dump(path: Path, data: Any, header: str) -> None:
        written.append(write_text(path, f"# {header}\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)))

    dump(out / "robot.yaml", robot_config_mapping(robot_config), "resolved robot config (all values explicit)")
    if topic_map is not None:
        dump(out / "topic_map.yaml", topic_map.to_mapping(), "resolved topic map")
    seen = set()
    for s in scenarios:
        if s.name in seen:
            continue
        seen.add(s.name)
        dump(out / "scenarios" / f"{s.name}.yaml", s.to_mapping(), "resolved scenario")
    if extra:
        dump(out / "run.yaml", plain(extra), "run settings")
    return written
