"""compare.paper (reduced: --quick) and the README example."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from compare.cli import main
from compare.config import load_robot_config
from compare.logio import open_log
from compare.paper import integrate_odometry, odometry_sensitivity
from compare.pipeline import GroupSpec, RunSpec, check_results_entry, run_groups
from compare.scenarios import builtin_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_paper_quick_cli(tmp_path, capsys):
    out = tmp_path / "paper"
    rc = main(["paper", "-o", str(out), "--quick", "--estimators", "ekf", "-q"])
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    assert {e["experiment"] for e in doc["runs"]} == {"E1", "E2", "E3"}
    assert len(doc["runs"]) == (3 + 1 + 1) * 2
    for e in doc["runs"]:
        check_results_entry(e)
    e1 = [e for e in doc["runs"] if e["experiment"] == "E1"]
    assert all("vs_map_pose" in e["metrics"] and "vs_gnss" in e["metrics"] for e in e1)
    e3 = doc["summary"]["E3"]["ekf@sim:0"]
    assert e3["reduction_pct"] >= 90.0, e3
    assert e3["distance_m"] > 50.0
    assert {r["parameter"] for r in doc["sensitivity"]} == {"left_radius_rel", "gyro_bias_rad_s"}
    report = (out / "report.md").read_text()
    for heading in ("## E1", "## E2", "## E3", "## E4", "## Runtime", "## Where we differ"):
        assert heading in report
    assert "0.35" in report and "5.3" in report
    figures = {p.name for p in (out / "figures").glob("*.png")}
    assert {"e1_errors_vs_map_pose.png", "e1_errors_vs_gnss.png", "e2_coherency.png", "e3_calibration.png",
            "e3_trajectories_after_loss.png", "e3_errors.png", "e3_drift.png", "e4_left_radius.png",
            "e4_gyro_bias.png", "runtime.png"} <= figures
    assert (out / "config" / "robot.yaml").is_file()
    assert "drift" in capsys.readouterr().out


def test_e3_drift_reduction_smoother():
    (g,) = run_groups([GroupSpec("sim:0", builtin_scenario("e3_total_outage"),
                                 (RunSpec("smoother", True), RunSpec("smoother", False)), "E3")], workers=1)
    on, off = (c.metrics["outage"][-1]["drift_m"] for c in g.cases)
    assert 100 * (1 - on / off) >= 90.0, (on, off)


def test_odometry_sensitivity_grows_with_the_error():
    robot = load_robot_config()
    runs = odometry_sensitivity(open_log("sim:0"), robot)
    radius = {r.perturbation: r.final_position_m for r in runs if r.parameter == "left_radius_rel"}
    assert radius[0.0] < radius[0.01] and radius[0.0] < radius[-0.01]
    bias = {r.perturbation: r.final_position_m for r in runs if r.parameter == "gyro_bias_rad_s"}
    assert bias[0.0] < bias[0.001] and bias[0.0] < bias[-0.001]


def test_integrate_odometry_straight_line():
    t = np.linspace(0, 10, 101)
    w = np.full(t.size, 4.0)
    xy, yaw = integrate_odometry(t, w, w, 0.125, 0.125, 0.5, (0.0, 0.0, 0.0))
    assert xy[-1] == pytest.approx([5.0, 0.0]) and np.allclose(yaw, 0.0)

