"""The EKF's mechanics on hand-made ticks: masking, ablation, stacking, Joseph form, gating, streaming."""

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from fusion import CALIBRATION, POSE, STATE_DIM, WHEEL_SPEEDS, EstimatorError, Measurement, S
from fusion.config import SourceConfig
from fusion.ekf import Ekf
from fusion.initialization import FROZEN_CALIBRATION_SIGMA, PoseInitializer, prior_state
from fusion.measurements import GnssModel
from tests.oracles import assert_records_equal, ekf_tick, finite, predict, process_noise, wrap
from tests.synthetic import synthetic_log

CONFIG = load_robot_config()
TS = 1.0 / 60
BACKENDS = ("compiled", "numpy")
PATHS = ("step", "run_ticks")


def enc(t, wr=4.0, wl=4.2):
    return Measurement(t, "encoders", np.array([wr, wl]))


def gyro(t, r=0.05):
    return Measurement(t, "gyro", np.array([r]))


def pose(t, x=0.0, y=0.0, psi=0.0):
    return Measurement(t, "map_pose", np.array([x, y, psi]))


def gnss(t, x=0.0, y=0.0, source="gnss"):
    return Measurement(t, source, np.array([x, y]))


def initialized_filter(config=CONFIG, backend="auto"):
    ekf = Ekf(config, backend=backend)
    ekf.step(0.0, [pose(0.0, 1.0, 2.0, 0.3), enc(0.0)])
    assert ekf.initialized
    # a few ticks with absolute sources so that the state is correlated
    for k in range(1, 30):
        t = k * TS
        ekf.step(t, [enc(t), gyro(t), pose(t, 1.0 + 0.5 * t, 2.0, 0.3)])
    return ekf


def predicted(ekf, Ts):
    F = ekf.model.F(ekf.x, Ts)
    return ekf.model.f(ekf.x, Ts), F @ ekf.P @ F.T + ekf.model.Q(Ts)


def test_relative_tick_corrects_only_wheel_speeds():
    ekf = initialized_filter()
    t = ekf.t + TS
    x_pred, P_pred = predicted(ekf, TS)
    est = ekf.step(t, [enc(t, 5.0, 3.0), gyro(t, 0.4)])
    keep = [S.X, S.Y, S.PSI, S.RR, S.RL, S.B]
    np.testing.assert_allclose(est.x[keep], x_pred[keep], rtol=0, atol=1e-12)
    assert not np.allclose(est.x[[S.WR, S.WL]], x_pred[[S.WR, S.WL]])
    # the uncorrected block keeps its predicted covariance (it grows under Q)
    np.testing.assert_allclose(est.P[np.ix_(keep, keep)], P_pred[np.ix_(keep, keep)], rtol=1e-12, atol=1e-15)


def test_calibration_covariance_grows_without_absolute_sources():
    ekf = initialized_filter()
    before = np.diag(ekf.P)[CALIBRATION].copy()
    for _k in range(1, 200):
        t = ekf.t + TS
        ekf.step(t, [enc(t), gyro(t)])
    assert np.all(np.diag(ekf.P)[CALIBRATION] > before)


def test_absolute_tick_corrects_calibration():
    ekf = initialized_filter()
    t = ekf.t + TS
    x_pred, _ = predicted(ekf, TS)
    est = ekf.step(t, [enc(t), gyro(t), pose(t, 3.0, 2.5, 0.4)])
    assert np.all(np.abs(est.x[CALIBRATION] - x_pred[CALIBRATION]) > 0)


def test_calibration_off_holds_nominal_values():
    config = CONFIG.with_calibration(False)
    ekf = initialized_filter(config)
    for _k in range(100):
        t = ekf.t + TS
        est = ekf.step(t, [enc(t), gyro(t, 0.3), pose(t, 2.0 + t, 1.0, 0.2 + t)])
    np.testing.assert_array_equal(est.x[CALIBRATION], config.geometry.nominal_calibration())
    np.linalg.cholesky(est.P)


@pytest.mark.parametrize("backend", BACKENDS)
def test_innovations_per_source_and_variable_size(backend):
    ekf = initialized_filter(backend=backend)
    t = ekf.t + TS
    x, P = ekf.x.copy(), ekf.P.copy()
    ms = [enc(t), enc(t + 1e-3, 4.4, 3.9), gyro(t), pose(t, 2.0, 2.0, 0.3 - 2 * math.pi + 0.02)]
    ekf.step(t, ms)
    by_source = {i.source: i for i in ekf.last_innovations}
    assert list(by_source) == ["encoders", "gyro", "map_pose"]
    assert by_source["encoders"].nu.shape == (4,)  # two encoder samples stacked
    assert by_source["map_pose"].S.shape == (3, 3)
    # nu = z - h(x_pred) (yaw wrapped) and S = H P_pred H' + R, per source, from the shared model
    x_pred, P_pred = predict(CONFIG, x, P, TS)
    for source, samples in (("encoders", ms[:2]), ("gyro", ms[2:3]), ("map_pose", ms[3:])):
        model = CONFIG.sources[source].model
        nu = np.concatenate([m.value - model.h(x_pred) for m in samples])
        if source == "map_pose":
            nu[2] = wrap(nu[2])
            assert abs(nu[2] - (0.02 - x_pred[S.PSI] + 0.3)) < 1e-9
        H = np.vstack([model.H(x_pred)] * len(samples))
        R = np.kron(np.eye(len(samples)), model.R)
        np.testing.assert_allclose(by_source[source].nu, nu, rtol=0, atol=1e-12)
        np.testing.assert_allclose(by_source[source].S, H @ P_pred @ H.T + R, rtol=1e-12, atol=1e-15)
        assert by_source[source].nis == pytest.approx(float(nu @ np.linalg.inv(H @ P_pred @ H.T + R) @ nu), rel=1e-9)
    t += TS
    ekf.step(t, [])
    assert ekf.last_innovations == []


def test_streaming_api_matches_batch_steps():
    batch, stream = Ekf(CONFIG), Ekf(CONFIG)
    rng = np.random.default_rng(1)
    for k in range(120):
        t = k * TS
        ms = [enc(t - 0.004, *rng.normal(4, 0.1, 2)), gyro(t - 0.002, rng.normal(0, 0.1))]
        if k % 3 == 0:
            ms.append(pose(t - 0.001, 0.01 * k, 0.0, 0.0))
        for m in reversed(ms):  # arrival order differs from stamp order
            stream.push(m)
        a = batch.step(t, sorted(ms, key=lambda m: m.t))
        b = stream.tick(t)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12)


def test_two_gnss_receivers_without_code_changes():
    sources = dict(CONFIG.sources)
    sources.pop("map_pose")
    sources["gnss2"] = SourceConfig("gnss2", GnssModel(lever_arm_d_m=0.1, lever_arm_alpha_rad=math.pi, sigma_m=0.05))
    from dataclasses import replace

    config = replace(CONFIG, sources=sources)
    ekf = Ekf(config)
    seen = set()
    for k in range(400):
        t = k * TS
        x = 0.5 * t
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms += [gnss(t, x + 0.3, 0.0), gnss(t, x - 0.1, 0.0, source="gnss2")]
        est = ekf.step(t, ms)
        seen |= {i.source for i in ekf.last_innovations}
    assert seen == {"encoders", "gyro", "gnss", "gnss2"}
    assert abs(est.x[S.Y]) < 0.05 and abs(est.x[S.PSI]) < 0.05


def test_gating_rejects_outlier_but_not_inliers():
    sources = dict(CONFIG.sources)
    sources["map_pose"] = SourceConfig("map_pose", sources["map_pose"].model, gate_probability=0.997)
    from dataclasses import replace

    ekf = initialized_filter(replace(CONFIG, sources=sources))
    t = ekf.t + TS
    x_before = ekf.x.copy()
    ekf.step(t, [pose(t, 50.0, -40.0, 2.0)])
    gated = [i for i in ekf.last_innovations if i.gated]
    assert len(gated) == 1 and gated[0].source == "map_pose"
    assert abs(ekf.x[S.X] - x_before[S.X]) < 0.1
    assert ekf.dropped["gated:map_pose"] == 1


def test_pure_odometry_initializes_at_origin():
    ekf = Ekf(CONFIG.with_sources(["encoders", "gyro"]))
    est = ekf.step(0.0, [enc(0.0)])
    assert ekf.initialized
    np.testing.assert_array_equal(est.x[POSE], [0.0, 0.0, 0.0])


def test_gnss_only_heading_initialization():
    ekf = Ekf(CONFIG.with_sources(["encoders", "gyro", "gnss"]))
    heading = 0.7
    for k in range(200):
        t = k * TS
        d = 0.5 * t
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms.append(gnss(t, (d + 0.3) * math.cos(heading), (d + 0.3) * math.sin(heading)))
        est = ekf.step(t, ms)
    assert ekf.initialized
    assert est.x[S.PSI] == pytest.approx(heading, abs=0.02)


def test_errors_unknown_source_and_time_backwards():
    ekf = Ekf(CONFIG)
    with pytest.raises(EstimatorError, match="unknown source 'lidar'"):
        ekf.step(0.0, [Measurement(0.0, "lidar", np.zeros(2))])
    ekf.step(1.0, [])
    with pytest.raises(EstimatorError, match="backwards"):
        ekf.step(0.5, [])
    with pytest.raises(EstimatorError, match="shape"):
        ekf.step(2.0, [Measurement(2.0, "gyro", np.zeros(2))])


def test_non_finite_measurements_are_dropped_and_counted():
    ekf = initialized_filter()
    t = ekf.t + TS
    est = ekf.step(t, [Measurement(t, "gyro", np.array([np.nan]))])
    assert ekf.dropped == {"non-finite": 1}
    assert np.all(np.isfinite(est.x))


def test_gnss_initializes_when_configured_pose_source_never_arrives():
    ekf = Ekf(CONFIG)  # map_pose configured, but the localizer is lost from the start
    for k in range(200):
        t = k * TS
        ms = [enc(t, 4.0, 4.0), gyro(t, 0.0)]
        if k % 6 == 0:
            ms.append(gnss(t, 0.5 * t + 0.3, 0.0))
        est = ekf.step(t, ms)
    assert ekf.initialized
    assert abs(est.x[S.PSI]) < 0.02 and abs(est.x[S.Y]) < 0.05


# -- every tick is the textbook update (an oracle on the shared model; tests/oracles.py) ------------------

# the true heading starts at 2.6 rad and crosses +-pi at t = 3.8 s, after every initialization
ORACLE_LOG = synthetic_log(CONFIG, duration_s=7.0, seed=4, initial_pose=(2.0, -1.0, 2.6))
GATED = replace(CONFIG, sources={n: replace(s, gate_probability=0.99) for n, s in CONFIG.sources.items()})
CASES = {
    "all sources": (CONFIG, {}),
    "gnss only": (CONFIG.with_sources(["encoders", "gyro", "gnss"]), {}),
    "pure odometry": (CONFIG.with_sources(["encoders", "gyro"]), {}),
    "calibration off": (CONFIG.with_calibration(False), {}),
    "gating on": (GATED, {}),
    "bias corrected without absolute": (CONFIG, {"corrected_without_absolute": (S.WR, S.WL, S.B)}),
}


def oracle_ticks(config):
    """The oracle log's ticks with per-sample covariances (full, off-diagonal), outliers and a repeated pose."""
    out, n_gnss = [], 0
    for k, tick in enumerate(tick_schedule(ORACLE_LOG, CONFIG.estimator.rate_hz)):
        ms = []
        for m in tick.measurements:
            if m.source not in config.sources:
                continue
            n_gnss += m.source == "gnss"
            if m.source == "gnss" and n_gnss % 2:  # every other fix with its own covariance
                m = Measurement(m.t, m.source, m.value, np.array([[6e-4, 2e-4], [2e-4, 9e-4]]))
            if m.source == "map_pose" and k % 17 == 0:
                m = Measurement(m.t, m.source, m.value + np.array([0.6, -0.4, 0.3]))  # outlier, for the gate
            if m.source == "map_pose" and k % 29 == 0:
                ms.append(Measurement(m.t, m.source, m.value + 0.01, np.diag([0.04, 0.03, 1e-3])))
            ms.append(m)
        out.append((tick.t, ms))
    return out


def run_path(ekf, ticks, path):
    """(x (K, 8), P (K, 8, 8), innovation records per tick) through ``step`` or ``run_ticks``."""
    if path == "step":
        xs, Ps, recs = [], [], []
        for t, ms in ticks:
            est = ekf.step(t, ms)
            xs.append(est.x)
            Ps.append(est.P)
            recs.append(list(ekf.last_innovations))
        return np.array(xs), np.array(Ps), recs
    off = ekf.run_ticks(ticks)
    recs = [[] for _ in ticks]
    for r in range(len(off.innovations)):
        recs[int(off.innovations.tick[r])].append(off.innovations.record(r))
    return off.x, off.P, recs


def initial_tick(config, ticks):
    init = PoseInitializer(config)
    return next(k for k, (t, ms) in enumerate(ticks) if init.offer(t, [m for m in ms if finite(m)]) is not None)


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", list(CASES))
def test_every_tick_is_the_textbook_update(case, backend, path):
    """Prediction, masked gain, Joseph form (cross blocks included), psi wrap, innovations and gating, per tick.

    The Joseph form is the exact covariance for the masked (sub-optimal) gain; P = (I - K H) P_pred is
    not, and differs in the cross blocks (checked below, so this test can fail on it).
    """
    config, options = CASES[case]
    relative_rows = options.get("corrected_without_absolute", WHEEL_SPEEDS)
    ticks = oracle_ticks(config)
    ekf = Ekf(config, backend=backend, **options)
    assert ekf.backend == backend
    X, P, recs = run_path(ekf, ticks, path)
    k0 = initial_tick(config, ticks)
    assert k0 < 120
    x0, P0 = prior_state(config)
    gated = absolute_ticks = relative_ticks = 0
    joseph_matters = 0.0
    for k, (t, ms) in enumerate(ticks):
        if k == k0:  # the pose is set from the initializer (tested below); relative sources fused after it
            continue
        if k < k0:
            ms = [m for m in ms if not config.sources[m.source].model.absolute]
        x_prev, P_prev, Ts = (x0, P0, 0.0) if k == 0 else (X[k - 1], P[k - 1], t - ticks[k - 1][0])
        e = ekf_tick(config, x_prev, P_prev, Ts, ms, relative_rows)
        what = f"{case} {backend} {path} tick {k}"
        np.testing.assert_allclose(P[k], e.P, rtol=0, atol=1e-12, err_msg=what)
        np.testing.assert_allclose(X[k], e.x, rtol=0, atol=1e-10, err_msg=what)
        assert -math.pi <= X[k, S.PSI] < math.pi, what
        assert_records_equal(recs[k], e.records, what)
        gated += sum(r.gated for r in e.records)
        if e.K is not None:
            absolute_ticks += e.absolute
            relative_ticks += not e.absolute
            # how far the simple form (I - K H) P_pred (symmetrized) is from the Joseph form on this tick
            simple = (np.eye(STATE_DIM) - e.K @ e.H) @ e.P_pred
            joseph_matters = max(joseph_matters, float(np.max(np.abs(0.5 * (simple + simple.T) - e.P))))
    assert relative_ticks > 100 and (absolute_ticks > 50 or "odometry" in case)
    assert joseph_matters > 1e-9  # the test above tells the Joseph form from (I - K H) P_pred
    if case == "gating on":
        assert gated > 5
        reported = sum(r.gated for tick in recs for r in tick)
        assert sum(v for k, v in ekf.dropped.items() if k.startswith("gated:")) == reported >= gated
    # the run crosses +-pi (so the psi range check is not vacuous; pure odometry starts at heading 0)
    if case != "pure odometry":
        assert np.max(np.abs(np.diff(X[k0 + 1:, S.PSI]))) > math.pi


# -- a non-finite covariance is dropped, counted, and changes nothing ------------------------------------


def _bad_covariance_ticks(bad):
    """(ticks with bad-covariance samples added, the same ticks without them, how many were added)."""
    base = oracle_ticks(CONFIG)[:90]
    with_bad, added = [], 0
    for k, (t, ms) in enumerate(base):
        extra = []
        if k >= 40 and k % 5 == 0:
            cov = np.diag([0.01, 0.01, 1e-4])
            cov[0, 1] = cov[1, 0] = bad  # one entry is enough to poison S
            extra.append(Measurement(t, "map_pose", np.array([9.0, -7.0, 1.0]), cov))
        if k >= 40 and k % 7 == 0:
            extra.append(Measurement(t, "encoders", np.array([-9.0, 9.0]), np.diag([bad, 0.01])))
            extra.append(Measurement(t, "gyro", np.array([2.0]), np.array([[bad]])))
        if k == 61:  # a tick with nothing but a bad sample: the twin steps with no measurement at all
            ms = []
            extra.append(Measurement(t, "gnss", np.array([50.0, 50.0]), np.full((2, 2), bad)))
        added += len(extra)
        with_bad.append((t, ms[: len(ms) // 2] + extra + ms[len(ms) // 2 :]))
    clean = [(t, [m for m in ms if finite(m)]) for t, ms in with_bad]
    assert clean[61][1] == []
    return with_bad, clean, added


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
def test_non_finite_covariance_is_dropped_counted_and_changes_nothing(backend, path, bad):
    with_bad, clean, added = _bad_covariance_ticks(bad)
    ekf, twin = Ekf(CONFIG, backend=backend), Ekf(CONFIG, backend=backend)
    X, P, _ = run_path(ekf, with_bad, path)
    X_twin, P_twin, _ = run_path(twin, clean, path)
    np.testing.assert_array_equal(X, X_twin)
    np.testing.assert_array_equal(P, P_twin)
    assert ekf.dropped == {"non-finite": added} and twin.dropped == {}
    assert added > 15


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
def test_non_finite_value_is_dropped_counted_and_changes_nothing(backend, path):
    base = oracle_ticks(CONFIG)[:60]
    with_bad = [(t, ms + ([Measurement(t, "gyro", np.array([np.nan])),
                           Measurement(t, "map_pose", np.array([1.0, np.inf, 0.0]))] if k % 9 == 4 else []))
                for k, (t, ms) in enumerate(base)]
    ekf, twin = Ekf(CONFIG, backend=backend), Ekf(CONFIG, backend=backend)
    X, P, _ = run_path(ekf, with_bad, path)
    X_twin, P_twin, _ = run_path(twin, base, path)
    np.testing.assert_array_equal(X, X_twin)
    np.testing.assert_array_equal(P, P_twin)
    assert ekf.dropped == {"non-finite": 2 * 7}


# -- psi in [-pi, pi): after a prediction alone, and after a correction that crosses pi ------------------


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
def test_heading_is_wrapped_on_ticks_without_a_correction(backend, path):
    """Spinning at 2 rad/s through +-pi with no measurement at all after the first tick."""
    ticks = [(0.0, [pose(0.0, 1.0, 2.0, math.pi - 0.05), enc(0.0, 4.0, -4.0)])]
    ticks += [(k * TS, []) for k in range(1, 61)]
    X, P, _ = run_path(Ekf(CONFIG, backend=backend), ticks, path)
    assert np.all(X[:, S.PSI] >= -math.pi) and np.all(X[:, S.PSI] < math.pi)
    turned = np.sum(wrap(np.diff(X[:, S.PSI])))
    assert 1.9 < turned < 2.0  # about 2 rad/s for 1 s from pi - 0.05: it crossed +-pi
    for k in range(1, len(ticks)):  # the prediction alone: f and F P F' + Q of the shared model
        x_e, P_e = predict(CONFIG, X[k - 1], P[k - 1], TS)
        np.testing.assert_allclose(X[k], x_e, rtol=0, atol=1e-12)
        np.testing.assert_allclose(P[k], P_e, rtol=0, atol=1e-12)


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
def test_heading_is_wrapped_after_a_correction_across_pi(backend, path):
    ticks = [(0.0, [pose(0.0, 1.0, 2.0, math.pi - 1e-3), enc(0.0, 0.0, 0.0)]),
             (TS, [pose(TS, 1.0, 2.0, -math.pi + 0.05)])]  # 0.051 rad further, across +pi
    X, _, _ = run_path(Ekf(CONFIG, backend=backend), ticks, path)
    assert -math.pi <= X[1, S.PSI] < -math.pi + 0.05  # the correction moved it across pi, and it was wrapped
    assert wrap(X[1, S.PSI] - X[0, S.PSI]) > 0.01


# -- the chi-square gate: threshold, record ----------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("side", [-1, 1])
def test_gate_threshold_is_the_chi_square_quantile_of_the_sources_dimension(backend, side):
    from scipy.stats import chi2

    probability = 0.95
    sources = dict(CONFIG.sources)
    sources["gnss"] = SourceConfig("gnss", sources["gnss"].model, gate_probability=probability)
    config = replace(CONFIG, sources=sources)
    ekf = initialized_filter(config, backend=backend)
    t = ekf.t + TS
    x_pred, P_pred = predict(config, ekf.x, ekf.P, TS)
    model = config.sources["gnss"].model
    H = model.H(x_pred)
    S_m = H @ P_pred @ H.T + model.R
    direction = np.array([0.8, -0.6])
    threshold = chi2.ppf(probability, 2)
    nu = direction * math.sqrt(threshold * (1 + side * 1e-6) / (direction @ np.linalg.inv(S_m) @ direction))
    ekf.step(t, [Measurement(t, "gnss", model.h(x_pred) + nu)])
    (record,) = ekf.last_innovations
    assert record.gated == (side > 0)
    assert record.nis == pytest.approx(threshold * (1 + side * 1e-6), rel=1e-9)
    np.testing.assert_allclose(record.nu, nu, rtol=0, atol=1e-12)
    np.testing.assert_allclose(record.S, S_m, rtol=1e-12)
    assert ekf.dropped == ({"gated:gnss": 1} if side > 0 else {})
    if side > 0:  # a gated tick is the prediction alone
        np.testing.assert_allclose(ekf.x, x_pred, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ekf.P, P_pred, rtol=0, atol=1e-12)


# -- calibration frozen (the ablation), the prior, and the initial pose ---------------------------------------


def test_calibration_off_has_zero_process_noise_and_a_tiny_prior():
    config = CONFIG.with_calibration(False)
    q = CONFIG.process_noise.densities()
    np.testing.assert_array_equal(np.diag(config.model.Q(0.5))[CALIBRATION], 0.0)
    np.testing.assert_array_equal(np.diag(config.model.Q(0.5))[:5], q[:5] * 0.5)
    np.testing.assert_array_equal(np.diag(CONFIG.model.Q(0.5)), q * 0.5)
    np.testing.assert_array_equal(process_noise(config, 0.5), config.model.Q(0.5))
    for cfg in (CONFIG, config):
        x0, P0 = prior_state(cfg)
        sigma = np.array(cfg.estimator.initial_sigma, dtype=float)
        if not cfg.estimator.calibration:
            sigma[CALIBRATION] = FROZEN_CALIBRATION_SIGMA
        np.testing.assert_array_equal(P0, np.diag(sigma**2))
        np.testing.assert_array_equal(x0[CALIBRATION], cfg.geometry.nominal_calibration())
        np.testing.assert_array_equal(x0[:5], 0.0)
        ekf = Ekf(cfg)
        np.testing.assert_array_equal(ekf.x, x0)
        np.testing.assert_array_equal(ekf.P, P0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_calibration_off_keeps_the_calibration_block_exactly(backend):
    config = CONFIG.with_calibration(False)
    ekf = initialized_filter(config, backend=backend)
    for _k in range(120):
        t = ekf.t + TS
        est = ekf.step(t, [enc(t, 5.0, 3.0), gyro(t, 0.3), pose(t, 2.0 + t, 1.0, 0.2 + t)])
        np.testing.assert_array_equal(np.diag(est.P)[CALIBRATION], FROZEN_CALIBRATION_SIGMA**2)
        np.testing.assert_array_equal(est.x[CALIBRATION], config.geometry.nominal_calibration())


def test_initial_pose_from_a_pose_source_and_its_covariance():
    init = PoseInitializer(CONFIG)
    assert init.needs_absolute
    assert init.offer(0.0, [enc(0.0), gyro(0.0)]) is None
    cov = np.diag([0.1, 0.2, 0.03])
    found = init.offer(0.1, [enc(0.1), Measurement(0.1, "map_pose", np.array([3.0, -2.0, 1.0]), cov)])
    assert found.t == 0.1
    np.testing.assert_array_equal(found.pose, [3.0, -2.0, 1.0])
    np.testing.assert_array_equal(found.covariance, cov)
    assert init.result is found and init.offer(0.2, [pose(0.2, 9.0, 9.0, 0.0)]) is None
    init.reset()
    found = init.offer(0.0, [pose(0.0, 1.0, 2.0, 0.3)])
    np.testing.assert_array_equal(found.covariance, CONFIG.sources["map_pose"].model.R)


@pytest.mark.parametrize("reverse", [False, True])
def test_initial_pose_from_two_gnss_fixes_with_lever_arm(reverse):
    config = CONFIG.with_sources(["encoders", "gyro", "gnss"])
    model = config.sources["gnss"].model
    assert model.lever_arm_d_m > 0
    init = PoseInitializer(config)
    speed = -4.0 if reverse else 4.0
    first, second = np.array([10.0, 5.0]), np.array([10.0 + 0.9, 5.0 + 1.2])  # 1.5 m apart
    assert init.offer(0.0, [enc(0.0, speed, speed), gnss(0.0, *first)]) is None
    assert init.offer(0.5, [gnss(0.5, *(first + [0.3, 0.4]))]) is None  # 0.5 m: too short a baseline
    assert init.offer(0.6, [gnss(0.6, np.nan, 0.0)]) is None  # non-finite: ignored
    found = init.offer(1.0, [gnss(1.0, *second)])
    heading = math.atan2(1.2, 0.9) + (math.pi if reverse else 0.0)
    heading = float(wrap(heading))
    assert found.t == 1.0
    assert found.pose[2] == pytest.approx(heading, abs=1e-12)
    d, a = model.lever_arm_d_m, model.lever_arm_alpha_rad
    np.testing.assert_allclose(found.pose[:2], second - d * np.array([math.cos(heading + a), math.sin(heading + a)]),
                               rtol=0, atol=1e-12)
    sigma_yaw = math.hypot(math.sqrt(2 * model.sigma_m**2) / 1.5, 0.1)
    expected = np.zeros((3, 3))
    expected[:2, :2] = model.R + np.eye(2) * (d * sigma_yaw) ** 2
    expected[2, 2] = sigma_yaw**2
    np.testing.assert_allclose(found.covariance, expected, rtol=1e-12, atol=0)


def test_initial_pose_without_absolute_sources_is_the_odometry_origin():
    init = PoseInitializer(CONFIG.with_sources(["encoders", "gyro"]))
    assert not init.needs_absolute
    found = init.offer(0.5, [])
    assert found.t == 0.5
    np.testing.assert_array_equal(found.pose, np.zeros(3))
    np.testing.assert_array_equal(found.covariance, np.eye(3) * 1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_filter_takes_the_initial_pose_with_zero_cross_covariances(backend):
    ekf = Ekf(CONFIG, backend=backend)
    est = ekf.step(0.0, [enc(0.0), gyro(0.0)])
    assert not ekf.initialized and np.all(est.x[POSE] == 0.0)
    cov = np.diag([0.1, 0.2, 0.03])
    est = ekf.step(TS, [enc(TS), Measurement(TS, "map_pose", np.array([3.0, -2.0, 1.0]), cov)])
    assert ekf.initialized
    np.testing.assert_array_equal(est.x[POSE], [3.0, -2.0, 1.0])
    np.testing.assert_array_equal(est.P[np.ix_(POSE, POSE)], cov)
    np.testing.assert_array_equal(est.P[np.ix_(POSE, [3, 4, 5, 6, 7])], 0.0)
    assert [i.source for i in ekf.last_innovations] == ["encoders"]  # the initializing pose is not fused again


@pytest.mark.parametrize("value, cov, problem", [
    (np.zeros(2), None, "value of shape (2,)"),                       # a gyro sample of two values
    (np.zeros((1, 1)), None, "value of shape (1, 1)"),                # the right size, not a vector
    (np.array([0.05]), np.eye(2) * 1e-4, "covariance of shape (2, 2)"),
    (np.array([0.05]), np.zeros(1) + 1e-4, "covariance of shape (1,)"),
])
def test_the_online_step_refuses_bad_shapes_and_changes_nothing(value, cov, problem):
    """The initialized filter's fast packing checks every value and covariance (by size, dimensions, dtype)
    before the compiled tick reads them: a wrong one is the same clear error as on the general path."""
    ekf = initialized_filter()
    assert ekf._fast
    x, P, t = ekf.x, ekf.P, ekf.t + TS
    with pytest.raises(EstimatorError, match=re.escape(f"source 'gyro' gave a {problem}")):
        ekf.step(t, [enc(t), Measurement(t, "gyro", value, cov)])
    np.testing.assert_array_equal(ekf.x, x)
    np.testing.assert_array_equal(ekf.P, P)
    # values the fast packing does not take as they are (another dtype, a list) are converted: the same
    # tick as with the converted float64 arrays
    t2 = ekf.t + TS
    enc32 = enc(t2).value.astype(np.float32)
    given = [Measurement(t2, "encoders", enc32), Measurement(t2, "gyro", [0.07]), pose(t2, 1.2, 2.0, 0.3)]
    as_f8 = [Measurement(t2, "encoders", enc32.astype(float)), gyro(t2, 0.07), pose(t2, 1.2, 2.0, 0.3)]
    twin = initialized_filter()
    a, b = ekf.step(t2, given), twin.step(t2, as_f8)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert not np.array_equal(a.x, x)
