"""Late measurements in the smoother (issue 12 item 2): attached at their stamp, counted when too old,
and the policies drop / apply; on time (t_arrival == t) nothing changes, bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from synthetic import synthetic_log

from baselines.smoother import FixedLagSmoother, OfflineSmoother
from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.log import crop_log
from compare.sim.simulator import simulated_log
from fusion import S
from fusion.angles import wrap_angle

CONFIG = load_robot_config()
RATE = CONFIG.estimator.rate_hz


def _with_policy(config, policy):
    return replace(config, estimator=replace(config.estimator, late_measurements=policy))


def delivered(ticks, delay_of, on_time_s=0.0):
    """Ticks [(t, measurements)] delivering each measurement at the first tick >= its arrival;
    delay_of(m) -> its delay [s] (0: on time, t_arrival left None); samples in the first on_time_s of the
    log come on time (so the smoother starts at the same tick as on time)."""
    times = np.array([tk.t for tk in ticks])
    t_on_time = times[0] + on_time_s
    out = [[] for _ in ticks]
    for tk in ticks:
        for m in tk.measurements:
            delay = delay_of(m) if m.t > t_on_time else 0.0
            if delay:
                m = replace(m, t_arrival=m.t + delay)
            k = int(np.searchsorted(times, m.arrival - 1e-12, side="left"))
            if k < len(ticks):
                out[k].append(m)
    return [(tk.t, ms) for tk, ms in zip(ticks, out)]


def _run(est, ticks):
    est.reset()
    x = np.array([est.step(t, ms).x for t, ms in ticks])
    return np.array([t for t, _ in ticks]), x


def _rmse(log, t, x, after_s=5.0):
    xy, _ = log.reference.interpolate(t)
    err = np.linalg.norm(x[:, :2] - xy, axis=1)
    return float(np.sqrt(np.mean(err[t > log.t_start + after_s] ** 2)))


def test_arrival_equal_to_stamp_is_bit_identical_to_on_time():
    log = synthetic_log(CONFIG, duration_s=6.0, seed=2)
    ticks = [(tk.t, list(tk.measurements)) for tk in tick_schedule(log, RATE)]
    stamped = [(t, [replace(m, t_arrival=m.t) for m in ms]) for t, ms in ticks]
    for every in (1, 4):
        a, b = FixedLagSmoother(CONFIG, every_n_ticks=every), FixedLagSmoother(CONFIG, every_n_ticks=every)
        for (t, ms), (_, ms2) in zip(ticks, stamped):
            ea, eb = a.step(t, ms), b.step(t, ms2)
            assert np.array_equal(ea.x, eb.x) and np.array_equal(ea.P, eb.P), t
        sa, sb = a.smoothed_trajectory(), b.smoothed_trajectory()
        assert np.array_equal(sa.t, sb.t) and np.array_equal(sa.x, sb.x)
        assert a.dropped == b.dropped == {}


@pytest.mark.parametrize("batch", [False, True], ids=["isam2", "batch"])
def test_late_samples_inside_the_window_give_the_on_time_problem(batch):
    """Samples arriving 1-5 ticks late (within the window) are attached at their stamp: the whole problem, and
    so its optimum, is the on-time one."""
    log = synthetic_log(CONFIG, duration_s=1.5, seed=7)
    absolute = ("gnss", "map_pose")
    # no absolute samples in the last 0.2 s: every late one arrives before the last state is made (a factor on
    # an older state enters the graph with the next state)
    t_last = log.t_end - 0.2
    ticks = [replace(tk, measurements=tuple(m for m in tk.measurements if m.source not in absolute or m.t < t_last))
             for tk in tick_schedule(log, RATE)]
    counter = iter(range(10**6))
    late = delivered(ticks, lambda m: (1 + next(counter) % 5) / RATE if m.source in absolute else 0.0, on_time_s=0.1)
    on_time = [(tk.t, list(tk.measurements)) for tk in ticks]
    assert sum(len(ms) for _, ms in late) == sum(len(ms) for _, ms in on_time)
    results = []
    for ticks_ in (on_time, late):
        est = OfflineSmoother(CONFIG, batch=batch, lag_s=0.5, every_n_ticks=3)
        _run(est, ticks_)
        assert est.dropped == {}
        results.append(est.smoothed_trajectory())
    a, b = results
    np.testing.assert_array_equal(a.t, b.t)
    d = a.x - b.x
    d[:, S.PSI] = wrap_angle(d[:, S.PSI])
    assert np.max(np.abs(d)) < 1e-7


def test_too_old_is_dropped_and_counted_and_the_drop_policy_drops_every_late_sample():
    log = synthetic_log(CONFIG, duration_s=6.0, seed=2)
    ticks = tick_schedule(log, RATE)
    # every 10th GNSS fix 1.5 s late (older than a 1 s window), the others 0.1 s late
    counter = iter(range(10**6))

    def delay(m):
        if m.source != "gnss":
            return 0.0
        return 1.5 if next(counter) % 10 == 5 else 0.1

    late = delivered(ticks, delay, on_time_s=0.1)
    n_old = sum(1 for _, ms in late for m in ms if m.t_arrival is not None and m.t_arrival - m.t > 1.0)
    n_late = sum(1 for _, ms in late for m in ms if m.t_arrival is not None and m.t_arrival > m.t)
    assert n_old >= 3
    est = FixedLagSmoother(CONFIG, lag_s=1.0)
    _run(est, late)
    assert est.dropped == {"too-old:gnss": n_old}
    dropper = FixedLagSmoother(_with_policy(CONFIG, "drop"), lag_s=1.0)
    _run(dropper, late)
    assert dropper.dropped == {"late:gnss": n_late}


@pytest.fixture(scope="module")
def sim_log():
    return crop_log(simulated_log(seed=9), 60.0)


def test_half_a_second_late_absolute_sources_cost_little(sim_log):
    """GNSS and map pose 0.5 s late (+-0.1 s jitter): the causal RMSE stays within 1.3x of on time, and
    fusing at arrival (apply) is clearly worse."""
    ticks = tick_schedule(sim_log, RATE)
    rng = np.random.default_rng(1)
    late = delivered(ticks, lambda m: 0.5 + rng.uniform(-0.1, 0.1) if m.source in ("gnss", "map_pose") else 0.0)
    on_time = [(tk.t, tk.measurements) for tk in ticks]
    est = FixedLagSmoother(CONFIG, every_n_ticks=6)
    rmse_on_time = _rmse(sim_log, *_run(est, on_time))
    rmse_late = _rmse(sim_log, *_run(est, late))
    assert set(est.dropped) <= {"too-old:gnss", "too-old:map_pose"}  # only before the first state
    assert sum(est.dropped.values()) < 20
    assert rmse_late <= 1.3 * rmse_on_time, (rmse_late, rmse_on_time)
    applier = FixedLagSmoother(_with_policy(CONFIG, "apply"), every_n_ticks=6)
    rmse_apply = _rmse(sim_log, *_run(applier, late))
    assert rmse_apply > 1.5 * rmse_late, (rmse_apply, rmse_late)
    assert math.isfinite(rmse_apply)
