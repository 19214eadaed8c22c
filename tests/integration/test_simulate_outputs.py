"""``locbench simulate --force`` stages its bag like every output set: a full disk (a real file-size limit, as
``ulimit -f`` sets), a SIGTERM in the middle of the bag, or a symbolic link where the bag's folder goes leave
the previous bag and truth as they were, no staging folder, and one line of error (exit 2, or 143)."""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys

import pytest

import compare.sim.bags as sim_bags
from compare.cli.main import main
from tests.data_paths import REPO
from tests.output_folders import bookkeeping, tree_digest, visible_files

NAME = "yape_mapping_seed0"
ARGS = ["simulate", "--seed", "0", "--run", "mapping", "--format", "ros2", "--force"]


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """A folder with one simulated mapping run in it (the previous outputs of every test)."""
    out = tmp_path_factory.mktemp("sim") / "out"
    assert main([*ARGS, "-o", str(out)]) == 0
    assert (out / NAME / "metadata.yaml").is_file()
    return out


@pytest.fixture
def previous(first, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(first, out, symlinks=True)
    return out, visible_files(out)


def assert_unchanged(out, before):
    assert visible_files(out) == before
    assert [b for b in bookkeeping(out) if ".g" not in b] == [f".locbench-{NAME}"]  # no staging folder left
    assert len(bookkeeping(out)) == 2


def test_a_full_disk_keeps_the_previous_bag_and_says_so_in_one_line(previous):
    out, before = previous

    def limit_file_size():
        # what `ulimit -f` does; Python ignores SIGXFSZ, so a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    proc = subprocess.run([sys.executable, "-m", "compare.cli", *ARGS, "-o", str(out)], cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True,
                          timeout=600, preexec_fn=limit_file_size)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "locbench simulate: error:" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert_unchanged(out, before)


def test_sigterm_while_the_bag_is_written_keeps_the_previous_bag(previous, monkeypatch, capsys):
    out, before = previous
    real_write_bag = sim_bags.write_bag

    def write_bag_then_sigterm(path, *args, **kwargs):
        written = real_write_bag(path, *args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # a real signal, handled by the CLI: the truth files are not written
        return written

    monkeypatch.setattr(sim_bags, "write_bag", write_bag_then_sigterm)
    assert main([*ARGS, "-o", str(out)]) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == "terminated"
    assert_unchanged(out, before)


def test_a_symlinked_bag_folder_is_never_written_through(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "metadata.yaml").write_text("someone else's")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / NAME)
    before = tree_digest(victim)
    assert main([*ARGS, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{NAME}: is a symbolic link" in err and "Traceback" not in err
    assert tree_digest(victim) == before
    assert bookkeeping(out) == []  # no staging folder, no partial bag
    assert sorted(p.name for p in out.iterdir()) == [NAME]
