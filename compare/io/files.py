"""File access with errors that name the file (the package's own exceptions, never a bare OSError).

Every file the harness reads or writes as text or JSON goes through here:
``read_text``, ``write_text``, ``make_dir``, ``write_json`` (the one JSON
writer: strict JSON, optionally atomic) and ``read_json``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import LocbenchError, LogError


def read_text(path: str | Path, error: type[LocbenchError] = LogError) -> str:
    """The file's text; ``error`` (LogError by default, ConfigError for configs) when it cannot be read."""
    path = Path(path)
    try:
        return path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file") from None


def write_text(path: str | Path, text: str, error: type[LocbenchError] = LogError) -> Path:
    """Write text (creating the parent folder); returns the path."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as exc:
        raise error(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def make_dir(path: str | Path) -> Path:
    """Create an output folder (and its parents); returns it."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{path}: cannot create output folder ({exc.strerror or exc})") from None
    return path


def _plain_json(value: Any) -> Any:
    """Numpy numbers and arrays to Python ones, tuples to lists, non-finite floats to None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain_json(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | Path, document: Any, *, atomic: bool = False, error: type[LocbenchError] = LogError) -> Path:
    """Write a document as strict JSON (indent 1; NaN and infinities as null; numpy values as plain ones).

    The one JSON writer of the harness. atomic: write a temporary file in the
    same folder, then rename it over ``path`` (a reader never sees half a file).
    """
    path = Path(path)
    try:
        text = json.dumps(_plain_json(document), indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise error(f"{path}: not JSON-serialisable ({exc})") from None
    if not atomic:
        return write_text(path, text + "\n", error)
    tmp = write_text(path.with_name(f".{path.name}.{os.getpid()}.tmp"), text + "\n", error)
    try:
        os.replace(tmp, path)
    except OSError as exc:
        raise error(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def read_json(path: str | Path, error: type[LocbenchError] = LogError) -> Any:
    """The parsed JSON of a file; ``error`` naming the file when it cannot be read or parsed."""
    text = read_text(path, error)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None
