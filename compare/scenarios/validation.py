"""Strict checks of scenario YAML values; errors name the file and the dotted key."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from fusion.errors import ConfigError


def expect_mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {type(value).__name__}")
    return value


def expect_keys(data: Mapping[str, Any], allowed: set[str], required: set[str], where: str) -> None:
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(data))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")


def expect_number(value: Any, where: str, *, minimum: float | None = None, strict: bool = False,
            maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    value = float(value)
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ConfigError(f"{where} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where} must be <= {maximum:g}, got {value!r}")
    return value


def expect_numbers(value: Any, where: str, *, minimum: float | None = None, length: int | None = None) -> tuple[float, ...]:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(f"{where} must not be empty")
    if length is not None and len(items) != length:
        raise ConfigError(f"{where} must hold {length} numbers, got {len(items)}")
    return tuple(expect_number(v, f"{where}[{i}]" if isinstance(value, list) else where, minimum=minimum)
                 for i, v in enumerate(items))


def expect_names(value: Any, where: str, allow_empty: bool = False) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(v, str) and v for v in items):
        raise ConfigError(f"{where} must be a source name or a list of source names, got {value!r}")
    if not items and not allow_empty:
        raise ConfigError(f"{where} must name at least one source")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} names a source twice: {items!r}")
    return tuple(items)
