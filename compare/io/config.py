"""Robot configs as files: YAML loading (errors name the file and the key) and writing back.

The typed models live in ``fusion.config``; this module reads YAML, resolves
the built-in ``configs/`` folder and ``include:``, and turns a resolved config
back into the same YAML layout (``robot_config_mapping``): load and write side
by side, so a result's ``config/robot.yaml`` loads again.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from compare.io.files import read_text
from fusion.config import RobotConfig
from fusion.errors import ConfigError

_REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def configs_dir() -> Path:
    """The built-in configs folder (override with LOCBENCH_CONFIGS)."""
    override = os.environ.get("LOCBENCH_CONFIGS")
    path = Path(override) if override else _REPO_CONFIGS
    if not path.is_dir():
        raise ConfigError(f"built-in configs folder not found at {path}; set LOCBENCH_CONFIGS")
    return path


def builtin_config(*parts: str) -> Path:
    """Path of a built-in config file, e.g. builtin_config('robots', 'yape.yaml')."""
    path = configs_dir().joinpath(*parts)
    if not path.is_file():
        raise ConfigError(f"no built-in config {'/'.join(parts)} in {configs_dir()}")
    return path


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; errors name the file (and line when YAML knows it)."""
    path = Path(path)
    text = read_text(path, ConfigError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{line} invalid YAML: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        raise ConfigError(f"{path}: empty file")
    return data


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """Load a robot config (default: the built-in Yape). Errors name the file and key."""
    path = Path(path) if path is not None else builtin_config("robots", "yape.yaml")
    return RobotConfig.from_mapping(load_yaml_with_includes(path), where=str(path))


def load_yaml_with_includes(path: str | Path) -> Any:
    """A YAML file with its ``include: [other.yaml, ...]`` resolved (see ``_merge_includes``)."""
    path = Path(path)
    data = load_yaml(path)
    if isinstance(data, dict) and "include" in data:
        data = _merge_includes(dict(data), path)
    return data


def _merge_includes(data: dict, path: Path) -> dict:
    """``include: [other.yaml, ...]``: take those files' top-level keys.

    A key set in two places (this file and an include, or two includes) is an
    error rather than a silent override: the user must say which one holds.
    """
    includes = data.pop("include")
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
        raise ConfigError(f"{path}: include must be a file name or a list of file names")
    merged: dict = {}
    for name in includes:
        inc_path = (path.parent / name).resolve()
        inc = load_yaml(inc_path)
        if not isinstance(inc, dict):
            raise ConfigError(f"{inc_path}: must hold a mapping to be included by {path}")
        for key, value in inc.items():
            if key in merged or key in data:
                other = path if key in data else "an earlier include"
                raise ConfigError(f"{inc_path}: key {key!r} is also set in {other}; keep it in one place")
            merged[key] = value
    merged.update(data)
    return merged


# --------------------------------------------------------------------------- writing back


def plain(value: Any) -> Any:
    """Plain YAML/JSON values: arrays and tuples to lists, numpy numbers to Python ones, None-valued keys dropped."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    return value


def robot_config_mapping(config: RobotConfig) -> dict[str, Any]:
    """The resolved robot config as a mapping in the configs/robots/*.yaml layout (loadable again)."""
    sources = {}
    for name, src in config.sources.items():
        d: dict[str, Any] = {"kind": src.kind}
        if src.rate_hz is not None:
            d["rate_hz"] = src.rate_hz
        if src.gate_probability is not None:
            d["gate_probability"] = src.gate_probability
        if src.robust.kernel != "none":
            d["robust"] = src.robust.to_mapping()
        for f in dataclasses.fields(src.model):
            if f.init and f.name != "track_width_m":
                d[f.name] = getattr(src.model, f.name)
        sources[name] = d
    return plain({
        "name": config.name,
        "geometry": dataclasses.asdict(config.geometry),
        "process_noise": dataclasses.asdict(config.process_noise),
        "estimator": config.estimator.to_mapping(),
        "sources": sources,
        "frames": {"T_work_enu": dataclasses.asdict(config.T_work_enu)},
    })
