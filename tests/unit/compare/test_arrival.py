"""Arrival times (issue 12 item 2, data side): SourceSeries.t_arrival_s, bags, and ticks by arrival."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines.smoother import FixedLagSmoother
from compare.harness.case import tick_fingerprint
from compare.harness.runner import run_estimator, tick_schedule
from compare.io.bags import read_log, write_bag
from compare.io.config import load_robot_config
from compare.io.topicmap import TopicMap, load_topic_map
from compare.log import Log, SourceSeries, crop_log
from compare.open_log import open_log
from compare.scenarios.operations import Latency, OperationContext
from compare.sim.simulator import simulate, simulated_log
from fusion.ekf import Ekf
from fusion.errors import LogError

RATE_HZ = 60.0


def _series(n=5, dt=0.1, **kw):
    t = np.arange(n) * dt
    return SourceSeries("gnss", "gnss", t, np.column_stack([t, -t]), **kw)


def _on_time_everywhere(log: Log) -> Log:
    """The same log with an explicit arrival equal to each stamp."""
    return log.with_sources({n: s.with_arrival(s.t.copy()) for n, s in log.sources.items()})


# --------------------------------------------------------------------------- the series API


def test_arrival_defaults_to_the_stamp_and_is_validated():
    s = _series()
    assert s.t_arrival_s is None
    np.testing.assert_array_equal(s.arrival, s.t)
    np.testing.assert_array_equal(s.delay, 0.0)
    assert s.measurement(2).t_arrival is None
    with pytest.raises(LogError, match="source 'gnss': arrival times of shape"):
        _series(t_arrival_s=np.zeros(4))
    with pytest.raises(LogError, match="non-finite arrival time at sample 1"):
        _series(t_arrival_s=np.array([0.0, np.nan, 0.3, 0.4, 0.5]))


def test_select_take_crop_and_measurements_keep_each_samples_arrival():
    late = np.array([0.5, 0.15, 0.9, 0.35, 0.41])  # out of order: the second overtakes the first
    s = _series(t_arrival_s=late)
    np.testing.assert_allclose(s.delay, late - s.t)
    kept = s.select(np.array([True, False, True, True, False]))
    np.testing.assert_array_equal(kept.t_arrival_s, late[[0, 2, 3]])
    np.testing.assert_array_equal(kept.z[:, 0], s.t[[0, 2, 3]])
    taken = s.take(np.array([1, 3]))
    np.testing.assert_array_equal(taken.t_arrival_s, late[[1, 3]])
    m = s.measurement(1)
    assert (m.t, m.t_arrival, m.arrival) == (0.1, 0.15, 0.15)
    log = Log("l", {"gnss": s, "gyro": SourceSeries("gyro", "gyro", [0.0, 0.3], [[0.0], [0.1]])})
    assert log.has_arrival and not log.with_sources({"gyro": log.sources["gyro"]}).has_arrival
    cropped = crop_log(log, 0.25)  # by stamp: the sample stamped 0.2 stays though it arrives at 0.9
    np.testing.assert_array_equal(cropped.source("gnss").t_arrival_s, late[:3])
    assert [(m.source, m.t_arrival) for m in log.measurements()][:3] == [("gnss", 0.5), ("gyro", None),
                                                                          ("gnss", 0.15)]


def test_with_arrival_and_shift_arrival_change_arrival_only():
    s = _series(cov=np.broadcast_to(np.eye(2), (5, 2, 2)).copy())
    shifted = s.shift_arrival(0.25)
    np.testing.assert_allclose(shifted.t_arrival_s, s.t + 0.25)
    np.testing.assert_array_equal(shifted.t, s.t)
    np.testing.assert_array_equal(shifted.z, s.z)
    np.testing.assert_array_equal(shifted.cov, s.cov)
    per_sample = shifted.shift_arrival(np.array([0.0, 0.1, 0.0, 0.2, 0.0]))  # adds to the current arrival
    np.testing.assert_allclose(per_sample.delay, [0.25, 0.35, 0.25, 0.45, 0.25])
    assert per_sample.with_arrival(None).t_arrival_s is None
    with pytest.raises(ValueError):
        s.shift_arrival(np.zeros(3))


def test_latency_shifts_stamps_and_each_sample_keeps_its_transport_delay():
    # a sample stamped late was produced late: its arrival moves with its stamp, reordered with it
    arrival = np.arange(5) * 0.1 + np.array([0.05, 0.01, 0.07, 0.02, 0.03])
    log = Log("l", {"gnss": _series(t_arrival_s=arrival)})
    op = Latency(sources=("gnss",), delay_s=0.0, jitter_s=0.5)  # jitter this large reorders the samples
    out = op.apply(log, OperationContext(0.0, 1.0, np.random.default_rng(4))).source("gnss")
    assert np.all(np.diff(out.t) > 0)
    original = np.rint(out.z[:, 0] * 10).astype(int)  # z[:, 0] is the original stamp
    assert list(original) != sorted(original), "the draw must reorder for this test to mean anything"
    np.testing.assert_allclose(out.t_arrival_s - out.t, arrival[original] - out.z[:, 0], atol=1e-12)


# --------------------------------------------------------------------------- ticks by arrival


def test_ticks_deliver_by_arrival_sorted_by_stamp_within_a_tick():
    t_gnss = np.array([0.0, 0.1, 0.2, 0.3])
    gnss = SourceSeries("gnss", "gnss", t_gnss, np.zeros((4, 2)), t_arrival_s=np.array([0.0, 0.34, 0.25, 0.3]))
    gyro = SourceSeries("gyro", "gyro", [0.05, 0.26, 0.29], np.zeros((3, 1)))
    ticks = tick_schedule(Log("l", {"gnss": gnss, "gyro": gyro}), 10.0)
    got = [[(m.source, m.t) for m in tk.measurements] for tk in ticks]
    assert [tk.t for tk in ticks] == pytest.approx([0.1, 0.2, 0.3, 0.4])  # runs to the last arrival (0.34)
    assert got == [[("gnss", 0.0), ("gyro", 0.05)], [], [("gnss", 0.2), ("gyro", 0.26), ("gyro", 0.29), ("gnss", 0.3)],
                   [("gnss", 0.1)]]


def test_a_sample_arriving_before_its_stamp_is_delivered_at_its_stamp():
    gnss = SourceSeries("gnss", "gnss", [0.0, 0.25], np.zeros((2, 2)), t_arrival_s=np.array([0.0, 0.05]))
    ticks = tick_schedule(Log("l", {"gnss": gnss}), 10.0)
    assert [len(tk.measurements) for tk in ticks] == [1, 0, 1]


def test_explicit_on_time_arrival_gives_the_same_ticks_and_fingerprint():
    log = crop_log(open_log("sim:0"), 30.0)
    a, b = tick_schedule(log, RATE_HZ), tick_schedule(_on_time_everywhere(log), RATE_HZ)
    assert [tk.t for tk in a] == [tk.t for tk in b]
    assert [[(m.t, m.source) for m in tk.measurements] for tk in a] == \
        [[(m.t, m.source) for m in tk.measurements] for tk in b]
    assert tick_fingerprint(a) == tick_fingerprint(b)
    late = log.with_sources(dict(log.sources) | {"gnss": log.source("gnss").shift_arrival(0.5)})
    assert tick_fingerprint(tick_schedule(late, RATE_HZ)) != tick_fingerprint(a)


def delivery_signature(ticks) -> dict:
    """Integers only (portable): the tick count and, per source, how many measurements, the sums of the tick
    indices they are delivered at and of their squares, and the sum of their places in the delivery order."""
    per_source: dict[str, list[int]] = {}
    place = 0
    for k, tick in enumerate(ticks):
        for m in tick.measurements:
            c = per_source.setdefault(m.source, [0, 0, 0, 0])
            c[0], c[1], c[2], c[3] = c[0] + 1, c[1] + k, c[2] + k * k, c[3] + place
            place += 1
    return {"ticks": len(ticks), "sources": {name: tuple(c) for name, c in sorted(per_source.items())}}


#: delivery_signature(tick_schedule(open_log(spec), 60 Hz)) and the first and last tick [s] before arrival times
#: existed (commit 0997498; the same schedule as its tick_fingerprint then)
SIM_DELIVERIES = {
    "sim:0": ({"ticks": 25215, "sources": {"encoders": (42025, 529796748, 8905602083670, 2030923538),
                                           "gnss": (4197, 52858635, 887648547837, 202631184),
                                           "gyro": (42025, 529801798, 8905728744170, 2030954053),
                                           "map_pose": (8404, 105951432, 1780920262158, 406150800)}},
              (1700000000.0285914, 1700000420.2619247)),
    "sim:0:mapping": ({"ticks": 7371, "sources": {"encoders": (12285, 45267563, 222423209599, 173535325),
                                                  "gnss": (1228, 4526418, 22239815514, 17353391),
                                                  "gyro": (12284, 45261665, 222379667835, 173516026),
                                                  "map_pose": (2456, 9051462, 44469628860, 34697136)}},
                      (1699998200.0272782, 1699998322.8606114)),
}


@pytest.mark.slow
@pytest.mark.portable
@pytest.mark.parametrize("spec", sorted(SIM_DELIVERIES))
def test_simulated_ticks_are_unchanged(spec):
    log = open_log(spec)
    assert not log.has_arrival  # the in-memory simulator delivers at the stamp
    ticks = tick_schedule(log, RATE_HZ)
    signature, (first_s, last_s) = SIM_DELIVERIES[spec]
    assert delivery_signature(ticks) == signature
    assert (ticks[0].t, ticks[-1].t) == pytest.approx((first_s, last_s), abs=1e-6)  # float stamps: ulp 2.4e-7 s


def test_the_delivery_signature_sees_one_measurement_a_tick_late_or_reordered():
    ticks = tick_schedule(crop_log(open_log("sim:0"), 10.0), RATE_HZ)
    base = delivery_signature(ticks)
    k = next(i for i, tk in enumerate(ticks) if len({m.source for m in tk.measurements}) >= 2)
    first, *rest = ticks[k].measurements
    late = list(ticks)  # the tick's first measurement delivered one tick later
    late[k] = dataclasses.replace(ticks[k], measurements=tuple(rest))
    late[k + 1] = dataclasses.replace(ticks[k + 1], measurements=(first, *ticks[k + 1].measurements))
    assert delivery_signature(late) != base
    order = list(ticks[k].measurements)  # two sources' measurements swapped inside the tick
    j = next(i for i, m in enumerate(order) if m.source != first.source)
    order[0], order[j] = order[j], order[0]
    swapped = list(ticks)
    swapped[k] = dataclasses.replace(ticks[k], measurements=tuple(order))
    assert delivery_signature(swapped) != base


@pytest.mark.parametrize("make, seconds", [(Ekf, 60.0), pytest.param(FixedLagSmoother, 12.0, marks=pytest.mark.slow)])
def test_on_time_arrival_is_bit_identical_for_the_estimators(make, seconds):
    config = load_robot_config()
    log = crop_log(open_log("sim:0"), seconds)
    runs = [run_estimator(make(config), lg, tick_schedule(lg, RATE_HZ)) for lg in (log, _on_time_everywhere(log))]
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    np.testing.assert_array_equal(runs[0].P, runs[1].P)


# --------------------------------------------------------------------------- bags


def _rows_with_delays(delay_ns: int):
    """The first 40 messages of each topic of a simulated run, recorded delay_ns after their stamp."""
    rows = {}
    for topic, r in simulate(3, "mapping").topics.items():
        r = r.take(np.arange(40))
        rows[topic] = type(r)(r.topic, r.msgtype, r.header_ns, np.asarray(r.header_ns) + delay_ns, r.columns,
                              r.frame_id)
    return rows


def test_bag_record_time_is_the_arrival_with_header_stamps(tmp_path):
    bag = write_bag(tmp_path / "late", _rows_with_delays(30_000_000).values(), "ros2")
    log = read_log(bag)
    for s in log.sources.values():
        np.testing.assert_allclose(s.delay, 0.030, atol=1e-6)  # float seconds near 1.7e9: ulp 2.4e-7
    data = load_topic_map().to_mapping()
    for spec in data["sources"].values():
        spec["stamp"] = "receive"
    on_receive = read_log(bag, TopicMap.from_mapping(data))
    assert not on_receive.has_arrival
    np.testing.assert_array_equal(on_receive.source("gyro").t, log.source("gyro").arrival)


def test_in_memory_simulator_log_is_on_time_but_its_bag_is_not(tmp_path):
    sim = simulate(3, "mapping")
    bag = write_bag(tmp_path / "sim.bag", (r.take(np.arange(40)) for r in sim.topics.values()), "ros1")
    assert not simulated_log(3, "mapping").has_arrival
    delay = read_log(bag).source("encoders").delay
    assert 0.003 < float(np.median(delay)) < 0.006  # configs/sim/yape.yaml: latency_s 0.004


# --------------------------------------------------------------------------- the Husky bag


def test_husky_imu_arrives_about_25_ms_after_its_stamp():
    from tests.data_paths import REPO, require

    bag = require("husky_test1.bag")
    log = open_log(str(bag), load_robot_config(REPO / "configs/robots/husky.yaml"), REPO / "configs/sources/husky.yaml")
    delay_ms = {n: 1e3 * float(np.median(s.delay)) for n, s in log.sources.items()}
    assert 20.0 < delay_ms["gyro"] < 30.0
    assert 0.0 < delay_ms["encoders"] < 2.0 and 0.0 < delay_ms["gnss"] < 2.0
