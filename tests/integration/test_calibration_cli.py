"""Per-group calibration from the command line and the library: --calibrate, --calibration ablation,
--sliding-windows, and calibration health in results.json and report.md."""

from __future__ import annotations

import json

import pytest

from compare.harness.comparison import calibration_modes, comparison_runs
from compare.studies.compare_logs import run_comparison
from fusion.errors import ConfigError


def test_ablation_runs_every_subset_for_estimators_that_calibrate():
    modes = calibration_modes("ablation")
    assert len(modes) == 8 and () in modes and ("radii", "bias", "track") in modes
    runs = comparison_runs(["ekf", "dead-reckoning"], "ablation")
    assert [r.calibration for r in runs if r.estimator == "ekf"] == list(modes)
    assert [r.calibration for r in runs if r.estimator == "dead-reckoning"] == [False]
    with pytest.raises(ConfigError, match="ablation"):
        calibration_modes("sometimes")


def test_run_refuses_contradictory_options():
    from compare.cli.main import main

    assert main(["run", "sim:0", "--calibrate", "radii", "--no-calibration", "-o", "/tmp/never", "-q"]) == 2
    assert main(["run", "sim:0", "--estimator", "dead-reckoning", "--calibrate", "radii", "-o", "/tmp/never",
                 "-q"]) == 2


@pytest.fixture(scope="module")
def short_sim():
    from compare.io.config import load_robot_config
    from compare.log import crop_log
    from compare.open_log import open_log

    return crop_log(open_log("sim:2", robot_config=load_robot_config()), 70.0)


@pytest.mark.slow
def test_ablation_comparison_records_groups_health_and_sliding_windows(short_sim, tmp_path):
    from compare.report.comparison import write_comparison
    from compare.studies.windows import WindowSpec

    comparison = run_comparison([short_sim], ["ekf"], ["nominal"], "ablation",
                                sliding_windows=WindowSpec(20.0, 10.0, tuning_end_s=40.0))
    written = write_comparison(comparison, tmp_path, figures=False)
    doc = json.loads(written.results.read_text())
    groups = [tuple(r["calibrate"]) for r in doc["runs"]]
    assert len(groups) == 8 and set(groups) == set(calibration_modes("ablation"))
    for r in doc["runs"]:
        assert r["error"] is None
        assert r["calibration"] is bool(r["calibrate"])
        assert ("calibration_health" in r) is bool(r["calibrate"])
    full = next(r for r in doc["runs"] if r["calibrate"] == ["radii", "bias", "track"])
    assert set(full["calibration_health"]["states"]) == {"RR", "RL", "b", "T"}
    sliding = doc["sliding_windows"]
    starts = sorted({w["start_s"] for w in sliding["windows"]})
    assert starts == [10.0, 20.0, 30.0, 40.0]
    summary = sliding["summary"][short_sim.name]["ekf"]
    assert summary["after_tuning"]["windows"] == 1 and summary["inside_tuning"]["windows"] == 3
    report = written.report.read_text()
    assert "radii+track" in report and "Sliding outage windows" in report and "Calibration health" in report


@pytest.mark.slow
def test_run_with_one_group_from_the_cli(tmp_path):
    """``locbench run sim:2 --estimator ekf --calibrate radii`` runs (issue 13's check), and holds the bias."""
    import numpy as np

    from compare.cli.main import main

    assert main(["run", "sim:2", "--estimator", "ekf", "--calibrate", "radii", "-o", str(tmp_path), "-q"]) == 0
    data = np.genfromtxt(tmp_path / "ekf.csv", delimiter=",", names=True)
    assert np.ptp(data["RR"]) > 1e-4  # the radii move
    assert np.ptp(data["b"]) == 0.0  # the bias is held at nominal
