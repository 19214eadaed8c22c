"""Soak, short version (6 minutes of log in 1-minute laps): no NaN, SPD covariances, bounded memory.
The full hour, with the per-tick time check, is ``locbench soak`` (a benchmark, not a test)."""

from __future__ import annotations

import numpy as np
import pytest

from compare.report.runtime import soak_table
from compare.sim.route import long_route
from compare.sim.simulator import simulate
from compare.studies.soak import soak, soak_log

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("soak")]  # one worker: the soak runs once
DURATION_S, WINDOW_S = 360.0, 60.0


@pytest.fixture(scope="module")
def results():
    # in this process (isolate=False) to stay fast: the log is built once and shared. The EKF's kernels
    # are loaded first: compiling them is the warm-up, not growth of a running filter
    from fusion.ekf import load_kernels

    load_kernels()
    return soak(("ekf", "smoother", "dead-reckoning", "generic-ekf"), DURATION_S, WINDOW_S, isolate=False)


@pytest.mark.parametrize("index", range(4))
def test_soak_checks(results, index):
    r = results[index]
    assert abs(r["ticks"] - DURATION_S * 60) <= 2
    assert r["nonfinite_ticks"] == 0
    assert r["spd_checks"] >= DURATION_S - 1 and r["spd_failures"] == 0
    assert r["peak_rss_bytes"] >= r["rss_end_bytes"] > 0
    assert r["checks"]["memory_bounded"], (r["rss_growth_bytes"], r["retained_output_growth_bytes"])
    # per-tick time stability is measured and reported (r["checks"]["time_stable"]) but not asserted:
    # a timed check fails on a loaded machine; `locbench soak` is the benchmark that judges it
    assert set(r["checks"]) >= {"time_stable", "memory_bounded"}


def test_smoother_window_does_not_grow(results):
    r = results[1]
    assert r["estimator"] == "smoother"
    assert r["live_states_first_window"] is not None
    assert r["live_states_end"] <= r["live_states_first_window"] + 2


def test_table(results):
    table = soak_table(results)
    assert table.count("\n") == 1 + len(results) and "ekf" in table


def test_long_run_laps_and_unchanged_main_run():
    route = long_route(3600.0, 600.0)
    assert route.duration_s >= 3600.0
    lap = len(route.segments) // 6
    assert abs(sum(s.duration_s for s in route.segments[:lap]) - 600.0) < 1e-9
    log = soak_log(0, 90.0, 30.0)
    assert 89.9 < log.duration_s <= 90.0 and log.reference is not None
    assert log.metadata["run"] == "long"
    # the main run is untouched by the long run (same seed stream, same length)
    main = simulate(0, "main")
    assert 419 < main.duration_s < 421
    assert np.isfinite(main.truth).all()
