"""The manifest of an output set: the files one set wrote, each with its SHA-256 and size.

A manifest is read back from a folder anyone may write into, so it is
validated like a config: a document that is not a manifest of this set
(garbage JSON, wrong types, another set's name) is treated as absent, and an
entry that is not a plain relative path (absolute, ``..``, empty parts,
locbench's own bookkeeping names, the manifest itself) or lacks a proper
hash and size is ignored; each with a warning naming the manifest and entry.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass
from typing import Any

logger = logging.getLogger(__name__)

MANIFEST_FORMAT = "locbench-output-set"
MANIFEST_VERSION = 1
#: Names starting with this are locbench's bookkeeping (current link, generations, staging), never a set's file.
RESERVED_PREFIX = ".locbench-"
#: A manifest larger than this is not one of ours.
MAX_MANIFEST_BYTES = 16 << 20

_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class FileRecord:
    """One file of a set: its path relative to the output folder, SHA-256 (hex) and size [bytes]."""

    path: str
    sha256: str
    size: int


@dataclass(frozen=True)
class Manifest:
    """The files of one output set named ``name``."""

    name: str
    files: tuple[FileRecord, ...]

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(f.path for f in self.files)

    def to_json(self, written: str) -> bytes:
        doc = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "name": self.name, "written": written,
               "files": [{"path": f.path, "sha256": f.sha256, "size": f.size} for f in self.files]}
        return (json.dumps(doc, indent=1) + "\n").encode()


def relpath_problem(path: Any) -> str | None:
    """Why ``path`` is not a plain relative path of a set's file (None when it is one)."""
    if not isinstance(path, str):
        return f"is a {type(path).__name__}, not a path"
    if not path:
        return "is empty"
    if "\x00" in path:
        return "holds a NUL character"
    if path.startswith("/"):
        return "is an absolute path"
    parts = path.split("/")
    if any(p == ".." for p in parts):
        return "leaves the folder (..)"
    if any(p in ("", ".") for p in parts):
        return "is not a normalized relative path (empty or '.' parts)"
    if any(p.startswith(RESERVED_PREFIX) for p in parts):
        return f"names locbench's own bookkeeping ({RESERVED_PREFIX}...), not a file of the set"
    return None


def _record(entry: Any) -> FileRecord | str:
    """A FileRecord from a manifest entry, or why the entry is not one."""
    if not isinstance(entry, dict) or set(entry) != {"path", "sha256", "size"}:
        return "is not a mapping of exactly path, sha256 and size"
    problem = relpath_problem(entry["path"])
    if problem:
        return f"{entry['path']!r} {problem}"
    sha, size = entry["sha256"], entry["size"]
    if not isinstance(sha, str) or not _SHA256.fullmatch(sha):
        return f"{entry['path']!r}: sha256 is not 64 lowercase hex digits"
    if isinstance(size, bool) or not isinstance(size, int) or size < 0:
        return f"{entry['path']!r}: size is not a non-negative integer"
    return FileRecord(entry["path"], sha, size)


def parse_manifest(data: bytes, where: str, name: str) -> Manifest | None:
    """The manifest of set ``name`` in data, or None (with a warning naming ``where``) when it is not one.

    Entries that are not proper file records are left out, each with a warning.
    """
    if len(data) > MAX_MANIFEST_BYTES:
        logger.warning("%s: larger than any manifest (%d bytes); treating it as absent", where, len(data))
        return None
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        logger.warning("%s: not valid JSON; treating the manifest as absent", where)
        return None
    if not isinstance(doc, dict):
        logger.warning("%s: not a manifest (a JSON object expected, got %s); treating it as absent",
                       where, type(doc).__name__)
        return None
    if doc.get("format") != MANIFEST_FORMAT or doc.get("version") != MANIFEST_VERSION:
        logger.warning("%s: not a %s manifest of version %d; treating it as absent", where, MANIFEST_FORMAT,
                       MANIFEST_VERSION)
        return None
    if doc.get("name") != name:
        logger.warning("%s: the manifest of set %r, not of %r; treating it as absent", where, doc.get("name"), name)
        return None
    entries = doc.get("files")
    if not isinstance(entries, list):
        logger.warning("%s: files is not a list; treating the manifest as absent", where)
        return None
    records: list[FileRecord] = []
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        record = _record(entry)
        if isinstance(record, str):
            logger.warning("%s: files[%d] %s; ignoring that entry", where, i, record)
        elif record.path in seen:
            logger.warning("%s: files[%d] lists %r twice; ignoring the repeat", where, i, record.path)
        else:
            seen.add(record.path)
            records.append(record)
    return Manifest(name, tuple(records))
