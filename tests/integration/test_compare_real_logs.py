"""`locbench compare` end to end on the real logs in ../shared/data (skipped when absent).

The command must give what the library gives (tests/real_log_figures.py, whose figures
tests/integration/test_real_logs.py holds to the baseline file) and stay within physical bounds; no
figure is pinned here.
"""

import json

import pytest

from compare.cli.main import main
from compare.io.config import builtin_config
from compare.report.results import check_results_entry
from tests import real_log_figures as figures
from tests.data_paths import require

# the same worker as tests/integration/test_real_logs.py: the library runs compared with are computed once
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("real_logs")]


def test_compare_husky_withheld_gnss(tmp_path):
    bag = require("husky_test1.bag")
    out = tmp_path / "husky"
    code = main(["compare", str(bag), "--robot", str(builtin_config("robots", "husky.yaml")),
                 "--topics", str(builtin_config("sources", "husky.yaml")), "--scenario", "husky_gnss_outage_130s",
                 "--estimators", "ekf", "--no-figures", "-q", "-o", str(out)])
    assert code == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["estimator"], r["calibration"]) for r in runs] == [("ekf", True), ("ekf", False)]
    for run in runs:
        check_results_entry(run)
        assert run["metrics"]["reference"] == "source:gnss"  # no ground truth: scored against the fixes
        (window,) = run["metrics"]["outage"]
        assert (window["t0"], window["t1"]) == pytest.approx((220.0, 350.0), abs=0.05)
        assert 100.0 < window["distance_m"] < 130.0
        assert 0.0 < window["drift_m"] < figures.MAX_DRIFT_PER_DISTANCE * window["distance_m"]
        library = figures.husky_run("ekf", run["calibration"]).drift
        assert window["drift_m"] == pytest.approx(library["drift_m"], rel=1e-9)
        assert window["distance_m"] == pytest.approx(library["distance_m"], rel=1e-9)
    # the resolved topic map reproduces the run: its twist track is the map's 1.0406 m, not the robot's
    assert "track_width_m: 1.0406" in (out / "config" / "topic_map.yaml").read_text()


def test_compare_mrclam_pose_outage(tmp_path):
    stem = require("mrclam", "D6_R1")
    out = tmp_path / "mrclam"
    code = main(["compare", str(stem), "--robot", str(builtin_config("robots", "mrclam.yaml")),
                 "--scenario", "mrclam_pose_outage_130s", "--estimators", "ekf",
                 "--no-figures", "-q", "-o", str(out)])
    assert code == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["estimator"], r["calibration"]) for r in runs] == [("ekf", True), ("ekf", False)]
    for run in runs:
        check_results_entry(run)
        m = run["metrics"]
        assert m["reference"] == "ground_truth" and m["nees_mean"] is not None  # motion-capture ground truth
        (window,) = m["outage"]
        assert 0.0 < window["drift_m"] < figures.MAX_DRIFT_PER_DISTANCE * window["distance_m"]
        _, library = figures.mrclam_run(run["calibration"])
        assert window["drift_m"] == pytest.approx(library["outage"][0]["drift_m"], rel=1e-9)
        assert window["yaw_drift_deg"] == pytest.approx(library["outage"][0]["yaw_drift_deg"], rel=1e-9)
