"""The per-sample arrival array of a SourceSeries: optional, validated, kept by every log operation."""

from __future__ import annotations

import numpy as np
import pytest

from compare.log import Log, SourceSeries, crop_log
from compare.scenarios.operations import AddNoise, Latency, OperationContext
from fusion.errors import LogError


def series(arrival=None) -> SourceSeries:
    t = 10.0 + 0.1 * np.arange(50)
    return SourceSeries("gnss", "gnss", t, np.column_stack([t, -t]), t_arrival_s=arrival)


def test_arrival_defaults_to_the_stamps():
    s = series()
    assert s.t_arrival_s is None
    np.testing.assert_array_equal(s.arrival, s.t)
    assert s.measurement(3).t_arrival is None and s.measurement(3).arrival == s.t[3]


def test_arrival_is_validated():
    with pytest.raises(LogError, match="source 'gnss': arrival times of shape"):
        series(np.zeros(3))
    bad = 10.0 + 0.1 * np.arange(50)
    bad[4] = np.nan
    with pytest.raises(LogError, match="non-finite arrival"):
        series(bad)


def test_select_crop_and_measurements_keep_each_samples_arrival():
    s = series(10.5 + 0.1 * np.arange(50))
    kept = s.select(np.arange(50) % 3 == 0)
    np.testing.assert_allclose(kept.arrival - kept.t, 0.5)
    assert kept.measurement(2).t_arrival == pytest.approx(kept.t[2] + 0.5)
    log = Log("x", {"gnss": s})
    cropped = crop_log(log, 2.0).source("gnss")
    np.testing.assert_allclose(cropped.arrival - cropped.t, 0.5)
    assert len(cropped) == 21
    moved = s.with_arrival(None)
    assert moved.t_arrival_s is None and np.array_equal(moved.t, s.t)


def test_scenario_operations_keep_arrival():
    s = series(10.5 + 0.1 * np.arange(50))
    log = Log("x", {"gnss": s})
    ctx = OperationContext(10.0, 15.0, np.random.default_rng(0))
    noisy = AddNoise(("gnss",), sigma=(0.1,)).apply(log, ctx).source("gnss")
    np.testing.assert_array_equal(noisy.t_arrival_s, s.t_arrival_s)
    # latency shifts stamps only (merge of h_sim into main's semantics, tests/test_arrival.py): each sample
    # keeps the arrival it had
    late = Latency(("gnss",), delay_s=0.2, jitter_s=0.05).apply(log, OperationContext(10.0, 15.0,
                                                                                    np.random.default_rng(1)))
    late = late.source("gnss")
    np.testing.assert_allclose(np.sort(late.arrival), np.sort(s.arrival), atol=1e-12)
    assert np.all(late.t - s.t >= 0.2) and np.all(late.t - s.t < 0.25)
