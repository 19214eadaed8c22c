"""Sweep inputs that are not what they should be: a scheduler that is no address or does not answer, and stored
cells that are not records (a string, a list, a metric that is not a number) on resume."""

from __future__ import annotations

import json
import logging
import socket
from pathlib import Path

import pytest
import yaml

from compare.cli.main import main as cli_main
from compare.harness.executors import DaskExecutor, LocalExecutor
from compare.studies.sweep import SweepSpec, cells_dir, expand, read_cell, run_sweep
from fusion.errors import ConfigError

ONE_CELL = {"name": "one", "duration_s": 6, "seeds": [0], "logs": ["sim"], "scenarios": ["nominal"],
            "estimators": ["dead-reckoning"], "calibration": [False]}


def spec_file(tmp_path: Path) -> Path:
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump(ONE_CELL))
    return path


def free_port() -> int:
    """A local port nobody listens on (bound and released again)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address, says", [
    ("not-an-address", "--scheduler 'not-an-address': not a Dask scheduler address; give tcp://HOST:PORT"),
    ("tcp://127.0.0.1:1", "--scheduler tcp://127.0.0.1:1: no Dask scheduler answered within"),
    ("tcp://127.0.0.1:99999", "--scheduler 'tcp://127.0.0.1:99999': not a Dask scheduler address"),
])
def test_a_bad_scheduler_is_one_line_exit_2_naming_the_option(tmp_path, capsys, address, says):
    pytest.importorskip("distributed")
    code = cli_main(["sweep", str(spec_file(tmp_path)), "--executor", "dask", "--scheduler", address,
                     "-o", str(tmp_path / "out"), "--quiet", "--no-figures"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
    assert not (tmp_path / "out" / "results.json").exists()


def test_an_unanswering_scheduler_fails_within_the_connect_timeout_not_dask_default():
    """The probe and the client share the short timeout; a refused port fails with the refusal, named."""
    pytest.importorskip("distributed")
    executor = DaskExecutor(f"tcp://127.0.0.1:{free_port()}", connect_timeout_s=1.0)
    with pytest.raises(ConfigError, match=r"--scheduler tcp://127\.0\.0\.1:\d+: no Dask scheduler answered "
                                          r"within 1 s \(Connection refused\)"):
        list(executor.map_unordered(abs, [1]))


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A finished one-cell sweep: (its folder, its cell, the stored document)."""
    out = tmp_path_factory.mktemp("one")
    spec = SweepSpec.from_mapping(ONE_CELL, where="one.yaml")
    result = run_sweep(spec, out, LocalExecutor(1))
    assert result.ok and len(result.computed) == 1
    (cell,) = expand(spec)
    path = cells_dir(out) / f"{cell.id}.json"
    return out, spec, cell, json.loads(path.read_text())


def _with_record(doc, record):
    return {**doc, "record": record}


def _with_metric(doc, key, value):
    return _with_record(doc, {**doc["record"], "metrics": {**doc["record"]["metrics"], key: value}})


@pytest.mark.parametrize("corrupt, says", [
    (lambda doc: "a string", "not the stored record of cell"),
    (lambda doc: [doc], "not the stored record of cell"),
    (lambda doc: _with_record(doc, "a string"), "the record is str, not a mapping"),
    (lambda doc: _with_record(doc, [doc["record"]]), "the record is list, not a mapping"),
    (lambda doc: _with_metric(doc, "position_rmse_m", "fast"), "record.metrics"),
    (lambda doc: _with_record(doc, {**doc["record"], "wall_s": "1 s"}), "record.wall_s is '1 s', not a number"),
])
def test_a_stored_cell_that_is_not_a_record_is_recomputed_with_a_warning(stored, tmp_path, caplog, corrupt, says):
    out, spec, cell, doc = stored
    folder = tmp_path / "resume"
    cells_dir(folder).mkdir(parents=True)
    path = cells_dir(folder) / f"{cell.id}.json"
    path.write_text(json.dumps(corrupt(doc)))
    with caplog.at_level(logging.WARNING):
        assert read_cell(folder, cell) is None
    assert str(path) in caplog.text and says in caplog.text and "recomputing the cell" in caplog.text


def test_the_stored_record_itself_is_reused_and_a_corrupted_one_recomputed(stored, tmp_path):
    out, spec, cell, doc = stored
    assert read_cell(out, cell) == doc["record"]
    folder = tmp_path / "resume"
    cells_dir(folder).mkdir(parents=True)
    (cells_dir(folder) / f"{cell.id}.json").write_text(json.dumps(_with_metric(doc, "position_rmse_m", [1, 2])))
    result = run_sweep(spec, folder, LocalExecutor(1))
    assert result.computed == [cell.id]
    assert read_cell(folder, cell) is not None
