"""Sweeps: grid expansion and IDs, config errors, resume, failing cells, executor-independent results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from compare.cli.main import main as cli_main
from compare.harness.executors import DaskExecutor, LocalExecutor
from compare.report.sweep import write_sweep_results
from compare.studies.sweep import TIMING_KEYS, SweepSpec, cell_id, cells_dir, expand, load_sweep, run_sweep
from fusion.errors import ConfigError
from tests.data_paths import REPO

# 2 seeds x (ekf with calibration on and off, dead-reckoning, which cannot calibrate, off only) x 2 outage lengths
# = 12 cells on 20 s crops
SMALL = {
    "name": "small",
    "duration_s": 20,
    "seeds": [0, 1],
    "logs": ["sim"],
    "scenarios": ["e3_total_outage"],
    "estimators": ["ekf", "dead-reckoning"],
    "calibration": [True, False],
    "parameters": {"outage_start_s": 8, "outage_duration_s": [4, 8]},
}


def write(tmp_path: Path, data: dict, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def spec_of(data: dict) -> SweepSpec:
    return SweepSpec.from_mapping(data, where="test.yaml")


# --------------------------------------------------------------------------- expansion


def test_grid_expansion_order_and_ids():
    cells = expand(spec_of(SMALL))
    assert len(cells) == 2 * (2 + 1) * 2
    assert [c.index for c in cells] == list(range(12))
    assert len({c.id for c in cells}) == 12
    assert {c.description["calibration"] for c in cells if c.description["estimator"] == "dead-reckoning"} == {False}
    first = cells[0].description
    assert first["log"] == "sim:0" and first["seed"] == 0 and first["estimator"] == "ekf"
    assert first["calibration"] is True and first["parameters"] == {"outage_duration_s": 4, "outage_start_s": 8}
    outage = first["scenario"]["operations"][0]["outage"]
    assert outage["duration_s"] == 4.0 and outage["start_s"] == 8.0
    assert cells[-1].description["log"] == "sim:1"
    # IDs are stable: same description, same ID; any change, another ID
    again = expand(spec_of(SMALL))
    assert [c.id for c in again] == [c.id for c in cells]
    assert cell_id(first) == cells[0].id
    changed = dict(SMALL, duration_s=21)
    assert not {c.id for c in expand(spec_of(changed))} & {c.id for c in cells}


def test_estimator_option_axis_multiplies_only_its_estimator():
    data = dict(SMALL, estimators=["ekf", {"name": "smoother", "options": {"lag_s": 2.0}}], calibration=True,
                seeds=[0], parameters={"smoother.lag_s": [1.0, 3.0], "outage_duration_s": [4, 8]})
    cells = expand(spec_of(data))
    ekf = [c for c in cells if c.description["estimator"] == "ekf"]
    sm = [c for c in cells if c.description["estimator"] == "smoother"]
    assert len(ekf) == 2 and len(sm) == 4
    assert sorted({c.description["options"]["lag_s"] for c in sm}) == [1.0, 3.0]
    assert all(c.description["options"] == {} for c in ekf)


def test_robot_parameter_and_seed_templates():
    data = dict(SMALL, logs=["sim:{seed}:mapping", "sim:5"], estimators=["ekf"], calibration=True,
                parameters={"robot.process_noise.b": [1e-6, 1e-5]})
    cells = expand(spec_of(data))
    logs = [c.description["log"] for c in cells]
    assert logs == ["sim:0:mapping"] * 2 + ["sim:1:mapping"] * 2 + ["sim:5"] * 2
    assert [c.description["robot"]["process_noise"]["b"] for c in cells[:2]] == [1e-6, 1e-5]


@pytest.mark.parametrize("change, key", [
    ({"bogus": 1}, "bogus"),
    ({"estimators": ["kalman"]}, "estimators[0].name"),
    ({"calibration": "yes"}, "calibration"),
    ({"seeds": [0, 0]}, "seeds"),
    ({"parameters": {"wheel": [1]}}, "wheel"),
    ({"parameters": {"outage_duration_s": [-1]}}, "outage_duration_s"),
    ({"parameters": {"outage_duration_s": []}}, "outage_duration_s"),
    ({"duration_s": 0}, "duration_s"),
    ({"name": "a b"}, "name"),
])
def test_config_errors_name_file_and_key(tmp_path, change, key):
    path = write(tmp_path, dict(SMALL, **change))
    with pytest.raises(ConfigError) as err:
        expand(load_sweep(path))
    assert str(path) in str(err.value) and key in str(err.value)


def test_config_errors_during_expansion(tmp_path):
    path = write(tmp_path, dict(SMALL, scenarios=["no_such_scenario"]))
    with pytest.raises(ConfigError, match=r"sweep.yaml: scenarios\[0\]"):
        expand(load_sweep(path))
    path = write(tmp_path, dict(SMALL, scenarios=["nominal"]))
    with pytest.raises(ConfigError, match="outage_duration_s needs a scenario with an outage"):
        expand(load_sweep(path))
    path = write(tmp_path, dict(SMALL, parameters={"robot.geometry.nope": [1.0]}))
    with pytest.raises(ConfigError, match="robot.geometry.nope"):
        expand(load_sweep(path))
    with pytest.raises(ConfigError, match="missing required key"):
        spec_of({"name": "x", "logs": ["sim"]})


# --------------------------------------------------------------------------- running


def deterministic(out: Path) -> bytes:
    return (out / "results.deterministic.json").read_bytes()


def sweep_and_write(spec, out: Path, executor, figures: bool = True):
    """What ``locbench sweep`` does: run the cells, then write the documents."""
    result = run_sweep(spec, out, executor)
    write_sweep_results(result, figures=figures)
    return result


#: the tests that run sweeps; those of the module fixture `local1` on one worker, which runs it once
LOCAL1 = pytest.mark.xdist_group("sweep_local1")


@pytest.fixture(scope="module")
def local1(tmp_path_factory):
    out = tmp_path_factory.mktemp("local1")
    result = sweep_and_write(spec_of(SMALL), out, LocalExecutor(1))
    return out, result


@pytest.mark.slow
@LOCAL1
def test_sweep_writes_results_summary_and_figures(local1):
    out, result = local1
    assert result.ok and len(result.computed) == 12
    doc = json.loads((out / "results.json").read_text())
    assert [r["cell_id"] for r in doc["runs"]] == [c.id for c in result.cells]
    for run in doc["runs"]:
        for key in ("log", "scenario", "estimator", "calibration", "experiment", "metrics"):
            assert key in run
        m = run["metrics"]
        for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "outage", "nees_mean",
                    "step_time_us", "realtime_factor"):
            assert key in m
    det = json.loads(deterministic(out))
    assert det["timing_keys_removed"] == list(TIMING_KEYS)
    assert all(k not in r["metrics"] for r in det["runs"] for k in TIMING_KEYS)
    summary = (out / "summary.md").read_text()
    assert "outage_duration_s=4" in summary and "Failures" in summary
    assert (out / "figures" / "drift_vs_outage_duration_s.png").stat().st_size > 1000
    assert len(list(cells_dir(out).glob("*.json"))) == 12
    # the outage parameter shapes the scored window, and a longer outage means more drift: for every
    # (estimator, calibration, seed), the drift at the end of the outage grows with its length
    drift: dict[tuple, dict[float, float]] = {}
    for r in doc["runs"]:
        (window,) = r["metrics"]["outage"]
        length = r["parameters"]["outage_duration_s"]
        assert window["t0"] == pytest.approx(8.0, abs=0.02)
        assert window["t1"] - window["t0"] == pytest.approx(length, abs=0.02)
        assert 0 < window["drift_m"] < 0.2 * window["distance_m"]
        drift.setdefault((r["estimator"], r["calibration"], r["seed"]), {})[length] = window["drift_m"]
    assert len(drift) == 2 * (2 + 1)
    for key, by_length in drift.items():
        lengths = sorted(by_length)
        assert lengths == [4, 8]
        assert all(by_length[a] < by_length[b] for a, b in zip(lengths, lengths[1:])), (key, by_length)


@pytest.mark.slow
@LOCAL1
def test_identical_results_local_2_workers_and_dask(local1, tmp_path):
    out1, _ = local1
    out2 = tmp_path / "local2"
    sweep_and_write(spec_of(SMALL), out2, LocalExecutor(2))
    assert deterministic(out2) == deterministic(out1)
    out3 = tmp_path / "dask"
    result = sweep_and_write(spec_of(SMALL), out3, DaskExecutor(None, workers=2))
    assert result.ok and result.metadata["executor"] == "dask"
    assert deterministic(out3) == deterministic(out1)


@pytest.mark.slow
@LOCAL1
def test_resume_recomputes_only_missing_cells(local1, tmp_path):
    out1, first = local1
    out = tmp_path / "resume"
    cells_dir(out).mkdir(parents=True)
    for p in cells_dir(out1).glob("*.json"):
        (cells_dir(out) / p.name).write_bytes(p.read_bytes())
    victim = first.cells[5]
    (cells_dir(out) / f"{victim.id}.json").unlink()
    (cells_dir(out) / f"{first.cells[6].id}.json").write_text("{truncated")  # an interrupted write is redone
    result = sweep_and_write(spec_of(SMALL), out, LocalExecutor(1))
    assert sorted(result.computed) == sorted([victim.id, first.cells[6].id])
    assert deterministic(out) == deterministic(out1)
    again = sweep_and_write(spec_of(SMALL), out, LocalExecutor(1))
    assert again.computed == []


@pytest.mark.slow
def test_failing_cell_is_reported_and_others_complete(tmp_path):
    data = dict(SMALL, seeds=[0], logs=["sim", str(tmp_path / "missing.bag")], estimators=["ekf"],
                calibration=True, parameters={"outage_start_s": 8, "outage_duration_s": 4})
    path = write(tmp_path, data)
    out = tmp_path / "out"
    code = cli_main(["sweep", str(path), "-o", str(out), "-q", "--no-figures"])
    assert code == 1
    doc = json.loads((out / "results.json").read_text())
    ok, bad = doc["runs"]
    assert ok["error"] is None and ok["metrics"]["position_rmse_m"] is not None
    assert bad["metrics"] is None and bad["error"]["type"] == "LogError" and "missing.bag" in bad["error"]["message"]
    assert "missing.bag" in (out / "summary.md").read_text()
    # the failure is stored, and retried on the next run; the good cell is not redone
    result = run_sweep(load_sweep(path), out, LocalExecutor(1))
    assert result.computed == [bad["cell_id"]]


def test_example_sweeps_are_valid():
    root = REPO / "configs" / "sweeps"
    files = sorted(root.glob("*.yaml"))
    assert files
    for path in files:
        assert expand(load_sweep(path))
