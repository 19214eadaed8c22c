"""`locbench paper --preset realistic`: E3 in the simulator's realistic world, every calibration subset."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from compare.cli.main import main
from fusion.state import ablation, calibration_label
from tests.integration.test_paper import tables

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def realistic_paper(tmp_path_factory):
    """`locbench paper --quick --preset realistic` for the EKF: (exit code, results.json, report.md, stdout)."""
    out = tmp_path_factory.mktemp("paper_realistic")
    capture = io.StringIO()
    with contextlib.redirect_stdout(capture):
        rc = main(["paper", "-o", str(out), "--quick", "--estimators", "ekf", "--preset", "realistic", "-q",
                   "--no-figures"])
    doc = json.loads((out / "results.json").read_text())
    return rc, doc, (out / "report.md").read_text(), capture.getvalue()


def test_every_calibration_subset_runs_in_the_realistic_world(realistic_paper):
    rc, doc, _report, stdout = realistic_paper
    assert rc == 0
    rows = doc["summary"]["E3_realistic"]
    assert [r["calibration"] for r in rows] == [calibration_label(g) for g in ablation()]
    assert {r["log"] for r in rows} == {"sim:0:main:realistic"}
    assert all(r["error"] is None and r["drift_m"] > 0 for r in rows)
    # the ideal world's E3 summary is the ideal log's alone, and the worlds differ
    assert list(doc["summary"]["E3"]) == ["ekf@sim:0"]
    assert rows[0]["drift_m"] != pytest.approx(doc["summary"]["E3"]["ekf@sim:0"]["drift_without_m"], rel=1e-3)
    assert "E3 in the realistic world" in stdout
    assert doc["metadata"]["presets"] == ["ideal", "realistic"]


def test_realistic_rows_are_the_runs_drifts_and_ratios(realistic_paper):
    _rc, doc, _report, _stdout = realistic_paper
    rows = doc["summary"]["E3_realistic"]
    runs = [r for r in doc["runs"] if r["experiment"] == "E3_REALISTIC"]
    assert len(runs) == len(rows) == len(ablation())
    for row, run in zip(rows, runs):
        outage = run["metrics"]["outage"][-1]
        assert row["drift_m"] == pytest.approx(outage["drift_m"], rel=1e-12)
        assert row["ratio_to_off"] == pytest.approx(row["drift_m"] / rows[0]["drift_m"], rel=1e-12)
    assert rows[0]["ratio_to_off"] == 1.0


def test_calibration_still_helps_in_the_realistic_world(realistic_paper):
    """The paper's default groups (radii and bias) at least halve the drift in a world the model does not
    describe (measured 0.30 with seed 0; the ideal world gives 0.07): a broken calibration fails this."""
    rows = {r["calibration"]: r for r in realistic_paper[1]["summary"]["E3_realistic"]}
    assert rows["radii+bias"]["ratio_to_off"] < 0.5
    assert rows["radii+bias+track"]["ratio_to_off"] < 0.5


def test_the_report_shows_the_realistic_table(realistic_paper):
    _rc, doc, report, _stdout = realistic_paper
    table = tables(report)["E3 in the realistic world (`--preset realistic`)"]
    rows = doc["summary"]["E3_realistic"]
    assert [(r[1], r[2]) for r in table] == [("ekf", r["calibration"]) for r in rows]
    for cells, row in zip(table, rows):
        assert cells[4] == f"{row['drift_m']:.3f}"
        assert cells[5] == f"{row['ratio_to_off']:.2f}"
