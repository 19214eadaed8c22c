"""The harness's one way to run a case (run_case / run_log), the estimator registry and the capability protocols."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from compare.estimators import (
    ENTRIES,
    ESTIMATOR_NAMES,
    OFFLINE_NAMES,
    REGISTRY,
    RUNNABLE_NAMES,
    estimator_entry,
    make_estimator,
)
from compare.harness.case import case_config, prepare_case, primary_reference, run_case, run_log
from compare.harness.comparison import comparison_runs
from compare.log import crop_log
from compare.open_log import open_log
from compare.scenarios.scenario import NOMINAL, builtin_scenario
from compare.studies.windows import WindowSpec, absolute_source_names, window_scenario
from fusion.errors import ConfigError
from fusion.types import HasGraphStats, HasInnovations, SmoothedTrajectory, Smooths
from tests.clocks import FakeClock

SHORT_S = 20.0


@pytest.fixture(scope="module")
def short_log(robot):
    return crop_log(open_log("sim:0", robot_config=robot), SHORT_S)


# -- the registry ------------------------------------------------------------------------------------------


def test_the_registry_names_every_compared_estimator_once():
    assert ESTIMATOR_NAMES == ("ekf", "smoother", "smoother-batch", "dead-reckoning", "generic-ekf")
    assert set(REGISTRY) == {*ESTIMATOR_NAMES, "filterpy-ekf", "smoother-offline"} and REGISTRY["filterpy-ekf"].peer
    assert OFFLINE_NAMES == ("smoother-offline",) and REGISTRY["smoother-offline"].offline
    assert RUNNABLE_NAMES == ESTIMATOR_NAMES + OFFLINE_NAMES
    assert "offline optimum" in REGISTRY["smoother-offline"].display_name
    assert len({e.label for e in ENTRIES}) == len(ENTRIES)
    colours = [c for e in ENTRIES for c in (e.colour, e.colour_off)]
    assert len(set(colours)) == len(colours), "every estimator and calibration setting has its own colour"


def test_the_filterpy_peer_lives_in_baselines():
    entry = estimator_entry("filterpy-ekf")
    assert entry.module == "baselines.filterpy_ekf" and entry.class_name == "FilterpyEkf"


def test_importing_the_registry_needs_neither_gtsam_nor_filterpy():
    code = ("import sys, compare.estimators, compare.harness.case, compare.harness.comparison; "
            "print(sorted(m for m in ('gtsam', 'filterpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_an_unknown_estimator_names_the_known_ones(robot):
    with pytest.raises(ConfigError, match="unknown estimator 'kalman'; known: ekf, smoother"):
        make_estimator("kalman", robot)


@pytest.mark.parametrize("name, can", [("ekf", True), ("smoother", True), ("smoother-batch", True),
                                       ("dead-reckoning", False), ("generic-ekf", False)])
def test_whether_an_estimator_can_calibrate(name, can):
    assert estimator_entry(name).can_calibrate is can


def test_an_estimator_that_cannot_calibrate_runs_once_with_calibration_off():
    runs = comparison_runs(["ekf", "dead-reckoning", "generic-ekf"], "both")
    assert [(r.estimator, r.calibration) for r in runs] == [
        ("ekf", True), ("ekf", False), ("dead-reckoning", False), ("generic-ekf", False)]
    assert [(r.estimator, r.calibration) for r in comparison_runs(["dead-reckoning"], "on")] == [
        ("dead-reckoning", False)]


# -- the capability protocols ------------------------------------------------------------------------------


def test_estimators_declare_their_abilities_through_the_protocols(robot):
    ekf, dr = make_estimator("ekf", robot), make_estimator("dead-reckoning", robot)
    assert isinstance(ekf, HasInnovations) and not isinstance(ekf, Smooths) and not isinstance(ekf, HasGraphStats)
    assert not isinstance(dr, HasInnovations) and not isinstance(dr, Smooths)
    smoother = make_estimator("smoother", robot)
    assert isinstance(smoother, Smooths) and isinstance(smoother, HasGraphStats)
    assert smoother.window_states == 0 and smoother.graph_stats is None  # before the first tick


# -- run_case ----------------------------------------------------------------------------------------------


def test_the_config_is_restricted_to_the_sources_present(robot, short_log):
    scenario = builtin_scenario("e1_gnss_only")  # map_pose withheld
    inputs = scenario.apply(short_log)
    config, estimator_config = case_config("ekf", robot, inputs)
    assert "map_pose" in config.sources and "map_pose" not in estimator_config.sources
    assert set(estimator_config.sources) == {n for n, s in inputs.sources.items() if len(s)} & set(config.sources)
    off, _ = case_config("dead-reckoning", robot, inputs)
    assert off.estimator.calibrate == ()
    with pytest.raises(ConfigError, match="dead-reckoning cannot calibrate"):
        case_config("dead-reckoning", robot, inputs, calibration=True)


def test_the_primary_reference_is_ground_truth_else_a_withheld_source_gnss_first(short_log, caplog):
    assert primary_reference(short_log, NOMINAL) == (short_log.reference, True)
    no_truth = dataclasses.replace(short_log, reference=None)
    both = dataclasses.replace(NOMINAL, name="both_withheld", withheld=("map_pose", "gnss"))
    ref, independent = primary_reference(no_truth, both)
    assert ref.name == "gnss" and independent
    ref, independent = primary_reference(no_truth, builtin_scenario("e1_gnss_only"))
    assert ref.name == "map_pose" and independent
    with caplog.at_level("WARNING"):
        ref, independent = primary_reference(no_truth, NOMINAL)
    assert ref.name == "gnss" and not independent and "FUSED" in caplog.text


def test_no_fused_source_warning_when_the_outage_windows_withhold_it(short_log, caplog):
    """A sliding window withholds every absolute source inside it: its drift is read against samples the
    estimator never had, so the FUSED warning, true of a run that fuses its reference throughout, stays quiet."""
    no_truth = dataclasses.replace(short_log, reference=None)
    window = window_scenario(5.0, WindowSpec(duration_s=10.0, step_s=5.0), absolute_source_names(no_truth))
    with caplog.at_level("WARNING"):
        ref, independent = primary_reference(no_truth, window)
    assert ref.name == "gnss" and not independent and "FUSED" not in caplog.text


def test_run_log_scores_against_the_primary_reference(robot, short_log):
    no_truth = dataclasses.replace(short_log, reference=None)
    both = dataclasses.replace(NOMINAL, name="both_withheld", withheld=("map_pose", "gnss"))
    done = run_log(no_truth, "dead-reckoning", robot, both)
    assert done.calibration == () and set(done.estimator_config.sources) == {"encoders", "gyro"}
    m = done.metrics
    assert m.reference == "source:gnss" and m.reference_independent
    assert m.position_rmse_m > 0 and set(m.vs) == {"gnss", "map_pose"}
    assert done.run.x.shape == (done.run.t.size, done.estimator_config.layout.dim)


def test_every_estimator_of_a_case_sees_the_same_ticks(robot, short_log):
    case = prepare_case(short_log, robot, builtin_scenario("e3_total_outage"))
    a = run_case("ekf", case, robot, calibration=True)
    b = run_case("generic-ekf", case, robot)
    assert np.array_equal(a.run.t, b.run.t) and a.run.t.size == len(case.ticks)
    assert a.metrics.ticks == b.metrics.ticks == len(case.ticks)
    assert a.calibrated and not b.calibrated


def test_a_smoother_case_carries_its_smoothed_trajectory(robot, short_log):
    done = run_case("smoother", prepare_case(crop_log(short_log, 8.0), robot), robot)
    smoothed = done.run.smoothed
    assert isinstance(smoothed, SmoothedTrajectory) and len(smoothed) > 0
    assert smoothed.x.shape == (len(smoothed), done.run.x.shape[1])
    assert np.all(np.diff(smoothed.t) > 0)


# -- honest runtime: the warm-up pass, shared identical groups ------------------------------------------------


def test_the_warm_up_pass_is_timed_apart_and_changes_no_estimate(robot, short_log):
    from compare.harness.runner import WARMUP_TICKS, run_estimator, tick_schedule

    ticks = tick_schedule(short_log, robot.estimator.rate_hz)[:300]
    warm = run_estimator(make_estimator("ekf", robot), short_log, ticks)
    # no tick pass, but the EKF's compiled kernels still compile before the clock starts
    cold = run_estimator(make_estimator("ekf", robot), short_log, ticks, warmup_ticks=0)
    plain = run_estimator(make_estimator("generic-ekf", robot), short_log, ticks, warmup_ticks=0)
    assert warm.warmup_s > 0 and cold.warmup_s is not None and WARMUP_TICKS < len(ticks)
    assert plain.warmup_s is None  # nothing compiled, no tick pass: no warm-up at all
    assert warm.step_ns.size == cold.step_ns.size == len(ticks)  # the pass is not in the step times
    assert np.array_equal(warm.x, cold.x) and np.array_equal(warm.P, cold.P)


def test_a_step_time_is_the_call_alone_not_the_freeing_of_the_last_estimate(robot, short_log):
    """The clock brackets ``step``: its own work is in the time, the freeing of the previous tick's estimate
    (which rebinding the loop's variable would do inside the next interval) is not. A fake clock: each step
    "takes" 1 us (every 10th 1 ms), the freeing of each estimate 2 ms."""
    from compare.harness.runner import run_estimator, tick_schedule
    from compare.metrics.runtime import runtime_stats
    from fusion.types import Estimate

    clock = FakeClock()

    class SlowToFree(Estimate):
        def __del__(self):
            clock.advance(2_000_000)

    class Wrapped:
        """The EKF, each estimate returned as one whose freeing takes 2 ms, every 10th step itself 1 ms."""

        def __init__(self, inner):
            self.inner, self.name, self.k = inner, "slow-to-free", 0

        def reset(self):
            self.inner.reset()
            self.k = 0

        @property
        def initialized_at_s(self):
            return self.inner.initialized_at_s

        def step(self, t, measurements):
            est = self.inner.step(t, measurements)
            self.k += 1
            clock.advance(1_000_000 if self.k % 10 == 0 else 1_000)
            return SlowToFree(est.t, est.x, est.P)

    ticks = tick_schedule(short_log, robot.estimator.rate_hz)[:60]
    run = run_estimator(Wrapped(make_estimator("ekf", robot)), short_log, ticks, clock_ns=clock)
    slow = np.arange(len(ticks)) % 10 == 9
    np.testing.assert_array_equal(run.step_ns[slow], 1_000_000)  # the step's own time is measured
    np.testing.assert_array_equal(run.step_ns[~slow], 1_000)  # the 2 ms freeing is not
    every_tick_s = (6 * 1e-3 + 54 * 1e-6) + 60 * 2e-3  # the steps and the freeing of all 60 estimates
    assert run.warmup_s == pytest.approx(every_tick_s, rel=1e-12)  # the warm-up pass: 60 ticks, freed as it goes
    assert run.wall_s == pytest.approx(every_tick_s, rel=1e-12)
    stats = runtime_stats(run.step_ns, run.duration_s)
    assert (stats.p50_us, stats.max_us, stats.total_step_s) == pytest.approx((1.0, 1000.0, 6.054e-3), rel=1e-12)


def test_warmup_s_is_reported_beside_the_step_times(robot, short_log):
    m = run_case("dead-reckoning", prepare_case(short_log, robot), robot).metrics
    d = m.to_dict()
    assert d["warmup_s"] == m.warmup_s > 0 and "warmup_s" not in d["step_time_us"]
    assert d["score_warmup_s"] == 5.0  # the seconds of log left out of the accuracy statistics


def test_paper_runs_e1_both_and_e2_once():
    from compare.studies.paper import identical_groups, paper_groups

    specs = paper_groups((0,), ("ekf",))
    names = [g.scenario.name for g in specs]
    assert names == ["e3_total_outage", "e1_gnss_only", "e1_map_only", "e1_both", "e2_all_sources"]
    assert identical_groups(specs) == {4: 3}
    two_seeds = paper_groups((0, 1), ("ekf",))
    assert identical_groups(two_seeds) == {4: 3, 9: 8}  # never across logs


def test_the_realistic_preset_adds_e3_with_every_calibration_subset_after_the_ideal_groups():
    from compare.studies.paper import E3_REALISTIC, check_presets, paper_groups
    from fusion.state import ablation

    specs = paper_groups((0, 1), ("ekf", "dead-reckoning"), presets=("realistic",))
    ideal = paper_groups((0, 1), ("ekf", "dead-reckoning"))
    assert [(g.log, g.scenario.name) for g in specs[: len(ideal)]] == [(g.log, g.scenario.name) for g in ideal]
    extra = specs[len(ideal):]
    assert [(g.log, g.scenario.name, g.experiment) for g in extra] == [
        ("sim:0:main:realistic", "e3_total_outage", E3_REALISTIC), ("sim:1:main:realistic", "e3_total_outage",
                                                                    E3_REALISTIC)]
    # every subset for the EKF; dead reckoning cannot calibrate: once, off
    assert [(r.estimator, r.calibration) for r in extra[0].runs] == (
        [("ekf", groups) for groups in ablation()] + [("dead-reckoning", False)])
    assert check_presets(("realistic", "ideal")) == ("ideal", "realistic")
    with pytest.raises(ConfigError, match="'wet'"):
        check_presets(("wet",))


def test_a_report_says_whether_its_runs_shared_the_cores():
    from compare.harness.comparison import parallel_note

    assert "2 parallel worker processes" in parallel_note({"parallel": True, "workers": 2})
    assert "one at a time" in parallel_note({"parallel": False, "workers": 2})


def test_a_run_without_innovation_records_keeps_the_same_trajectory(robot, short_log):
    from compare.harness.runner import run_estimator, tick_schedule

    ticks = tick_schedule(short_log, robot.estimator.rate_hz)
    full = run_estimator(make_estimator("ekf", robot), short_log, ticks)
    lean = run_estimator(make_estimator("ekf", robot), short_log, ticks, innovations=False)
    assert len(full.innovations) > len(ticks) // 2  # once initialized, every tick fuses the encoders
    assert lean.innovations == []
    assert np.array_equal(full.x, lean.x) and np.array_equal(full.P, lean.P) and lean.x.shape == (len(ticks), 8)


def test_the_bench_times_its_runs_without_innovation_records(monkeypatch, robot, short_log):
    # the bench reports no NIS: building records between timed steps would only evict the step's data
    import compare.studies.bench as bench
    from compare.harness.case import run_case as real_run_case

    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs.get("innovations", True))
        return real_run_case(*args, **kwargs)

    monkeypatch.setattr(bench, "run_case", spy)
    bench.run_bench(crop_log(short_log, 10.0), robot,
                    estimators=["ekf-online", "dead-reckoning"], repeats=1)
    timed = seen[1:]  # the first is the EKF's warm-up on both paths (not timed)
    assert timed == [False, False]
