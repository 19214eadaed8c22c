"""File access with errors that name the file (the package's own exceptions, never a bare OSError).

Outputs are written safely:

- ``write_text`` / ``write_bytes`` write one file atomically: the data goes to a
  temporary name in the same folder, is flushed to disk, and is renamed over
  the target (``os.replace``), so a reader sees the old file or the new one,
  never a file cut mid-line (a full disk or an interrupt leaves the old file).
- ``output_set(folder, name)`` writes the files of one run as a set, all or
  none. Everything is written into a staging folder inside ``folder``
  (``.locbench-staging-<name>-*``, the same file system, so renames are
  atomic); only when every file is complete are they renamed into place, with
  SIGINT/SIGTERM deferred for those few renames. A manifest
  (``.locbench-<name>.json``) lists the set's files: a rerun under the same
  name replaces the previous set as a whole (its files that the new run does
  not write are removed) and says so in a warning. Files of other sets and
  the user's own files in the folder are left alone.

Every file the harness reads or writes as text or JSON goes through here:
``read_text``, ``write_text``, ``make_dir``, ``write_json`` (the one JSON
writer: strict JSON) and ``read_json``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import LocbenchError, LogError

logger = logging.getLogger(__name__)

MANIFEST_PREFIX = ".locbench-"
STAGING_PREFIX = ".locbench-staging-"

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


# --------------------------------------------------------------------------- output sets


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back until the block ends, then deliver them, so a commit is not cut in two.

    The Python-level handlers are swapped for one that only records the signal (a thread mask
    would not do: a process-directed signal goes to any thread that does not block it, such as
    a BLAS worker); on exit the original handlers are restored and a recorded signal re-raised.
    """
    held = (signal.SIGINT, signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    original = {s: signal.getsignal(s) for s in held}
    for s in held:
        signal.signal(s, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, original[s])
        for signum in dict.fromkeys(received):
            handler = original[signal.Signals(signum)]
            if callable(handler):
                handler(signum, None)  # e.g. signal.default_int_handler: KeyboardInterrupt
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def _check_name(name: str) -> str:
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"output set name must be a plain non-empty file name part, got {name!r}")
    return name


class OutputSet:
    """The files of one run, staged and then put in ``folder`` together (see the module docstring).

    Write into ``staging`` (or ``path(relpath)``); ``commit()`` moves every
    staged file to the same relative path under ``folder`` and returns the
    final paths; ``discard()`` drops them. Use through ``output_set``.
    """

    def __init__(self, folder: str | Path, name: str) -> None:
        self.folder = make_dir(folder)
        self.name = _check_name(name)
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{name}-", dir=self.folder))
        except OSError as exc:
            raise LogError(f"{self.folder}: cannot write outputs ({exc.strerror or exc})") from None
        self.replaced: list[str] = []
        self.removed: list[str] = []

    @property
    def manifest_path(self) -> Path:
        return self.folder / f"{MANIFEST_PREFIX}{self.name}.json"

    def path(self, relpath: str | Path) -> Path:
        """Where to write the file that will be ``folder / relpath`` (its staging folder is created)."""
        staged = self.staging / relpath
        staged.parent.mkdir(parents=True, exist_ok=True)
        return staged

    def final(self, staged: str | Path) -> Path:
        """The final path of a staged path (a path outside the staging folder is returned as is)."""
        staged = Path(staged)
        try:
            return self.folder / staged.relative_to(self.staging)
        except ValueError:
            return staged

    def _previous(self) -> list[str]:
        try:
            doc = json.loads(self.manifest_path.read_text())
            files = doc.get("files", []) if isinstance(doc, dict) else []
            return [f for f in files if isinstance(f, str) and ".." not in Path(f).parts]
        except (OSError, ValueError):
            return []

    def commit(self) -> list[Path]:
        """Move every staged file into place as one set; returns the final paths (sorted)."""
        staged = sorted(p for p in self.staging.rglob("*") if p.is_file())
        rel = [p.relative_to(self.staging).as_posix() for p in staged]
        previous = self._previous()
        manifest = json.dumps({"name": self.name, "files": rel,
                               "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=1).encode()
        try:
            for src, r in zip(staged, rel):  # on disk, and their folders made, before anything is replaced
                with open(src, "rb") as f:
                    os.fsync(f.fileno())
                (self.folder / r).parent.mkdir(parents=True, exist_ok=True)
            manifest_tmp = _write_temp(self.manifest_path, manifest)
            existing = {r for r in rel if (self.folder / r).exists()}
            with _signals_held():
                for src, r in zip(staged, rel):
                    os.replace(src, self.folder / r)
                os.replace(manifest_tmp, self.manifest_path)
                stale = [r for r in previous if r not in set(rel)]
                for r in stale:
                    with contextlib.suppress(FileNotFoundError):
                        (self.folder / r).unlink()
        except OSError as exc:
            raise LogError(f"{self.folder}: cannot put the outputs of {self.name} in place "
                           f"({exc.strerror or exc})") from None
        finally:
            shutil.rmtree(self.staging, ignore_errors=True)
        self.replaced, self.removed = sorted(existing), stale
        if previous or existing:
            what = f"replaced the files of an earlier {self.name} run ({', '.join(sorted(existing)) or 'none'})"
            if stale:
                what += f" and removed its files this run does not write ({', '.join(stale)})"
            logger.warning("%s: %s", self.folder, what)
        return [self.folder / r for r in rel]

    def discard(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


@contextlib.contextmanager
def output_set(folder: str | Path, name: str) -> Iterator[OutputSet]:
    """Stage the files of one run and put them in ``folder`` together when the block ends without error.

    An exception or an interrupt inside the block (a full disk, Ctrl-C, a
    failed run) discards the staged files and leaves the folder as it was.
    """
    out = OutputSet(folder, name)
    try:
        yield out
    except BaseException:
        out.discard()
        raise
    out.commit()
