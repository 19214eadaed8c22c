"""Late measurements in the EKF (issue 12 item 2): the apply, drop and replay policies.

A tick delivers what arrived in (t_{k-1}, t_k]; a measurement is late when
its stamp is not after the previous tick. The tests delay chosen GNSS fixes
(their arrival moves to a later tick, the stamp stays true) and compare each
policy with the filter that got every fix on time.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.sim.simulator import simulated_log
from fusion import Measurement
from fusion.config import LATE_POLICIES
from fusion.ekf import CAPABILITIES, DEFAULT_LATE_POLICY, Ekf
from fusion.errors import ConfigError

CONFIG = load_robot_config()
BACKENDS = ("compiled", "numpy")
DURATION_S = 40.0


@pytest.fixture(scope="module")
def on_time():
    """(t, measurements) pairs of the first DURATION_S of simulated log 0 at 60 Hz, every measurement on time."""
    log = simulated_log(0)
    ticks = tick_schedule(log, CONFIG.estimator.rate_hz)
    t0 = ticks[0].t
    return [(tk.t, list(tk.measurements)) for tk in ticks if tk.t <= t0 + DURATION_S]


def delayed(ticks, every: int, delay_s: float, source: str = "gnss", start_s: float = 5.0):
    """The ticks with every ``every``-th measurement of ``source`` (after start_s) arriving delay_s late.

    Returns (ticks, [(stamp tick index, arrival tick index)] of the delayed ones).
    """
    t = np.array([p[0] for p in ticks])
    out = [(tk, [m for m in ms]) for tk, ms in ticks]
    moved = []
    seen = 0
    for k, (tk, ms) in enumerate(ticks):
        if tk < t[0] + start_s:
            continue
        for m in ms:
            if m.source != source:
                continue
            seen += 1
            if seen % every:
                continue
            arrival = m.t + delay_s
            j = int(np.searchsorted(t, arrival))  # the first tick at or after the arrival
            if j >= len(ticks):
                continue
            out[k][1].remove(m)
            out[j][1].append(replace(m, t_arrival=arrival))
            moved.append((k, j))
    return out, moved


def run_steps(config, ticks, **options):
    ekf = Ekf(config, **options)
    xs, Ps = [], []
    for t, ms in ticks:
        est = ekf.step(t, ms)
        xs.append(est.x)
        Ps.append(est.P)
    return ekf, np.array(xs), np.array(Ps)


def pending(moved, K):
    """(K,) bool: at tick k some delayed measurement was stamped at or before k but had not arrived yet."""
    out = np.zeros(K, dtype=bool)
    for k, j in moved:
        out[k:j] = True
    return out


# -- on time, every policy is today's filter, bit for bit ---------------------------------------------------


@pytest.mark.portable
@pytest.mark.parametrize("backend", BACKENDS)
def test_on_time_measurements_give_the_same_bits_under_every_policy(on_time, backend):
    ticks = on_time[:900]
    # t_arrival == t given explicitly is the same as "arrived on time" (None)
    stamped = [(t, [replace(m, t_arrival=m.t) for m in ms]) for t, ms in ticks]
    runs = {}
    for policy in LATE_POLICIES:
        ekf, x, P = run_steps(CONFIG, stamped, backend=backend, late_measurements=policy)
        assert ekf.late == {"applied": 0, "replayed": 0, "dropped": 0, "too-old": 0}, policy
        offline = Ekf(CONFIG, backend=backend, late_measurements=policy).run_ticks(ticks)
        runs[policy] = (x, P)
        assert np.array_equal(offline.x, x) and np.array_equal(offline.P, P), f"{policy}: run_ticks != step"
    x0, P0 = runs["apply"]
    for policy, (x, P) in runs.items():
        assert np.array_equal(x, x0) and np.array_equal(P, P0), policy


# -- replay: the on-time filter once the history covers the delay -----------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_replay_equals_the_on_time_filter_after_each_arrival(on_time, backend):
    late, moved = delayed(on_time, every=25, delay_s=0.4)
    assert len(moved) >= 8
    _, x_ref, P_ref = run_steps(CONFIG, on_time, backend=backend)
    ekf, x, P = run_steps(CONFIG, late, backend=backend, late_measurements="replay", history_s=1.0)
    assert ekf.late["replayed"] == len(moved) and ekf.dropped.get("too-old", 0) == 0
    waiting = pending(moved, len(on_time))
    settled = ~waiting
    # the replay re-runs each stored tick with the late row in its stamp's place, as it came on time: same bits
    np.testing.assert_array_equal(x[settled], x_ref[settled])
    np.testing.assert_array_equal(P[settled], P_ref[settled])
    # while a fix is on its way the filter does not know it: the estimates differ (this test can fail)
    assert np.max(np.abs(x[waiting, :2] - x_ref[waiting, :2])) > 1e-4


@pytest.mark.parametrize("backend", BACKENDS)
def test_replay_older_than_the_history_is_counted_and_dropped(on_time, backend):
    late, moved = delayed(on_time, every=25, delay_s=0.4)
    ekf, x, P = run_steps(CONFIG, late, backend=backend, late_measurements="replay", history_s=0.2)
    assert ekf.dropped["too-old"] == len(moved) and ekf.late["replayed"] == 0
    dropper, x_drop, _ = run_steps(CONFIG, late, backend=backend, late_measurements="drop")
    assert dropper.dropped["late"] == len(moved)
    np.testing.assert_array_equal(x, x_drop)


@pytest.mark.parametrize("backend", BACKENDS)
def test_drop_equals_a_filter_that_never_got_them(on_time, backend):
    late, moved = delayed(on_time, every=25, delay_s=0.4)
    without = [(t, [m for m in ms if m.t_arrival is None]) for t, ms in late]
    ekf, x, P = run_steps(CONFIG, late, backend=backend, late_measurements="drop")
    _, x_without, P_without = run_steps(CONFIG, without, backend=backend)
    assert ekf.dropped["late"] == len(moved) and ekf.late["dropped"] == len(moved)
    np.testing.assert_array_equal(x, x_without)
    np.testing.assert_array_equal(P, P_without)


@pytest.mark.parametrize("backend", BACKENDS)
def test_apply_fuses_them_now_and_is_worse_than_replay(on_time, backend):
    late, moved = delayed(on_time, every=1, delay_s=0.5)
    _, x_ref, _ = run_steps(CONFIG, on_time, backend=backend)
    applier, x_apply, _ = run_steps(CONFIG, late, backend=backend, late_measurements="apply")
    replayer, x_replay, _ = run_steps(CONFIG, late, backend=backend, late_measurements="replay", history_s=1.0)
    assert applier.late["applied"] == len(moved) and applier.dropped.get("late", 0) == 0
    assert replayer.late["replayed"] == len(moved)
    after = slice(len(on_time) // 4, None)
    err_apply = np.sqrt(np.mean(np.sum((x_apply[after, :2] - x_ref[after, :2]) ** 2, axis=1)))
    err_replay = np.sqrt(np.mean(np.sum((x_replay[after, :2] - x_ref[after, :2]) ** 2, axis=1)))
    assert err_replay < 0.5 * err_apply


# -- run_ticks equals step, and the backends agree, under every policy -------------------------------------


@pytest.mark.portable
@pytest.mark.parametrize("policy", LATE_POLICIES)
def test_run_ticks_equals_step_and_the_backends_agree_with_late_measurements(on_time, policy):
    late, moved = delayed(on_time, every=5, delay_s=0.3)
    results = {}
    for backend in BACKENDS:
        ekf, x, P = run_steps(CONFIG, late, backend=backend, late_measurements=policy, history_s=1.0)
        offline_ekf = Ekf(CONFIG, backend=backend, late_measurements=policy, history_s=1.0)
        offline = offline_ekf.run_ticks(late)
        np.testing.assert_array_equal(offline.x, x, err_msg=f"{backend}: run_ticks != step")
        np.testing.assert_array_equal(offline.P, P, err_msg=f"{backend}: run_ticks != step")
        assert offline_ekf.late == ekf.late and offline_ekf.dropped == ekf.dropped
        results[backend] = (x, P, ekf.late)
    (xc, Pc, late_c), (xn, Pn, late_n) = results["compiled"], results["numpy"]
    assert late_c == late_n
    assert np.max(np.abs(xc - xn)) <= 1e-9 and np.max(np.abs(Pc - Pn)) <= 1e-9


def test_replayed_records_are_reported_with_their_arrival_tick(on_time):
    late, moved = delayed(on_time, every=25, delay_s=0.4)
    k, j = moved[0]
    ekf = Ekf(CONFIG, backend="compiled", late_measurements="replay", history_s=1.0)
    for t, ms in late[:j]:
        ekf.step(t, ms)
    before = [r.source for r in ekf.last_innovations]
    ekf.step(*late[j])
    gnss = [r for r in ekf.last_innovations if r.source == "gnss"]
    assert gnss, before
    stamp_tick_t = late[k][0]
    assert any(abs(r.t - stamp_tick_t) < 1e-12 for r in gnss)  # fused at the tick of its stamp


# -- the policy comes from the config or the constructor ------------------------------------------------------


def test_policy_from_config_and_constructor_and_its_default():
    assert Ekf(CONFIG).late_measurements == (CONFIG.estimator.late_measurements or DEFAULT_LATE_POLICY)
    cfg = replace(CONFIG, estimator=replace(CONFIG.estimator, late_measurements="drop", history_s=3.0))
    assert Ekf(cfg).late_measurements == "drop" and Ekf(cfg).history_s == 3.0
    assert Ekf(cfg, late_measurements="apply", history_s=0.5).late_measurements == "apply"
    assert CAPABILITIES.late_policies == frozenset(LATE_POLICIES)
    with pytest.raises(ConfigError, match="late_measurements"):
        Ekf(CONFIG, late_measurements="later")
    with pytest.raises(ConfigError, match="history_s"):
        Ekf(CONFIG, history_s=-1.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_replay_reaches_back_exactly_history_s(on_time, backend):
    """A late sample a hair older than history_s is too old even when its stamp lies after the oldest stored tick
    (the ring keeps the newest tick at or before t - history_s, so such a stamp can be inside it); a hair younger,
    it is replayed."""
    t = np.array([p[0] for p in on_time])
    k, m = next((k, m) for k, (tk, ms) in enumerate(on_time) if tk > t[0] + 5.0
                for m in ms if m.source == "gnss" and tk - m.t > 0.004 and m.t > t[k - 1])
    j = k + 30
    ticks = [(tk, list(ms)) for tk, ms in on_time]
    ticks[k][1].remove(m)
    ticks[j][1].append(replace(m, t_arrival=t[j]))
    age = t[j] - m.t
    older, _, _ = run_steps(CONFIG, ticks, backend=backend, late_measurements="replay", history_s=age - 0.002)
    assert older.dropped.get("too-old", 0) == 1 and older.late["replayed"] == 0
    younger, _, _ = run_steps(CONFIG, ticks, backend=backend, late_measurements="replay", history_s=age + 0.002)
    assert younger.dropped.get("too-old", 0) == 0 and younger.late["replayed"] == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sample_stamped_at_the_previous_tick_is_late_before_and_after_initialization(on_time, backend):
    """The previous tick already covered its own time, so a sample stamped exactly then that arrives a tick
    later is late: dropped under "drop", on the general path (before the pose is known) as in the compiled tick."""
    t = np.array([p[0] for p in on_time])
    ticks = [(tk, list(ms)) for tk, ms in on_time]
    probe = Ekf(CONFIG, backend=backend)
    k_init = 0
    while not probe.initialized:
        probe.step(*ticks[k_init])
        k_init += 1
    assert k_init >= 3  # initialized by tick k_init - 1 >= 2, so tick 1 runs before initialization
    for k in (1, k_init + 4):
        ticks[k][1].append(Measurement(t[k - 1], "encoders", np.array([1.0, 1.0]), t_arrival=t[k]))
    ekf, _, _ = run_steps(CONFIG, ticks, backend=backend, late_measurements="drop")
    assert ekf.dropped.get("late", 0) == 2 and ekf.late["dropped"] == 2
    applier, _, _ = run_steps(CONFIG, ticks, backend=backend, late_measurements="apply")
    assert applier.late["applied"] == 2
