"""Atomic outputs: one file is replaced whole or not at all; a run's files are a set.

Interrupts and a full disk are simulated where they would strike: an OSError(ENOSPC) from the
write, a KeyboardInterrupt between two output files, a real SIGINT during the commit.
(Kills at every step of the commit: test_output_kills.py; hostile folders: test_output_sets.py.)
"""

from __future__ import annotations

import errno
import logging
import os
import signal

import numpy as np
import pytest

from compare.cli.main import main
from compare.harness.runner import RunResult
from compare.io import files, output_sets
from compare.io.files import write_text
from compare.io.output_sets import output_set
from compare.io.tum import read_tum
from compare.report.run_outputs import write_run_outputs
from fusion.errors import LogError
from tests.output_folders import bookkeeping, dangling_links, visible_files


def _run(name="ekf", offset=0.0, k=50, smoothed=False) -> RunResult:
    t = np.arange(k) / 60.0
    x = np.tile(np.array([1.0, 2.0, 0.1, 4.0, 4.0, 0.125, 0.125, 0.0]), (k, 1)) + offset
    P = np.tile(np.eye(8) * 1e-3, (k, 1, 1))
    sm = RunResult(name, "log", t, x, P, np.zeros(k, dtype=np.int64), 0.0, 0.0) if smoothed else None
    return RunResult(name, "log", t, x, P, np.zeros(k, dtype=np.int64), 0.0, 0.0, smoothed=sm)


def _contents(folder):
    """Everything a user sees in the folder, and locbench's bookkeeping entries."""
    return visible_files(folder), bookkeeping(folder)


def _full_disk(monkeypatch, after_calls=0):
    calls = {"n": 0}
    real = os.fsync

    def fsync(fd):
        calls["n"] += 1
        if calls["n"] > after_calls:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    monkeypatch.setattr(files.os, "fsync", fsync)


def test_write_text_on_a_full_disk_keeps_the_previous_file(tmp_path, monkeypatch):
    path = write_text(tmp_path / "ekf.tum", "old line 1\nold line 2\n")
    _full_disk(monkeypatch)
    with pytest.raises(LogError, match=r"ekf.tum: cannot write \(No space left on device\); any previous file"):
        write_text(path, "new\n" * 1000)
    assert path.read_text() == "old line 1\nold line 2\n"
    assert [p.name for p in tmp_path.iterdir()] == ["ekf.tum"]  # no temporary file left


def test_write_text_keeps_the_usual_file_mode(tmp_path):
    path = write_text(tmp_path / "a.txt", "x")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_run_outputs_are_all_or_none_on_an_interrupt_between_files(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_run_outputs(out, _run(offset=0.0))
    before = _contents(out)
    import compare.report.run_outputs as estimate_io

    def interrupted(path, run):
        raise KeyboardInterrupt  # Ctrl-C after the .tum, before the .csv

    monkeypatch.setattr(estimate_io, "write_estimate_csv", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_run_outputs(out, _run(offset=1.0))
    assert _contents(out) == before  # the old .tum beside the old .csv, nothing staged left


def test_run_outputs_on_a_full_disk_keep_the_previous_set(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_run_outputs(out, _run(offset=0.0))
    before = _contents(out)
    _full_disk(monkeypatch, after_calls=1)  # the first file fits, the second does not
    with pytest.raises(LogError, match="No space left"):
        write_run_outputs(out, _run(offset=1.0))
    assert _contents(out) == before


def test_sigint_during_the_commit_is_held_until_the_set_is_in_place(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_run_outputs(out, _run(offset=0.0, smoothed=True))
    real_rename = os.rename
    sent = {"done": False}

    def rename(src, dst, **kwargs):
        if not sent["done"] and str(src).startswith(output_sets.STAGING_PREFIX):  # the staged set becomes a generation
            sent["done"] = True
            os.kill(os.getpid(), signal.SIGINT)  # arrives before the links and the swap
        return real_rename(src, dst, **kwargs)

    monkeypatch.setattr(files.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        write_run_outputs(out, _run(offset=1.0, smoothed=True))
    assert sent["done"]
    new_x = np.loadtxt(out / "ekf.csv", delimiter=",", skiprows=1)[:, 1]
    assert np.allclose(new_x, 2.0)  # the whole new set is in place: X = 1 + offset 1
    assert np.allclose(read_tum(out / "ekf.tum").xy[:, 0], 2.0)
    assert np.allclose(read_tum(out / "ekf.smoothed.tum").xy[:, 0], 2.0)
    assert [b for b in bookkeeping(out) if not b.startswith(".locbench-ekf.g")] == [".locbench-ekf"]
    assert len(bookkeeping(out)) == 2  # the current link and one generation: no staging left


def test_a_rerun_replaces_the_previous_set_and_says_so(tmp_path, caplog):
    out = tmp_path / "out"
    write_run_outputs(out, _run("smoother", smoothed=True))
    write_run_outputs(out, _run("ekf"))  # another set beside it: untouched
    ekf_before = {k: v for k, v in visible_files(out).items() if k.startswith("ekf")}
    (out / "notes.txt").write_text("the user's own file")
    with caplog.at_level(logging.WARNING):
        paths = write_run_outputs(out, _run("smoother", offset=1.0))  # this time without a smoothed trajectory
    assert sorted(paths) == ["csv", "tum"] and paths["csv"] == out / "smoother.csv"
    seen = visible_files(out)
    assert sorted(seen) == ["ekf.csv", "ekf.tum", "notes.txt", "smoother.csv",
                            "smoother.tum"]  # the stale smoother.smoothed.tum went with its set
    assert {k: v for k, v in seen.items() if k.startswith("ekf")} == ekf_before
    assert seen["notes.txt"] == b"the user's own file"
    assert not dangling_links(out)
    assert [b.split(".g")[0] for b in bookkeeping(out)] == [".locbench-ekf"] * 2 + [".locbench-smoother"] * 2
    message = caplog.text
    assert "replaced the files of an earlier smoother run (smoother.csv, smoother.tum)" in message
    assert "removed its files this run does not write (smoother.smoothed.tum)" in message


def test_a_first_run_into_a_fresh_folder_says_nothing(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        write_run_outputs(tmp_path / "new", _run())
    assert "replaced" not in caplog.text


def test_an_exception_inside_an_output_set_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), output_set(out, "compare") as stage:
        write_text(stage.path("results.json"), "{}")
        write_text(stage.path("figures/a.png"), "png")
        raise RuntimeError("the run failed after writing two files")
    assert list(out.iterdir()) == []  # no staging folder either


def test_output_set_nested_files_and_final_paths(tmp_path):
    out = tmp_path / "out"
    with output_set(out, "compare") as stage:
        staged = write_text(stage.path("figures/a.png"), "png")
        assert stage.final(staged) == out / "figures" / "a.png"
    assert (out / "figures" / "a.png").read_text() == "png"


def test_cli_run_interrupted_keeps_the_previous_results(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    assert main(["run", "sim:0:mapping", "--quiet", "-o", str(out)]) == 0
    before = _contents(out)
    import compare.report.run_outputs as estimate_io

    monkeypatch.setattr(estimate_io, "write_estimate_csv", lambda path, run: (_ for _ in ()).throw(KeyboardInterrupt))
    assert main(["run", "sim:0:mapping", "--quiet", "-o", str(out)]) == 130
    assert _contents(out) == before
