"""The real-log skips: a clear reason per test, and one summary line for the session saying how to run them."""

from __future__ import annotations

import pytest

from tests.data_paths import SKIP_REASON, real_log_skip_summary, require


def _skipped(reason: str) -> pytest.TestReport:
    return pytest.TestReport("t.py::x", ("t.py", 1, "x"), {}, "skipped", ("t.py", 3, f"Skipped: {reason}"), "call")


def test_a_missing_log_skips_naming_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCBENCH_DATA", str(tmp_path))
    with pytest.raises(pytest.skip.Exception, match=f"{SKIP_REASON}: {tmp_path}/husky_test1.bag.*LOCBENCH_DATA"):
        require("husky_test1.bag")


def test_the_summary_counts_only_real_log_skips_and_says_how_to_run_them(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCBENCH_DATA", str(tmp_path))
    reports = [_skipped(f"{SKIP_REASON}: a.bag"), _skipped("iSAM2 once is enough"), _skipped(f"{SKIP_REASON}: b")]
    line = real_log_skip_summary(reports)
    assert line is not None and line.startswith("2 real-log test(s) skipped")
    assert str(tmp_path) in line and "LOCBENCH_DATA=" in line
    assert real_log_skip_summary(reports[1:2]) is None
    assert real_log_skip_summary([]) is None
