"""The online EKF step (issue 15): fast through the public ``step``, its warm-up measured apart, and its
estimates the filter's own (copies, equal to the offline path); the EKF's declared capabilities.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.sim.simulator import simulated_log
from fusion.config import LATE_POLICIES, ROBUST_KERNELS
from fusion.ekf import CAPABILITIES, Ekf, load_kernels
from fusion.errors import ConfigError
from fusion.state import GROUP_NAMES

CONFIG = load_robot_config()


@pytest.fixture(scope="module")
def ticks():
    log = simulated_log(0)
    return [(tk.t, list(tk.measurements)) for tk in tick_schedule(log, 60.0)][: 60 * 60]


def test_load_kernels_reports_the_warm_up_in_seconds():
    first = load_kernels()
    again = load_kernels()
    assert 0.0 <= again <= max(first, 0.5)
    assert again < 0.5  # loaded: a second call compiles nothing


def test_the_step_returns_copies_and_equals_the_offline_path(ticks):
    ekf = Ekf(CONFIG, backend="compiled")
    xs = []
    for t, ms in ticks[:600]:
        est = ekf.step(t, ms)
        xs.append(est.x.copy())
        est.x[:] = 1e9  # the caller owns what it got
        est.P[:] = 1e9
    offline = Ekf(CONFIG, backend="compiled").run_ticks(ticks[:600])
    np.testing.assert_array_equal(np.array(xs), offline.x)
    np.testing.assert_array_equal(ekf.x, offline.x[-1])


def test_the_online_step_retains_no_memory(ticks):
    """The step keeps nothing per call, not even on the caller's arrays (joining an array's buffer made numpy
    keep ~57 bytes of buffer info on every measurement value until it died: ~0.2 MB per 1000 ticks here)."""
    ekf = Ekf(CONFIG, backend="compiled")
    for t, ms in ticks[:100]:
        ekf.step(t, ms)
    live = ticks[100:1100]  # held, as a log holds its measurements
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for t, ms in live:
            ekf.step(t, ms)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    grown = {str(st.traceback): st.size_diff for st in after.compare_to(before, "lineno")
             if "fusion" in st.traceback[0].filename and st.size_diff > 0}
    assert sum(grown.values()) < 4096, grown


@pytest.mark.slow
def test_online_step_p50_is_a_few_microseconds(ticks):
    """p50 of the public step at 60 Hz with all four sources, best of three passes: below the old step's
    15 us (issue 15, measured loaded) even on a loaded machine, so a return of the old per-call costs
    (dispatch on many arguments, per-call allocation, eager innovation records) fails. The issue's
    5 us target on a quiet machine is what ``locbench bench`` reports."""
    load_kernels()
    ekf = Ekf(CONFIG, backend="compiled")
    clock = time.perf_counter_ns
    best = np.inf
    for _ in range(3):
        ekf.reset()
        for t, ms in ticks[:10]:
            ekf.step(t, ms)
        spent = np.empty(len(ticks) - 10)
        for i, (t, ms) in enumerate(ticks[10:]):
            start = clock()
            ekf.step(t, ms)
            spent[i] = clock() - start
        best = min(best, float(np.median(spent)) / 1e3)
    assert best <= 15.0, f"online step p50 {best:.2f} us"


# -- capabilities ------------------------------------------------------------------------------------------


def test_the_ekf_declares_everything_it_honours():
    assert CAPABILITIES.robust_kernels == frozenset(ROBUST_KERNELS)
    assert CAPABILITIES.late_policies == frozenset(LATE_POLICIES)
    assert CAPABILITIES.calibration_groups == frozenset(GROUP_NAMES)
    assert CAPABILITIES.options == {"corrected_without_absolute", "backend", "late_measurements", "history_s",
                                    "input_limits"}
    assert Ekf.capabilities is CAPABILITIES


@pytest.mark.parametrize("options", [{"bogus": 1}, {"backend": "gpu"}, {"late_measurements": "sometimes"},
                                     {"history_s": 0.0}, {"input_limits": 3.0}])
def test_an_unknown_option_or_value_is_a_config_error(options):
    with pytest.raises(ConfigError, match="ekf"):
        Ekf(CONFIG, **options)
