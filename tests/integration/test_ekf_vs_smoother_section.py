"""The paper's "EKF against smoother" section: the smoothed column, lag trade-off, late, multipath and
unknown-heading tables, with plain statements computed from them."""

from __future__ import annotations

import json

import pytest

from compare.io.config import load_robot_config
from compare.report.differences import ekf_vs_smoother_lines, rows_document
from compare.studies.differences import run_differences


@pytest.fixture(scope="module")
def differences():
    # short logs: the section's wiring, not its numbers (the paper runs 60 s and 170 s)
    return run_differences("sim:9", load_robot_config(), log_s=20.0, multipath_log_s=20.0, lags=(0.5, 2.0))


def test_the_section_has_every_table_and_says_what_they_show(differences):
    smoother = [c for c in differences.lag_cases if c.estimator == "smoother"]
    assert [c.lag_s for c in smoother] == [0.5, 2.0]
    text = "\n".join(ekf_vs_smoother_lines(smoother[1:], differences, []))
    for heading in ("## EKF against smoother", "### Lag trade-off", "### Late measurements", "### Multipath",
                    "### Unknown heading"):
        assert heading in text
    assert "smoothed pos RMSE [m]" in text  # the smoothed column of the runs given
    assert "`apply`) costs" in text and "the RMSE of `replay`" in text
    assert "The EKF's heading converges after" in text
    assert differences.elapsed_s > 0
    late = rows_document(differences.late)
    assert json.dumps(late) and {r["policy"] for r in late} >= {"apply", "drop", "replay"}


def test_without_the_runs_the_section_says_how_to_get_them():
    text = "\n".join(ekf_vs_smoother_lines([], None))
    assert "## EKF against smoother" in text and "--ekf-vs-smoother" in text
