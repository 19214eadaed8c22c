"""compare.paper (reduced: --quick) and the README example."""

from __future__ import annotations

import contextlib
import io
import json
import re

import numpy as np
import pytest

from compare.cli.main import main
from compare.report.results import check_results_entry
from compare.studies.paper import integrate_odometry
from tests.data_paths import REPO

ROOT = REPO


#: the tests of the one `locbench paper --quick` run: one worker runs them, so the paper runs once
PAPER_RUN = pytest.mark.xdist_group("paper_quick")


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """`locbench paper --quick` for the EKF: (exit code, output folder, results.json, report.md, stdout)."""
    out = tmp_path_factory.mktemp("paper")
    capture = io.StringIO()
    with contextlib.redirect_stdout(capture):
        rc = main(["paper", "-o", str(out), "--quick", "--estimators", "ekf", "-q"])
    doc = json.loads((out / "results.json").read_text())
    return rc, out, doc, (out / "report.md").read_text(), capture.getvalue()


def tables(report: str) -> dict[str, list[list[str]]]:
    """The first table under each '## ' heading of a markdown report, as rows of cells (header row dropped)."""
    out: dict[str, list[list[str]]] = {}
    for section in report.split("\n## ")[1:]:
        heading, _, body = section.partition("\n")
        rows = [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
                for line in body.splitlines() if line.startswith("|")]
        if rows:
            header, separator, *data = rows
            assert len(separator) == len(header) and all(len(r) == len(header) for r in data), heading
            assert set("".join(separator)) == {"-"}, heading
            out[heading.split(":")[0]] = data
    return out


def shows(cell: str, value, digits: int) -> bool:
    """The report cell is the value with that many decimals (as compare.report.fmt writes it)."""
    if value is None:
        return cell == "-"
    if isinstance(value, bool):
        return cell == ("yes" if value else "no")
    return cell == f"{value:.{digits}f}"


@pytest.mark.slow
@PAPER_RUN
def test_paper_quick_cli_writes_everything(paper):
    rc, out, doc, report, printed = paper
    assert rc == 0
    assert {e["experiment"] for e in doc["runs"]} == {"E1", "E2", "E3"}
    assert len(doc["runs"]) == (3 + 1 + 1) * 2
    for e in doc["runs"]:
        check_results_entry(e)
        assert e["error"] is None
    e1 = [e for e in doc["runs"] if e["experiment"] == "E1"]
    assert all("vs_map_pose" in e["metrics"] and "vs_gnss" in e["metrics"] for e in e1)
    assert {r["parameter"] for r in doc["sensitivity"]} == {"left_radius_rel", "gyro_bias_rad_s"}
    for heading in ("## E1", "## E2", "## E3", "## E4", "## Runtime", "## Where we differ"):
        assert heading in report
    assert "## Failed runs" not in report
    figures = {p.name: p for p in (out / "figures").glob("*.png")}
    assert {"e1_errors_vs_map_pose.png", "e1_errors_vs_gnss.png", "e2_coherency.png", "e3_calibration.png",
            "e3_trajectories_after_loss.png", "e3_errors.png", "e3_drift.png", "e4_left_radius.png",
            "e4_gyro_bias.png", "runtime.png"} <= set(figures)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000 for p in figures.values())
    assert (out / "config" / "robot.yaml").is_file()
    v = doc["summary"]["E3"]["ekf@sim:0"]
    assert f"drift {v['drift_with_m']:.3f} m with estimation, {v['drift_without_m']:.2f} m without" in printed


@pytest.mark.slow
@PAPER_RUN
def test_paper_summary_is_computed_from_the_runs(paper):
    _, _, doc, _, _ = paper
    (on,) = [e for e in doc["runs"] if e["experiment"] == "E3" and e["calibration"]]
    (off,) = [e for e in doc["runs"] if e["experiment"] == "E3" and not e["calibration"]]
    v = doc["summary"]["E3"]["ekf@sim:0"]
    (w_on,), (w_off,) = on["metrics"]["outage"], off["metrics"]["outage"]
    assert (w_on["t0"], w_on["t1"]) == pytest.approx((220.0, 350.0), abs=0.02)
    assert v["drift_with_m"] == w_on["drift_m"] and v["drift_without_m"] == w_off["drift_m"]
    assert v["yaw_drift_with_deg"] == w_on["yaw_drift_deg"] and v["yaw_drift_without_deg"] == w_off["yaw_drift_deg"]
    assert v["distance_m"] == w_on["distance_m"] == w_off["distance_m"]
    assert v["reduction_pct"] == pytest.approx(100.0 * (1.0 - w_on["drift_m"] / w_off["drift_m"]), rel=1e-12)
    assert [(r["estimator"], r["calibration"]) for r in doc["summary"]["E2"]] == [("ekf", True), ("ekf", False)]


@pytest.mark.slow
@PAPER_RUN
def test_paper_report_shows_the_results(paper):
    """Every number of the E1-E4 tables of report.md is the one in results.json."""
    _, _, doc, report, _ = paper
    t = tables(report)
    assert set(t) >= {"E1", "E2", "E3", "E4", "Runtime"}
    paper_row, *ours = t["E3"]
    assert paper_row[:2] == ["paper (Yape, Niguarda)", "EKF"] and paper_row[3:5] == ["0.35", "5.3"]
    summary = doc["summary"]["E3"]
    assert len(ours) == len(summary)
    for row, v in zip(ours, summary.values()):
        assert row[:2] == [f"ours ({v['log']})", v["estimator"]]
        for cell, key, digits in zip(row[2:], ("distance_m", "drift_with_m", "drift_without_m", "reduction_pct",
                                                "yaw_drift_with_deg", "yaw_drift_without_deg"), (1, 3, 2, 1, 2, 2)):
            assert shows(cell, v[key], digits), (key, cell, v[key])

    labels = {"GNSS": "e1_gnss_only", "map pose": "e1_map_only", "both": "e1_both"}
    e1 = {(e["scenario"], e["calibration"]): e["metrics"] for e in doc["runs"] if e["experiment"] == "E1"}
    assert len(t["E1"]) == len(e1)
    for row in t["E1"]:
        m = e1[labels[row[0].split(" (")[0]], row[2] == "yes"]
        expected = [(m["vs_map_pose"]["position"]["median"], 3), (m["vs_map_pose"]["position"]["p95"], 3),
                    (m["vs_map_pose"]["yaw_deg"]["median"], 2), (m["vs_gnss"]["position"]["median"], 3),
                    (m["vs_gnss"]["position"]["p95"], 3), (m["position_rmse_m"], 3), (m["yaw_rmse_deg"], 2)]
        assert all(shows(cell, value, digits) for cell, (value, digits) in zip(row[3:], expected)), row

    assert len(t["E2"]) == len(doc["summary"]["E2"])
    for row, v in zip(t["E2"], doc["summary"]["E2"]):
        expected = [(v["estimator"], 0), (v["calibration"], 0), (v["final_distance_error_m"], 3),
                    (v["max_abs_distance_error_m"], 3), (v["final_yaw_error_deg"], 2),
                    (v["max_abs_yaw_error_deg"], 2), (v["distance_m"], 1)]
        assert row[0] == v["estimator"] and all(shows(c, x, d) for c, (x, d) in zip(row[1:], expected[1:])), row

    assert len(t["E4"]) == len(doc["sensitivity"])
    for row, r in zip(t["E4"], doc["sensitivity"]):
        assert row[:2] == [r["parameter"], r["label"]]
        assert shows(row[2], r["final_position_m"], 2) and shows(row[3], r["max_position_m"], 2)
        assert shows(row[4], r["final_yaw_unwrapped_deg"], 1)


@pytest.mark.slow
@PAPER_RUN
def test_paper_quick_results_show_the_papers_effects(paper):
    """Our figures (not the paper's constants) show what the paper claims. The 90 % E3 reduction over seeds
    is asserted in tests/integration/test_paper_claims.py; here, the seed-0 run of the command."""
    _, _, doc, _, _ = paper
    v = doc["summary"]["E3"]["ekf@sim:0"]
    # E3 (measured 0.31 m / 4.58 m, 0.60 / 12.1 deg over 71.3 m): estimation keeps the drift well below
    assert 60.0 < v["distance_m"] < 85.0  # the paper's loss covers about 70 m
    assert v["drift_with_m"] < 0.25 * v["drift_without_m"] and v["drift_without_m"] > 2.0
    assert v["yaw_drift_with_deg"] < 2.0 < v["yaw_drift_without_deg"]
    # E2 (measured 0.125 vs 0.217 m, 0.27 vs 11.1 deg): coherency holds with estimation, diverges without
    on, off = doc["summary"]["E2"]
    assert on["calibration"] and not off["calibration"]
    assert abs(on["final_distance_error_m"]) < 0.8 * abs(off["final_distance_error_m"])
    assert abs(on["final_yaw_error_deg"]) < 2.0 and abs(on["final_yaw_error_deg"]) < 0.25 * abs(off["final_yaw_error_deg"])
    # E1: every fused combination tracks the truth, GNSS only included (the paper: yaw median 1 deg)
    for e in doc["runs"]:
        if e["experiment"] == "E1" and e["calibration"]:
            assert e["metrics"]["position_rmse_m"] < 0.05 and e["metrics"]["yaw_rmse_deg"] < 1.0, e["scenario"]
    # E4: the end-point error grows with the size of the error on either side of the true value, and a
    # fraction of a percent (of a mrad/s) already moves it by metres
    for parameter, big in (("left_radius_rel", 10.0), ("gyro_bias_rad_s", 5.0)):
        final = {r["perturbation"]: r["final_position_m"] for r in doc["sensitivity"] if r["parameter"] == parameter}
        steps = sorted(final)
        assert len(steps) == 5 and steps[2] == 0.0
        assert final[0.0] < 1.0
        assert final[steps[0]] > final[steps[1]] > final[0.0] < final[steps[3]] < final[steps[4]], final
        assert min(final[steps[1]], final[steps[3]]) > big, final


def test_integrate_odometry_straight_line():
    t = np.linspace(0, 10, 101)
    w = np.full(t.size, 4.0)
    xy, yaw = integrate_odometry(t, w, w, 0.125, 0.125, 0.5, (0.0, 0.0, 0.0))
    assert xy[-1] == pytest.approx([5.0, 0.0]) and np.allclose(yaw, 0.0)

