"""The online EKF step (issue 15): fast through the public ``step``, its warm-up measured apart, and its
estimates the filter's own (copies, equal to the offline path); the EKF's declared capabilities.
"""

from __future__ import annotations

import sys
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
from tests.clocks import FakeClock

CONFIG = load_robot_config()


@pytest.fixture(scope="module")
def ticks():
    log = simulated_log(0)
    return [(tk.t, list(tk.measurements)) for tk in tick_schedule(log, 60.0)][: 60 * 60]


def _compiled_signatures() -> dict[str, int]:
    """How many machine-code specializations every numba kernel of fusion holds."""
    from numba.core.dispatcher import Dispatcher

    return {f"{name}.{attr}": len(obj.signatures) for name, module in list(sys.modules.items())
            if name.split(".")[0] == "fusion" for attr, obj in vars(module).items() if isinstance(obj, Dispatcher)}


def test_load_kernels_loads_every_kernel_once_and_reports_seconds():
    load_kernels()
    loaded = _compiled_signatures()
    assert sum(loaded.values()) > 0  # the EKF's kernels, compiled or loaded from the cache
    clock = FakeClock(read_cost_ns=250_000_000)
    assert load_kernels(clock.seconds) == 0.25  # the clock's two reads, in seconds
    assert clock.reads == 2
    assert _compiled_signatures() == loaded  # loaded: a second call compiles nothing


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


def test_the_online_step_stays_on_its_fast_path(ticks, monkeypatch):
    """Every tick of a log with all four sources is one compiled call: no general (Python) packing or step, no
    innovation records unless they are read. A return of the old per-call costs fails here on any machine; the
    step's time itself is what ``locbench bench`` reports (a timed assertion fails on a loaded machine)."""
    calls = dict.fromkeys(("_pack_general", "_step_general", "_online", "_compiled_records"), 0)
    for name in calls:
        original = getattr(Ekf, name)

        def counted(self, *args, _name=name, _original=original, **kwargs):
            calls[_name] += 1
            return _original(self, *args, **kwargs)
        monkeypatch.setattr(Ekf, name, counted)
    ekf = Ekf(CONFIG, backend="compiled")
    for t, ms in ticks[:10]:  # the first ticks initialize the filter (the general path)
        ekf.step(t, ms)
    calls.update(dict.fromkeys(calls, 0))
    sources = set()
    for t, ms in ticks[10:1210]:
        ekf.step(t, ms)
        sources.update(m.source for m in ms)
    assert sources == {"encoders", "gyro", "gnss", "map_pose"}
    assert calls == dict.fromkeys(calls, 0)
    assert ekf.last_innovations and calls["_compiled_records"] == 1  # built when read, once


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
