"""Scenarios: pure transformations of a Log, declared in YAML, strictly validated."""

from __future__ import annotations

import numpy as np
import pytest

from compare.log import Log, SourceSeries, Trajectory
from compare.scenarios.operations import (
    AddNoise,
    Disable,
    DropMessages,
    Latency,
    Multipath,
    Outage,
    ScaleCovariance,
    added_sigma_for_scale,
)
from compare.scenarios.scenario import Scenario, builtin_scenario, builtin_scenario_names, load_scenario
from fusion.errors import ConfigError, LogError

T0 = 1000.0  # logs do not start at zero: scenario times are relative to t_start


def make_log(duration_s: float = 400.0, gnss_cov: bool = False) -> Log:
    def stamps(rate):
        return T0 + np.arange(0.0, duration_s, 1.0 / rate)

    t_enc, t_gyro, t_gnss, t_map = stamps(100.0), stamps(100.0) + 0.003, stamps(10.0) + 0.001, stamps(20.0) + 0.002
    rng = np.random.default_rng(7)
    gnss_z = np.column_stack([np.cos(t_gnss / 50.0) * 20.0, np.sin(t_gnss / 50.0) * 20.0])
    sources = {
        "encoders": SourceSeries("encoders", "encoders", t_enc, rng.normal(8.0, 0.1, (t_enc.size, 2))),
        "gyro": SourceSeries("gyro", "gyro", t_gyro, rng.normal(0.0, 0.01, (t_gyro.size, 1))),
        "gnss": SourceSeries("gnss", "gnss", t_gnss, gnss_z,
                             cov=np.tile(np.eye(2) * 4e-4, (t_gnss.size, 1, 1)) if gnss_cov else None),
        "map_pose": SourceSeries("map_pose", "pose", t_map,
                                 np.column_stack([t_map * 0.1, t_map * 0.0, np.zeros(t_map.size)])),
    }
    ref_t = stamps(100.0)
    reference = Trajectory(ref_t, np.column_stack([ref_t, ref_t * 0]), np.zeros(ref_t.size))
    return Log("synthetic", sources, reference=reference)


def snapshot(log: Log) -> dict:
    return {n: (s.t.copy(), s.z.copy(), None if s.cov is None else s.cov.copy()) for n, s in log.sources.items()}


def assert_unchanged(log: Log, snap: dict) -> None:
    assert set(log.sources) == set(snap)
    for n, (t, z, cov) in snap.items():
        np.testing.assert_array_equal(log.sources[n].t, t)
        np.testing.assert_array_equal(log.sources[n].z, z)
        if cov is not None:
            np.testing.assert_array_equal(log.sources[n].cov, cov)


def write(tmp_path, text: str, name: str = "s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- operations


def test_outage_removes_exactly_the_samples_in_the_closed_window():
    log = make_log()
    snap = snapshot(log)
    sc = Scenario("x", operations=(Outage(("gnss", "map_pose"), start_s=220.0, duration_s=130.0),))
    out = sc.apply(log)
    assert_unchanged(log, snap)
    t0, t1 = T0 + 220.0, T0 + 350.0
    for name in ("gnss", "map_pose"):
        before, after = log.sources[name], out.sources[name]
        inside = (before.t >= t0) & (before.t <= t1)
        assert inside.sum() > 0
        np.testing.assert_array_equal(after.t, before.t[~inside])
        np.testing.assert_array_equal(after.z, before.z[~inside])
    for name in ("encoders", "gyro"):
        np.testing.assert_array_equal(out.sources[name].t, log.sources[name].t)
    assert sc.outage_windows(log) == [(t0, t1)]


def test_outage_on_exact_stamps_is_closed():
    t = T0 + np.arange(0.0, 10.0, 1.0)
    log = Log("l", {"gnss": SourceSeries("gnss", "gnss", t, np.zeros((t.size, 2)))})
    out = Scenario("x", operations=(Outage(("gnss",), start_s=2.0, duration_s=3.0),)).apply(log)
    np.testing.assert_array_equal(out.sources["gnss"].t - T0, [0, 1, 6, 7, 8, 9])


def test_withheld_sources_are_removed_from_the_input_and_kept_as_reference():
    log = make_log()
    sc = builtin_scenario("e1_gnss_only")
    assert sc.experiment == "E1" and sc.withheld == ("map_pose",)
    out = sc.apply(log)
    assert "map_pose" not in out.sources
    assert set(out.sources) == {"encoders", "gyro", "gnss"}
    ref = sc.reference_sources(log)
    assert ref["map_pose"] is log.sources["map_pose"]
    assert out.metadata["withheld"] == ["map_pose"] and out.metadata["scenario"] == "e1_gnss_only"
    assert out.metadata["t_origin"] == log.t_start
    assert out.reference is log.reference
    # only gnss is an absolute input, and it is never out
    assert sc.outage_windows(log) == []
    map_only = builtin_scenario("e1_map_only")
    assert "gnss" not in map_only.apply(log).sources


def test_disable_empties_the_source_and_counts_as_outage():
    log = make_log(100.0)
    sc = Scenario("x", operations=(Disable(("gnss",)), Outage(("map_pose",), start_s=10.0, duration_s=20.0)))
    out = sc.apply(log)
    assert len(out.sources["gnss"]) == 0 and out.sources["gnss"].z.shape == (0, 2)
    assert sc.source_outage_windows(log)["gnss"] == [(log.t_start, log.t_end)]
    assert sc.outage_windows(log) == [(T0 + 10.0, T0 + 30.0)]


def test_outage_windows_intersect_absolute_sources_and_merge():
    log = make_log(200.0)
    sc = Scenario("x", operations=(
        Outage(("gnss",), start_s=10.0, duration_s=40.0),
        Outage(("gnss",), start_s=45.0, duration_s=10.0),  # overlaps: merged to [10, 55]
        Outage(("map_pose",), start_s=30.0, duration_s=50.0),
        Outage(("gnss", "map_pose"), start_s=150.0, duration_s=100.0),  # clipped to the log end
        Outage(("encoders",), start_s=0.0, duration_s=5.0),  # not absolute
    ))
    per = sc.source_outage_windows(log)
    assert per["gnss"] == [(T0 + 10.0, T0 + 55.0), (T0 + 150.0, log.t_end)]
    assert per["encoders"] == [(T0, T0 + 5.0)]
    assert per["gyro"] == []
    assert sc.outage_windows(log) == [(T0 + 30.0, T0 + 55.0), (T0 + 150.0, log.t_end)]
    # no absolute input at all: the whole log is one window
    dr = Scenario("dr", withheld=("gnss", "map_pose"))
    assert dr.outage_windows(log) == [(log.t_start, log.t_end)]


def test_add_noise_has_the_requested_sigma_and_leaves_covariance():
    log = make_log(gnss_cov=True)
    out = Scenario("x", operations=(AddNoise(("gnss",), sigma=(0.5, 0.1)),)).apply(log)
    d = out.sources["gnss"].z - log.sources["gnss"].z
    assert np.allclose(d.std(axis=0), [0.5, 0.1], rtol=0.05)
    assert np.all(np.abs(d.mean(axis=0)) < 0.05)
    np.testing.assert_array_equal(out.sources["gnss"].cov, log.sources["gnss"].cov)
    np.testing.assert_allclose(added_sigma_for_scale([0.02], 5.0), [0.02 * np.sqrt(24.0)])
    with pytest.raises(LogError, match="gnss.*2 components"):
        Scenario("x", operations=(AddNoise(("gnss",), sigma=(0.1, 0.1, 0.1)),)).apply(log)


def test_scale_covariance():
    log = make_log(50.0, gnss_cov=True)
    out = Scenario("x", operations=(ScaleCovariance(("gnss",), factor=25.0),)).apply(log)
    np.testing.assert_allclose(out.sources["gnss"].cov, log.sources["gnss"].cov * 25.0)
    out = Scenario("x", operations=(ScaleCovariance(("map_pose",), factor=4.0, sigma=(0.05, 0.05, 0.01)),)).apply(log)
    np.testing.assert_allclose(out.sources["map_pose"].cov[3], np.diag([0.01, 0.01, 4e-4]))
    with pytest.raises(LogError, match="map_pose.*sigma"):
        Scenario("x", operations=(ScaleCovariance(("map_pose",), factor=4.0),)).apply(log)


def test_multipath_fixed_jump_offsets_exactly_the_window():
    from compare.scenarios.operations import Jump

    log = make_log(100.0)
    sc = Scenario("x", operations=(Multipath(("gnss",), jumps=(Jump(40.0, 3.0, (5.0, -1.0)),)),))
    out = sc.apply(log)
    t = log.sources["gnss"].t
    inside = (t >= T0 + 40.0) & (t < T0 + 43.0)
    d = out.sources["gnss"].z - log.sources["gnss"].z
    np.testing.assert_allclose(d[inside], np.tile([5.0, -1.0], (inside.sum(), 1)))
    np.testing.assert_array_equal(d[~inside], 0.0)
    assert sc.outage_windows(log) == []
    with pytest.raises(LogError, match="encoders"):
        Scenario("x", operations=(Multipath(("encoders",), jumps=(Jump(1.0, 1.0, (1.0, 1.0)),)),)).apply(log)


def test_latency_and_jitter():
    log = make_log(50.0)
    out = Scenario("x", operations=(Latency(("gnss",), delay_s=0.1),)).apply(log)
    np.testing.assert_allclose(out.sources["gnss"].t, log.sources["gnss"].t + 0.1)
    np.testing.assert_array_equal(out.sources["gnss"].z, log.sources["gnss"].z)
    out = Scenario("x", operations=(Latency(("gnss",), delay_s=0.1, jitter_s=0.05),)).apply(log)
    shift = out.sources["gnss"].t - log.sources["gnss"].t  # 10 Hz, jitter < period: no reordering
    assert np.all(shift >= 0.1) and np.all(shift < 0.15) and shift.std() > 0.005
    # jitter larger than the period reorders, stamps stay strictly increasing
    out = Scenario("x", operations=(Latency(("encoders",), delay_s=0.0, jitter_s=0.05),)).apply(log)
    assert np.all(np.diff(out.sources["encoders"].t) > 0)
    assert len(out.sources["encoders"]) == len(log.sources["encoders"])


def test_drop_fraction():
    log = make_log(100.0)
    out = Scenario("x", operations=(DropMessages(("encoders",), fraction=0.3),)).apply(log)
    kept = len(out.sources["encoders"]) / len(log.sources["encoders"])
    assert 0.67 < kept < 0.73
    assert np.all(np.isin(out.sources["encoders"].t, log.sources["encoders"].t))


def test_seeded_operations_are_deterministic_and_seed_dependent():
    log = make_log(100.0)
    from compare.scenarios.operations import RandomJumps

    ops = (
        AddNoise(("gnss",), sigma=(0.1,)),
        Latency(("map_pose",), delay_s=0.05, jitter_s=0.02),
        DropMessages(("encoders", "gyro"), fraction=0.2),
        Multipath(("gnss",), random=RandomJumps(3, 2.0, (3.0, 8.0))),
    )
    a, b = Scenario("x", ops, seed=3).apply(log), Scenario("x", ops, seed=3).apply(log)
    c = Scenario("x", ops, seed=4).apply(log)
    for name in log.sources:
        np.testing.assert_array_equal(a.sources[name].t, b.sources[name].t)
        np.testing.assert_array_equal(a.sources[name].z, b.sources[name].z)
    assert not np.array_equal(a.sources["gnss"].z, c.sources["gnss"].z)
    assert not np.array_equal(a.sources["encoders"].t, c.sources["encoders"].t)
    # multipath drew 3 jumps of 3-8 m
    jump = np.linalg.norm(a.sources["gnss"].z - Scenario("x", ops[:1], seed=3).apply(log).sources["gnss"].z, axis=1)
    assert jump.max() >= 3.0 and jump.max() <= 16.0 and np.count_nonzero(jump > 1.0) >= 20


def test_apply_is_pure():
    log = make_log(100.0, gnss_cov=True)
    snap = snapshot(log)
    sources_before = dict(log.sources)
    for name in builtin_scenario_names():
        builtin_scenario(name).apply(log)
    assert_unchanged(log, snap)
    assert dict(log.sources) == sources_before and log.metadata == {}


def test_every_builtin_scenario_loads_and_applies():
    names = builtin_scenario_names()
    for required in ("nominal", "e1_gnss_only", "e1_map_only", "e1_both", "e3_total_outage", "gnss_outage_120s",
                     "multipath", "latency_jitter", "dropped_messages", "noisy_gnss"):
        assert required in names
    log = make_log()
    for name in names:
        sc = builtin_scenario(name)
        assert sc.name == name
        out = sc.apply(log)
        assert isinstance(out, Log)
    nominal = builtin_scenario("nominal").apply(log)
    for name in log.sources:
        np.testing.assert_array_equal(nominal.sources[name].z, log.sources[name].z)
    assert builtin_scenario("e3_total_outage").outage_windows(log) == [(T0 + 220.0, T0 + 350.0)]
    assert builtin_scenario("gnss_outage_120s").outage_windows(log) == [(T0 + 60.0, T0 + 180.0)]


# --------------------------------------------------------------------------- loading and errors


def test_load_scenario_from_yaml(tmp_path):
    path = write(tmp_path, """
name: mine
experiment: E3
seed: 5
withheld: [map_pose]
operations:
  - outage: {source: gnss, start_s: 10, duration_s: 5}
  - disable: {sources: [gyro]}
  - add_noise: {source: gnss, sigma: 0.1}
  - scale_covariance: {source: gnss, factor: 2.0, sigma: [0.02, 0.02]}
  - multipath: {source: gnss, jumps: [{start_s: 1, duration_s: 2, offset_m: [3, 4]}], random: {count: 1, duration_s: 1, magnitude_m: 4}}
  - latency: {source: gnss, delay_s: 0.1}
  - drop: {sources: [encoders], fraction: 0.1}
""")
    sc = load_scenario(path)
    assert sc.name == "mine" and sc.seed == 5 and sc.source_file == str(path)
    assert [type(o) for o in sc.operations] == [Outage, Disable, AddNoise, ScaleCovariance, Multipath, Latency,
                                                 DropMessages]
    assert sc.operations[0] == Outage(("gnss",), 10.0, 5.0)
    assert sc.operations[4].random.magnitude_m == (4.0, 4.0)
    sc.apply(make_log(50.0))


@pytest.mark.parametrize("text, key", [
    ("name: a\nbogus: 1\n", "bogus"),
    ("name: a\noperations:\n  - outage: {source: gnss, start_s: 1, duration_s: -2}\n", "operations[0].outage.duration_s"),
    ("name: a\noperations:\n  - outage: {source: gnss, start_s: 1, duration_s: 2, end_s: 3}\n", "end_s"),
    ("name: a\noperations:\n  - outage: {source: gnss, start_s: one, duration_s: 2}\n", "operations[0].outage.start_s"),
    ("name: a\noperations:\n  - teleport: {source: gnss}\n", "teleport"),
    ("name: a\noperations:\n  - drop: {source: gnss, fraction: 1.5}\n", "fraction"),
    ("name: a\noperations:\n  - drop: {fraction: 0.5}\n", "source"),
    ("name: a\noperations:\n  - latency: {source: gnss, delay_s: -0.1}\n", "delay_s"),
    ("name: a\noperations:\n  - multipath: {source: gnss}\n", "jumps"),
    ("name: a\noperations:\n  - multipath: {source: gnss, jumps: [{start_s: 1, duration_s: 1, offset_m: [1]}]}\n",
     "offset_m"),
    ("name: a\noperations: {outage: {}}\n", "operations"),
    ("name: a\nseed: -1\n", "seed"),
    ("name: a\nseed: 1.5\n", "seed"),
    ("name: a\nexperiment: E9\n", "experiment"),
    ("name: 3\n", "name"),
    ("experiment: E1\n", "name"),
    ("name: a\nwithheld: [gnss]\noperations:\n  - outage: {source: gnss, start_s: 1, duration_s: 1}\n", "withheld"),
    ("name: a\nwithheld: 5\n", "withheld"),
])
def test_config_errors_name_file_and_key(tmp_path, text, key):
    path = write(tmp_path, text, "bad_scenario.yaml")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "bad_scenario.yaml" in message
    assert key in message


def test_unknown_source_is_a_log_error_at_apply_time(tmp_path):
    path = write(tmp_path, "name: a\noperations:\n  - outage: {source: lidar, start_s: 1, duration_s: 1}\n")
    sc = load_scenario(path)  # loading does not know the log
    with pytest.raises(LogError, match="lidar"):
        sc.apply(make_log(20.0))
    with pytest.raises(LogError, match="lidar"):
        sc.outage_windows(make_log(20.0))
    with pytest.raises(LogError, match="radar"):
        Scenario("w", withheld=("radar",)).apply(make_log(20.0))


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_scenario(tmp_path / "nope.yaml")
