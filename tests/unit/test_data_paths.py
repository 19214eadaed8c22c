"""tests/data_paths: the suite's closing line on real-log skips."""

from __future__ import annotations

import pytest

from tests.data_paths import SKIP_REASON, require, skip_summary


def test_the_summary_counts_the_real_log_skips_and_says_how_to_run_them(monkeypatch, tmp_path):
    monkeypatch.setenv("LOCBENCH_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(pytest.skip.Exception) as skipped:
        require("husky_test1.bag")
    reason = str(skipped.value)
    assert reason.startswith(SKIP_REASON) and str(tmp_path / "nowhere" / "husky_test1.bag") in reason
    line = skip_summary([reason, "needs a display", reason, reason])
    assert line.startswith("3 real-log tests skipped: the shared logs are not in LOCBENCH_DATA=")
    assert "set LOCBENCH_DATA to the folder holding husky_test1.bag" in line
    assert skip_summary(["needs a display"]) is None
