"""YAML loading with errors that name the file and the key.

The typed models live in ``fusion.config``; this module only reads files
and resolves the built-in ``configs/`` folder.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from compare.files import read_text
from fusion.config import RobotConfig
from fusion.errors import ConfigError

_REPO_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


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
    data = load_yaml(path)
    if isinstance(data, dict) and "include" in data:
        data = _merge_includes(dict(data), path)
    return RobotConfig.from_mapping(data, where=str(path))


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
