"""A real process SIGKILLed by strace at the N-th call of each renaming, linking or unlinking system call while it
writes an output set (``strace -f -e inject=SYSCALL:signal=KILL:when=N``, for every N until the process gets
through): the folder shows exactly the old set or exactly the new one, and the next run recovers the new one.

strace counts each system call on its own, so each is swept separately (Python renames with ``rename`` and,
relative to a folder descriptor, ``renameat``). Skipped without strace or where ptrace is not allowed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from compare.io.files import write_bytes
from compare.io.output_sets import output_set
from tests.data_paths import REPO
from tests.output_folders import bookkeeping, dangling_links, visible_files

USER = {"notes.txt": b"the user's own notes"}
OLD = {"ekf.csv": b"old csv", "ekf.tum": b"old tum", "figures/a.png": b"old a", "figures/old.png": b"old only"}
NEW = {"ekf.csv": b"new csv", "ekf.tum": b"new tum", "figures/a.png": b"new a", "figures/new/b.png": b"new only"}
#: the calls that change the folder, as Python makes them on Linux (rmdir and unlink relative to a descriptor
#: are unlinkat); the writer makes every one of them at least once
SYSCALLS = ("rename", "renameat", "symlinkat", "unlinkat", "mkdir", "mkdirat")

WRITER = """
import json, sys
from compare.io.files import write_bytes
from compare.io.output_sets import output_set
folder, files = sys.argv[1], json.loads(sys.argv[2])
with output_set(folder, "ekf") as out:
    for rel, text in files.items():
        write_bytes(out.path(rel), text.encode())
"""


def write_set(folder, files):
    with output_set(folder, "ekf") as out:
        for rel, data in files.items():
            write_bytes(out.path(rel), data)


def strace_works() -> bool:
    if shutil.which("strace") is None:
        return False
    try:
        return subprocess.run(["strace", "-f", "-o", os.devnull, "true"], capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def killed_by_strace(syscall: str, n: int, folder) -> bool:
    """Write NEW into folder in a python run under strace, SIGKILLed at the n-th ``syscall``; True when killed.

    No bytecode is written, so the interpreter's own mkdir calls for ``__pycache__`` do not count.
    """
    files = json.dumps({k: v.decode() for k, v in NEW.items()})
    proc = subprocess.run(["strace", "-f", "-o", os.devnull, "-e", f"trace={syscall}", "-e",
                           f"inject={syscall}:signal=KILL:when={n}", sys.executable, "-c", WRITER, str(folder), files],
                          cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONDONTWRITEBYTECODE": "1"},
                          capture_output=True, text=True, timeout=300)
    if proc.returncode == 0:
        return False
    assert proc.returncode in (137, -9), proc.stderr  # strace passes the tracee's SIGKILL on
    return True


@pytest.mark.slow
@pytest.mark.parametrize("syscall", SYSCALLS)
def test_a_kill_at_every_call_leaves_the_old_set_or_the_new_one(tmp_path, syscall):
    if not strace_works():
        pytest.skip("needs strace and ptrace")
    for n in range(1, 60):
        folder = tmp_path / f"{syscall}{n}"
        folder.mkdir()
        (folder / "notes.txt").write_bytes(USER["notes.txt"])
        write_set(folder, OLD)
        killed = killed_by_strace(syscall, n, folder)
        view = visible_files(folder)
        assert view in ({**USER, **OLD}, {**USER, **NEW}), f"{syscall} #{n} left a mixed folder: {sorted(view)}"
        write_set(folder, NEW)  # the next run
        assert visible_files(folder) == {**USER, **NEW} and not dangling_links(folder)
        assert len(bookkeeping(folder)) == 2
        if not killed:
            break
    else:
        pytest.fail(f"the writer never got through {syscall}")
    assert n > 1, f"the writer made no {syscall} call: nothing was tested"
