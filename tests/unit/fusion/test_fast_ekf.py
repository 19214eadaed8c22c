"""The compiled EKF: its kernels equal the shared model, and every path gives the same estimates (1e-9).

Paths: the online ``step`` path on the compiled kernels, the offline whole-log
path ``Ekf.run_ticks`` (one compiled loop over packed ticks), and the
reference numpy backend that calls the shared model's classes directly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import load_robot_config
from compare.open_log import open_log
from fusion import STATE_DIM, Measurement, S
from fusion import _ekf_kernels as kernels
from fusion.config import SourceConfig
from fusion.ekf import Ekf, run_offline
from fusion.errors import ConfigError, EstimatorError
from fusion.measurements import EncoderModel, GnssModel, GyroModel, MeasurementModel
from tests.oracles import ekf_tick
from tests.states import random_states

CONFIG = load_robot_config()
TOL = 1e-9


@pytest.fixture(scope="module")
def sim_ticks():
    log = open_log("sim")
    return log, tick_schedule(log, CONFIG.estimator.rate_hz)



# -- the EKF packs each source's kernel parameters correctly (the kernels themselves are the shared
# model's own h/H, which tests/unit/fusion/test_model.py checks against finite differences)


def test_packed_source_parameters_reproduce_each_model():
    ekf = Ekf(replace(CONFIG, sources=CONFIG.sources | {
        "gnss_arm": SourceConfig("gnss_arm", GnssModel(lever_arm_d_m=0.4, lever_arm_alpha_rad=0.7))}))
    z_hat, H = np.empty(3), np.empty((3, STATE_DIM))
    for i, (name, m) in enumerate(ekf._models.items()):
        row = ekf._sources[i]
        for x in random_states(20, seed=i + 1):
            dim = kernels.measure(int(row[kernels.SRC_KIND]), row[kernels.SRC_P0], row[kernels.SRC_P1], x, z_hat, H)
            assert dim == m.dim, name
            np.testing.assert_allclose(z_hat[:dim], m.h(x), rtol=0, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(H[:dim], m.H(x), rtol=0, atol=1e-12, err_msg=name)


# -- the same estimates on every path ---------------------------------------------------------------------


def _configs():
    gated = replace(CONFIG, sources={n: replace(s, gate_probability=0.99) for n, s in CONFIG.sources.items()})
    return {
        "all four sources": CONFIG,
        "gnss only": CONFIG.with_sources(["encoders", "gyro", "gnss"]),
        "pure odometry": CONFIG.with_sources(["encoders", "gyro"]),
        "calibration off": CONFIG.with_calibration(False),
        "gating on": gated,
    }


def _assert_same(a_x, a_P, b_x, b_P, what):
    assert np.max(np.abs(a_x - b_x)) <= TOL, what
    assert np.max(np.abs(a_P - b_P)) <= TOL, what


@pytest.mark.portable
@pytest.mark.parametrize("case", list(_configs()))
def test_online_step_and_offline_path_agree(sim_ticks, case):
    log, ticks = sim_ticks
    config = _configs()[case]
    keep = set(config.sources)
    if keep != set(CONFIG.sources):
        ticks = [type(tk)(tk.t, tuple(m for m in tk.measurements if m.source in keep)) for tk in ticks]
    online = Ekf(config)
    assert online.backend == "compiled"
    run = run_estimator(online, log, ticks)
    offline = Ekf(config)
    off = offline.run_ticks(ticks)
    np.testing.assert_array_equal(off.t, run.t)
    _assert_same(off.x, off.P, run.x, run.P, case)
    # the same innovations, in the same order, and the same drop counts
    assert len(off.innovations) == len(run.innovations)
    for r in np.linspace(0, len(run.innovations) - 1, 200).astype(int):
        a, b = run.innovations[r], off.innovations.record(int(r))
        assert (a.t, a.source, a.gated) == (b.t, b.source, b.gated)
        assert abs(a.nis - b.nis) <= TOL * max(1.0, abs(a.nis))
        np.testing.assert_allclose(a.nu, b.nu, rtol=0, atol=TOL)
        np.testing.assert_allclose(a.S, b.S, rtol=0, atol=TOL)
    assert offline.dropped == online.dropped
    if case == "gating on":
        assert any(k.startswith("gated:") for k in online.dropped)
    # the offline path leaves the filter where step would
    _assert_same(offline.x, offline.P, online.x, online.P, case)
    assert offline.t == online.t
    assert [i.source for i in offline.last_innovations] == [i.source for i in online.last_innovations]


@pytest.mark.portable
@pytest.mark.parametrize("case", list(_configs()))
def test_compiled_equals_reference_numpy_backend(sim_ticks, case):
    """The compiled kernels against the implementation on the shared model's classes (first 60 s)."""
    log, ticks = sim_ticks
    config = _configs()[case]
    keep = set(config.sources)
    ticks = [type(tk)(tk.t, tuple(m for m in tk.measurements if m.source in keep)) for tk in ticks[:3600]]
    ref = run_estimator(Ekf(config, backend="numpy"), log, ticks)
    fast = run_offline(config, ticks)
    _assert_same(fast.x, fast.P, ref.x, ref.P, case)
    assert [(i.source, i.gated) for i in ref.innovations] == [
        (fast.innovations.sources[s], bool(g)) for s, g in zip(fast.innovations.source, fast.innovations.gated)]


@pytest.mark.portable
def test_streaming_tick_matches_offline_path():
    log = open_log("sim")
    ticks = tick_schedule(log, 60.0)[:600]
    ekf = Ekf(CONFIG)
    xs = []
    for tk in ticks:
        for m in tk.measurements:
            ekf.push(m)
        xs.append(ekf.tick(tk.t).x)
    off = Ekf(CONFIG).run_ticks([(tk.t, tk.measurements) for tk in ticks])
    assert np.max(np.abs(np.array(xs) - off.x)) <= TOL


def test_non_finite_and_errors_on_the_offline_path():
    ticks = [(0.0, [Measurement(0.0, "map_pose", np.array([1.0, 2.0, 0.3]))]),
             (1 / 60, [Measurement(1 / 60, "encoders", np.array([np.nan, 1.0])),
                       Measurement(1 / 60, "gyro", np.array([0.1]))])]
    ekf = Ekf(CONFIG)
    ekf.run_ticks(ticks)
    assert ekf.dropped == {"non-finite": 1}
    with pytest.raises(EstimatorError, match="unknown source"):
        Ekf(CONFIG).run_ticks(ticks + [(2 / 60, [Measurement(2 / 60, "lidar", np.zeros(2))])])
    with pytest.raises(EstimatorError, match="shape"):
        Ekf(CONFIG).run_ticks(ticks + [(2 / 60, [Measurement(2 / 60, "gyro", np.zeros(2))])])
    with pytest.raises(EstimatorError, match="backwards"):
        Ekf(CONFIG).run_ticks(ticks + [(0.001, [])])


def test_per_sample_covariance_is_used_on_both_paths():
    rng = np.random.default_rng(3)
    ticks = []
    for k in range(120):
        t = k / 60
        ms = [Measurement(t, "encoders", np.array([4.0, 4.2]) + rng.normal(0, 0.05, 2)),
              Measurement(t, "gnss", np.array([1.0 + 0.5 * t, 2.0]) + rng.normal(0, 0.02, 2),
                          np.diag(rng.uniform(1e-4, 1e-2, 2)))]
        if k == 0:
            ms.append(Measurement(t, "map_pose", np.array([1.0, 2.0, 0.0])))
        ticks.append((t, ms))
    online = Ekf(CONFIG)
    xs = np.array([online.step(t, ms).x for t, ms in ticks])
    ref = Ekf(CONFIG, backend="numpy")
    xr = np.array([ref.step(t, ms).x for t, ms in ticks])
    off = Ekf(CONFIG).run_ticks(ticks)
    assert np.max(np.abs(xs - off.x)) <= TOL and np.max(np.abs(xs - xr)) <= TOL


def _numpy_subclass(model):
    """The same model as a subclass whose h and H are plain numpy (no compiled kernel)."""
    from dataclasses import asdict

    kind = type(model)

    def h(self, x):
        x = np.asarray(x, dtype=float)
        if isinstance(self, EncoderModel):
            return x[[S.WR, S.WL]].copy()
        if isinstance(self, GyroModel):
            return np.array([(x[S.WR] * x[S.RR] - x[S.WL] * x[S.RL]) / self.track_width_m + x[S.B]])
        if isinstance(self, GnssModel):
            a = x[S.PSI] + self.lever_arm_alpha_rad
            return x[[S.X, S.Y]] + self.lever_arm_d_m * np.array([np.cos(a), np.sin(a)])
        return x[[S.X, S.Y, S.PSI]].copy()

    def H(self, x):
        return _analytic_H(self, x)

    cls = type(f"Numpy{kind.__name__}", (kind,), {"h": h, "H": H, "__module__": __name__})
    return dataclass(frozen=True)(cls)(**asdict(model))


def _analytic_H(model, x):
    J = np.zeros((model.dim, STATE_DIM))
    if isinstance(model, EncoderModel):
        J[0, S.WR] = J[1, S.WL] = 1.0
    elif isinstance(model, GyroModel):
        T = model.track_width_m
        J[0, [S.WR, S.WL, S.RR, S.RL, S.B]] = [x[S.RR] / T, -x[S.RL] / T, x[S.WR] / T, -x[S.WL] / T, 1.0]
    elif isinstance(model, GnssModel):
        a = x[S.PSI] + model.lever_arm_alpha_rad
        J[0, S.X] = J[1, S.Y] = 1.0
        J[:, S.PSI] = model.lever_arm_d_m * np.array([-np.sin(a), np.cos(a)])
    else:
        J[[0, 1, 2], [S.X, S.Y, S.PSI]] = 1.0
    return J


def test_custom_measurement_models_fall_back_to_numpy_with_the_same_estimates(sim_ticks):
    """Subclasses of the built-in models with plain-numpy h and H: the numpy backend, the same numbers."""
    log, ticks = sim_ticks
    ticks = ticks[:1800]
    config = replace(CONFIG, sources={n: replace(s, model=_numpy_subclass(s.model)) for n, s in CONFIG.sources.items()})
    for name, source in config.sources.items():
        x = random_states(1, seed=3)[0]
        assert type(source.model) is not type(CONFIG.sources[name].model)
        np.testing.assert_allclose(source.model.h(x), CONFIG.sources[name].model.h(x), rtol=0, atol=1e-12)
        np.testing.assert_allclose(source.model.H(x), CONFIG.sources[name].model.H(x), rtol=0, atol=1e-12)
    custom = Ekf(config)
    assert custom.backend == "numpy"
    with pytest.raises(ConfigError, match="compiled"):
        Ekf(config, backend="compiled")
    ran = custom.run_ticks(ticks)
    fast = run_offline(CONFIG, ticks)
    _assert_same(ran.x, ran.P, fast.x, fast.P, "numpy subclasses")
    assert len(ran.innovations) == len(fast.innovations)
    np.testing.assert_allclose(ran.innovations.nis, fast.innovations.nis, rtol=1e-9, atol=1e-12)


def test_a_new_measurement_kind_runs_on_the_numpy_path():
    from typing import ClassVar

    @dataclass(frozen=True)
    class Speedometer(MeasurementModel):
        kind: ClassVar[str] = "speedometer"
        dim: ClassVar[int] = 1

        @property
        def R(self):
            return np.array([[0.01]])

        def h(self, x):
            return np.array([0.5 * (x[S.WR] * x[S.RR] + x[S.WL] * x[S.RL])])

        def H(self, x):
            J = np.zeros((1, STATE_DIM))
            J[0, [S.WR, S.WL, S.RR, S.RL]] = 0.5 * x[[S.RR, S.RL, S.WR, S.WL]]
            return J

    config = replace(CONFIG, sources=CONFIG.sources | {"speed": SourceConfig("speed", Speedometer())})
    assert Ekf(config).backend == "numpy"
    with pytest.raises(ConfigError, match="compiled"):
        Ekf(config, backend="compiled")
    ekf = Ekf(config)
    ticks = [(0.0, [Measurement(0.0, "map_pose", np.zeros(3))]),
             (0.1, [Measurement(0.1, "speed", np.array([0.3]))])]
    off = ekf.run_ticks(ticks)
    assert off.x.shape == (2, STATE_DIM) and len(off.innovations) == 1
    # the update is the textbook one on the new model (the oracle of tests/oracles.py)
    expected = ekf_tick(config, off.x[0], off.P[0], 0.1, ticks[1][1])
    np.testing.assert_allclose(off.x[1], expected.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(off.P[1], expected.P, rtol=0, atol=1e-12)
    assert off.x[1, S.WR] > 0 and off.x[1, S.WL] > 0  # a forward speed spreads onto both wheels
    record = off.innovations.record(0)
    np.testing.assert_allclose(record.nu, expected.records[0].nu, atol=1e-12)
    np.testing.assert_allclose(record.S, expected.records[0].S, rtol=1e-12)
