"""The calibration verdict: the position error at the return of the absolute sources, against the uncalibrated
run; its table over windows; and how the health section shows it."""

from __future__ import annotations

import numpy as np
import pytest

from compare.io.config import load_robot_config
from compare.metrics.calibration_health import calibration_health
from compare.metrics.calibration_verdict import (
    VerdictThresholds,
    calibration_verdict,
    return_errors,
    return_ratio,
)
from compare.report.calibration_health import health_markdown
from compare.report.health_check import verdict_table_markdown
from compare.studies.health_check import WindowVerdict, ratio_class, verdict_counts
from fusion.ekf import InnovationArrays
from fusion.types import Innovation


def _fixes(return_error_m: float, gap=(100.0, 230.0), rate_hz=2.0, source="gnss", noise_m=0.3, seed=0):
    """Position innovations of a fix stream at rate_hz over [40, 300) s (noise_m per axis) with a gap; the first
    fix after it is return_error_m off in x (and gated when that is over 5 m, as a chi-square gate would)."""
    rng = np.random.default_rng(seed)
    out = []
    for t in np.arange(40.0, 300.0, 1.0 / rate_hz):
        if gap[0] <= t < gap[1]:
            continue
        nu, gated = rng.normal(size=2) * noise_m, False
        if t >= gap[1] and not any(i.t >= gap[1] for i in out):
            nu, gated = np.array([return_error_m, 0.0]), return_error_m > 5.0
        out.append(Innovation(float(t), source, nu, np.eye(2), float(nu @ nu), gated=gated))
    return out


def test_return_errors_are_the_first_fix_after_each_gap_gated_or_not():
    errors = return_errors(_fixes(7.0), ["gnss"], gap_s=10.0)
    assert errors == {("gnss", 230.0): pytest.approx(7.0)}  # gated (7 m), still the return; the start is none
    assert return_errors(_fixes(7.0), ["map_pose"], gap_s=10.0) == {}  # only the named sources
    assert return_errors(_fixes(7.0), ["gnss"], gap_s=200.0) == {}  # a 130 s gap is shorter


def test_return_ratio_over_common_returns():
    ratio, n = return_ratio(_fixes(3.0), _fixes(1.5), ["gnss"], 10.0)
    assert n == 1 and ratio == pytest.approx(2.0)
    assert return_ratio(_fixes(3.0), _fixes(1.5, gap=(150.0, 200.0)), ["gnss"], 10.0) == (None, 0)


def test_the_verdict_fires_when_the_calibrated_return_is_worse_and_not_when_it_is_better():
    robot = load_robot_config()  # yape: gnss and map_pose are absolute; calibrates radii and bias
    worse = calibration_verdict(robot, _fixes(1.2), _fixes(1.0))
    assert worse["basis"] == "outage_returns" and worse["likely_harming"] is True
    assert worse["return_ratio"] == pytest.approx(1.2) and worse["returns"] == 1 and "1.20x" in worse["reasons"][0]
    better = calibration_verdict(robot, _fixes(0.3), _fixes(1.0))
    assert better["likely_harming"] is False and better["reasons"] == []
    tie = calibration_verdict(robot, _fixes(1.05), _fixes(1.0))  # within worse_ratio 1.1
    assert tie["likely_harming"] is False
    strict = calibration_verdict(robot, _fixes(1.05), _fixes(1.0), VerdictThresholds(worse_ratio=1.01))
    assert strict["likely_harming"] is True


def test_without_a_return_or_an_uncalibrated_run_nothing_is_judged():
    robot = load_robot_config()
    no_gap = _fixes(1.0, gap=(0.0, 0.0))
    for verdict in (calibration_verdict(robot, no_gap, no_gap), calibration_verdict(robot, _fixes(9.0), None)):
        assert verdict["basis"] == "none" and verdict["likely_harming"] is False and verdict["reasons"] == []


def test_innovation_arrays_give_the_same_returns_as_records():
    records = _fixes(2.5)
    k = len(records)
    arrays = InnovationArrays(("gyro", "gnss"), np.arange(k), np.array([i.t for i in records]), np.ones(k, int),
                              np.full(k, 2), np.array([i.gated for i in records]), np.array([i.nis for i in records]),
                              np.arange(k) * 2, np.arange(k) * 4, np.concatenate([i.nu for i in records]),
                              np.concatenate([i.S.ravel() for i in records]))
    assert return_errors(arrays, ["gnss"], 10.0) == return_errors(records, ["gnss"], 10.0)


def _trace(robot, n=600):
    t = np.arange(n, dtype=float)
    g = robot.geometry
    x = np.zeros((n, 8))
    x[:, 5], x[:, 6], x[:, 7] = g.wheel_radius_right_m, g.wheel_radius_left_m, -1e-3
    return t, x, np.full((n, 8), 1e-4)


def test_health_takes_the_uncalibrated_run_and_the_report_says_what_its_columns_mean():
    robot = load_robot_config()
    t, x, sigma = _trace(robot)
    h = calibration_health(t, x, sigma, robot, _fixes(2.0), uncalibrated_innovations=_fixes(1.0))
    assert h["likely_harming"] is True and h["verdict"]["basis"] == "outage_returns"
    lines = "\n".join(health_markdown([("ekf (cal on)", h)]))
    assert "| inside bounds all run |" in lines and "| 3σ |" in lines and "| half shift [σ] |" in lines
    # bounds and 3 sigma in the unit of the value: b -1 mrad/s, bounds +-10 mrad/s, 3 sigma 0.3 mrad/s
    assert "| ekf (cal on) | b | -1 mrad/s | 0.3 mrad/s | -10 to 10 mrad/s | -1 to -1 mrad/s | yes |" in lines
    assert "calibration is likely harming here** (from the position error where the absolute sources return" in lines
    healthy = calibration_health(t, x, sigma, robot, _fixes(0.5), uncalibrated_innovations=_fixes(1.0))
    assert "no sign that calibration harms" in "\n".join(health_markdown([("ekf (cal on)", healthy)]))
    alone = calibration_health(t, x, sigma, robot, _fixes(9.0))
    assert "ekf (cal on): not judged" in "\n".join(health_markdown([("ekf (cal on)", alone)]))


def test_verdict_counts_per_class():
    def v(ratio, fired, shift=False, log="a"):
        return WindowVerdict(log, "ekf", 0.0, ratio, fired, "outage_returns", ratio, shift)

    assert [ratio_class(r) for r in (0.5, 0.9, 1.0, 1.1, 1.2, None)] == ["helped", "neutral", "neutral", "neutral",
                                                                         "harmed", None]
    rows = verdict_counts([v(0.5, False), v(0.8, True, True), v(1.0, False), v(2.0, True), v(3.0, True, True),
                           v(1.5, False, log="b"), v(None, True, log="b")])
    assert [r.log for r in rows] == ["a", "b", "all"]
    assert rows[0].counts == {"helped": (2, 1, 1), "neutral": (1, 0, 0), "harmed": (2, 2, 1)}
    assert rows[1].counts == {"helped": (0, 0, 0), "neutral": (0, 0, 0), "harmed": (1, 0, 0)}
    assert rows[2].counts["harmed"] == (3, 2, 1)
    table = "\n".join(verdict_table_markdown(rows))
    assert "| a | ekf | 1/2 (1/2) | 0/1 (0/1) | 2/2 (1/2) |" in table and "| b | ekf | – (–) | – (–) | 0/1 (0/1) |" in table


def _case(estimator, calibrate, robot, innovations, options=None):
    from compare.harness.comparison import CaseResult

    t, x, sigma = _trace(robot)
    health = calibration_health(t, x, sigma, robot.with_calibration(calibrate), innovations) if calibrate else None
    return CaseResult("log", "log", "slide_100s", estimator, bool(calibrate), None, (), "sha", None, t, x, sigma,
                      np.zeros(t.size, dtype=np.int64), calibrate=calibrate, health=health, options=options or {})


def test_the_harness_judges_each_calibrated_case_against_its_uncalibrated_sibling():
    from compare.harness.comparison import _judge_against_uncalibrated

    robot = load_robot_config()
    cal, off = _fixes(2.0), _fixes(1.0)
    cases = [_case("ekf", ("radii", "bias"), robot, cal), _case("ekf", (), robot, off),
             _case("smoother", ("radii", "bias"), robot, cal),  # no uncalibrated smoother: not judged
             _case("ekf", ("radii", "bias"), robot, cal, {"lag_s": 2.0})]  # other options: not its sibling
    assert all(c.health["verdict"]["basis"] == "none" for c in cases if c.health is not None)
    _judge_against_uncalibrated(cases, [cal, off, cal, cal], robot)
    judged, _, lonely, other = cases
    assert judged.health["verdict"]["basis"] == "outage_returns"
    assert judged.health["verdict"]["return_ratio"] == pytest.approx(2.0)
    assert judged.health["likely_harming"] is True and "2.00x" in judged.health["warnings"][0]
    assert lonely.health["verdict"]["basis"] == "none" and lonely.health["likely_harming"] is False
    assert other.health["verdict"]["basis"] == "none"


def test_window_verdicts_pair_each_calibrated_run_with_the_uncalibrated_drift(monkeypatch):
    from types import SimpleNamespace

    import compare.studies.health_check as study

    def case(estimator, calibrate, drift_m, fired=False, shift=None):
        metrics = SimpleNamespace(initialized_after_s=10.0, smoothed=None,
                                  outage=[SimpleNamespace(t0=start, drift_m=drift_m, distance_m=50.0)])
        health = {"verdict": {"likely_harming": fired, "basis": "outage_returns", "return_ratio": 1.5 if fired
                              else 0.5}, "states": {"RR": {"half_shift_sigma": shift}}} if calibrate else None
        return SimpleNamespace(estimator=estimator, calibration=calibrate, calibrate=calibrate, metrics=metrics,
                               health=health, error=None)

    start = 100.0
    groups = [SimpleNamespace(log_name="a", cases=[case("ekf", True, 1.0, shift=4.0), case("ekf", False, 4.0)])]
    start = 120.0
    groups.append(SimpleNamespace(log_name="a", cases=[case("ekf", True, 6.0, fired=True), case("ekf", False, 3.0)]))
    start = 140.0
    groups.append(SimpleNamespace(log_name="a", cases=[case("ekf", True, 2.0), case("ekf", False, None)]))
    monkeypatch.setattr(study, "sliding_window_groups", lambda *a, **k: ([100.0, 120.0, 140.0], groups))
    verdicts = study.window_verdicts("log", load_robot_config(), None)
    assert [(v.start_s, v.drift_ratio, v.likely_harming, v.half_shift_fired) for v in verdicts] == [
        (100.0, pytest.approx(0.25), False, True), (120.0, pytest.approx(2.0), True, False), (140.0, None, False, False)]
    (row,) = study.verdict_counts(verdicts)
    assert row.counts == {"helped": (1, 0, 1), "neutral": (0, 0, 0), "harmed": (1, 1, 0)}  # the unscored one: none
