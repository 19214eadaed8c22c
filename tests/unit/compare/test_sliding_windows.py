"""Sliding outage windows: where they start, and the statistics of drift with and without calibration."""

from __future__ import annotations

import numpy as np
import pytest

from compare.log import Log, SourceSeries
from compare.studies.windows import WindowDrift, WindowSpec, summarize_windows, window_starts
from fusion.errors import ConfigError


def _log(gap=None, duration=400.0):
    t = np.arange(0.0, duration, 0.4)
    if gap is not None:
        t = t[(t < gap[0]) | (t > gap[1])]
    enc = np.arange(0.0, duration, 0.1)
    return Log("l", {"gnss": SourceSeries("gnss", "gnss", t, np.zeros((t.size, 2))),
                     "encoders": SourceSeries("encoders", "encoders", enc, np.zeros((enc.size, 2)))})


def test_starts_every_step_while_the_source_brackets_the_window():
    spec = WindowSpec(130.0, 20.0)
    assert window_starts(_log(), spec) == [20.0 * k for k in range(1, 14)]  # 260 + 130 = 390 <= 399.6
    # no fix from 100 s to 160 s: a window needs a fix within 5 s before its start and after its end, so one
    # may contain the gap (100 s) but neither start in it (120, 140, 160 s) nor end in it (20 s: ends at 150)
    starts = window_starts(_log(gap=(100.0, 160.0)), spec)
    assert starts == [40.0, 60.0, 80.0, 100.0] + [20.0 * k for k in range(9, 14)]


def test_spec_parsing_and_errors():
    assert WindowSpec.parse("130:20") == WindowSpec(130.0, 20.0)
    with pytest.raises(ConfigError, match="--sliding-windows"):
        WindowSpec.parse("130")
    with pytest.raises(ConfigError, match="step_s"):
        WindowSpec(130.0, 0.0)
    enc = np.arange(0.0, 10.0, 0.1)
    with pytest.raises(ConfigError, match="absolute source"):
        window_starts(Log("x", {"encoders": SourceSeries("encoders", "encoders", enc, np.zeros((enc.size, 2)))}),
                      WindowSpec())


def test_summary_splits_at_the_tuning_end_and_pairs_windows():
    drifts = []
    for s, on, off in ((20, 1.0, 2.0), (40, 3.0, 2.0), (200, 1.0, 4.0), (220, 6.0, 2.0), (240, 2.0, 2.0)):
        drifts += [WindowDrift("l", s, "ekf", "radii+bias", on, 50.0), WindowDrift("l", s, "ekf", "off", off, 50.0)]
    drifts.append(WindowDrift("l", 260, "ekf", "off", 1.0, 50.0))  # its calibrated run failed: not paired
    drifts.append(WindowDrift("l", 260, "ekf", "radii+bias", None, None))
    (summary,) = summarize_windows(drifts, tuning_end_s=220.0)
    assert (summary.log, summary.estimator) == ("l", "ekf")
    s = summary.subsets
    assert s["all"].windows == 6 and s["inside_tuning"].windows == 3 and s["after_tuning"].windows == 3
    assert s["all"].ratio_to_off["radii+bias"].n == 5
    assert s["all"].ratio_to_off["radii+bias"].median == pytest.approx(1.0)   # 0.5, 1.5, 0.25, 3, 1
    assert s["inside_tuning"].ratio_to_off["radii+bias"].median == pytest.approx(0.5)
    assert s["after_tuning"].ratio_to_off["radii+bias"].median == pytest.approx(2.0)
    assert s["after_tuning"].drift_m["off"].median == pytest.approx(2.0)
    assert s["all"].drift_m["radii+bias"].max == pytest.approx(6.0)
    # the JSON form keeps the nesting results.json has always had
    assert summary.to_dict()["all"]["ratio_to_off"]["radii+bias"]["median"] == pytest.approx(1.0)


def test_calibrate_option_and_ablation_subsets():
    from fusion.state import ablation, calibration_label, parse_calibrate

    assert parse_calibrate("bias,radii") == ("radii", "bias")
    assert parse_calibrate("all") == ("radii", "bias", "track")
    assert parse_calibrate("none") == ()
    assert parse_calibrate(None) is None
    with pytest.raises(ConfigError, match="--calibrate: unknown calibration group 'wheels'"):
        parse_calibrate("radii,wheels")
    subsets = ablation()
    assert len(subsets) == 8 and subsets[0] == () and subsets[-1] == ("radii", "bias", "track")
    assert len(set(subsets)) == 8
    assert [calibration_label(s) for s in subsets[:2]] == ["off", "radii"]
    assert calibration_label(True) == "on" and calibration_label(("radii", "track")) == "radii+track"
