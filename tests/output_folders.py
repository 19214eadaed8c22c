"""What a user sees in an output folder, and locbench's bookkeeping in it, for the output-set tests.

``visible_files`` reads every file a user would open (links followed, a link to nothing is absent),
leaving out locbench's own ``.locbench-*`` entries; ``bookkeeping`` lists those entries.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

RESERVED = ".locbench-"


def visible_files(folder: str | Path) -> dict[str, bytes]:
    """{relative path: content} of every file a user sees in folder (links followed; dangling ones absent)."""
    folder = Path(folder)
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = [d for d in dirnames if not d.startswith(RESERVED) and not os.path.islink(Path(dirpath, d))]
        for name in filenames:
            path = Path(dirpath, name)
            if name.startswith(RESERVED) or not path.is_file():
                continue
            out[path.relative_to(folder).as_posix()] = path.read_bytes()
    return out


def bookkeeping(folder: str | Path) -> list[str]:
    """Every ``.locbench-*`` entry anywhere below folder (relative paths, sorted; not inside one)."""
    folder = Path(folder)
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in [*dirnames, *filenames]:
            if name.startswith(RESERVED):
                out.append(Path(dirpath, name).relative_to(folder).as_posix())
        dirnames[:] = [d for d in dirnames if not d.startswith(RESERVED)]
    return sorted(out)


def dangling_links(folder: str | Path) -> list[str]:
    """Links below folder (outside locbench's own entries) that point at nothing."""
    folder = Path(folder)
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = [d for d in dirnames if not d.startswith(RESERVED)]
        for name in [*dirnames, *filenames]:
            path = Path(dirpath, name)
            if path.is_symlink() and not path.exists():
                out.append(path.relative_to(folder).as_posix())
    return sorted(out)


def tree_digest(folder: str | Path) -> dict[str, str]:
    """{relative path: sha256 or 'link -> text' or 'dir'} of everything below folder, links not followed."""
    folder = Path(folder)
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in [*dirnames, *filenames]:
            path = Path(dirpath, name)
            rel = path.relative_to(folder).as_posix()
            if path.is_symlink():
                out[rel] = f"link -> {os.readlink(path)}"
            elif path.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out
