"""Operations on paths inside one folder that never follow a symbolic link.

An output folder may hold anything anyone wrote, symbolic links planted in
place of a file or a folder included. Every path here is relative to a folder
opened once (a file descriptor), and each of its components is opened with
``O_NOFOLLOW``: a link where a folder should be makes the operation fail
(``ELOOP``) instead of leading it out of the folder. POSIX only.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import stat
from collections.abc import Iterator

#: Flags that open a folder, never through a symbolic link.
DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0)


def open_folder(path: str | os.PathLike) -> int:
    """A descriptor of the output folder itself (the folder the user named; a link to it is followed)."""
    return os.open(path, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))


def kind(dir_fd: int, name: str) -> str:
    """What ``name`` in the folder is, without following it: missing, file, dir, link or other."""
    try:
        mode = os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode
    except FileNotFoundError:
        return "missing"
    if stat.S_ISLNK(mode):
        return "link"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "dir"
    return "other"


KIND_TEXT = {"link": "is a symbolic link", "file": "is a file, not a folder", "dir": "is a folder",
             "other": "is not a regular file or folder", "missing": "does not exist",
             "under-link": "lies under a symbolic link", "under-other": "lies under something that is not a folder"}


def read_link(dir_fd: int, name: str) -> str | None:
    """The text of the link ``name``, or None when it is not a symbolic link."""
    if kind(dir_fd, name) != "link":
        return None
    return os.readlink(name, dir_fd=dir_fd)


def open_subfolder(dir_fd: int, name: str, create: bool = False) -> int:
    """A descriptor of the real folder ``name`` inside dir_fd (created when missing and ``create``).

    OSError ELOOP when it is a link, ENOTDIR when it is something else.
    """
    if create:
        with contextlib.suppress(FileExistsError):
            os.mkdir(name, dir_fd=dir_fd)
    return os.open(name, DIR_FLAGS, dir_fd=dir_fd)


@contextlib.contextmanager
def parent_of(root_fd: int, relpath: str, create: bool = False) -> Iterator[tuple[int, str]]:
    """(descriptor of the folder holding relpath's last part, that part), walking without following links.

    relpath is a plain relative path ("a/b/c.png"); its folders are created when ``create``.
    FileNotFoundError when a folder is missing, OSError ELOOP/ENOTDIR when one is not a real folder.
    """
    parts = relpath.split("/")
    opened: list[int] = []
    fd = root_fd
    try:
        for part in parts[:-1]:
            fd = open_subfolder(fd, part, create)
            opened.append(fd)
        yield fd, parts[-1]
    finally:
        for f in reversed(opened):
            os.close(f)


def path_kind(root_fd: int, relpath: str) -> str:
    """What relpath below the folder is, without following links: a ``kind`` of its last part, or
    "under-link" / "under-other" when one of its folders is a link or not a folder ("missing" when absent)."""
    parts = relpath.split("/")
    opened: list[int] = []
    fd = root_fd
    try:
        for part in parts[:-1]:
            what = kind(fd, part)
            if what == "missing":
                return "missing"
            if what != "dir":
                return "under-link" if what == "link" else "under-other"
            fd = open_subfolder(fd, part)
            opened.append(fd)
        return kind(fd, parts[-1])
    finally:
        for f in reversed(opened):
            os.close(f)


def not_a_real_path(exc: OSError) -> bool:
    """Whether an OSError says a path's folder is missing, a link or not a folder (the path is not ours)."""
    return isinstance(exc, FileNotFoundError) or exc.errno in (errno.ELOOP, errno.ENOTDIR)


def _open_regular(dir_fd: int, name: str) -> int | None:
    """A descriptor of the regular file ``name`` (not followed through a link); None when it is missing or not
    a regular file."""
    try:
        fd = os.open(name, FILE_FLAGS, dir_fd=dir_fd)
    except OSError as exc:
        if not_a_real_path(exc):
            return None
        raise
    try:
        regular = stat.S_ISREG(os.fstat(fd).st_mode)
    except BaseException:
        os.close(fd)
        raise
    if not regular:
        os.close(fd)
        return None
    return fd


def digest(dir_fd: int, name: str, sync: bool = False) -> tuple[str, int] | None:
    """(SHA-256 hex, size) of the regular file ``name``; None when it is missing or not a regular file.

    sync: also flush it to disk (``fsync``), for files about to be committed.
    """
    fd = _open_regular(dir_fd, name)
    if fd is None:
        return None
    try:
        h = hashlib.sha256()
        size = 0
        while chunk := os.read(fd, 1 << 20):
            h.update(chunk)
            size += len(chunk)
        if sync:
            os.fsync(fd)
        return h.hexdigest(), size
    finally:
        os.close(fd)


def read_regular(dir_fd: int, name: str, limit: int) -> bytes | None:
    """The bytes of the regular file ``name`` (at most limit + 1 of them); None when it is not one."""
    fd = _open_regular(dir_fd, name)
    if fd is None:
        return None
    try:
        chunks, size = [], 0
        while size <= limit and (chunk := os.read(fd, min(1 << 20, limit + 1 - size))):
            chunks.append(chunk)
            size += len(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def write_new(dir_fd: int, name: str, data: bytes, mode: int) -> None:
    """Create the file ``name`` (it must not exist) with data, flushed to disk."""
    fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), mode,
                 dir_fd=dir_fd)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_folder(fd: int) -> None:
    """Flush a folder's entries to disk (a rename or a new link survives a power loss once this returns)."""
    with contextlib.suppress(OSError):  # some file systems cannot fsync a folder; nothing more can be done there
        os.fsync(fd)


def sync_tree(dir_fd: int, name: str) -> None:
    """Flush the file ``name``, or the folder ``name`` and everything below it, to disk (links not followed)."""
    what = kind(dir_fd, name)
    if what not in ("file", "dir"):
        return
    fd = os.open(name, DIR_FLAGS if what == "dir" else FILE_FLAGS, dir_fd=dir_fd)
    try:
        if what == "dir":
            with os.scandir(fd) as it:
                entries = [e.name for e in it]
            for entry in entries:
                sync_tree(fd, entry)
            fsync_folder(fd)
        else:
            os.fsync(fd)
    finally:
        os.close(fd)


def tree(dir_fd: int, prefix: str = "") -> Iterator[tuple[str, str]]:
    """(relative path, kind) of every entry below the folder, folders before their contents; links not followed."""
    with os.scandir(dir_fd) as it:
        entries = sorted((e.name, e) for e in it)
    for name, entry in entries:
        rel = f"{prefix}{name}"
        if entry.is_symlink():
            yield rel, "link"
        elif entry.is_dir(follow_symlinks=False):
            yield rel, "dir"
            sub = open_subfolder(dir_fd, name)
            try:
                yield from tree(sub, rel + "/")
            finally:
                os.close(sub)
        elif entry.is_file(follow_symlinks=False):
            yield rel, "file"
        else:
            yield rel, "other"


def remove_empty_folders(dir_fd: int) -> bool:
    """Remove every empty folder below dir_fd (bottom up, links not followed); True when dir_fd is now empty."""
    empty = True
    with os.scandir(dir_fd) as it:
        entries = list(it)
    for entry in entries:
        if entry.is_dir(follow_symlinks=False):
            sub = open_subfolder(dir_fd, entry.name)
            try:
                sub_empty = remove_empty_folders(sub)
            finally:
                os.close(sub)
            if sub_empty:
                try:
                    os.rmdir(entry.name, dir_fd=dir_fd)
                    continue
                except OSError:
                    pass
        empty = False
    return empty
