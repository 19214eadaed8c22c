"""One conformance suite, parametrized over every estimator behind the `Estimator` interface.

Runs on a short simulated log (32 s of the default robot, a window in which
the true heading crosses +-pi): the interface, finite outputs, symmetric
positive definite covariances, psi in [-pi, pi), tracking of the truth when
absolute sources are present, measurements with a non-finite covariance
dropped without effect, determinism, reset, and that the harness hands every
estimator the identical tick sequence.
"""

import logging
import math
from dataclasses import replace

import numpy as np
import pytest

from compare.estimators import ESTIMATOR_NAMES, make_estimator
from compare.harness.runner import run_estimator, tick_schedule
from compare.io.config import load_robot_config
from compare.log import Trajectory
from compare.open_log import open_log
from fusion import Estimate, Estimator, EstimatorError, Measurement, S

CONFIG = load_robot_config()
WINDOW_S = (143.0, 175.0)  # [s] after the start of sim:1; the true heading crosses +-pi at ~158 s
WARMUP_S = 5.0
# position RMSE bound against truth after the warm-up [m]; dead reckoning ignores absolute
# sources, so it only has to stay near the truth over these 40 s
TRACKING_BOUND_M = {"ekf": 0.05, "smoother": 0.05, "smoother-batch": 0.05, "dead-reckoning": 1.0,
                    "generic-ekf": 0.15}
OPTIONS = {"smoother-batch": {"every_n_ticks": 6}}  # the batch smoother is slow at 60 Hz states


def window_log(log, t0_s, t1_s):
    """The part of a log between t0_s and t1_s seconds after its start (sources and reference)."""
    a, b = log.t_start + t0_s, log.t_start + t1_s
    sources = {n: s.select((s.t >= a) & (s.t <= b)) for n, s in log.sources.items()}
    ref = log.reference
    keep = (ref.t >= a - 1.0) & (ref.t <= b + 1.0)
    return replace(log, sources=sources, reference=Trajectory(ref.t[keep], ref.xy[keep], ref.yaw[keep]),
                   calibration_truth=None)


@pytest.fixture(scope="module")
def short_log():
    logging.disable(logging.WARNING)
    try:
        log = window_log(open_log("sim:1"), *WINDOW_S)
    finally:
        logging.disable(logging.NOTSET)
    yaw = log.reference.yaw[log.reference.t > log.t_start + WARMUP_S]
    assert np.any(np.abs(np.diff(yaw)) > math.pi)  # the truth crosses +-pi after the warm-up
    return log


@pytest.fixture(scope="module")
def ticks(short_log):
    return tick_schedule(short_log, CONFIG.estimator.rate_hz)


class Recorder:
    """Wraps an estimator and records the (t, measurement stamps and sources) it is handed."""

    def __init__(self, inner):
        self.inner, self.name, self.seen = inner, inner.name, []

    def reset(self):
        self.seen.clear()
        self.inner.reset()

    @property
    def initialized_at_s(self):
        return self.inner.initialized_at_s

    def step(self, t, measurements):
        self.seen.append((t, tuple((m.t, m.source) for m in measurements)))
        return self.inner.step(t, measurements)


@pytest.fixture(scope="module")
def runs(short_log, ticks):
    out = {}
    for name in ESTIMATOR_NAMES:
        recorder = Recorder(make_estimator(name, CONFIG, **OPTIONS.get(name, {})))
        out[name] = (recorder, run_estimator(recorder, short_log, ticks))
    return out


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_interface(name, ticks):
    estimator = make_estimator(name, CONFIG, **OPTIONS.get(name, {}))
    assert isinstance(estimator, Estimator)
    assert estimator.name == name
    estimator.reset()
    for tick in ticks[:30]:
        estimate = estimator.step(tick.t, tick.measurements)
        assert isinstance(estimate, Estimate)
        assert estimate.t == pytest.approx(tick.t, abs=1e-9)
        assert estimate.x.shape == (8,) and estimate.P.shape == (8, 8)


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_reports_its_initialization_at_the_first_map_pose(name, runs, ticks):
    """The log has a map pose, which gives the initial pose at once: the tick that delivers the first one."""
    _, run = runs[name]
    first = next(tk.t for tk in ticks if any(m.source == "map_pose" for m in tk.measurements))
    assert run.initialized_at_s == first
    estimator = make_estimator(name, CONFIG, **OPTIONS.get(name, {}))
    assert estimator.initialized_at_s is None
    for tick in ticks[:30]:
        estimator.step(tick.t, tick.measurements)
    assert estimator.initialized_at_s == first
    estimator.reset()
    assert estimator.initialized_at_s is None


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_outputs_finite_and_covariance_spd(name, runs):
    _, run = runs[name]
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.P))
    np.testing.assert_allclose(run.P, np.swapaxes(run.P, 1, 2), rtol=0, atol=1e-12)
    for P in run.P[::20]:
        np.linalg.cholesky(P)  # raises if not positive definite


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_tracks_truth_with_absolute_sources(name, runs, short_log):
    _, run = runs[name]
    keep = run.t - short_log.t_start > WARMUP_S
    xy, _ = short_log.reference.interpolate(run.t[keep])
    rmse = float(np.sqrt(np.mean(np.sum((run.x[keep, :2] - xy) ** 2, axis=1))))
    assert rmse < TRACKING_BOUND_M[name], rmse


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_heading_in_minus_pi_to_pi(name, runs, short_log):
    _, run = runs[name]
    assert np.all(run.x[:, S.PSI] >= -math.pi) and np.all(run.x[:, S.PSI] < math.pi)
    # the estimate itself crossed +-pi after the warm-up (the check is not vacuous)
    after = run.t > short_log.t_start + WARMUP_S
    assert np.any(np.abs(np.diff(run.x[after, S.PSI])) > math.pi)


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_deterministic_and_reset(name, runs, short_log, ticks):
    recorder, first = runs[name]
    n = 600  # a prefix is enough: reset must return to the same start, and the run repeat bit for bit
    again = run_estimator(recorder.inner, short_log, ticks[:n])  # run_estimator resets the same object
    np.testing.assert_array_equal(first.x[:n], again.x)
    np.testing.assert_array_equal(first.P[:n], again.P)


def _with_bad_covariances(ticks, n):
    """The first n ticks, with samples whose covariance is NaN or inf added (absurd values) from tick 60 on."""
    out, added = [], 0
    for k, tick in enumerate(ticks[:n]):
        extra = []
        if k >= 60 and k % 10 == 5:
            cov = np.diag([0.01, 0.01, 1e-4])
            cov[0, 1] = cov[1, 0] = np.nan
            extra += [Measurement(tick.t, "map_pose", np.array([50.0, -50.0, 2.0]), cov),
                      Measurement(tick.t, "gyro", np.array([3.0]), np.array([[np.inf]]))]
        if k >= 60 and k % 10 == 8:
            extra += [Measurement(tick.t, "encoders", np.array([-20.0, 20.0]), np.diag([np.inf, 1.0])),
                      Measurement(tick.t, "gnss", np.array([80.0, 80.0]), np.full((2, 2), np.nan))]
        added += len(extra)
        out.append((tick.t, sorted(tick.measurements + tuple(extra), key=lambda m: m.t)))
    return out, added


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_non_finite_covariance_is_dropped_counted_and_changes_nothing(name, runs, ticks):
    _, clean = runs[name]
    n = 450
    bad, added = _with_bad_covariances(ticks, n)
    estimator = make_estimator(name, CONFIG, **OPTIONS.get(name, {}))
    estimator.reset()
    for k, (t, ms) in enumerate(bad):
        est = estimator.step(t, ms)
        np.testing.assert_array_equal(est.x, clean.x[k], err_msg=f"tick {k}")
        np.testing.assert_array_equal(est.P, clean.P[k], err_msg=f"tick {k}")
    assert estimator.dropped == {"non-finite": added}


def test_every_estimator_receives_the_identical_tick_sequence(runs, ticks):
    sequences = {name: recorder.seen for name, (recorder, _) in runs.items()}
    reference = sequences["ekf"]
    assert len(reference) == len(ticks)
    assert sum(len(ms) for _, ms in reference) == sum(len(t.measurements) for t in ticks)
    for name, seen in sequences.items():
        assert seen == reference, name


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_time_going_backwards_is_a_clear_error(name, ticks):
    estimator = make_estimator(name, CONFIG, **OPTIONS.get(name, {}))
    estimator.reset()
    for tick in ticks[:3]:
        estimator.step(tick.t, tick.measurements)
    with pytest.raises(EstimatorError, match="backwards"):
        estimator.step(ticks[0].t, ())


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_before_the_first_fix_the_pose_sigma_is_the_configured_prior(name):
    """Odometry alone says nothing about where the robot is: until an absolute source initializes the pose,
    its reported sigma is ``estimator.initial_sigma`` (for the default robot a heading sigma of pi rad)."""
    estimator = make_estimator(name, CONFIG, **OPTIONS.get(name, {}))
    estimator.reset()
    for k in range(3):
        t = k / CONFIG.estimator.rate_hz
        estimate = estimator.step(t, [Measurement(t, "encoders", np.ones(2))])
    prior_sigma = np.asarray(CONFIG.estimator.initial_sigma)[[S.X, S.Y, S.PSI]]
    assert prior_sigma[2] == pytest.approx(math.pi, rel=0.01)  # the default robot's: a sigma far from 1
    sigma = np.sqrt(np.diag(estimate.P)[[S.X, S.Y, S.PSI]])
    np.testing.assert_allclose(sigma, prior_sigma, rtol=1e-5)
