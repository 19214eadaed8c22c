"""``locbench benchmark``: a suite of two short simulated logs end to end, its resume, a missing log, bad keys."""

from __future__ import annotations

import json

import pytest
import yaml

from compare.cli.main import main
from compare.io.config import builtin_config
from compare.studies.benchmark import BenchmarkSuite, load_suite, run_benchmark, spread_starts
from fusion.errors import ConfigError

YAPE = str(builtin_config("robots", "yape.yaml"))


def _suite(tmp_path, **over):
    doc = {"name": "two-sims", "estimators": ["ekf", "dead-reckoning"], "calibrations": ["none", "paper"],
           "windows": {"duration_s": 10, "step_s": 10, "margin_s": 3, "tuning_end_s": 20},
           "logs": [{"name": "sim0", "log": "sim:0", "robot": YAPE, "duration_s": 40},
                    {"name": "sim1", "log": "sim:1", "robot": YAPE, "duration_s": 40},
                    {"name": "absent", "log": "nowhere/robot.bag", "robot": YAPE,
                     "get": "from the robot's owner"}]}
    doc.update(over)
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("benchmark")
    out = tmp / "out"
    first = run_benchmark(_suite(tmp), out, data_dir=tmp / "data")
    again = run_benchmark(_suite(tmp), out, data_dir=tmp / "data")
    return tmp, out, first, again


def test_a_suite_runs_every_log_estimator_and_calibration_on_its_windows(ran):
    _, _, result, _ = ran
    assert [log.name for log in result.logs] == ["sim0", "sim1"]
    for log in result.logs:
        assert log.starts_s == (10.0, 20.0)
        rows = {(r.estimator, r.calibration): r for r in log.rows}
        assert set(rows) == {("ekf", "none"), ("ekf", "paper"), ("dead-reckoning", "none")}
        for r in rows.values():
            assert r.drift_m.n == 2 and r.drift_m.median > 0
            assert r.nominal.error is None and r.nominal.rmse_m > 0
            assert 0 < r.nominal.initialized_after_s < 5  # a GNSS fix 1 m from the first (map pose: at once)
        paper = rows[("ekf", "paper")]
        assert paper.ratio_to_none.n == 2 and 0 <= paper.better_fraction <= 1
        assert log.verdict.startswith(("calibration helps here: ", "calibration does not help here: "))
        assert "% of 2 windows (ekf, paper (radii+bias) / off)" in log.verdict
    assert result.failed_cells == 0 and result.cells == 2 * 3 * 3


def test_a_log_missing_from_the_data_folder_is_skipped_with_where_to_get_it(ran):
    tmp, _, result, _ = ran
    (skipped,) = result.skipped
    assert skipped.name == "absent"
    assert str(tmp / "data" / "nowhere" / "robot.bag") in skipped.message
    assert "LOCBENCH_DATA" in skipped.message and "README.md" in skipped.message
    assert "from the robot's owner" in skipped.message


def test_a_rerun_resumes_every_cell_and_reports_the_same(ran):
    _, _, first, again = ran
    assert first.computed == first.cells and again.computed == 0
    assert [log.to_dict() for log in again.logs] == [log.to_dict() for log in first.logs]


def test_the_cli_writes_the_report_with_verdicts(ran, capsys):
    tmp, out, result, _ = ran
    code = main(["benchmark", str(_suite(tmp)), "-o", str(out), "--data", str(tmp / "data"), "-q"])
    assert code == 0
    printed = capsys.readouterr()
    assert "18 runs (0 computed, 18 resumed, 0 failed)" in printed.out
    assert f"sim0: {result.logs[0].verdict}" in printed.out
    assert "absent: skipped" in printed.err
    md = (out / "benchmark.md").read_text()
    assert "## Verdicts" in md and "## Skipped logs" in md and "## sim1" in md
    assert "| ekf | paper (radii+bias) |" in md and "ekf: 2 of 2 windows scored." in md
    doc = json.loads((out / "benchmark.json").read_text())
    assert [log["name"] for log in doc["logs"]] == ["sim0", "sim1"]
    assert doc["skipped"][0]["name"] == "absent"


def test_max_windows_spreads_the_windows_it_keeps():
    assert spread_starts([10.0, 20.0, 30.0, 40.0, 50.0], 3) == [10.0, 30.0, 50.0]
    assert spread_starts([10.0, 20.0], 3) == [10.0, 20.0]


@pytest.mark.parametrize("change, message", [
    ({"colour": "red"}, r"suite.yaml: unknown key\(s\) colour"),
    ({"estimators": ["ekf", "kalman"]}, r"suite.yaml: estimators: unknown 'kalman'"),
    ({"calibrations": ["none", "always"]}, r"suite.yaml: calibrations: unknown 'always'"),
    ({"windows": {"step_s": -1}}, r"suite.yaml: logs\[0\].windows.step_s must be a positive number"),
    ({"windows": {"max_windows": 0}}, r"logs\[0\].windows.max_windows must be a positive integer"),
    ({"windows": {"length": 3}}, r"suite.yaml: windows: unknown key\(s\) length"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "topic": "x"}]}, r"logs\[0\]: unknown key\(s\) topic"),
    ({"logs": [{"name": "a", "log": "sim"}]}, r"logs\[0\]: missing required key\(s\) robot"),
    ({"logs": [{"name": "a", "log": "sim", "robot": "nope.yaml"}]}, r"logs\[0\].robot: no such robot config"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE}] * 2}, r"logs: a name is given twice"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "duration_s": "long"}]},
     r"logs\[0\].duration_s must be a positive number"),
    ({"logs": []}, r"logs must be a non-empty list"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "estimators": ["ekf", "ukf"]}]},
     r"logs\[0\].estimators: unknown 'ukf'"),
])
def test_bad_suite_keys_are_errors_naming_the_key(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message):
        load_suite(_suite(tmp_path, **change))


def test_a_missing_suite_file_is_a_user_error(tmp_path, capsys):
    assert main(["benchmark", str(tmp_path / "none.yaml"), "-o", str(tmp_path / "o")]) == 2
    assert "no such benchmark suite file" in capsys.readouterr().err


def test_the_committed_real_suite_is_valid():
    suite = load_suite(builtin_config("benchmarks", "real.yaml"))
    assert isinstance(suite, BenchmarkSuite)
    assert [log.name for log in suite.logs] == ["husky", "mrclam_D6_R1", "tuc_lecture_hall"]
