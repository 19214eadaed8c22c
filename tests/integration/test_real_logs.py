"""The real logs end to end: robot_localization's Husky bag and UTIAS MRCLAM D6 robot 1.

Two kinds of checks. Facts of the data and physical bounds are asserted here (message
counts, rates, that the drift is a fraction of the distance travelled, radii near the
nominal ones). Regression figures (errors, drifts, fitted ratios) are compared with the
reviewed baseline file tests/regression/real_logs.yaml (see tests/regression_baseline.py:
a regression beyond the tolerance fails, an improvement warns), recomputed by
``python tests/update_baselines.py``; tests/real_log_figures.py computes them, for both.
Skipped when ../shared/data (or $LOCBENCH_DATA) is absent.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compare.io.textlog import read_mrclam
from fusion.state import S
from tests import real_log_figures as figures
from tests.data_paths import data_dir
from tests.regression_baseline import BaselineImprovement, load_baseline

# one worker runs the module, so the logs are read and every estimator run once
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("real_logs")]

BASELINE = load_baseline()
MAX_DRIFT_PER_DISTANCE = figures.MAX_DRIFT_PER_DISTANCE


@pytest.fixture(scope="module")
def computed():
    """group -> {figure name: Figure}, each group computed on first use."""
    cache: dict[str, dict] = {}

    def get(group: str) -> dict:
        if group not in cache:
            cache[group] = figures.GROUPS[group]()
        return cache[group]

    return get


# --------------------------------------------------------------------------- regression figures vs the baseline


@pytest.mark.portable
@pytest.mark.parametrize("name", sorted(BASELINE))
def test_figure_within_its_baseline(computed, name):
    entry = BASELINE[name]
    assert entry.group in figures.GROUPS, f"{name}: unknown group {entry.group!r}"
    measured = computed(entry.group)
    assert name in measured, f"{name}: group {entry.group} no longer computes it; run python tests/update_baselines.py"
    verdict = entry.check(measured[name].value)
    if verdict.kind == "improvement":
        warnings.warn(verdict.message, BaselineImprovement, stacklevel=1)
    assert verdict.ok, verdict.message


@pytest.mark.portable
@pytest.mark.parametrize("group", sorted(figures.GROUPS))
def test_baseline_lists_every_figure(computed, group):
    listed = {n for n, e in BASELINE.items() if e.group == group}
    assert set(computed(group)) == listed, "run python tests/update_baselines.py " + group


# --------------------------------------------------------------------------- husky: the data


def test_husky_reads_all_sources():
    husky = figures.husky_log()
    assert {n: len(s) for n, s in husky.sources.items()} == {"encoders": 3952, "gyro": 11865, "gnss": 989}
    assert husky.duration_s == pytest.approx(395.65, abs=0.1)  # with the odometry's -0.40 s time offset
    assert "dropped" not in husky.metadata  # clean bag: nothing dropped, every fix is an SBAS fix
    gnss = husky.source("gnss")
    np.testing.assert_allclose(gnss.z[0], [0.0, 0.0], atol=1e-9)  # datum = first fix
    assert gnss.cov is not None and np.all(gnss.cov[:, 0, 0] >= 0.64)  # reported covariance is used
    assert husky.source("gyro").cov is None  # configs/sources/husky.yaml: the tuned sigma, not the IMU's covariance
    for name, rate in (("encoders", 10.0), ("gyro", 30.0), ("gnss", 2.5)):
        s = husky.source(name)
        assert (len(s) - 1) / (s.t[-1] - s.t[0]) == pytest.approx(rate, rel=0.01), name


def test_husky_imu_mounting_gives_the_yaw_rate():
    """With the mounting rotation the IMU yaw rate agrees in sign and scale with the odometry twist."""
    husky, config = figures.husky_log(), figures.husky_config()
    enc, gyro = husky.source("encoders"), husky.source("gyro")
    wz_imu = np.interp(enc.t, gyro.t, gyro.z[:, 0])
    # measured 0.855 (the data README's roll -pi/2 gives -0.855)
    assert np.corrcoef(figures.husky_odometry_yaw_rate(husky, config), wz_imu)[0, 1] > 0.8


def test_husky_effective_track_fit(computed):
    """The configured track (configs/robots/husky.yaml) lies between the two fits of k = IMU / odometry yaw rate
    (the fitted ratios themselves are baseline figures)."""
    fit = computed("husky_track_fit")
    k, total = fit["husky.data.yaw_rate_ratio_turns"].value, fit["husky.data.yaw_rate_ratio_total"].value
    assert 1.0 < total < k < 1.1
    assert 1.0406 / k <= figures.husky_config().geometry.track_width_m <= 1.0406 / total + 1e-3


# --------------------------------------------------------------------------- husky: the paper's protocol


@pytest.mark.parametrize("estimator, calibration", [("ekf", True), ("ekf", False), ("smoother", False),
                                                    ("dead-reckoning", True), ("generic-ekf", True)])
def test_husky_withheld_gnss_physical_bounds(estimator, calibration):
    r = figures.husky_run(estimator, calibration)
    assert np.all(np.isfinite(r.run.x)) and np.all(np.isfinite(r.run.P))
    assert r.window["position"]["count"] == 326  # fixes inside [220, 350] s (from the offset odometry's start)
    assert r.drift["distance_m"] == pytest.approx(115.6, abs=1.0)  # path of the fixes in the window
    assert 0.0 < r.drift["drift_m"] < MAX_DRIFT_PER_DISTANCE * r.drift["distance_m"]
    assert 0.0 < r.window["position_rmse_m"] <= r.window["position"]["max"] < MAX_DRIFT_PER_DISTANCE * 115.6
    nominal = figures.husky_config().geometry.wheel_radius_right_m
    radii, bias = r.run.x[:, [S.RR, S.RL]], r.run.x[:, S.B]
    if estimator == "ekf" and calibration:  # estimated: within 10 % of the 13" tyre, |bias| < 3 deg/s (MEMS)
        assert np.all(np.abs(radii / nominal - 1.0) < 0.10) and np.all(np.abs(bias) < 0.05)
        # no absolute fix in the window: the calibration states are frozen (paper Section IV)
        ((t0, t1),) = figures.husky_protocol().windows
        inside = (r.run.t > t0 + 0.5) & (r.run.t < t1)
        assert np.ptp(r.run.x[inside][:, [S.RR, S.RL, S.B]], axis=0).max() == 0.0
        assert np.ptp(r.run.x[r.run.t < t0][:, S.RR]) > 1e-4  # and they move when fixes arrive
    else:  # held at nominal (the ablation, and the references that have no calibration)
        assert np.allclose(radii, nominal, rtol=0, atol=1e-9) and np.allclose(bias, 0.0, atol=1e-9)


def test_husky_pure_odometry(computed):
    """Encoders + gyro, no GNSS, from the odometry-frame origin.

    robot_localization's own test expects (-40.05, -77.00) m (86.8 m from the start) in its odom
    frame; its heading comes from the IMU's magnetometer orientation, which we do not use, so only
    the distance from the start is comparable -- and it is not close: we end 11.4 m from the start
    (the baseline figure), the GNSS fixes 13.5 m (13.38, -1.35). That reference is not a sensible
    target for us; we assert that our end point is within 3 m of the GNSS displacement.
    """
    end = computed("husky_odometry")["husky.ekf.odometry_only.end_distance_m"].value
    gnss = figures.husky_log().source("gnss")
    assert abs(end - float(np.hypot(*gnss.z[-1]))) < 3.0


# --------------------------------------------------------------------------- MRCLAM


def test_mrclam_reads():
    mrclam = figures.mrclam_log()
    assert {n: len(s) for n, s in mrclam.sources.items()} == {"encoders": 49236, "map_pose": 3799}
    assert mrclam.duration_s == pytest.approx(760.0, abs=0.2)  # the ground truth's span, commands +0.21 s
    assert len(mrclam.reference) == 48561  # of 49241, cropped to the odometry start
    pose = mrclam.source("map_pose")
    rate = (len(pose) - 1) / (pose.t[-1] - pose.t[0])
    assert rate == pytest.approx(5.0, rel=0.02)
    xy, _ = mrclam.reference.interpolate(pose.t)
    assert np.std(pose.z[:, :2] - xy) == pytest.approx(0.05, rel=0.1)  # the added noise


def test_mrclam_noise_is_seeded():
    mrclam, config = figures.mrclam_log(), figures.mrclam_config()
    again = read_mrclam(data_dir() / "mrclam" / "D6_R1", config, seed=0)
    np.testing.assert_array_equal(again.source("map_pose").z, mrclam.source("map_pose").z)
    other = read_mrclam(data_dir() / "mrclam" / "D6_R1", config, seed=1)
    assert not np.array_equal(other.source("map_pose").z, mrclam.source("map_pose").z)


@pytest.mark.parametrize("calibration", [True, False])
def test_mrclam_ekf_pose_outage_physical_bounds(calibration):
    run, score = figures.mrclam_run(calibration)
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.P))
    (outage,) = score["outage"]
    assert outage["distance_m"] == pytest.approx(8.89, abs=0.05)  # motion-capture path in the window
    assert 0.0 < outage["drift_m"] < MAX_DRIFT_PER_DISTANCE * outage["distance_m"]
    assert 0.0 < score["position_rmse_m"] < 0.5 and 0.0 < outage["yaw_drift_deg"] < 90.0
    assert score["nees_mean"] is not None and np.isfinite(score["nees_mean"])
    config = figures.mrclam_config()
    nominal = config.geometry.wheel_radius_right_m
    radii = run.x[-1, [S.RR, S.RL]]
    # the committed config calibrates the track alone (tuned/mrclam_calibration.yaml): the radii stay nominal
    assert config.calibrate == ("track",)
    assert np.allclose(radii, nominal, rtol=0, atol=1e-12)
    if calibration:  # the real yaw rate is below the commanded one (tune: 0.88x): the effective track grows
        assert run.x.shape[1] == 9
        assert 1.0 < run.x[-1, S.T] / config.geometry.track_width_m < 1.15


# --------------------------------------------------------------------------- TUC Lecture Hall


@pytest.mark.parametrize("calibration", [True, False])
def test_tuc_ekf_pose_outage_physical_bounds(calibration):
    run, score = figures.tuc_run(calibration)
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.P))
    (outage,) = score["outage"]
    assert outage["distance_m"] == pytest.approx(78.5, abs=0.5)  # ground-truth path in the window
    assert 0.0 < outage["drift_m"] < MAX_DRIFT_PER_DISTANCE * outage["distance_m"]
    assert 0.0 < score["position_rmse_m"] < 1.0
    nominal = figures.tuc_config().geometry.wheel_radius_right_m
    radii = run.x[-1, [S.RR, S.RL]] / nominal
    if calibration:  # the odometry is 2.6 % long in distance (data README): both radii come out short
        assert np.all((radii > 0.93) & (radii < 0.99))
    else:
        assert np.allclose(radii, 1.0, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- calibration groups chosen on the tuning data


def test_husky_tuning_data_reject_the_bias_group():
    """Held-out 60 s outages inside [0, 220) s (data before the scored window): every subset with the gyro bias
    at least 1.5x the drift of none, the radii and track alone no gain beyond the margin; so the committed
    config calibrates nothing (tuned/husky_calibration.yaml), and `compare`'s calibrated runs show the paper's
    radii and bias against it."""
    from compare.studies.calibration_selection import select_calibration
    from compare.studies.windows import WindowSpec

    sel = select_calibration(figures.husky_log_as_read(), figures.husky_config(), (0.0, 220.0), WindowSpec(60.0, 20.0),
                             topic_map=figures.HUSKY_TOPICS)
    assert sel.windows >= 7
    for label, st in sel.ratios.items():
        if "bias" in label.split("+"):
            assert st.median > 1.5, label
        else:
            assert 0.9 < st.median < 1.1, label
    assert sel.chosen == () == figures.husky_config().calibrate
