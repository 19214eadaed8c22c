"""A kill -9 between any two system calls of a run's writing leaves exactly the old set or exactly the new one.

The run writes its set in a forked child whose ``os.rename/replace/unlink/symlink/mkdir/rmdir``
count their calls; at the k-th one the child SIGKILLs itself (the call is not made). For every k
until the child gets through, the folder must show, by content, the old set or the new one (and
the user's own file); the next run must recover: the new set, no staging folder, no unused
generation, no link to nothing.
"""

from __future__ import annotations

import os

import pytest

from compare.io.files import write_bytes
from compare.io.output_sets import output_set
from tests.kills import killed_at
from tests.output_folders import bookkeeping, dangling_links, visible_files

USER = {"notes.txt": b"the user's own notes"}
OLD = {"ekf.csv": b"old csv", "ekf.tum": b"old tum", "ekf.smoothed.tum": b"old smoothed",
       "figures/a.png": b"old a", "figures/old.png": b"only in the old set"}
NEW = {"ekf.csv": b"new csv", "ekf.tum": b"new tum", "figures/a.png": b"new a",
       "figures/new/b.png": b"only in the new set", "report.md": b"new report"}


@pytest.fixture(autouse=True)
def no_flush(monkeypatch):
    """A killed process's writes survive in the page cache: flushing to disk is for power loss, not tested here
    (and a few thousand fsyncs would make these tests slow on a busy disk)."""
    monkeypatch.setattr(os, "fsync", lambda fd: None)


def write_set(folder, files, force=False):
    with output_set(folder, "ekf", force=force) as out:
        for rel, data in files.items():
            write_bytes(out.path(rel), data)


def written_in_a_child_killed_at(k: int, folder, files, force=False) -> bool:
    """Write the set in a forked child that is SIGKILLed at its k-th hooked call; True when it was killed."""
    return killed_at(k, lambda: write_set(folder, files, force))


def assert_recovered(folder, files):
    write_set(folder, files)  # the next run
    assert visible_files(folder) == {**USER, **files}
    internals = bookkeeping(folder)
    assert len(internals) == 2 and internals[0] == ".locbench-ekf" and internals[1].startswith(".locbench-ekf.g")
    assert not dangling_links(folder)


def _folder(tmp_path, k, old=True):
    folder = tmp_path / f"k{k}"
    folder.mkdir()
    for rel, data in USER.items():
        (folder / rel).write_bytes(data)
    if old:
        write_set(folder, OLD)
    return folder


def test_a_kill_at_every_step_leaves_the_old_set_or_the_new_one(tmp_path):
    seen = []
    for k in range(1, 500):
        folder = _folder(tmp_path, k)
        killed = written_in_a_child_killed_at(k, folder, NEW)
        view = visible_files(folder)
        assert view in ({**USER, **OLD}, {**USER, **NEW}), f"a kill at call {k} left a mixed folder: {sorted(view)}"
        seen.append("old" if view == {**USER, **OLD} else "new")
        assert_recovered(folder, NEW)
        if not killed:
            break
    else:
        pytest.fail("the child never got through")
    # the switch happens once: old before the commit point, new after it, and both were seen
    assert seen == sorted(seen, key=["old", "new"].index) and "old" in seen and seen.count("new") >= 5
    assert len(seen) > 20  # every write, the staging, the links, the swap and the clean-up were cut


def test_a_kill_at_every_step_of_a_first_run_leaves_nothing_or_the_new_set(tmp_path):
    for k in range(1, 500):
        folder = _folder(tmp_path, k, old=False)
        killed = written_in_a_child_killed_at(k, folder, NEW)
        assert visible_files(folder) in (USER, {**USER, **NEW}), k
        assert_recovered(folder, NEW)
        if not killed:
            break


def test_kills_of_runs_one_after_another_each_recover_what_the_last_one_left(tmp_path):
    """Each run is killed one call later than the previous one, in the same folder, over the leftovers."""
    folder = _folder(tmp_path, "chain")
    for k in range(1, 500):
        killed = written_in_a_child_killed_at(k, folder, NEW)
        assert visible_files(folder) in ({**USER, **OLD}, {**USER, **NEW}), k
        if not killed:
            break
    assert_recovered(folder, NEW)


def test_with_force_only_the_forced_file_may_be_missing_after_a_kill(tmp_path):
    """--force: the user's ekf.csv is given up from the moment its link is put in place (before the swap)."""
    users_csv = {"ekf.csv": b"the user's csv, to be replaced"}
    before = {**USER, **users_csv}
    for k in range(1, 500):
        folder = _folder(tmp_path, k, old=False)
        (folder / "ekf.csv").write_bytes(users_csv["ekf.csv"])
        killed = written_in_a_child_killed_at(k, folder, NEW, force=True)
        assert visible_files(folder) in (before, USER, {**USER, **NEW}), k
        write_set(folder, NEW, force=True)
        assert visible_files(folder) == {**USER, **NEW} and not dangling_links(folder)
        if not killed:
            break
