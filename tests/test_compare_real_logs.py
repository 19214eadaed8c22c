"""`locbench compare` end to end on the real logs in ../shared/data (skipped when absent)."""

import json

from data_paths import require

from compare.cli import main
from compare.config import builtin_config
from compare.pipeline import check_results_entry


def test_compare_husky_withheld_gnss(tmp_path):
    bag = require("husky_test1.bag")
    out = tmp_path / "husky"
    code = main(["compare", str(bag), "--robot", str(builtin_config("robots", "husky.yaml")),
                 "--topics", str(builtin_config("sources", "husky.yaml")), "--scenario", "husky_gnss_outage_130s",
                 "--estimators", "ekf", "--calibration", "both", "--no-figures", "-q", "-o", str(out)])
    assert code == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["estimator"], r["calibration"]) for r in runs] == [("ekf", True), ("ekf", False)]
    for run in runs:
        check_results_entry(run)
        (window,) = run["metrics"]["outage"]
        assert window["distance_m"] > 100
    drift = {r["calibration"]: r["metrics"]["outage"][0]["drift_m"] for r in runs}
    # measured: 16.4 m with calibration, 7.8 m without (see tests/test_real_logs.py)
    assert 6.0 < drift[False] < 10.0 and 13.0 < drift[True] < 20.0


def test_compare_mrclam_pose_outage(tmp_path):
    stem = require("mrclam", "D6_R1")
    out = tmp_path / "mrclam"
    code = main(["compare", str(stem), "--robot", str(builtin_config("robots", "mrclam.yaml")),
                 "--scenario", "mrclam_pose_outage_130s", "--estimators", "ekf", "--calibration", "both",
                 "--no-figures", "-q", "-o", str(out)])
    assert code == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    for run in runs:
        check_results_entry(run)
        assert run["metrics"]["nees_mean"] is not None  # motion-capture ground truth
    drift = {r["calibration"]: r["metrics"]["outage"][0]["drift_m"] for r in runs}
    # measured: 0.24 m with calibration, 0.95 m without
    assert drift[True] < 0.5 * drift[False]
