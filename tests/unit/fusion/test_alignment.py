"""Frame alignment (paper Section II, Horn's closed form): fusion.alignment and `locbench align`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from compare.log import Log, SourceSeries
from fusion.alignment import (
    align_sources,
    apply_lever_arm,
    associate,
    horizontal_sigma,
    horn_align_2d,
    horn_align_3d,
    select_reliable,
)
from fusion.config import Transform2D
from fusion.errors import LocbenchError, LogError

LEVER = (0.30, 0.4)


def random_rotation_3d(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


# --------------------------------------------------------------------------- Horn, exact


@pytest.mark.parametrize("seed", range(10))
def test_horn_2d_recovers_random_transform_exactly(seed):
    rng = np.random.default_rng(seed)
    T = Transform2D(rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-math.pi, math.pi))
    p = rng.uniform(-50, 50, size=(int(rng.integers(2, 200)), 2))
    fit = horn_align_2d(p, T.apply(p))
    assert abs(fit.transform.x_m - T.x_m) < 1e-9
    assert abs(fit.transform.y_m - T.y_m) < 1e-9
    assert yaw_error(fit.transform.yaw_rad, T.yaw_rad) < 1e-9
    assert fit.residuals.rms_m < 1e-9 and fit.residuals.max_m < 1e-9
    assert fit.residuals.count == p.shape[0]


@pytest.mark.parametrize("seed", range(10))
def test_horn_3d_recovers_random_transform_exactly(seed):
    rng = np.random.default_rng(100 + seed)
    R = random_rotation_3d(rng)
    t = rng.uniform(-500, 500, size=3)
    p = rng.uniform(-50, 50, size=(int(rng.integers(3, 200)), 3))
    fit = horn_align_3d(p, p @ R.T + t)
    assert np.max(np.abs(fit.transform.rotation - R)) < 1e-9
    assert np.max(np.abs(fit.transform.translation - t)) < 1e-9
    assert abs(np.linalg.det(fit.transform.rotation) - 1.0) < 1e-12
    assert abs(np.linalg.norm(fit.quaternion) - 1.0) < 1e-12
    assert fit.residuals.max_m < 1e-9


def test_horn_3d_planar_points_match_2d():
    rng = np.random.default_rng(7)
    T = Transform2D(3.0, -4.0, 2.5)
    p = rng.uniform(-10, 10, size=(30, 2))
    q = T.apply(p)
    fit3 = horn_align_3d(np.column_stack([p, np.zeros(30)]), np.column_stack([q, np.zeros(30)]))
    R = fit3.transform.rotation
    assert abs(math.atan2(R[1, 0], R[0, 0]) - T.yaw_rad) < 1e-9
    assert np.allclose(fit3.transform.translation, [3.0, -4.0, 0.0], atol=1e-9)


def test_transform_helpers_round_trip():
    rng = np.random.default_rng(3)
    fit = horn_align_3d(p := rng.normal(size=(10, 3)), p @ random_rotation_3d(rng).T + 1.0)
    T = fit.transform
    assert np.allclose(T.inverse().apply(T.apply(p)), p, atol=1e-12)
    assert np.allclose(T.matrix[:3, :3], T.rotation)


# --------------------------------------------------------------------------- Horn, noise and weights


def test_horn_2d_noisy_estimate_is_unbiased():
    """Isotropic noise sigma = 5 cm on both sets, 100 points over 40 m, 400 trials.

    Bound: the mean error over trials is within 4 standard errors of zero
    (standard error = sample std / sqrt(trials)); the spread itself matches
    the Cramer-Rao scale sigma * sqrt(2 / N) for translation.
    """
    rng = np.random.default_rng(42)
    T = Transform2D(12.0, -7.0, 0.8)
    sigma, n, trials = 0.05, 100, 400
    errs = np.empty((trials, 3))
    for k in range(trials):
        p = rng.uniform(-20, 20, size=(n, 2))
        q = T.apply(p)
        fit = horn_align_2d(p + rng.normal(0, sigma, p.shape), q + rng.normal(0, sigma, q.shape))
        # error of the translation at the points' centroid (decoupled from yaw)
        c = p.mean(axis=0)
        errs[k] = [*(fit.transform.apply(c) - T.apply(c)), math.remainder(fit.transform.yaw_rad - T.yaw_rad, 2 * math.pi)]
    mean, std = errs.mean(axis=0), errs.std(axis=0, ddof=1)
    assert np.all(np.abs(mean) < 4 * std / math.sqrt(trials)), (mean, std)
    assert np.all(std[:2] < 2 * sigma * math.sqrt(2 / n))


def test_horn_3d_noisy_estimate_is_unbiased():
    rng = np.random.default_rng(43)
    R = random_rotation_3d(rng)
    t = np.array([1.0, 2.0, 3.0])
    sigma, n, trials = 0.05, 100, 300
    errs = np.empty((trials, 6))
    for k in range(trials):
        p = rng.uniform(-20, 20, size=(n, 3))
        q = p @ R.T + t + rng.normal(0, sigma, (n, 3))
        fit = horn_align_3d(p, q)
        dR = fit.transform.rotation @ R.T  # small rotation
        rotvec = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        c = p.mean(axis=0)
        errs[k] = [*(fit.transform.apply(c) - (R @ c + t)), *rotvec]
    mean, std = errs.mean(axis=0), errs.std(axis=0, ddof=1)
    assert np.all(np.abs(mean) < 4 * std / math.sqrt(trials)), (mean, std)


def test_weights_select_the_consistent_points():
    rng = np.random.default_rng(5)
    T = Transform2D(1.0, 2.0, -0.3)
    p = rng.uniform(-10, 10, size=(40, 2))
    q = T.apply(p)
    q[:10] += rng.uniform(-3, 3, size=(10, 2))  # ten outliers
    w = np.ones(40)
    w[:10] = 0.0
    fit = horn_align_2d(p, q, w)
    assert abs(fit.transform.x_m - 1.0) < 1e-9 and abs(fit.transform.yaw_rad + 0.3) < 1e-9
    assert fit.residuals.weighted_rms_m < 1e-9 and fit.residuals.max_m > 0.1  # max over all points
    unweighted = horn_align_2d(p, q)
    assert abs(unweighted.transform.x_m - 1.0) > 1e-3
    # integer weights equal duplicated points
    w2 = rng.integers(1, 4, size=40).astype(float)
    dup = np.repeat(np.arange(40), w2.astype(int))
    a, b = horn_align_2d(p, q, w2), horn_align_2d(p[dup], q[dup])
    assert abs(a.transform.yaw_rad - b.transform.yaw_rad) < 1e-12 and abs(a.transform.x_m - b.transform.x_m) < 1e-9
    a3 = horn_align_3d(np.column_stack([p, p[:, 0] * 0.1]), np.column_stack([q, p[:, 0] * 0.1]), w2)
    b3 = horn_align_3d(np.column_stack([p, p[:, 0] * 0.1])[dup], np.column_stack([q, p[:, 0] * 0.1])[dup])
    assert np.allclose(a3.transform.rotation, b3.transform.rotation, atol=1e-12)


def test_reflection_is_not_returned_as_rotation():
    rng = np.random.default_rng(9)
    p = rng.uniform(-10, 10, size=(50, 3))
    mirror = np.diag([1.0, 1.0, -1.0])
    fit = horn_align_3d(p, p @ mirror.T)
    assert abs(np.linalg.det(fit.transform.rotation) - 1.0) < 1e-12
    assert np.allclose(fit.transform.rotation @ fit.transform.rotation.T, np.eye(3), atol=1e-12)
    assert fit.residuals.rms_m > 1.0  # a proper rotation cannot explain a mirror
    p2 = p[:, :2]
    fit2 = horn_align_2d(p2, p2 * [1.0, -1.0])
    assert abs(np.linalg.det(fit2.transform.rotation) - 1.0) < 1e-12
    assert fit2.residuals.rms_m > 1.0


@pytest.mark.parametrize("make", [
    lambda: horn_align_2d(np.zeros((1, 2)), np.zeros((1, 2))),                      # too few
    lambda: horn_align_2d(np.ones((5, 2)), np.random.default_rng(0).normal(size=(5, 2))),  # coincident source
    lambda: horn_align_2d(np.zeros((3, 3)), np.zeros((3, 3))),                      # not (N, 2)
    lambda: horn_align_2d(np.zeros((3, 2)), np.zeros((4, 2))),                      # mismatch
    lambda: horn_align_2d(np.array([[0.0, 0], [1, np.nan]]), np.zeros((2, 2))),    # NaN
    lambda: horn_align_2d(np.eye(2), np.eye(2), weights=np.array([1.0, -1.0])),     # negative weight
    lambda: horn_align_2d(np.eye(2), np.eye(2), weights=np.array([1.0, 0.0])),      # one positive weight
    lambda: horn_align_3d(np.eye(3)[:2], np.eye(3)[:2]),                            # too few
    lambda: horn_align_3d(np.outer(np.arange(5.0), [1, 2, 3]), np.random.default_rng(0).normal(size=(5, 3))),
    lambda: horn_align_3d(np.random.default_rng(0).normal(size=(5, 3)), np.outer(np.arange(5.0), [1, 2, 3])),
    lambda: horn_align_3d(np.full((4, 3), np.inf), np.zeros((4, 3))),
    lambda: horn_align_3d(np.zeros((4, 2)), np.zeros((4, 2))),
])
def test_degenerate_inputs_raise(make):
    with pytest.raises(LogError) as info:
        make()
    assert isinstance(info.value, ValueError) and isinstance(info.value, LocbenchError)
    assert "alignment" in str(info.value)


# --------------------------------------------------------------------------- synthetic mapping run


def mapping_run(T_map_enu: Transform2D, *, lever=LEVER, duration_s=60.0, gnss_hz=10.0, pose_hz=20.0,
                gnss_offset_s=0.013, gnss_sigma=None, bad_interval=None, rng=None):
    """Robot on a smooth closed curve in the map frame; GNSS antenna in raw ENU at gnss_hz, pose at pose_hz.

    bad_interval: (t0, t1, sigma_m) where the GNSS reports (and has) a large error.
    """

    def truth(t):
        x = 8.0 * np.sin(0.1 * t) + 2.0 * np.sin(0.23 * t)
        y = 5.0 * np.sin(0.2 * t) - 1.0 * np.cos(0.07 * t)
        dx = 0.8 * np.cos(0.1 * t) + 0.46 * np.cos(0.23 * t)
        dy = 1.0 * np.cos(0.2 * t) + 0.07 * np.sin(0.07 * t)
        return np.column_stack([x, y]), np.arctan2(dy, dx)

    t_pose = np.arange(0.0, duration_s, 1.0 / pose_hz)
    xy, yaw = truth(t_pose)
    pose = SourceSeries("map_pose", "pose", t_pose, np.column_stack([xy, yaw]),
                        np.tile(np.diag([0.05**2, 0.05**2, 0.01**2]), (t_pose.size, 1, 1)))
    t_gnss = np.arange(gnss_offset_s, duration_s, 1.0 / gnss_hz)
    gxy, gyaw = truth(t_gnss)
    antenna_map = apply_lever_arm(gxy, gyaw, *lever)
    enu = T_map_enu.inverse().apply(antenna_map)
    sig = np.full(t_gnss.size, 0.02)
    if bad_interval is not None:
        bad = (t_gnss >= bad_interval[0]) & (t_gnss <= bad_interval[1])
        sig[bad] = bad_interval[2]
        enu[bad] += (rng or np.random.default_rng(0)).normal(0, bad_interval[2], (int(bad.sum()), 2))
    if gnss_sigma is not None:
        enu += (rng or np.random.default_rng(0)).normal(0, gnss_sigma, enu.shape)
    cov = np.zeros((t_gnss.size, 2, 2))
    cov[:, 0, 0] = cov[:, 1, 1] = sig**2
    gnss = SourceSeries("gnss", "gnss", t_gnss, enu, cov)
    return gnss, pose


T_TRUE = Transform2D(x_m=-37.25, y_m=112.5, yaw_rad=math.radians(63.0))


def test_associate_10hz_to_20hz_recovers_transform():
    gnss, pose = mapping_run(T_TRUE)
    assoc = associate(gnss, pose)
    assert assoc.interpolated == "target"  # pose at 20 Hz is interpolated at the 10 Hz GNSS stamps
    assert len(assoc) == gnss.t.size and assoc.n_dropped == 0  # every GNSS stamp lies inside the pose stream
    result = align_sources(gnss, pose, target_lever_arm=LEVER)
    T = result.transform
    assert math.hypot(T.x_m - T_TRUE.x_m, T.y_m - T_TRUE.y_m) < 0.01
    assert math.degrees(yaw_error(T.yaw_rad, T_TRUE.yaw_rad)) < 0.05
    assert result.residuals.rms_m < 1e-3 and result.residuals.count == len(assoc)
    assert "lever arm" in result.compared
    # the same run the other way round: pose is the source, GNSS the target
    back = align_sources(pose, gnss, source_lever_arm=LEVER)
    Tb = back.transform.inverse()
    assert back.association.interpolated == "source"
    assert math.hypot(Tb.x_m - T_TRUE.x_m, Tb.y_m - T_TRUE.y_m) < 0.01
    assert math.degrees(yaw_error(Tb.yaw_rad, T_TRUE.yaw_rad)) < 0.05


def test_associate_with_noise_meets_acceptance_bound():
    gnss, pose = mapping_run(T_TRUE, gnss_sigma=0.02, rng=np.random.default_rng(11))
    result = align_sources(gnss, pose, target_lever_arm=LEVER)
    T = result.transform
    assert math.hypot(T.x_m - T_TRUE.x_m, T.y_m - T_TRUE.y_m) < 0.05
    assert math.degrees(yaw_error(T.yaw_rad, T_TRUE.yaw_rad)) < 0.2
    assert 0.01 < result.residuals.rms_m < 0.04


def test_ignoring_the_lever_arm_biases_the_fit():
    gnss, pose = mapping_run(T_TRUE)
    result = align_sources(gnss, pose)
    assert result.residuals.rms_m > 0.1  # the 30 cm lever arm shows up in the residuals


def test_association_drops_samples_across_gaps_and_wraps_yaw():
    t = np.round(np.arange(0.0, 10.0, 0.05), 9)
    # two outages of the dense (20 Hz) source: 4.0 -> 4.6 (0.6 s) and 7.0 -> 7.3 (0.3 s)
    keep = ((t <= 4.0) | (t >= 4.6)) & ((t <= 7.0) | (t >= 7.3))
    yaw = np.pi - 0.01 + 0.5 * t  # crosses +pi -> -pi
    dense = SourceSeries("pose", "pose", t[keep], np.column_stack([t, t, wrap(yaw)])[keep])
    ts = np.round(np.arange(0.025, 10.0, 0.1), 9)
    sparse = SourceSeries("gnss", "gnss", ts, np.column_stack([ts, ts]))
    a = associate(sparse, dense, max_gap_s=0.2)
    # Kept when the dense neighbours before and after are each within 0.2 s:
    # nothing inside the 0.6 s outage; inside the 0.3 s one only 7.125 (0.125 s / 0.175 s away);
    # after the dense stream's last stamp (9.95) nothing.
    dropped = ((ts > 4.0) & (ts < 4.6)) | (ts == 7.025) | (ts == 7.225) | (ts > 9.95)
    assert np.array_equal(np.isin(ts, a.t), ~dropped), ts[np.isin(ts, a.t) == dropped]
    assert a.n_dropped == int(dropped.sum())
    assert np.allclose(a.target_z[:, 0], a.t)  # linear in time is exact
    assert np.allclose(wrap(a.target_z[:, 2] - (np.pi - 0.01 + 0.5 * a.t)), 0.0, atol=1e-12)
    assert np.all(np.abs(a.target_z[:, 2]) <= np.pi)
    assert len(associate(sparse, dense, max_gap_s=0.03)) > 0  # regular neighbours are 0.025 s away
    with pytest.raises(LogError):
        associate(sparse, dense, max_gap_s=0.0)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_exact_stamp_match_needs_no_neighbours():
    t = np.array([0.0, 1.0, 2.0])
    a = SourceSeries("a", "gnss", t, np.column_stack([t, t]))
    b = SourceSeries("b", "gnss", t, np.column_stack([2 * t, t]))
    assoc = associate(a, b, max_gap_s=0.1)
    assert len(assoc) == 3 and np.allclose(assoc.target_z[:, 0], 2 * t)


# --------------------------------------------------------------------------- segment selection


def test_horizontal_sigma_takes_largest_eigenvalue():
    cov = np.zeros((2, 3, 3))
    cov[0, :2, :2] = [[0.04, 0.0], [0.0, 0.01]]
    cov[1, :2, :2] = [[0.02, 0.01], [0.01, 0.02]]
    cov[:, 2, 2] = 100.0  # yaw variance is ignored
    assert np.allclose(horizontal_sigma(cov), [0.2, math.sqrt(0.03)])
    assert horizontal_sigma(None, 4).shape == (4,)


def test_segment_selection_drops_the_high_covariance_part():
    rng = np.random.default_rng(12)
    gnss, pose = mapping_run(T_TRUE, bad_interval=(20.0, 35.0, 1.5), rng=rng)
    result = align_sources(gnss, pose, target_lever_arm=LEVER)
    sel = result.selection
    bad_stamps = (result.association.t >= 20.0) & (result.association.t <= 35.0)
    assert sel.n_high_sigma == int(bad_stamps.sum()) > 100
    assert not np.any(sel.keep & bad_stamps)
    assert sel.n_kept == sel.n_total - sel.n_high_sigma
    assert len(sel.segments) == 2 and sel.segments[0][1] < 20.0 < 35.0 < sel.segments[1][0]
    T = result.transform
    assert math.hypot(T.x_m - T_TRUE.x_m, T.y_m - T_TRUE.y_m) < 0.01
    assert result.residuals.max_m < 1e-3
    # without selection (a huge threshold) the bad part spoils the fit
    loose = align_sources(gnss, pose, target_lever_arm=LEVER, max_sigma_m=10.0)
    assert loose.residuals.max_m > 1.0
    # weighting by the covariances also tames it, less well than dropping
    w = align_sources(gnss, pose, target_lever_arm=LEVER, max_sigma_m=10.0, weighted=True)
    assert math.hypot(w.transform.x_m - T_TRUE.x_m, w.transform.y_m - T_TRUE.y_m) < 0.05


def test_weighting_takes_the_covariances_of_either_side_and_needs_one():
    rng = np.random.default_rng(12)
    gnss, pose = mapping_run(T_TRUE, bad_interval=(20.0, 35.0, 1.5), rng=rng)
    bare_gnss, bare_pose = dataclasses.replace(gnss, cov=None), dataclasses.replace(pose, cov=None)

    def error_m(result):
        T = result.transform
        return math.hypot(T.x_m - T_TRUE.x_m, T.y_m - T_TRUE.y_m)

    loose = align_sources(gnss, bare_pose, target_lever_arm=LEVER, max_sigma_m=10.0)
    # the GNSS (source) covariances alone weight the fit, and tame the bad part as both sides' do
    one_sided = align_sources(gnss, bare_pose, target_lever_arm=LEVER, max_sigma_m=10.0, weighted=True)
    assert one_sided.weighted and error_m(one_sided) < 0.05 < error_m(loose)
    with pytest.raises(LogError, match="weighted=True needs per-sample covariances"):
        align_sources(bare_gnss, bare_pose, target_lever_arm=LEVER, max_sigma_m=10.0, weighted=True)


def test_min_segment_length_drops_short_segments():
    t = np.arange(0.0, 10.0, 0.1)
    sig = np.full(t.size, 0.02)
    sig[(t > 2.0) & (t < 2.6)] = 1.0  # segment [0, 2.0] stays, [2.6, 3.0] is short
    sig[(t > 3.0) & (t < 4.0)] = 1.0
    cov = np.zeros((t.size, 2, 2))
    cov[:, 0, 0] = cov[:, 1, 1] = sig**2
    sel = select_reliable(t, cov, None, max_sigma_m=0.1, min_segment_s=1.0)
    kept_t = t[sel.keep]
    assert kept_t.min() == 0.0 and not np.any((kept_t > 2.0) & (kept_t < 4.0))
    assert sel.n_short == int(np.count_nonzero((t >= 2.55) & (t <= 3.05)))
    assert len(sel.segments) == 2
    all_kept = select_reliable(t, None, None)
    assert all_kept.n_kept == t.size and all_kept.segments == ((0.0, float(t[-1])),)
    # a time gap breaks a segment too
    t_gap = np.concatenate([np.arange(0, 1.0, 0.1), np.arange(5.0, 5.5, 0.1)])
    sel_gap = select_reliable(t_gap, None, None, min_segment_s=0.8)
    assert sel_gap.n_kept == 10 and len(sel_gap.segments) == 1


def test_align_sources_reports_too_few_reliable_pairs():
    gnss, pose = mapping_run(T_TRUE, duration_s=5.0, bad_interval=(0.0, 5.0, 1.0))
    with pytest.raises(LogError, match="reliable"):
        align_sources(gnss, pose)


def test_lever_arm_on_a_position_only_series_is_refused():
    gnss, pose = mapping_run(T_TRUE, duration_s=5.0)
    with pytest.raises(LogError, match="yaw"):
        align_sources(gnss, pose, source_lever_arm=LEVER)


# --------------------------------------------------------------------------- the command


def _log(T=T_TRUE, **kw) -> Log:
    gnss, pose = mapping_run(T, **kw)
    return Log("synthetic-mapping", {"gnss": gnss, "map_pose": pose},
               metadata={"true_T_work_enu": {"x_m": T.x_m, "y_m": T.y_m, "yaw_rad": T.yaw_rad}})


def _robot_with_lever(lever=LEVER):
    from compare.io.config import load_robot_config

    robot = load_robot_config()
    gnss = robot.sources["gnss"]
    model = dataclasses.replace(gnss.model, lever_arm_d_m=lever[0], lever_arm_alpha_rad=lever[1])
    return dataclasses.replace(robot, sources={**robot.sources, "gnss": dataclasses.replace(gnss, model=model)})


def test_align_log_uses_the_robot_lever_arm_and_reports_truth_error():
    from compare.cli.align import format_alignment
    from compare.studies.alignment import align_log

    found = align_log(_log(gnss_sigma=0.02, rng=np.random.default_rng(1)), "gnss", "map_pose", _robot_with_lever())
    assert found.lever_arm == LEVER
    dpos, dyaw = found.error_vs_truth()
    assert dpos < 0.05 and math.degrees(dyaw) < 0.2
    text = format_alignment(found)
    assert "rms" in text and "deg" in text and "count" in text
    reverse = align_log(_log(), "map_pose", "gnss", _robot_with_lever())
    dpos, dyaw = reverse.error_vs_truth()
    assert dpos < 0.01 and math.degrees(dyaw) < 0.05
    with pytest.raises(LogError):
        align_log(_log(), "gnss", "nope")


def test_alignment_yaml_is_includable_by_the_robot_config(tmp_path):
    import yaml

    from compare.io.alignment_yaml import read_alignment_yaml, write_alignment_yaml
    from compare.io.config import builtin_config, load_robot_config

    T = Transform2D(1.25, -3.5, 0.123456789)
    path = write_alignment_yaml(tmp_path / "alignment.yaml", T, comments=["test"])
    assert read_alignment_yaml(path) == T
    robot = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    robot.pop("frames", None)  # an including file's own frames: would win over the include
    robot["include"] = ["alignment.yaml"]
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    assert load_robot_config(tmp_path / "robot.yaml").T_work_enu == T


def test_cli_registers_align():
    from compare.cli.main import build_parser

    args = build_parser().parse_args(["align", "sim:0:mapping", "-o", "x.yaml"])
    assert args.source == "gnss" and args.target == "map_pose" and args.output == "x.yaml"
    assert callable(args.func)


def test_end_to_end_on_simulated_mapping_run(tmp_path, capsys):
    """Acceptance: on the simulated mapping run, T_work_enu within 5 cm and 0.2 deg of the truth."""
    from compare.cli.main import main
    from compare.io.alignment_yaml import read_alignment_yaml
    from compare.io.config import load_robot_config
    from compare.studies.alignment import as_transform2d, open_raw_enu_log

    log = open_raw_enu_log("sim:0:mapping", load_robot_config(), None)
    truth = as_transform2d(log.metadata.get("true_T_work_enu"))
    assert truth is not None, "the simulator should put true_T_work_enu into log.metadata"
    out = tmp_path / "alignment.yaml"
    assert main(["align", "sim:0:mapping", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "rms" in printed
    T = read_alignment_yaml(out)
    assert math.hypot(T.x_m - truth.x_m, T.y_m - truth.y_m) < 0.05
    assert math.degrees(yaw_error(T.yaw_rad, truth.yaw_rad)) < 0.2


@pytest.mark.parametrize("seed", [0, 1])
def test_acceptance_on_simulated_mapping_run_in_memory(seed):
    """Acceptance without open_log: compare.sim.simulator.simulated_log with T_work_enu = identity (raw ENU GNSS)."""
    from compare.io.config import load_robot_config
    from compare.sim.simulator import simulated_log
    from compare.studies.alignment import align_log

    raw = dataclasses.replace(load_robot_config(), T_work_enu=Transform2D())
    found = align_log(simulated_log(seed, "mapping", robot_config=raw), "gnss", "map_pose", raw)
    assert found.truth is not None, "the simulator should put true_T_work_enu into log.metadata"
    dpos, dyaw = found.error_vs_truth()
    assert dpos < 0.05 and math.degrees(dyaw) < 0.2
    # The log applies the robot's T_work_enu to GNSS: with the truth configured the residual transform is ~identity,
    # which is why the command must open the log with the identity.
    cooked = dataclasses.replace(raw, T_work_enu=found.truth)
    again = align_log(simulated_log(seed, "mapping", robot_config=cooked), "gnss", "map_pose", cooked).result.transform
    assert math.hypot(again.x_m, again.y_m) < 0.05 and abs(again.yaw_rad) < math.radians(0.2)
