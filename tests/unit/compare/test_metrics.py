"""Metrics: known-answer cases and independent re-computations."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import chi2

from compare.harness.runner import RunResult
from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from compare.metrics.accuracy import estimate_trajectory, outage_drift, pose_errors, rpe
from compare.metrics.calibration import calibration_errors
from compare.metrics.consistency import averaged_nees, chi2_band, coherency_check, nis_by_source, pose_nees
from compare.metrics.result import RunMetrics
from compare.metrics.runtime import runtime_stats
from compare.metrics.score import score_run
from compare.metrics.stats import ErrorStats
from fusion.config import RobotConfig
from fusion.errors import LogError
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import S
from fusion.types import Innovation

GEOMETRY = RobotGeometry(track_width_m=0.5, wheel_radius_right_m=0.125, wheel_radius_left_m=0.125)
T0 = 100.0


def robot_config() -> RobotConfig:
    return RobotConfig.from_mapping({
        "name": "test",
        "geometry": {"track_width_m": 0.5, "wheel_radius_right_m": 0.125, "wheel_radius_left_m": 0.125},
        "process_noise": {"X": 1e-4, "Y": 1e-4, "psi": 1e-5, "wR": 4.0, "wL": 4.0, "RR": 1e-9, "RL": 1e-9, "b": 1e-9},
        "sources": {
            "encoders": {"kind": "encoders", "sigma_rad_s": 0.05},
            "gyro": {"kind": "gyro", "sigma_rad_s": 0.005},
            "gnss": {"kind": "gnss", "lever_arm_d_m": 0.3, "lever_arm_alpha_rad": 0.5, "sigma_m": 0.02},
            "map_pose": {"kind": "pose", "sigma_xy_m": 0.05, "sigma_yaw_rad": 0.01},
        },
    })


def model_states(duration_s=60.0, rate=60.0, v=1.0, r_of_t=lambda t: 0.2 * np.sin(0.1 * t)):
    """States integrated exactly with the model's own f: (t (K,), x (K, 8))."""
    model = DiffDriveModel(GEOMETRY)
    Ts = 1.0 / rate
    t = T0 + Ts * np.arange(int(duration_s * rate) + 1)
    x = np.zeros((t.size, 8))
    state = np.array([1.0, -2.0, 0.3, 0.0, 0.0, 0.125, 0.125, 0.0])
    for k, tk in enumerate(t):
        wR, wL = model.wheel_speeds_from_body(v, r_of_t(tk))
        state[S.WR], state[S.WL] = wR, wL
        x[k] = state
        state = model.f(state, Ts)
    return t, x


def truth_of(t, x) -> Trajectory:
    return Trajectory(t, x[:, :2], x[:, 2])


def make_run(t, x, P=None, step_ns=None, innovations=()) -> RunResult:
    K = t.size
    if P is None:
        P = np.tile(np.diag([0.01, 0.01, 0.001, 0.1, 0.1, 1e-6, 1e-6, 1e-6]), (K, 1, 1))
    if step_ns is None:
        step_ns = np.full(K, 50_000, dtype=np.int64)
    return RunResult("est", "log", t, x, P, np.asarray(step_ns), cpu_s=1.5, wall_s=2.0,
                     innovations=list(innovations))


# --------------------------------------------------------------------------- statistics


def test_error_stats_known_answer():
    s = ErrorStats.from_errors([3.0, 4.0, np.nan, 0.0])
    assert s.count == 3
    assert s.rmse == pytest.approx(math.sqrt(25.0 / 3.0))
    assert s.mean == pytest.approx(7.0 / 3.0) and s.median == 3.0 and s.max == 4.0
    assert s.p95 == pytest.approx(np.percentile([3.0, 4.0, 0.0], 95))
    empty = ErrorStats.from_errors([])
    assert empty.count == 0 and math.isnan(empty.rmse)
    assert empty.to_dict()["rmse"] is None


# --------------------------------------------------------------------------- APE


def test_constant_offset_gives_rmse_equal_to_offset():
    t, x = model_states()
    truth = truth_of(t, x)
    est = Trajectory(t, x[:, :2] + [0.3, 0.4], x[:, 2] + math.radians(2.0))
    err = pose_errors(est, truth)
    assert len(err) == t.size
    for value in (err.position.rmse, err.position.mean, err.position.median, err.position.p95, err.position.max):
        assert value == pytest.approx(0.5)
    assert err.yaw_deg.rmse == pytest.approx(2.0)
    assert err.final_yaw_deg == pytest.approx(2.0)


def test_yaw_error_is_wrapped():
    t = T0 + np.arange(10.0)
    truth = Trajectory(t, np.zeros((10, 2)), np.full(10, math.pi - 0.05))
    est = Trajectory(t, np.zeros((10, 2)), np.full(10, -math.pi + 0.05))
    err = pose_errors(est, truth)
    np.testing.assert_allclose(err.yaw_rad, 0.1, atol=1e-12)


def test_se2_alignment_recovers_a_pure_rotation_and_shift():
    t, x = model_states()
    truth = truth_of(t, x)
    theta, shift = math.radians(30.0), np.array([5.0, -3.0])
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    est = Trajectory(t, x[:, :2] @ R.T + shift, x[:, 2] + theta)  # the estimate in a rotated frame
    unaligned = pose_errors(est, truth)
    assert unaligned.position.rmse > 1.0
    aligned = pose_errors(est, truth, align=True)
    assert aligned.position.max < 1e-9
    assert np.max(np.abs(aligned.yaw_rad)) < 1e-9
    # the transform maps the estimate onto the reference: the inverse rotation
    assert aligned.alignment.yaw_rad == pytest.approx(-theta)
    back = aligned.alignment.apply(shift)  # the estimate-frame point "shift" is the reference origin
    np.testing.assert_allclose(back, [0.0, 0.0], atol=1e-9)


def test_association_against_a_sampled_source_uses_its_stamps():
    t, x = model_states()
    truth = truth_of(t, x)
    t_ref = T0 - 1.0 + np.arange(0.0, 70.0, 0.1) + 0.004  # starts before and ends after the estimate
    xy, yaw = truth.interpolate(t_ref)
    inside = np.isfinite(xy[:, 0])
    pose = SourceSeries("map_pose", "pose", t_ref[inside], np.column_stack([xy[inside], yaw[inside]]))
    err = pose_errors(truth, pose)
    np.testing.assert_array_equal(err.t, t_ref[inside][(t_ref[inside] >= t[0]) & (t_ref[inside] <= t[-1])])
    assert err.position.max < 1e-3 and err.reference == "source:map_pose"


def test_gnss_reference_compares_the_antenna_position():
    t, x = model_states()
    truth = truth_of(t, x)
    d, alpha = 0.3, 0.5
    antenna = x[:, :2] + d * np.column_stack([np.cos(x[:, 2] + alpha), np.sin(x[:, 2] + alpha)])
    gnss = SourceSeries("gnss", "gnss", t[::6], antenna[::6])
    with_arm = pose_errors(truth, gnss, lever_arm=(d, alpha))
    assert with_arm.position.max < 1e-9 and with_arm.yaw_rad is None and with_arm.yaw_deg is None
    without = pose_errors(truth, gnss)
    assert without.position.mean == pytest.approx(d)
    callable_arm = pose_errors(truth, gnss, lever_arm=lambda xy, yaw: xy + d * np.column_stack(
        [np.cos(yaw + alpha), np.sin(yaw + alpha)]))
    assert callable_arm.position.max < 1e-9
    with pytest.raises(LogError, match="yaw"):
        rpe(truth, gnss)


def test_a_non_absolute_source_is_not_a_reference():
    t = T0 + np.arange(5.0)
    enc = SourceSeries("encoders", "encoders", t, np.zeros((5, 2)))
    with pytest.raises(LogError, match="encoders"):
        pose_errors(Trajectory(t, np.zeros((5, 2)), np.zeros(5)), enc)


# --------------------------------------------------------------------------- RPE


def _se2(x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def _rpe_loop(est_xy, est_yaw, ref_xy, ref_yaw, delta):
    """Independent implementation with explicit SE(2) matrices."""
    n = len(ref_yaw)
    s = [0.0]
    for k in range(1, n):
        s.append(s[-1] + math.hypot(*(ref_xy[k] - ref_xy[k - 1])))
    trans, rot = [], []
    for i in range(n):
        j = next((j for j in range(i, n) if s[j] - s[i] >= delta), None)
        if j is None:
            continue
        d_ref = np.linalg.inv(_se2(*ref_xy[i], ref_yaw[i])) @ _se2(*ref_xy[j], ref_yaw[j])
        d_est = np.linalg.inv(_se2(*est_xy[i], est_yaw[i])) @ _se2(*est_xy[j], est_yaw[j])
        E = np.linalg.inv(d_ref) @ d_est
        trans.append(math.hypot(E[0, 2], E[1, 2]))
        rot.append(abs(math.atan2(E[1, 0], E[0, 0])))
    return np.array(trans), np.array(rot)


def test_rpe_matches_an_independent_se2_loop():
    t, x = model_states(duration_s=40.0, rate=10.0)
    truth = truth_of(t, x)
    rng = np.random.default_rng(1)
    # a drifting, noisy estimate: scale error, yaw drift and noise
    est_xy = x[:, :2] * 1.02 + rng.normal(0, 0.05, (t.size, 2))
    est_yaw = x[:, 2] + 0.01 * (t - T0) + rng.normal(0, 0.01, t.size)
    est = Trajectory(t, est_xy, est_yaw)
    result = rpe(est, truth, delta_m=5.0)
    trans, rot = _rpe_loop(est_xy, est_yaw, x[:, :2], x[:, 2], 5.0)
    assert len(result) == trans.size > 100
    np.testing.assert_allclose(result.translation_m, trans, atol=1e-9)
    np.testing.assert_allclose(result.rotation_rad, rot, atol=1e-9)
    assert np.all(result.distance_m >= 5.0)
    np.testing.assert_allclose(result.translation_pct.mean, np.mean(100 * trans / result.distance_m))
    # a perfect estimate has zero RPE; a rigidly moved one too
    assert rpe(truth, truth, 5.0).translation.max < 1e-12
    moved = Trajectory(t, x[:, :2] @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + 7.0, x[:, 2] + math.pi / 2)
    assert rpe(moved, truth, 5.0).translation.max < 1e-9


# --------------------------------------------------------------------------- outage drift


def test_known_drift_at_the_end_of_a_window():
    t, x = model_states(duration_s=100.0)
    truth = truth_of(t, x)
    t0, t1 = T0 + 30.0, T0 + 70.00833  # t1 between two ticks
    drift_rate = np.array([0.01, 0.02])  # m/s
    age = np.clip(t - t0, 0.0, None)
    est_xy = x[:, :2] + age[:, None] * drift_rate
    est_yaw = x[:, 2] + math.radians(0.05) * age
    est = Trajectory(t, est_xy, est_yaw)
    (d,) = outage_drift(est, truth, [(t0, t1)])
    t_eval = t[t <= t1][-1]
    assert d.t_eval == t_eval and t_eval < t1
    assert d.drift_m == pytest.approx(np.linalg.norm(drift_rate) * (t_eval - t0))
    assert d.yaw_drift_deg == pytest.approx(0.05 * (t_eval - t0))
    assert d.error_t0_m == pytest.approx(0.0, abs=1e-9)
    assert d.distance_m == pytest.approx(1.0 * (t1 - t0), rel=1e-3)  # v = 1 m/s
    out = d.to_dict(T0)
    assert out["t0"] == pytest.approx(30.0) and out["t1"] == pytest.approx(70.00833)


# --------------------------------------------------------------------------- coherency (E2)


def test_coherency_zero_for_a_consistent_trajectory_and_not_for_scaled_velocity():
    t, x = model_states(duration_s=60.0)
    ok = coherency_check((t, x), GEOMETRY)
    assert np.max(np.abs(ok.distance_error_m)) < 1e-9
    assert np.max(np.abs(ok.yaw_error_rad)) < 1e-9
    assert ok.s_pose_m[-1] == pytest.approx(60.0, rel=1e-6)
    scaled = x.copy()
    scaled[:, [S.RR, S.RL]] *= 1.1  # radii 10 % too big: velocities 10 % too high, poses unchanged
    bad = coherency_check(make_run(t, scaled), DiffDriveModel(GEOMETRY))
    assert bad.final_distance_error_m == pytest.approx(-0.1 * 60.0, rel=1e-6)
    assert abs(bad.final_yaw_error_deg) > 0.1
    np.testing.assert_allclose(bad.yaw_error_rad, -0.1 * bad.yaw_pose_rad, atol=1e-9)
    late = coherency_check((t, x), GEOMETRY, t_from=T0 + 30.0)
    assert late.t[0] >= T0 + 30.0 and late.s_pose_m[0] == 0.0


# --------------------------------------------------------------------------- consistency


def test_known_nees_for_a_hand_made_covariance():
    t = T0 + np.arange(4.0)
    truth = Trajectory(t, np.zeros((4, 2)), np.full(4, math.pi - 0.05))
    x = np.zeros((4, 8))
    x[:, S.X], x[:, S.Y], x[:, S.PSI] = 0.2, -0.3, -math.pi + 0.05  # yaw error +0.1 after wrapping
    P = np.tile(np.eye(8), (4, 1, 1))
    P[:, 0, 0], P[:, 1, 1], P[:, 2, 2] = 0.04, 0.09, 0.01
    P[3, 0, 0] = 0.01  # one tick with a smaller X variance: 4 + 1 + 1
    result = pose_nees((t, x, P), truth)
    np.testing.assert_allclose(result.nees, [3.0, 3.0, 3.0, 6.0])
    assert result.mean == pytest.approx(3.75)
    lo, hi = chi2.ppf([0.025, 0.975], 3)
    assert result.band == pytest.approx((lo, hi))
    assert result.fraction_in_band == 1.0  # 6.0 < 9.35
    # correlated covariance: compare with an explicit inverse
    A = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.01]])
    P2 = P.copy()
    P2[:, :3, :3] = A
    e = np.array([0.2, -0.3, 0.1])
    assert pose_nees((t, x, P2), truth).nees[0] == pytest.approx(e @ np.linalg.inv(A) @ e)


def test_averaged_nees_band_uses_n_runs_times_dof():
    lo, hi = chi2_band(3, n_runs=10)
    assert lo == pytest.approx(chi2.ppf(0.025, 30) / 10) and hi == pytest.approx(chi2.ppf(0.975, 30) / 10)
    runs = np.full((10, 5), 3.0)
    runs[:, 4] = 6.0  # above the averaged band's upper limit (~4.6)
    res = averaged_nees(runs)
    assert res.n_runs == 10 and res.fraction_in_band == pytest.approx(0.8)
    # Monte Carlo: consistent NEES samples stay mostly in the band
    rng = np.random.default_rng(0)
    mc = averaged_nees(rng.chisquare(3, (20, 2000)))
    assert 0.92 < mc.fraction_in_band < 0.98


def test_nis_per_source():
    rng = np.random.default_rng(2)
    inns = []
    for k in range(2000):
        nu = rng.normal(size=2)
        inns.append(Innovation(T0 + k * 0.1, "gnss", nu, np.eye(2), float(nu @ nu)))
        nu1 = rng.normal(size=1) * 3.0  # inconsistent: 9x the NIS
        inns.append(Innovation(T0 + k * 0.1, "gyro", nu1, np.eye(1), float(nu1 @ nu1)))
    inns.append(Innovation(T0, "gnss", np.array([50.0, 0.0]), np.eye(2), 2500.0, gated=True))
    stats = nis_by_source(inns)
    assert stats["gnss"].count == 2000 and stats["gnss"].gated == 1
    assert stats["gnss"].mean_nis == pytest.approx(2.0, rel=0.1) and stats["gnss"].mean_dof == 2.0
    assert 0.92 < stats["gnss"].fraction_in_band < 0.98
    assert stats["gyro"].mean_nis == pytest.approx(9.0, rel=0.1) and stats["gyro"].fraction_in_band < 0.7
    with_gated = nis_by_source(inns, include_gated=True)
    assert with_gated["gnss"].count == 2001
    assert nis_by_source(inns, t_min=T0 + 100.0)["gnss"].count == 1000


# --------------------------------------------------------------------------- runtime and calibration


def test_runtime_stats():
    step_ns = np.array([1_000, 2_000, 3_000, 4_000, 100_000])
    rt = runtime_stats(step_ns, duration_s=0.22, cpu_time_s=0.5)
    assert rt.mean_us == pytest.approx(22.0) and rt.p50_us == pytest.approx(3.0) and rt.max_us == 100.0
    assert rt.p99_us == pytest.approx(np.percentile([1, 2, 3, 4, 100], 99))
    assert rt.total_step_s == pytest.approx(110e-6)
    assert rt.realtime_factor == pytest.approx(0.22 / 110e-6)
    assert rt.cpu_time_s == 0.5 and rt.ticks == 5


def test_calibration_errors():
    t = T0 + np.arange(100.0)
    x = np.zeros((100, 8))
    x[:, S.RR] = 0.126
    x[:, S.RL] = np.linspace(0.13, 0.124, 100)
    x[:, S.B] = 0.001
    truth = CalibrationTruth(t, np.full(100, 0.125), np.full(100, 0.124), np.zeros(100))
    cal = calibration_errors((t, x), truth, last_fraction=0.1)
    np.testing.assert_allclose(cal.final, [0.001, 0.0, 0.001], atol=1e-15)
    assert cal.rms_last[0] == pytest.approx(0.001)
    expected = np.sqrt(np.mean((x[-10:, S.RL] - 0.124) ** 2))
    assert cal.rms_last[1] == pytest.approx(expected)
    d = cal.to_dict()
    assert d["RR"]["final"] == pytest.approx(0.001) and d["last_fraction"] == 0.1


# --------------------------------------------------------------------------- score_run


def _scored_inputs():
    t, x = model_states(duration_s=60.0)
    truth = truth_of(t, x)
    est_x = x.copy()
    est_x[:, S.X] += 0.1  # constant 0.1 m error ...
    warm = t < T0 + 5.0
    est_x[warm, S.Y] += 10.0  # ... and a huge one during the warm-up
    sources = {
        "encoders": SourceSeries("encoders", "encoders", t, x[:, [S.WR, S.WL]]),
        "gnss": SourceSeries("gnss", "gnss", t[::6], x[::6, :2]),
    }
    cal = CalibrationTruth(t, np.full(t.size, 0.125), np.full(t.size, 0.125), np.zeros(t.size))
    log = Log("synthetic", sources, reference=truth, calibration_truth=cal)
    inns = [Innovation(float(tk), "gnss", np.array([0.1, -0.1]), np.eye(2) * 0.01, 2.0) for tk in t[::6]]
    run = make_run(t, est_x, innovations=inns)
    return t, x, log, run


def test_score_run_keys_values_and_warmup():
    t, x, log, run = _scored_inputs()
    windows = [(T0 + 20.0, T0 + 30.0)]
    metrics = score_run(run, log, None, windows, robot_config())
    assert metrics.position_rmse_m == pytest.approx(0.1) and metrics.last_outage_drift_m == pytest.approx(0.1)
    assert metrics.last_outage is metrics.outage[-1] and metrics.step_time_us.mean == 50.0
    result = metrics.to_dict()
    json.dumps(result, allow_nan=False)  # strictly JSON-serialisable
    assert RunMetrics.from_dict(result).to_dict() == result  # what a sweep stores reads back the same
    for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "outage", "nees_mean",
                "step_time_us", "realtime_factor", "cpu_time_s", "position", "yaw_deg"):
        assert key in result
    assert result["reference"] == "ground_truth"
    assert result["position_rmse_m"] == pytest.approx(0.1)  # the warm-up's 10 m are excluded
    assert result["position_final_m"] == pytest.approx(0.1)
    assert result["yaw_rmse_deg"] == pytest.approx(0.0, abs=1e-9)
    assert result["position"]["count"] == np.count_nonzero(t >= T0 + 5.0)
    (o,) = result["outage"]
    assert o["t0"] == pytest.approx(20.0) and o["t1"] == pytest.approx(30.0)
    assert o["drift_m"] == pytest.approx(0.1) and o["distance_m"] == pytest.approx(10.0, rel=1e-3)
    assert result["nees_mean"] == pytest.approx(0.1**2 / 0.01)
    assert result["step_time_us"] == {"mean": 50.0, "p50": 50.0, "p99": 50.0, "max": 50.0}
    assert result["realtime_factor"] == pytest.approx(log.duration_s / (t.size * 50e-6))
    assert result["cpu_time_s"] == 1.5
    assert result["nis"]["gnss"]["mean_nis"] == 2.0
    assert abs(result["coherency"]["distance_final_m"]) < 1e-9
    assert result["calibration"]["RR"]["final"] == pytest.approx(0.0)
    assert result["rpe"]["translation_m"]["max"] < 1e-9
    assert result["distance_m"] == pytest.approx(55.0, rel=1e-3)
    with_warmup_0 = score_run(run, log, None, windows, robot_config(), warmup_s=0.0)
    assert with_warmup_0.position_rmse_m > 1.0


def test_score_run_against_a_withheld_gnss_source_uses_the_lever_arm():
    t, x, log, run = _scored_inputs()
    d, alpha = 0.3, 0.5  # as in robot_config()
    antenna = x[:, :2] + d * np.column_stack([np.cos(x[:, 2] + alpha), np.sin(x[:, 2] + alpha)])
    gnss_ref = SourceSeries("gnss", "gnss", t[::6], antenna[::6])
    no_truth = Log("no_truth", log.sources)
    metrics = score_run(run, no_truth, gnss_ref, [], robot_config())
    assert metrics.last_outage is None and metrics.last_outage_drift_m is None  # no outage window
    result = metrics.to_dict()
    json.dumps(result, allow_nan=False)
    assert result["reference"] == "source:gnss"
    assert result["position_rmse_m"] == pytest.approx(0.1, rel=1e-6)
    assert result["yaw_rmse_deg"] is None and result["yaw_deg"] is None and result["rpe"] is None
    assert result["nees_mean"] is None and result["calibration"] is None
    without_config = score_run(run, no_truth, gnss_ref, [], None)
    assert without_config.position_rmse_m > 0.15 and without_config.coherency is None
    with pytest.raises(LogError, match="reference"):
        score_run(run, no_truth, None, [], None)


def test_estimate_trajectory_from_run():
    t, x = model_states(duration_s=2.0)
    traj = estimate_trajectory(make_run(t, x))
    np.testing.assert_array_equal(traj.xy, x[:, :2])
    np.testing.assert_array_equal(traj.yaw, x[:, 2])


def test_scoring_refuses_a_non_finite_estimate_naming_the_log_and_tick():
    from compare.metrics.score import require_finite
    from fusion.errors import EstimatorError

    t = np.arange(5) * 0.1
    x = np.zeros((5, 8))
    x[3, 1] = np.inf
    run = RunResult("ekf", "l", t, x, np.tile(np.eye(8), (5, 1, 1)), np.zeros(5, dtype=np.int64), 0.0, 0.0)
    with pytest.raises(EstimatorError, match=r"non-finite estimate on log 'walk' at tick t=0\.300000 s \(4 of 5; 1 such"):
        require_finite(run, "walk")
    x[3, 1] = 0.0
    require_finite(run, "walk")  # finite: no error
