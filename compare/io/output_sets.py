"""Output sets: the files of one run, put into an output folder all together or not at all.

The files of one run (``locbench run``'s .tum/.csv, the results of ``compare``,
``paper``, ``bench`` and a sweep, ``simulate``'s bag and truth) are an
*output set*, ``output_set(folder, name)``. An output folder is shared and
untrusted, so a set is put in place by this protocol:

1. stage: every file is written into ``DIR/.locbench-staging-NAME.XXXXXXXX/``
   (ours: created with mode 0700, marked with an empty manifest, locked with
   ``flock`` while the run lives);
2. seal: each staged file is flushed to disk and hashed; the manifest
   ``.locbench-NAME.json`` (path, SHA-256 and size per file) replaces the
   marker; the folders are flushed;
3. rename the staging folder to a generation ``DIR/.locbench-NAME.gXXXXXXXX/``;
4. link: for each file, ``DIR/<path>`` becomes the fixed relative link
   ``.locbench-NAME/<path>`` (new links are created; our own links are kept;
   a file no set of this name wrote is an error naming it unless ``force``);
5. swap, the commit point: a link ``.locbench-NAME.swap -> <generation>`` is
   renamed over ``DIR/.locbench-NAME``, in one ``rename``;
6. clean: the previous generation's links to files the new set lacks are
   removed, then each of its files whose content still matches its manifest,
   then its manifest and folders.

Users open ``DIR/ekf.csv`` as before: it is a link through ``.locbench-NAME``,
so what every path shows switches from the old set to the new one at step 5
and at no other instant. A kill (or a power loss: every step is flushed
before the next) leaves: in 1-3, the old set, and a staging folder or an
unused generation that the next run of that name removes; in 4, the old set
(a new name's link points at nothing, so it reads as absent; with ``force``, a
replaced file of the user's is gone from here on); after 5, the
new set, with leftovers of the old generation (its links point at nothing)
that the next run removes. Every run first finishes that clean-up, under a
lock on the folder. Nothing is replaced or removed unless checked to be ours
(a link whose text is ours, a real folder, a file matching its hash), every
path is walked without following links (``compare.io.nofollow``), and a
manifest is validated like a config (``compare.io.manifest``); anything else
is left with a warning.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import re
import secrets
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.io import nofollow
from compare.io.files import make_dir
from compare.io.manifest import MAX_MANIFEST_BYTES, RESERVED_PREFIX, FileRecord, Manifest, parse_manifest, relpath_problem
from fusion.errors import LocbenchError, LogError

logger = logging.getLogger(__name__)

STAGING_PREFIX = f"{RESERVED_PREFIX}staging-"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
_TOKEN = "[a-z0-9_]{8}"

# mkdtemp makes folders readable by the owner only; a committed set gets the usual umask-based mode
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def check_name(name: str) -> str:
    """A set name: letters, digits, '_' and '-', not starting with '-', '_' or 'staging-' (ValueError otherwise)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name.startswith("staging-"):
        raise ValueError(f"output set name must be letters, digits, '_' and '-' (not starting with 'staging-'), "
                         f"got {name!r}")
    return name


@dataclass(frozen=True)
class SetNames:
    """The bookkeeping names of set ``name`` in its output folder."""

    name: str

    @property
    def current(self) -> str:
        """The link to the current generation: ``.locbench-NAME``."""
        return f"{RESERVED_PREFIX}{self.name}"

    @property
    def manifest(self) -> str:
        """The manifest inside a generation (and the marker inside a staging folder)."""
        return f"{RESERVED_PREFIX}{self.name}.json"

    @property
    def swap(self) -> str:
        """The new current link before it is renamed over the old one."""
        return f"{RESERVED_PREFIX}{self.name}.swap"

    @property
    def link_temp(self) -> str:
        """A replacement link before it is renamed over a file (``force``), in the file's folder."""
        return f"{RESERVED_PREFIX}{self.name}.link"

    def new_generation(self) -> str:
        return f"{RESERVED_PREFIX}{self.name}.g{secrets.token_hex(4)}"

    def is_generation(self, entry: str) -> bool:
        return re.fullmatch(re.escape(f"{RESERVED_PREFIX}{self.name}.g") + _TOKEN, entry) is not None

    def is_staging(self, entry: str) -> bool:
        return re.fullmatch(re.escape(f"{STAGING_PREFIX}{self.name}.") + _TOKEN, entry) is not None

    def link_text(self, relpath: str) -> str:
        """What the link at ``DIR/relpath`` says: through the current link, relative to the link's folder."""
        return "../" * relpath.count("/") + f"{self.current}/{relpath}"


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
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
    original: dict[int, Any] = {s: signal.getsignal(s) for s in held}
    for s in held:
        signal.signal(s, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, original[s])
        for signum in dict.fromkeys(received):
            handler = original[signum]
            if callable(handler):
                handler(signum, None)  # e.g. signal.default_int_handler: KeyboardInterrupt
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


@contextlib.contextmanager
def locked_folder(folder: Path) -> Iterator[int]:
    """The output folder's descriptor, holding its lock (one commit or clean-up at a time in a folder)."""
    fd = nofollow.open_folder(folder)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield fd
    finally:
        os.close(fd)  # releases the lock


@dataclass(frozen=True)
class _Link:
    """One file of the new set in the output folder: its path and what the commit does there."""

    path: str
    action: str  # "new": no entry yet; "keep": already our link; "replace": a file not ours, replaced (force)


class _Folder:
    """The output folder of set ``name`` (an open descriptor ``root``) and the operations of the protocol."""

    def __init__(self, folder: Path, root: int, names: SetNames) -> None:
        self.folder, self.root, self.names = folder, root, names

    # ------------------------------------------------------------------ reading what is there

    def current(self, strict: bool = False) -> str | None:
        """The current generation's folder name, or None (a link that is not ours is ignored with a warning).

        strict: a ``.locbench-NAME`` that is not a link at all is a LogError (the commit would replace it).
        """
        link = self.names.current
        what = nofollow.kind(self.root, link)
        if what == "missing":
            return None
        if what != "link":
            if strict:
                raise LogError(f"{self.folder / link}: {nofollow.KIND_TEXT[what]}, not locbench's link to the "
                               f"current {self.names.name} outputs; remove it or choose another output folder")
            return None
        target = os.readlink(link, dir_fd=self.root)
        if self.names.is_generation(target) and nofollow.kind(self.root, target) == "dir":
            return target
        logger.warning("%s: not a link to a folder of %s outputs (it points to %r); ignoring it",
                       self.folder / link, self.names.name, target)
        return None

    def holds_file(self, generation: str | None, relpath: str) -> bool:
        """Whether the generation folder holds a regular file at relpath (walked without following links)."""
        if generation is None:
            return False
        try:
            gen = nofollow.open_subfolder(self.root, generation)
        except OSError:
            return False
        try:
            return nofollow.path_kind(gen, relpath) == "file"
        finally:
            os.close(gen)

    def manifest_of(self, generation: str) -> tuple[Manifest, list[FileRecord]] | None:
        """(manifest, its entries that are regular files of the generation) or None, with warnings."""
        where = self.folder / generation / self.names.manifest
        gen = nofollow.open_subfolder(self.root, generation)
        try:
            data = nofollow.read_regular(gen, self.names.manifest, MAX_MANIFEST_BYTES)
            if data is None:
                logger.warning("%s: missing or not a regular file; treating the manifest as absent", where)
                return None
            manifest = parse_manifest(data, str(where), self.names.name)
            if manifest is None:
                return None
            files = []
            for record in manifest.files:
                what = nofollow.path_kind(gen, record.path)
                if what == "file":
                    files.append(record)
                elif what != "missing":  # missing: removed already by an interrupted clean-up
                    logger.warning("%s: lists %r, which %s in the set; ignoring that entry", where, record.path,
                                   nofollow.KIND_TEXT[what])
            return manifest, files
        finally:
            os.close(gen)

    # ------------------------------------------------------------------ checking where the new set goes

    def plan(self, relpaths: Iterable[str], force: bool) -> list[_Link]:
        """What the commit does at each file's place; a LogError naming the first place it must not write."""
        out = []
        for rel in relpaths:
            parts = rel.split("/")
            fd, opened, missing = self.root, [], False
            try:
                for i, part in enumerate(parts[:-1]):
                    what = nofollow.kind(fd, part)
                    if what == "missing":
                        missing = True
                        break
                    if what != "dir":
                        raise LogError(f"{self.folder.joinpath(*parts[:i + 1])}: {nofollow.KIND_TEXT[what]}; "
                                       f"locbench writes {rel} only into a real folder inside {self.folder} (remove "
                                       f"it or choose another output folder)")
                    fd = nofollow.open_subfolder(fd, part)
                    opened.append(fd)
                if missing:
                    out.append(_Link(rel, "new"))
                    continue
                leaf = parts[-1]
                what = nofollow.kind(fd, leaf)
                if what == "missing":
                    out.append(_Link(rel, "new"))
                elif what == "link" and os.readlink(leaf, dir_fd=fd) == self.names.link_text(rel):
                    out.append(_Link(rel, "keep"))
                elif what == "dir":
                    raise LogError(f"{self.folder / rel}: is a folder where the {self.names.name} outputs write a "
                                   f"file; remove or rename it, or choose another output folder")
                elif force:
                    out.append(_Link(rel, "replace"))
                else:
                    raise LogError(f"{self.folder / rel}: exists and was not written by locbench's "
                                   f"{self.names.name} outputs; use --force to replace it, or choose another "
                                   f"output folder")
            finally:
                for f in reversed(opened):
                    os.close(f)
        return out

    # ------------------------------------------------------------------ changing the folder

    def put_link(self, link: _Link) -> None:
        """Make DIR/path our link (its folders created, never through a link); flushed to disk."""
        text = self.names.link_text(link.path)
        with nofollow.parent_of(self.root, link.path, create=True) as (fd, leaf):
            if link.action == "new":
                os.symlink(text, leaf, dir_fd=fd)
            elif link.action == "replace":
                with contextlib.suppress(FileNotFoundError):
                    if nofollow.kind(fd, self.names.link_temp) == "link":
                        os.unlink(self.names.link_temp, dir_fd=fd)
                os.symlink(text, self.names.link_temp, dir_fd=fd)
                os.replace(self.names.link_temp, leaf, src_dir_fd=fd, dst_dir_fd=fd)
                logger.warning("%s: replaced (it was not written by the %s outputs; force)", self.folder / link.path,
                               self.names.name)
            nofollow.fsync_folder(fd)

    def make_current(self, generation: str) -> None:
        """The commit point: one rename puts the current link to ``generation`` in place."""
        swap = self.names.swap
        if nofollow.kind(self.root, swap) == "link":  # left by a run killed just before its swap
            os.unlink(swap, dir_fd=self.root)
        os.symlink(generation, swap, dir_fd=self.root)
        os.replace(swap, self.names.current, src_dir_fd=self.root, dst_dir_fd=self.root)
        nofollow.fsync_folder(self.root)

    def remove_link(self, relpath: str) -> bool:
        """Remove DIR/relpath if it is our link (and folders it leaves empty); True when it was removed."""
        parts = relpath.split("/")
        removed = False
        try:
            with nofollow.parent_of(self.root, relpath) as (fd, leaf):
                if nofollow.read_link(fd, leaf) == self.names.link_text(relpath):
                    os.unlink(leaf, dir_fd=fd)
                    removed = True
                if nofollow.kind(fd, self.names.link_temp) == "link":  # a replacement cut short by a kill
                    os.unlink(self.names.link_temp, dir_fd=fd)
        except OSError as exc:
            if not nofollow.not_a_real_path(exc):
                raise
            return False
        for depth in range(len(parts) - 1, 0, -1):  # folders made for the set's files, now empty
            try:
                with nofollow.parent_of(self.root, "/".join(parts[:depth])) as (fd, leaf):
                    os.rmdir(leaf, dir_fd=fd)
            except OSError:
                break
        return removed

    def remove_generation(self, generation: str, current: str | None) -> list[str]:
        """Remove a generation that is not current: first the links of its files that the current set does not
        hold, then each of its files that still holds what the set wrote, then its manifest and folders.

        Whatever is not ours (a changed file, a file no manifest lists, a generation without a valid
        manifest) is left in place with a warning. Returns the links removed.
        """
        where = self.folder / generation
        what = nofollow.kind(self.root, generation)
        if what != "dir":
            logger.warning("%s: %s, not a folder of %s outputs; left alone", where, nofollow.KIND_TEXT[what],
                           self.names.name)
            return []
        if os.stat(generation, dir_fd=self.root, follow_symlinks=False).st_uid != os.getuid():
            logger.warning("%s: belongs to another user; left alone", where)
            return []
        gen = nofollow.open_subfolder(self.root, generation)
        try:
            emptied = nofollow.remove_empty_folders(gen)  # a clean-up cut short after its manifest went
        finally:
            os.close(gen)
        if emptied:
            os.rmdir(generation, dir_fd=self.root)
            return []
        read = self.manifest_of(generation)
        if read is None:
            logger.warning("%s: left in place (without a valid manifest its files cannot be checked)", where)
            return []
        manifest, files = read
        removed = [r for r in manifest.paths if not self.holds_file(current, r) and self.remove_link(r)]
        gen = nofollow.open_subfolder(self.root, generation)
        try:
            changed = []
            for record in files:
                with nofollow.parent_of(gen, record.path) as (fd, leaf):
                    if nofollow.digest(fd, leaf) == (record.sha256, record.size):
                        os.unlink(leaf, dir_fd=fd)
                    else:
                        changed.append(record.path)
            if changed:
                logger.warning("%s: left %s in place: changed since the set wrote them", where, ", ".join(changed))
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.names.manifest, dir_fd=gen)
            nofollow.remove_empty_folders(gen)
        finally:
            os.close(gen)
        try:
            os.rmdir(generation, dir_fd=self.root)
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            gen = nofollow.open_subfolder(self.root, generation)
            try:
                left = [rel for rel, kind in nofollow.tree(gen) if kind != "dir"]
            finally:
                os.close(gen)
            logger.warning("%s: left in place: it holds %s, which its set did not write (or changed)", where,
                           ", ".join(left[:5]) + (" ..." if len(left) > 5 else ""))
        return removed

    def remove_staging(self, entry: str) -> None:
        """Remove the staging folder of a dead run of this set: a real folder of ours, not locked by a live run,
        holding our marker and only regular files and folders. Anything else is left with a warning."""
        where = self.folder / entry
        what = nofollow.kind(self.root, entry)
        if what != "dir":
            logger.warning("%s: %s, not a staging folder of locbench; left alone", where, nofollow.KIND_TEXT[what])
            return
        fd = nofollow.open_subfolder(self.root, entry)
        try:
            if os.fstat(fd).st_uid != os.getuid():
                logger.warning("%s: belongs to another user; left alone", where)
                return
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return  # a live run is writing into it
            marker = nofollow.read_regular(fd, self.names.manifest, MAX_MANIFEST_BYTES)
            entries = list(nofollow.tree(fd))
            # a run killed while it made or removed its staging folder leaves nothing in it to lose
            empty = all(kind == "dir" or (rel == self.names.manifest and marker == b"") for rel, kind in entries)
            if not empty and (marker is None or
                              parse_manifest(marker, str(where / self.names.manifest), self.names.name) is None):
                logger.warning("%s: holds no staging marker of the %s outputs; left alone", where, self.names.name)
                return
            foreign = [rel for rel, kind in entries if kind not in ("file", "dir")]
            if foreign:
                logger.warning("%s: holds %s, which locbench does not write; left alone", where, ", ".join(foreign))
                return
            remove_staging_folder(self.root, entry, self.names.manifest)
            logger.info("%s: removed the staging folder of an interrupted %s run", where, self.names.name)
        finally:
            os.close(fd)

    def recover(self) -> None:
        """Finish what a killed run of this set left: dead generations and staging folders, a swap link."""
        current = self.current()
        with os.scandir(self.root) as it:
            entries = sorted(e.name for e in it)
        for entry in entries:
            if entry == current:
                continue
            if self.names.is_generation(entry):
                self.remove_generation(entry, current)
            elif self.names.is_staging(entry):
                self.remove_staging(entry)
            elif entry == self.names.swap and nofollow.kind(self.root, entry) == "link":
                os.unlink(entry, dir_fd=self.root)
        nofollow.fsync_folder(self.root)


def remove_staging_folder(root: int, entry: str, marker: str) -> None:
    """Remove the staging folder ``entry``: its contents, then its marker, then itself, so that a kill at any
    instant leaves a folder that still has its marker or holds nothing (the next run removes either)."""
    fd = nofollow.open_subfolder(root, entry)
    try:
        with os.scandir(fd) as it:
            names = sorted(e.name for e in it if e.name != marker)
        for name in names:
            if nofollow.kind(fd, name) == "dir":
                shutil.rmtree(name, dir_fd=fd)  # fd-based: never follows a link out
            else:
                os.unlink(name, dir_fd=fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(marker, dir_fd=fd)
    finally:
        os.close(fd)
    os.rmdir(entry, dir_fd=root)


def _staging_marker(name: str) -> bytes:
    return Manifest(name, ()).to_json(time.strftime("%Y-%m-%dT%H:%M:%S%z"))


def check_output_set(folder: str | Path, name: str, relpaths: Sequence[str], force: bool = False) -> None:
    """Check, before any work, that set ``name`` may put these files into folder (LogError naming the first
    place it must not: a file not ours without ``force``, a folder, a symbolic link where a folder is)."""
    folder = Path(folder)
    names = SetNames(check_name(name))
    if not folder.exists():
        return
    for rel in relpaths:
        if relpath_problem(rel):
            raise ValueError(f"{rel!r}: not a plain relative path ({relpath_problem(rel)})")
    try:
        root = nofollow.open_folder(folder)
    except OSError as exc:
        raise LogError(f"{folder}: cannot write outputs ({exc.strerror or exc})") from None
    try:
        place = _Folder(folder, root, names)
        place.current(strict=True)
        place.plan(relpaths, force)
    finally:
        os.close(root)


class OutputSet:
    """The files of one run, staged and then put in ``folder`` together (see the module docstring).

    Write into ``staging`` (or ``path(relpath)``); ``commit()`` seals them and makes them the folder's
    current set of this name, returning the final paths; ``discard()`` drops them. ``force``: replace
    files in the folder that no set of this name wrote. Use through ``output_set``.
    """

    def __init__(self, folder: str | Path, name: str, *, force: bool = False) -> None:
        self.folder = make_dir(folder)
        self.name = check_name(name)
        self.names = SetNames(name)
        self.force = force
        self.replaced: list[str] = []
        self.removed: list[str] = []
        self._staging_fd: int | None = None
        try:
            with locked_folder(self.folder) as root:
                _Folder(self.folder, root, self.names).recover()
            self.staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{name}.", dir=self.folder))
            self._staging_fd = os.open(self.staging, nofollow.DIR_FLAGS)
            fcntl.flock(self._staging_fd, fcntl.LOCK_EX)  # a live run's: the next run's clean-up leaves it alone
            nofollow.write_new(self._staging_fd, self.names.manifest, _staging_marker(name), 0o600)
        except OSError as exc:
            self.discard()
            raise LogError(f"{self.folder}: cannot write outputs ({exc.strerror or exc})") from None

    @property
    def staging_fd(self) -> int:
        """The staging folder's descriptor (it holds the staging lock); RuntimeError once committed or discarded."""
        if self._staging_fd is None:
            raise RuntimeError("this output set was committed or discarded already")
        return self._staging_fd

    @property
    def manifest_path(self) -> Path:
        """Where the current set's manifest is read (through the current link)."""
        return self.folder / self.names.current / self.names.manifest

    def path(self, relpath: str | Path) -> Path:
        """Where to write the file that will be ``folder / relpath`` (its staging folder is created)."""
        rel = Path(relpath).as_posix()
        problem = relpath_problem(rel)
        if problem:
            raise ValueError(f"{rel!r}: not a plain relative path of an output ({problem})")
        staged = self.staging / rel
        staged.parent.mkdir(parents=True, exist_ok=True)
        return staged

    def final(self, staged: str | Path) -> Path:
        """The final path of a staged path (a path outside the staging folder is returned as is)."""
        staged = Path(staged)
        try:
            return self.folder / staged.relative_to(self.staging)
        except ValueError:
            return staged

    def _seal(self) -> tuple[list[str], Manifest]:
        """The staged files (relative paths, sorted), flushed to disk, and their manifest."""
        fd = self.staging_fd
        records = []
        for rel, kind in nofollow.tree(fd):
            if rel == self.names.manifest:
                continue
            if kind == "dir":  # our own folder (mode 0700): no one else could have put a link in its path
                sub = os.open(rel, nofollow.DIR_FLAGS, dir_fd=fd)
                try:
                    nofollow.fsync_folder(sub)
                finally:
                    os.close(sub)
                continue
            if kind != "file" or relpath_problem(rel):
                raise LogError(f"{self.staging / rel}: a staged output that is not a plain regular file")
            with nofollow.parent_of(fd, rel) as (parent, leaf):
                sealed = nofollow.digest(parent, leaf, sync=True)
            if sealed is None:
                raise LogError(f"{self.staging / rel}: a staged output went missing before the commit")
            records.append(FileRecord(rel, *sealed))
        return [r.path for r in records], Manifest(self.name, tuple(records))

    def commit(self) -> list[Path]:
        """Put every staged file in place as one set; returns the final paths (sorted)."""
        if self._staging_fd is None:
            raise RuntimeError("this output set was committed or discarded already")
        names = self.names
        try:
            rel, manifest = self._seal()
            with locked_folder(self.folder) as root, signals_held():
                place = _Folder(self.folder, root, names)
                place.recover()
                old = place.current(strict=True)
                links = place.plan(rel, self.force)
                # seal: the marker becomes the manifest, the folder readable like any output
                tmp = f"{names.manifest}.tmp"
                nofollow.write_new(self._staging_fd, tmp, manifest.to_json(time.strftime("%Y-%m-%dT%H:%M:%S%z")),
                                   0o666 & ~_UMASK)
                os.replace(tmp, names.manifest, src_dir_fd=self._staging_fd, dst_dir_fd=self._staging_fd)
                os.fchmod(self._staging_fd, 0o777 & ~_UMASK)
                nofollow.fsync_folder(self._staging_fd)
                generation = names.new_generation()
                os.rename(self.staging.name, generation, src_dir_fd=root, dst_dir_fd=root)
                nofollow.fsync_folder(root)
                self._close_staging()
                try:
                    for link in links:
                        place.put_link(link)
                    place.make_current(generation)
                except BaseException:
                    with contextlib.suppress(OSError):  # not current: its links and files go again
                        place.remove_generation(generation, old)
                    raise
                self.replaced = [link.path for link in links if link.action == "keep"]
                try:  # the new set is in place; what is left of the old one only costs space
                    self.removed = [] if old is None else place.remove_generation(old, generation)
                    nofollow.fsync_folder(root)
                except OSError as exc:
                    logger.warning("%s: the %s outputs are in place, but the previous ones could not all be "
                                   "removed (%s); the next run retries", self.folder, self.name, exc.strerror or exc)
        except OSError as exc:
            raise LogError(f"{self.folder}: cannot put the outputs of {self.name} in place "
                           f"({exc.strerror or exc}); the previous ones are unchanged") from None
        finally:
            self.discard()
        if old is not None:
            what = f"replaced the files of an earlier {self.name} run ({', '.join(self.replaced) or 'none'})"
            if self.removed:
                what += f" and removed its files this run does not write ({', '.join(self.removed)})"
            logger.warning("%s: %s", self.folder, what)
        return [self.folder / r for r in rel]

    def _close_staging(self) -> None:
        if self._staging_fd is not None:
            os.close(self._staging_fd)  # releases its lock
            self._staging_fd = None

    def discard(self) -> None:
        """Drop the staged files (nothing else in the folder changes); what cannot be removed is left, with a
        warning, for the next run of this set."""
        if self._staging_fd is None:
            return
        try:
            root = nofollow.open_folder(self.folder)
            try:
                remove_staging_folder(root, self.staging.name, self.names.manifest)
            finally:
                os.close(root)
        except OSError as exc:
            logger.warning("%s: could not remove the staged outputs (%s); the next %s run retries", self.staging,
                           exc.strerror or exc, self.name)
        finally:
            self._close_staging()  # the lock goes last: no other run removes the folder while this one does


@contextlib.contextmanager
def output_set(folder: str | Path, name: str, *, force: bool = False) -> Iterator[OutputSet]:
    """Stage the files of one run and put them in ``folder`` together when the block ends without error.

    An exception or an interrupt inside the block (a full disk, Ctrl-C, a failed run) discards the
    staged files and leaves the folder as it was. force: replace files no set of this name wrote.
    """
    out = OutputSet(folder, name, force=force)
    try:
        yield out
    except LocbenchError as exc:  # name the file the user will look for, not its staged copy
        out.discard()
        message = str(exc).replace(str(out.staging), str(out.folder))
        if message == str(exc):
            raise
        raise type(exc)(f"{message}; the previous outputs are unchanged") from None
    except BaseException:
        out.discard()
        raise
    out.commit()
