"""Robot configs as files: YAML loading (errors name the file and the key) and writing back.

The typed models live in ``fusion.config``; this module reads YAML, resolves
the built-in ``configs/`` folder and ``include:``, and turns a resolved config
back into the same YAML layout (``robot_config_mapping``): load and write side
by side, so a result's ``config/robot.yaml`` loads again.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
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


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: Any, first_line: int, line: int) -> None:
        super().__init__(f"duplicate key {key!r}")
        self.key, self.first_line, self.line = key, first_line, line


class StrictLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            # only the keys written in this mapping: a key merged in with "<<" may be overridden here
            seen: dict[Any, int] = {}
            for key_node, _value in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: SafeLoader reports it below
                    continue
                line = key_node.start_mark.line + 1
                if first is not None:
                    raise _DuplicateKey(key, first, line)
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; errors name the file (and line when YAML knows it).

    A key given twice in one mapping is an error naming both lines.
    """
    path = Path(path)
    text = read_text(path, ConfigError)
    try:
        data = yaml.load(text, Loader=StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except _DuplicateKey as exc:
        raise ConfigError(f"{path}: line {exc.line}: duplicate key {exc.key!r} (first given at line "
                          f"{exc.first_line}); keep one") from None
    except yaml.MarkedYAMLError as exc:
        line = f" line {exc.problem_mark.line + 1}" if exc.problem_mark is not None else ""
        raise ConfigError(f"{path}:{line} invalid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML: {exc}") from None
    if data is None:
        raise ConfigError(f"{path}: empty file")
    return data


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """Load a robot config (default: the built-in Yape). Errors name the file and key."""
    path = Path(path) if path is not None else builtin_config("robots", "yape.yaml")
    return RobotConfig.from_mapping(load_yaml_with_includes(path), where=str(path))


def load_yaml_with_includes(path: str | Path) -> Any:
    """A YAML file with its ``include: [other.yaml, ...]`` resolved, includes of includes too.

    A cycle (a file that includes itself, directly or through others) is an
    error naming the chain: ``a.yaml includes b.yaml includes a.yaml``.
    """
    return _load_with_includes(Path(path), ())


def _load_with_includes(path: Path, chain: tuple[Path, ...]) -> Any:
    """``load_yaml_with_includes`` for a file reached through ``chain`` (the includers, outermost first)."""
    resolved = path.resolve()
    if resolved in chain:
        cycle = (*chain[chain.index(resolved):], resolved)
        raise ConfigError(f"{chain[0]}: include cycle: {_chain_text(cycle)}")
    data = load_yaml(path)
    if isinstance(data, dict) and "include" in data:
        data = _merge_includes(dict(data), path, (*chain, resolved))
    return data


def _chain_text(chain: Sequence[Path]) -> str:
    """'a.yaml includes b.yaml includes a.yaml': file names, or full paths when two files share a name."""
    names = [p.name for p in chain]
    distinct = set(chain)
    unique = len({p.name for p in distinct}) == len(distinct)
    return " includes ".join(names if unique else [str(p) for p in chain])


def _merge_includes(data: dict, path: Path, chain: tuple[Path, ...]) -> dict:
    """``include: [other.yaml, ...]`` (names relative to ``path``'s folder): take those files' keys.

    Mappings merge key by key (a tuned file may add ``estimator.calibrate`` to
    the robot file's ``estimator``); a value set in two places (this file and
    an include, or two includes) is an error rather than a silent override:
    the user must say which one holds. An included file may include others.
    """
    includes = data.pop("include")
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
        raise ConfigError(f"{path}: include must be a file name or a list of file names")
    merged: dict = {}
    origin: dict[str, str] = {}  # dotted key -> the file that set it
    for name in includes:
        inc_path = (path.parent / name).resolve()
        if not inc_path.is_file():
            raise ConfigError(f"{path}: include {name!r}: no such file {inc_path}")
        inc = _load_with_includes(inc_path, chain)
        if not isinstance(inc, dict):
            raise ConfigError(f"{inc_path}: must hold a mapping to be included by {path}")
        _merge_into(merged, inc, "", str(inc_path), origin)
    _merge_into(merged, data, "", str(path), origin)
    return merged


def _merge_into(target: dict, source: dict, prefix: str, where: str, origin: dict[str, str]) -> None:
    """Add ``source``'s keys to ``target``: mappings on both sides merge, anything else set twice is an error."""
    for key, value in source.items():
        dotted = f"{prefix}{key}"
        if key not in target:
            target[key] = value
            origin[dotted] = where
        elif isinstance(target[key], dict) and isinstance(value, dict):
            target[key] = dict(target[key])
            _merge_into(target[key], value, f"{dotted}.", where, origin)
        else:
            other = origin.get(dotted) or next((origin[k] for k in origin if dotted.startswith(k + ".")), "another file")
            raise ConfigError(f"{where}: key {dotted!r} is also set in {other}; keep it in one place")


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
        if src.time_offset_s != 0.0:
            d["time_offset_s"] = src.time_offset_s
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
        "limits": config.limits.to_mapping(),
    })
