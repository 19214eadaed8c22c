"""Files the user names on their own (soak -o, tune -o, convert -o): the old file or the new one, never written
through a link, a dead run's staging removed by the next; a folder of files written one by one (a sweep's cells/)
is a real folder."""

from __future__ import annotations

import os
import signal

import pytest

from compare.io.files import write_text
from compare.io.output_files import check_output_file, file_set_name, output_file, real_folder
from fusion.errors import LogError
from tests.kills import killed_at
from tests.output_folders import bookkeeping, tree_digest


def write(path, text, **kwargs):
    with output_file(path, **kwargs) as staged:
        write_text(staged, text)


def test_a_named_file_is_replaced_whole_and_stays_a_plain_file(tmp_path):
    path = tmp_path / "soak.json"
    write(path, "old")
    write(path, "new")
    assert path.read_text() == "new" and not path.is_symlink()
    assert bookkeeping(tmp_path) == []


def test_an_error_inside_the_block_keeps_the_old_file(tmp_path):
    path = tmp_path / "tuned.yaml"
    path.write_text("old")
    with pytest.raises(RuntimeError), output_file(path) as staged:
        write_text(staged, "half")
        raise RuntimeError("the run failed")
    assert path.read_text() == "old" and bookkeeping(tmp_path) == []


def test_a_link_or_a_folder_at_the_named_path_is_an_error_and_nothing_is_written_through(tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text("someone else's")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / "soak.json")
    (out / "dir.json").mkdir()
    with pytest.raises(LogError, match=r"out/soak.json: is a symbolic link; locbench writes it only"):
        check_output_file(out / "soak.json")
    with pytest.raises(LogError, match=r"out/soak.json: is a symbolic link"):
        write(out / "soak.json", "new")
    with pytest.raises(LogError, match=r"out/dir.json: is a folder"):
        write(out / "dir.json", "new")
    assert victim.read_text() == "someone else's"
    assert bookkeeping(out) == []


def test_without_replace_an_existing_file_is_an_error(tmp_path):
    path = tmp_path / "out.bag"
    path.write_text("mine")
    with pytest.raises(LogError, match="out.bag: exists already, not overwriting"):
        write(path, "new", replace=False)
    assert path.read_text() == "mine"


def test_the_staging_of_a_dead_run_is_removed_by_the_next_run_of_that_file(tmp_path):
    path = tmp_path / "soak.json"
    pid = os.fork()
    if pid == 0:  # a run killed inside the block, its staging folder left behind
        try:
            with output_file(path) as staged:
                write_text(staged, "half")
                os.kill(os.getpid(), signal.SIGKILL)
        finally:
            os._exit(3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status)
    (left,) = bookkeeping(tmp_path)
    assert left.startswith(f".locbench-staging-{file_set_name('soak.json')}.")
    write(path, "new")
    assert path.read_text() == "new" and bookkeeping(tmp_path) == []


def test_set_names_of_named_files_differ_for_different_names():
    names = {file_set_name(n) for n in ("a.b.yaml", "a_b.yaml", "a-b.yaml", "a.b_yaml", "x" * 60, "x" * 61)}
    assert len(names) == 6


def test_a_kill_at_every_step_leaves_the_old_file_or_the_new_one(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "fsync", lambda fd: None)  # a killed process's writes survive in the page cache
    for k in range(1, 100):
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        path = folder / "tuned.yaml"
        path.write_text("old")
        killed = killed_at(k, lambda path=path: write(path, "new"))
        assert path.read_text() in ("old", "new"), k
        write(path, "new")  # the next run
        assert path.read_text() == "new" and bookkeeping(folder) == [], k
        if not killed:
            break
    else:
        pytest.fail("the child never got through")
    assert k > 3


def test_a_folder_of_files_written_one_by_one_must_be_real(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    assert real_folder(out, "fresh").is_dir()
    os.symlink(victim, out / "cells")
    before = tree_digest(victim)
    with pytest.raises(LogError, match=r"out/cells: is a symbolic link; locbench writes its files only into a real "
                                       r"folder"):
        real_folder(out, "cells")
    assert tree_digest(victim) == before
