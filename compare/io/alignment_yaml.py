"""Writing and reading the frame-alignment YAML that a robot config can include.

The file holds only the top-level key the robot config understands:

    frames:
      T_work_enu: {x_m: ..., y_m: ..., yaw_rad: ...}

so ``include: [alignment.yaml]`` in a robot config (see
``compare.io.config.load_robot_config``) picks it up. Residuals and provenance
go into comments, since ``RobotConfig.from_mapping`` rejects unknown keys.
Note that ``include`` merges top-level keys with the including file winning:
a robot config that has its own ``frames:`` block overrides the included one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import yaml

from compare.io.config import load_yaml
from compare.io.files import write_text
from fusion.config import Transform2D, build_flat_dataclass
from fusion.errors import ConfigError


def alignment_mapping(T_work_enu: Transform2D) -> dict:
    """The includable mapping ``{"frames": {"T_work_enu": {x_m, y_m, yaw_rad}}}`` (plain floats)."""
    return {
        "frames": {
            "T_work_enu": {
                "x_m": float(T_work_enu.x_m),
                "y_m": float(T_work_enu.y_m),
                "yaw_rad": float(T_work_enu.yaw_rad),
            }
        }
    }


def write_alignment_yaml(path: str | Path, T_work_enu: Transform2D, comments: Iterable[str] = ()) -> Path:
    """Write the includable alignment YAML to ``path``; ``comments`` become leading ``#`` lines.

    Values are written with full float precision (repr), yaw in radians; a
    comment gives yaw in degrees. Raises ConfigError when the file cannot be written.
    """
    path = Path(path)
    lines = [f"# {c}" if c else "#" for c in comments]
    lines.append(f"# yaw = {math.degrees(T_work_enu.yaw_rad):.6f} deg")
    body = yaml.safe_dump(alignment_mapping(T_work_enu), default_flow_style=False, sort_keys=False)
    return write_text(path, "\n".join(lines) + "\n" + body, ConfigError)


def read_alignment_yaml(path: str | Path) -> Transform2D:
    """Read back ``frames.T_work_enu`` from an alignment YAML written by ``write_alignment_yaml``."""
    data = load_yaml(path)
    where = str(path)
    if not isinstance(data, dict) or not isinstance(data.get("frames"), dict) or "T_work_enu" not in data["frames"]:
        raise ConfigError(f"{where}: expected frames: {{T_work_enu: {{x_m, y_m, yaw_rad}}}}")
    return build_flat_dataclass(Transform2D, data["frames"]["T_work_enu"], f"{where}: frames.T_work_enu")
