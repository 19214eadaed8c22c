"""The arithmetic of ``locbench bench`` on a fake clock: every reading costs READ_NS and nothing else moves
time, so every step is READ_NS long and every mean, percentile, real-time factor and ratio is exact."""

from __future__ import annotations

import numpy as np
import pytest

from compare.log import crop_log
from compare.open_log import open_log
from compare.studies.bench import BenchEntry, _callback_shares, bench_ratios, run_bench
from tests.clocks import FakeClock

READ_NS = 2_000  # one clock reading: the step between two readings takes 2 us
REPEATS = 2


@pytest.fixture(scope="module")
def bench(robot):
    log = crop_log(open_log("sim:0", robot_config=robot), 5.0)
    return run_bench(log, robot, ["ekf", "ekf-online", "dead-reckoning"], repeats=REPEATS,
                     clock_ns=FakeClock(read_cost_ns=READ_NS))


def test_a_per_tick_configuration_reports_the_runners_step_times(bench):
    K = bench.ticks
    for name in ("ekf-online", "dead-reckoning"):
        entry = bench.entries[name]
        assert entry.ticks == K and entry.step_time_us == {"mean": 2.0, "p50": 2.0, "p99": 2.0, "max": 2.0}
        assert entry.realtime_factor == pytest.approx(entry.duration_s / (K * READ_NS / 1e9), rel=1e-12)
        assert entry.extra["runs_mean_us"] == [2.0] * REPEATS
        # the warm-up pass: the first WARMUP_TICKS ticks, between two readings
        assert entry.extra["warmup_s"] == pytest.approx(READ_NS / 1e9, rel=1e-12)


def test_the_offline_path_is_its_median_total_over_the_ticks(bench):
    K, entry = bench.ticks, bench.entries["ekf"]
    assert entry.step_time_us == {"mean": pytest.approx(READ_NS / 1e3 / K, rel=1e-12), "p50": None, "p99": None,
                                  "max": None}
    assert entry.extra["runs_total_s"] == [READ_NS / 1e9] * REPEATS
    assert entry.realtime_factor == pytest.approx(entry.duration_s / (READ_NS / 1e9), rel=1e-12)
    assert entry.extra["warmup_s"] == pytest.approx(READ_NS / 1e9, rel=1e-12)  # two readings around the warm-up


def _timed(name: str, mean_us: float, p50_us: float | None) -> BenchEntry:
    return BenchEntry(name, "", 10, 1.0, {"mean": mean_us, "p50": p50_us, "p99": None, "max": None}, 1.0)


def test_the_ratios_divide_the_first_named_time_by_the_second(bench):
    assert bench.ratios["ekf_vs_filterpy"] is None and bench.ratios["ekf_vs_ekf_numpy"] is None  # not run
    assert bench.duration_s == pytest.approx(5.0, abs=1 / 60) and bench.rate_hz == 60.0
    entries = {e.name: e for e in (_timed("ekf", 2.0, None), _timed("ekf-online", 4.0, 3.0),
                                   _timed("filterpy-ekf", 40.0, 12.0), _timed("ekf-numpy", 50.0, 45.0))}
    assert bench_ratios(entries) == {"ekf_vs_filterpy": 20.0, "ekf_online_vs_filterpy": 10.0,
                                     "ekf_online_vs_filterpy_p50": 4.0, "ekf_online_vs_filterpy_mean": 10.0,
                                     "ekf_vs_ekf_numpy": 25.0, "ekf_vs_filterpy_median_tick": 6.0}
    assert bench_ratios({"ekf": entries["ekf"]})["ekf_vs_filterpy"] is None


def test_the_smoothers_shares_split_its_step_time():
    stats = {"callback_s": 0.25, "gtsam_in_update_s": 0.5, "query_s": 0.125, "callbacks": 10}
    d = _callback_shares(stats, np.full(4, 250_000_000))  # 1 s of steps
    assert d["step_total_s"] == 1.0 and d["callbacks"] == 10
    assert (d["callback_share"], d["gtsam_in_update_share"], d["python_other_share"]) == (0.25, 0.5, 0.125)
    assert _callback_shares(stats, np.zeros(0))["callback_share"] is None
