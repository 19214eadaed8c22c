"""Output sets in a folder anyone could have written into: nothing outside it changes, nothing not ours is lost.

Each test plants what a hostile or careless writer could (a manifest naming files outside, links in
place of folders, garbage JSON, a file of the user's where an output goes) and checks, by content,
that a victim file outside the folder and the user's files are unchanged, that the new set is in
place (or a clear error names the file), and that a warning names what was ignored.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os

import pytest

from compare.cli.main import main
from compare.io.files import write_bytes
from compare.io.manifest import parse_manifest
from compare.io.output_sets import SetNames, check_output_set, output_set
from fusion.errors import LogError
from tests.output_folders import bookkeeping, dangling_links, tree_digest, visible_files

OLD = {"ekf.csv": b"old csv\n", "ekf.tum": b"old tum\n", "figures/a.png": b"old a"}
NEW = {"ekf.csv": b"new csv\n", "ekf.tum": b"new tum\n", "figures/a.png": b"new a"}


def write_set(folder, files, name="ekf", force=False):
    with output_set(folder, name, force=force) as out:
        for rel, data in files.items():
            write_bytes(out.path(rel), data)
    return out


@pytest.fixture
def victim(tmp_path):
    """A folder outside the output folder, with files a hostile manifest or link points at."""
    folder = tmp_path / "victim"
    folder.mkdir()
    (folder / "keep.csv").write_bytes(b"the user's data elsewhere")
    (folder / "ekf.csv").write_bytes(b"another file elsewhere")
    return folder


def generation(out, name="ekf"):
    return out / os.readlink(out / SetNames(name).current)


def plant_manifest(out, document, name="ekf"):
    """Replace the current generation's manifest (as anyone who can write into the folder could)."""
    path = generation(out, name) / SetNames(name).manifest
    path.write_text(document if isinstance(document, str) else json.dumps(document))


def manifest_doc(files, name="ekf"):
    return {"format": "locbench-output-set", "version": 1, "name": name, "files": files}


def entry(path, data=b"x"):
    import hashlib

    return {"path": path, "sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}


# --------------------------------------------------------------------------- the ordinary case


def test_the_set_is_reached_at_its_usual_paths_through_one_link(tmp_path):
    out = tmp_path / "out"
    write_set(out, OLD)
    assert visible_files(out) == OLD
    assert os.readlink(out / "ekf.csv") == ".locbench-ekf/ekf.csv"
    assert os.readlink(out / "figures" / "a.png") == "../.locbench-ekf/figures/a.png"
    gen = generation(out)
    assert gen.is_dir() and not gen.is_symlink()
    manifest = parse_manifest((gen / ".locbench-ekf.json").read_bytes(), "m", "ekf")
    assert sorted(manifest.paths) == sorted(OLD)
    assert {f.path: f.size for f in manifest.files} == {k: len(v) for k, v in OLD.items()}
    write_set(out, NEW)
    assert visible_files(out) == NEW
    assert len(bookkeeping(out)) == 2 and not dangling_links(out)


def test_a_folder_left_empty_by_the_previous_set_goes_with_it(tmp_path):
    out = tmp_path / "out"
    write_set(out, OLD)
    write_set(out, {"ekf.csv": b"only"})
    assert visible_files(out) == {"ekf.csv": b"only"}
    assert not (out / "figures").exists()


# --------------------------------------------------------------------------- files that are not ours


def test_the_users_own_file_is_never_overwritten_without_force(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "ekf.csv").write_bytes(b"the user's own csv")
    with pytest.raises(LogError, match=r"out/ekf.csv: exists and was not written by locbench's ekf outputs; "
                                       r"use --force to replace it, or choose another output folder"):
        check_output_set(out, "ekf", ["ekf.tum", "ekf.csv"])
    with pytest.raises(LogError, match="ekf.csv: exists and was not written"):
        write_set(out, NEW)
    assert visible_files(out) == {"ekf.csv": b"the user's own csv"}
    assert bookkeeping(out) == []  # no staging folder, no generation


def test_force_replaces_the_users_file_and_says_so(tmp_path, caplog):
    out = tmp_path / "out"
    out.mkdir()
    (out / "ekf.csv").write_bytes(b"the user's own csv")
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW, force=True)
    assert visible_files(out) == NEW
    assert "ekf.csv: replaced (it was not written by the ekf outputs; force)" in caplog.text


def test_another_sets_link_is_not_ours(tmp_path):
    out = tmp_path / "out"
    write_set(out, {"shared.csv": b"smoother's"}, name="smoother")
    with pytest.raises(LogError, match="shared.csv: exists and was not written by locbench's ekf outputs"):
        write_set(out, {"shared.csv": b"ekf's"})
    assert visible_files(out) == {"shared.csv": b"smoother's"}


def test_a_folder_where_a_file_goes_is_an_error_even_with_force(tmp_path):
    out = tmp_path / "out"
    (out / "ekf.csv").mkdir(parents=True)
    (out / "ekf.csv" / "inside.txt").write_bytes(b"mine")
    with pytest.raises(LogError, match="ekf.csv: is a folder where the ekf outputs write a file"):
        write_set(out, NEW, force=True)
    assert visible_files(out) == {"ekf.csv/inside.txt": b"mine"}


def test_a_symlinked_folder_is_never_written_through(tmp_path, victim):
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / "figures")
    before = tree_digest(victim)
    with pytest.raises(LogError, match=r"out/figures: is a symbolic link; locbench writes figures/a.png only "
                                       r"into a real folder"):
        write_set(out, NEW, force=True)
    assert tree_digest(victim) == before
    assert bookkeeping(out) == []


def test_a_current_link_that_is_a_file_is_an_error(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".locbench-ekf").write_bytes(b"someone's file")
    with pytest.raises(LogError, match=r"\.locbench-ekf: is a file, not a folder, not locbench's link"):
        write_set(out, NEW)
    assert (out / ".locbench-ekf").read_bytes() == b"someone's file"


def test_cli_run_refuses_the_users_file_before_running(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ekf.csv").write_bytes(b"the user's own csv")
    import compare.harness.case as case

    monkeypatch.setattr(case, "run_log", lambda *a, **k: pytest.fail("ran before checking the output folder"))
    assert main(["run", "sim:0:mapping", "--quiet", "-o", "."]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ekf.csv: exists and was not written by locbench's ekf outputs; use --force" in err
    assert (tmp_path / "ekf.csv").read_bytes() == b"the user's own csv"


def test_cli_compare_refuses_the_users_results_before_running(tmp_path, monkeypatch, capsys):
    (tmp_path / "results.json").write_bytes(b"{}")
    import compare.studies.compare_logs as comparison

    monkeypatch.setattr(comparison, "run_comparison", lambda *a, **k: pytest.fail("ran before checking"))
    assert main(["compare", "sim:0:mapping", "--estimators", "ekf", "--quiet", "-o", str(tmp_path)]) == 2
    assert "results.json: exists and was not written by locbench's compare outputs" in capsys.readouterr().err
    assert (tmp_path / "results.json").read_bytes() == b"{}"


# --------------------------------------------------------------------------- hostile manifests


@pytest.mark.parametrize("planted, says", [
    ("ABS", "is an absolute path; ignoring that entry"),
    ("../../victim/keep.csv", "leaves the folder (..); ignoring that entry"),
    (".locbench-ekf.json", "names locbench's own bookkeeping"),
    ("figures", "which is a folder in the set; ignoring that entry"),
    ("lnk/keep.csv", "which lies under a symbolic link in the set; ignoring that entry"),
])
def test_a_manifest_entry_that_is_not_a_file_of_the_set_is_ignored(tmp_path, victim, caplog, planted, says):
    out = tmp_path / "out"
    write_set(out, OLD)
    os.symlink(victim, out / "lnk")  # a link in the output folder ...
    os.symlink(victim, generation(out) / "lnk")  # ... and in the set's own folder
    path = str(victim / "keep.csv") if planted == "ABS" else planted
    data = (victim / "keep.csv").read_bytes()
    plant_manifest(out, manifest_doc([entry(path, data)] + [entry(k, v) for k, v in OLD.items()]))
    before = tree_digest(victim)
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert tree_digest(victim) == before
    assert visible_files(out) == NEW
    assert says in caplog.text and repr(path) in caplog.text


@pytest.mark.parametrize("document, says", [
    ("{not json", "not valid JSON; treating the manifest as absent"),
    (json.dumps(["ekf.csv"]), "a JSON object expected, got list"),
    (json.dumps({"format": "locbench-output-set", "version": 1, "name": "ekf", "files": "ekf.csv"}),
     "files is not a list"),
    (json.dumps({"format": "locbench-output-set", "version": 1, "name": "smoother", "files": []}),
     "the manifest of set 'smoother', not of 'ekf'"),
    (json.dumps({"files": [{"path": "ekf.csv"}]}), "not a locbench-output-set manifest"),
])
def test_a_manifest_that_is_not_one_leaves_the_previous_files_in_place(tmp_path, caplog, document, says):
    out = tmp_path / "out"
    write_set(out, OLD)
    old_gen = generation(out)
    plant_manifest(out, document)
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert visible_files(out) == NEW
    assert says in caplog.text
    assert "left in place (without a valid manifest its files cannot be checked)" in caplog.text
    assert {p.name for p in old_gen.iterdir()} == {"ekf.csv", "ekf.tum", "figures", ".locbench-ekf.json"}


def test_manifest_entries_of_the_wrong_shape_are_ignored_one_by_one(tmp_path, caplog):
    out = tmp_path / "out"
    write_set(out, OLD)
    old_gen = generation(out)
    good = [entry(k, v) for k, v in OLD.items() if k != "ekf.tum"]
    plant_manifest(out, manifest_doc([*good, "ekf.tum", {"path": "ekf.tum", "sha256": "00", "size": 8},
                                      {"path": "ekf.tum", "sha256": "a" * 64, "size": "8"}, 7]))
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert "files[2] is not a mapping of exactly path, sha256 and size" in caplog.text
    assert "files[3] 'ekf.tum': sha256 is not 64 lowercase hex digits" in caplog.text
    assert "files[4] 'ekf.tum': size is not a non-negative integer" in caplog.text
    assert visible_files(out) == NEW
    assert sorted(p.name for p in old_gen.rglob("*")) == ["ekf.tum"]  # unlisted: kept; the listed ones went
    assert "it holds ekf.tum, which its set did not write (or changed)" in caplog.text


def test_a_file_changed_since_its_set_wrote_it_is_not_removed(tmp_path, caplog):
    out = tmp_path / "out"
    write_set(out, OLD)
    old_gen = generation(out)
    (old_gen / "ekf.tum").write_bytes(b"edited by the user")
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert (old_gen / "ekf.tum").read_bytes() == b"edited by the user"
    assert not (old_gen / "ekf.csv").exists()
    assert "left ekf.tum in place: changed since the set wrote them" in caplog.text
    assert visible_files(out) == NEW


def test_a_hardlink_in_a_set_only_loses_its_extra_name(tmp_path, victim):
    out = tmp_path / "out"
    write_set(out, {"ekf.csv": b"x"})
    data = (victim / "keep.csv").read_bytes()
    os.link(victim / "keep.csv", generation(out) / "keep.csv")
    plant_manifest(out, manifest_doc([entry("ekf.csv"), entry("keep.csv", data)]))
    write_set(out, NEW)
    assert (victim / "keep.csv").read_bytes() == data


def test_a_legacy_manifest_at_the_top_is_never_read(tmp_path, victim):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".locbench-ekf.json").write_text(json.dumps({"name": "ekf", "files": [str(victim / "keep.csv"),
                                                                                 "../victim/ekf.csv"]}))
    before = tree_digest(victim)
    write_set(out, NEW)
    write_set(out, OLD)
    assert tree_digest(victim) == before and visible_files(out) == OLD


def test_a_current_link_pointing_outside_is_ignored(tmp_path, victim, caplog):
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / ".locbench-ekf")
    before = tree_digest(victim)
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert tree_digest(victim) == before
    assert visible_files(out) == NEW
    assert "not a link to a folder of ekf outputs" in caplog.text


# --------------------------------------------------------------------------- leftovers of dead runs


def _dead_staging(out, token="abcdefgh", marker=True):
    staging = out / f".locbench-staging-ekf.{token}"
    (staging / "figures").mkdir(parents=True)
    (staging / "figures" / "a.png").write_bytes(b"half")
    if marker:
        (staging / ".locbench-ekf.json").write_text(json.dumps(manifest_doc([])))
    return staging


def test_the_staging_folder_of_a_dead_run_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _dead_staging(out)
    write_set(out, NEW)
    assert visible_files(out) == NEW and len(bookkeeping(out)) == 2


def test_a_staging_folder_in_use_by_a_live_run_is_left_alone(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    staging = _dead_staging(out)
    fd = os.open(staging, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # as the live run holds it
        write_set(out, NEW)
        assert (staging / "figures" / "a.png").read_bytes() == b"half"
    finally:
        os.close(fd)


def test_staging_lookalikes_that_are_not_ours_are_left_alone(tmp_path, victim, caplog):
    out = tmp_path / "out"
    out.mkdir()
    _dead_staging(out, "nomarker", marker=False)
    os.symlink(victim, out / ".locbench-staging-ekf.linkedxx")
    other = _dead_staging(out, "withlink")
    os.symlink(victim / "keep.csv", other / "lnk")
    before = tree_digest(victim)
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert tree_digest(victim) == before
    assert (out / ".locbench-staging-ekf.nomarker" / "figures" / "a.png").exists()
    assert (other / "figures" / "a.png").exists()
    text = caplog.text
    assert "staging-ekf.nomarker: holds no staging marker of the ekf outputs; left alone" in text
    assert "staging-ekf.linkedxx: is a symbolic link, not a staging folder of locbench; left alone" in text
    assert "staging-ekf.withlink: holds lnk, which locbench does not write; left alone" in text


def test_a_generation_lookalike_that_is_a_link_is_left_alone(tmp_path, victim, caplog):
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / ".locbench-ekf.gdeadbeef")
    before = tree_digest(victim)
    with caplog.at_level(logging.WARNING):
        write_set(out, NEW)
    assert tree_digest(victim) == before
    assert ".locbench-ekf.gdeadbeef: is a symbolic link, not a folder of ekf outputs; left alone" in caplog.text


@pytest.mark.parametrize("bad", ["", "../x", ".hidden", "a/b", "ekf.v2", "staging-ekf", "-x"])
def test_set_names_cannot_reach_other_sets_names(bad):
    with pytest.raises(ValueError, match="output set name"):
        check_output_set("/nonexistent", bad, [])
