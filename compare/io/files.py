"""File access with errors that name the file (the package's own exceptions, never a bare OSError)."""

from __future__ import annotations

from pathlib import Path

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
