"""One conformance suite, parametrized over every estimator behind the `Estimator` interface.

Runs on a short simulated log (the first 40 s of the default robot): the
interface, finite outputs, symmetric positive definite covariances, tracking
of the truth when absolute sources are present, determinism, reset, and that
the harness hands every estimator the identical tick sequence.
"""

import logging

import numpy as np
import pytest

from compare.config import load_robot_config
from compare.estimators import ESTIMATOR_NAMES, make_estimator
from compare.logio import open_log
from compare.pipeline import crop_log
from compare.runner import run_estimator, tick_schedule
from fusion import Estimate, Estimator, EstimatorError

CONFIG = load_robot_config()
DURATION_S = 40.0
WARMUP_S = 5.0
# position RMSE bound against truth after the warm-up [m]; dead reckoning ignores absolute
# sources, so it only has to stay near the truth over these 40 s
TRACKING_BOUND_M = {"ekf": 0.05, "smoother": 0.05, "smoother-batch": 0.05, "dead-reckoning": 1.0,
                    "generic-ekf": 0.15}
OPTIONS = {"smoother-batch": {"every_n_ticks": 6}}  # the batch smoother is slow at 60 Hz states


@pytest.fixture(scope="module")
def short_log():
    logging.disable(logging.WARNING)
    try:
        return crop_log(open_log("sim:1"), DURATION_S)
    finally:
        logging.disable(logging.NOTSET)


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
def test_deterministic_and_reset(name, runs, short_log, ticks):
    recorder, first = runs[name]
    again = run_estimator(recorder, short_log, ticks)  # run_estimator resets the same object
    np.testing.assert_array_equal(first.x, again.x)
    np.testing.assert_array_equal(first.P, again.P)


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
