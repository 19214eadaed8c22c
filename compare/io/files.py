"""File access with errors that name the file (the package's own exceptions, never a bare OSError).

Every file the harness reads or writes as text or JSON goes through here:
``read_text``, ``write_text``, ``make_dir``, ``write_json`` (the one JSON
writer: strict JSON) and ``read_json``. ``write_text`` / ``write_bytes``
write one file atomically: the data goes to a temporary name in the same
folder, is flushed to disk and renamed over the target, so a reader sees the
old file or the new one, never a file cut mid-line.

Files that belong together (the outputs of one run) are written as an output
set (``compare.io.output_sets``), a file the user names on its own through
``compare.io.output_files``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import LocbenchError, LogError

logger = logging.getLogger(__name__)

# mkstemp makes files readable by the owner only; outputs get the usual umask-based mode
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def read_text(path: str | Path, error: type[LocbenchError] = LogError) -> str:
    """The file's text; ``error`` (LogError by default, ConfigError for configs) when it cannot be read."""
    path = Path(path)
    try:
        return path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file") from None


def _write_temp(path: Path, data: bytes) -> Path:
    """Write data to a new temporary file beside path, flushed to disk; returns the temporary path."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return Path(tmp)


def write_bytes(path: str | Path, data: bytes, error: type[LocbenchError] = LogError) -> Path:
    """Write bytes atomically (temporary name in the same folder, then rename); creates the folder."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = _write_temp(path, data)
        try:
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as exc:
        raise error(f"{path}: cannot write ({exc.strerror or exc}); any previous file is unchanged") from None
    return path


def write_text(path: str | Path, text: str, error: type[LocbenchError] = LogError) -> Path:
    """Write text atomically (see ``write_bytes``); returns the path."""
    return write_bytes(path, text.encode(), error)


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


def write_json(path: str | Path, document: Any, *, atomic: bool = True, error: type[LocbenchError] = LogError) -> Path:
    """Write a document as strict JSON (indent 1; NaN and infinities as null; numpy values as plain ones).

    The one JSON writer of the harness. Always atomic (``write_text``); ``atomic`` is kept for callers
    that asked for it explicitly.
    """
    path = Path(path)
    try:
        text = json.dumps(_plain_json(document), indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise error(f"{path}: not JSON-serialisable ({exc})") from None
    return write_text(path, text + "\n", error)


def read_json(path: str | Path, error: type[LocbenchError] = LogError) -> Any:
    """The parsed JSON of a file; ``error`` naming the file when it cannot be read or parsed."""
    text = read_text(path, error)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None
