"""The baseline file and its verdicts (tests/regression_baseline.py); no real log needed."""

from __future__ import annotations

import math

import pytest

from tests import real_log_figures
from tests.regression_baseline import BASELINE_FILE, Entry, entry_from_mapping, load_baseline, render, rounded


def entry(better="lower", tolerance=None, value=10.0):
    return Entry("x.y_m", "a figure [m]", "g", value, tolerance or {"rel": 0.05}, better)


@pytest.mark.parametrize("better, measured, kind", [
    ("lower", 10.4, "ok"), ("lower", 9.6, "ok"), ("lower", 10.6, "regression"), ("lower", 9.4, "improvement"),
    ("higher", 10.6, "improvement"), ("higher", 9.4, "regression"),
    ("none", 10.6, "regression"), ("none", 9.4, "regression"), ("none", 10.49, "ok"),
    ("lower", math.nan, "regression"), ("lower", -math.inf, "regression"),
])
def test_verdicts(better, measured, kind):
    verdict = entry(better).check(measured)
    assert verdict.kind == kind, verdict.message
    assert verdict.ok == (kind != "regression")
    assert "x.y_m" in verdict.message and "a figure" in verdict.message


def test_absolute_tolerance():
    e = entry("none", {"abs": 0.5}, value=0.0)
    assert e.check(0.5).kind == "ok" and e.check(-0.51).kind == "regression"


def test_render_and_load_round_trip(tmp_path):
    entries = {"b.fig": entry("higher", {"abs": 0.25}), "a.fig": Entry("a.fig", 'quotes " and: colons', "g2",
                                                                        0.0123456, {"rel": 0.1}, "none")}
    path = tmp_path / "baseline.yaml"
    path.write_text(render(entries))
    loaded = load_baseline(path)
    assert list(loaded) == ["a.fig", "b.fig"]  # sorted: a stable file
    assert loaded["a.fig"] == Entry("a.fig", 'quotes " and: colons', "g2", 0.01235, {"rel": 0.1}, "none")
    assert loaded["b.fig"] == Entry("b.fig", "a figure [m]", "g", 10.0, {"abs": 0.25}, "higher")


def test_rounding_keeps_four_significant_digits():
    assert rounded(16.4404) == 16.44 and rounded(0.034046) == 0.03405 and rounded(1234.56) == 1235.0


@pytest.mark.parametrize("data, words", [
    ({"what": "w", "group": "g", "value": 1.0, "tolerance": {"rel": 0.1}}, "better"),
    ({"what": "w", "group": "g", "value": 1.0, "tolerance": {"pct": 5}, "better": "lower"}, "tolerance"),
    ({"what": "w", "group": "g", "value": 1.0, "tolerance": {"rel": -0.1}, "better": "lower"}, "tolerance"),
    ({"what": "w", "group": "g", "value": 1.0, "tolerance": {"rel": 0.1}, "better": "smaller"}, "better"),
    ({"what": "w", "group": "g", "value": "1", "tolerance": {"rel": 0.1}, "better": "lower"}, "value"),
])
def test_malformed_entries_are_rejected(data, words):
    with pytest.raises(ValueError, match=words):
        entry_from_mapping("fig", data, "file.yaml")


def test_committed_baseline_is_as_the_update_command_writes_it():
    """Every entry is well formed, names a known group, and the file is byte for byte what
    ``python tests/update_baselines.py`` writes for it (so hand edits show up as such)."""
    entries = load_baseline()
    assert entries
    assert {e.group for e in entries.values()} == set(real_log_figures.GROUPS)
    assert BASELINE_FILE.read_text() == render(entries)
