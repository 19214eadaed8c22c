"""Outputs named one by one: a file (or a bag folder) the user names with ``-o``, and a folder of files
written one at a time (a sweep's ``cells/``).

A named output is staged like an output set (``compare.io.output_sets``: a
locked, marked ``.locbench-staging-NAME.*`` folder beside it, removed by the
next run of that name if this one dies) and put in place by one ``rename``
under the folder's lock, so a kill at any instant leaves the old file or the
new one. The user named the file, so a regular file there is replaced (or,
with ``replace=False``, is an error); a link, a folder where a file goes or
anything else is an error naming it, never written through.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

from compare.io import nofollow
from compare.io.files import make_dir
from compare.io.output_sets import OutputSet, locked_folder, signals_held
from fusion.errors import LogError


def file_set_name(filename: str) -> str:
    """The output-set name of a file named on its own: readable, and distinct for distinct names."""
    readable = re.sub(r"[^A-Za-z0-9_-]", "_", filename)[:40]
    return f"file-{readable}-{hashlib.sha256(filename.encode()).hexdigest()[:8]}"


def _check_target(folder: Path, root: int, filename: str, replace: bool) -> None:
    """LogError when ``folder/filename`` is not a place a named output may go."""
    what = nofollow.kind(root, filename)
    if what == "missing" or (what == "file" and replace):
        return
    target = folder / filename
    if what == "file":
        raise LogError(f"{target}: exists already, not overwriting")
    raise LogError(f"{target}: {nofollow.KIND_TEXT[what]}; locbench writes it only where nothing is or as a "
                   f"regular file it replaces (remove it or choose another name)")


def check_output_file(path: str | Path, *, replace: bool = True) -> None:
    """Before any work: LogError when ``path`` may not be written (see ``output_file``)."""
    path = Path(path)
    if not path.parent.is_dir():
        return
    root = nofollow.open_folder(path.parent)
    try:
        _check_target(path.parent, root, path.name, replace)
    finally:
        os.close(root)


@contextlib.contextmanager
def output_file(path: str | Path, *, replace: bool = True) -> Iterator[Path]:
    """Yield where to write ``path`` (a file or a bag folder); put it in place when the block ends without error.

    An exception or an interrupt in the block leaves ``path`` as it was. replace: a regular file at
    ``path`` is replaced (otherwise it is an error, as is anything but a regular file, even so).
    """
    path = Path(path)
    out = OutputSet(path.parent, file_set_name(path.name))
    try:
        staged = out.path(path.name)
        yield staged
        with locked_folder(out.folder) as root, signals_held():
            _check_target(out.folder, root, path.name, replace)
            nofollow.sync_tree(out.staging_fd, path.name)
            os.rename(path.name, path.name, src_dir_fd=out.staging_fd, dst_dir_fd=root)
            nofollow.fsync_folder(root)
    except OSError as exc:
        raise LogError(f"{path}: cannot write ({exc.strerror or exc}); any previous file is unchanged") from None
    finally:
        out.discard()


def real_folder(folder: str | Path, name: str) -> Path:
    """``folder/name``, a real folder (created when missing) for files written one by one; LogError when it is a
    symbolic link or not a folder (files written there would land elsewhere)."""
    folder = make_dir(folder)
    root = nofollow.open_folder(folder)
    try:
        what = nofollow.kind(root, name)
        if what not in ("missing", "dir"):
            raise LogError(f"{folder / name}: {nofollow.KIND_TEXT[what]}; locbench writes its files only into a "
                           f"real folder inside {folder} (remove it or choose another output folder)")
        os.close(nofollow.open_subfolder(root, name, create=True))
    finally:
        os.close(root)
    return folder / name
