"""Property-based tests: estimators fed random measurement streams stay finite and consistent.

Finite but absurd values (1e308, 1e30, a millionfold reading) are checked through the harness: a
run either fails its case with an EstimatorError or every estimate is finite and consistent; an
estimator never hands the harness a NaN estimate that reaches the outputs.

A short synthetic log's measurements are damaged by hypothesis-chosen drops, duplicates,
reorders (within a tick and across ticks: late arrivals), bursts (a window held back and
delivered at once) and non-finite values; every tick's estimate must be finite, at the tick
time, with its heading in [-pi, pi) and a symmetric positive semi-definite covariance, and no
estimator may raise.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compare.estimators import make_estimator
from compare.io.config import load_robot_config
from fusion.types import Measurement
from tests.synthetic import synthetic_log

RATE_HZ = 60.0


@pytest.fixture(scope="module")
def config():
    return load_robot_config()


@pytest.fixture(scope="module")
def base(config):
    return synthetic_log(config, duration_s=6.0, seed=1).measurements()


streams = st.fixed_dictionaries({
    "seed": st.integers(0, 2**31 - 1),
    "drop": st.floats(0.0, 0.95),
    "duplicate": st.floats(0.0, 0.3),
    "reorder": st.floats(0.0, 0.3),
    "late": st.floats(0.0, 0.2),
    "nonfinite": st.floats(0.0, 0.05),
    "bursts": st.lists(st.tuples(st.floats(0.0, 6.0), st.floats(0.0, 2.0)), max_size=3),
})


def damaged_ticks(measurements: list[Measurement], p: dict, tail_s: float = 2.5,
                  max_burst_s: float | None = None) -> list[tuple[float, list[Measurement]]]:
    rng = np.random.default_rng(p["seed"])
    t0 = measurements[0].t
    items = []  # (arrival time, order key, measurement)
    for m in measurements:
        if rng.random() < p["drop"]:
            continue
        copies = 2 if rng.random() < p["duplicate"] else 1
        for _ in range(copies):
            value = m.value
            if rng.random() < p["nonfinite"]:
                value = value.copy()
                value[rng.integers(value.size)] = rng.choice([np.nan, np.inf, -np.inf])
            if rng.random() < p.get("absurd", 0.0):  # finite but physically impossible
                value = value.copy()
                i = rng.integers(value.size)
                value[i] = rng.choice([1e308, -1e308, 1e30, -1e30, value[i] * 1e6 + 1e6])
            arrival = m.t
            if rng.random() < p["late"]:
                arrival += rng.integers(1, 4) / RATE_HZ  # delivered one to three ticks late
            for start, length in p["bursts"]:
                if max_burst_s is not None:
                    length = min(length, max_burst_s)
                if t0 + start <= m.t < t0 + start + length:
                    arrival = max(arrival, t0 + start + length)  # held back, then all at once
            key = rng.random() if rng.random() < p["reorder"] else m.t
            items.append((arrival, key, Measurement(m.t, m.source, value, m.covariance)))
    t_end = max(m.t for m in measurements) + tail_s
    n_ticks = int(np.ceil((t_end - t0) * RATE_HZ))
    ticks: list[tuple[float, list]] = [(t0 + (k + 1) / RATE_HZ, []) for k in range(n_ticks)]
    for arrival, key, m in items:
        k = min(max(int(np.ceil((arrival - t0) * RATE_HZ - 1e-9)) - 1, 0), n_ticks - 1)
        ticks[k][1].append((key, m))
    return [(t, [m for _key, m in sorted(batch, key=lambda b: b[0])]) for t, batch in ticks]


def check_run(estimator, ticks):
    estimator.reset()
    for t, batch in ticks:
        est = estimator.step(t, batch)
        assert est.t == pytest.approx(t)
        assert np.all(np.isfinite(est.x)), f"non-finite state at t={t}"
        assert -np.pi <= est.x[2] < np.pi, f"heading {est.x[2]} outside [-pi, pi) at t={t}"
        P = np.asarray(est.P)
        assert np.all(np.isfinite(P)), f"non-finite covariance at t={t}"
        np.testing.assert_allclose(P, P.T, rtol=1e-6, atol=1e-9)
        assert np.min(np.linalg.eigvalsh(0.5 * (P + P.T))) > -1e-9 * max(1.0, np.max(np.abs(P)))


@pytest.mark.parametrize("name", ["ekf", "dead-reckoning", "generic-ekf"])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(p=streams)
def test_estimators_survive_random_streams(config, base, name, p):
    check_run(make_estimator(name, config), damaged_ticks(base, p))


def test_dead_reckoning_drops_non_finite_values(config, base):
    p = dict(seed=3, drop=0.0, duplicate=0.0, reorder=0.0, late=0.0, nonfinite=1.0, bursts=[])
    check_run(make_estimator("dead-reckoning", config), damaged_ticks(base[:200], p))


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(p=streams)
def test_smoother_survives_random_streams(config, base, p):
    """Slow: few examples, 1.5 s of data; silences kept shorter than the smoother's 2 s lag (see below)."""
    short = [m for m in base if m.t < base[0].t + 1.5]
    check_run(make_estimator("smoother", config), damaged_ticks(short, p, tail_s=0.5, max_burst_s=1.0))


def test_smoother_survives_a_silence_longer_than_its_lag(config, base):
    """No state is added while nothing arrives, so a silence longer than the lag is one motion factor."""
    short = [m for m in base if m.t < base[0].t + 1.0]
    p = dict(seed=0, drop=0.0, duplicate=0.0, reorder=0.0, late=0.0, nonfinite=0.0, bursts=[])
    check_run(make_estimator("smoother", config), damaged_ticks(short, p, tail_s=2.5))


absurd_streams = st.fixed_dictionaries({
    "seed": st.integers(0, 2**31 - 1),
    "drop": st.floats(0.0, 0.5),
    "duplicate": st.floats(0.0, 0.1),
    "reorder": st.floats(0.0, 0.1),
    "late": st.floats(0.0, 0.1),
    "nonfinite": st.just(0.0),
    "absurd": st.floats(0.001, 0.05),
    "bursts": st.just([]),
})


def check_harness_run(estimator, ticks):
    """Through the runner: an EstimatorError (the case fails, clearly), or a run whose every tick passes check_run."""
    from types import SimpleNamespace

    from compare.harness.runner import Tick, run_estimator
    from fusion.errors import EstimatorError

    schedule = [Tick(t, tuple(batch)) for t, batch in ticks]
    try:
        run = run_estimator(estimator, SimpleNamespace(name="absurd stream"), schedule)
    except EstimatorError as exc:  # the message says when (and, from the estimators' own guards, which source)
        assert "t=" in str(exc) or "source" in str(exc), str(exc)
        return
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.P))
    assert np.all((-np.pi <= run.x[:, 2]) & (run.x[:, 2] < np.pi))
    for P in run.P[:: max(1, len(run.P) // 50)]:
        np.testing.assert_allclose(P, P.T, rtol=1e-6, atol=1e-9)
        assert np.min(np.linalg.eigvalsh(0.5 * (P + P.T))) > -1e-9 * max(1.0, np.max(np.abs(P)))


@pytest.mark.parametrize("name", ["ekf", "dead-reckoning", "generic-ekf"])
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(p=absurd_streams)
def test_harness_fails_cleanly_on_finite_but_absurd_streams(config, base, name, p):
    check_harness_run(make_estimator(name, config), damaged_ticks(base, p))


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(p=absurd_streams)
def test_smoother_fails_cleanly_on_finite_but_absurd_streams(config, base, p):
    short = [m for m in base if m.t < base[0].t + 1.5]
    check_harness_run(make_estimator("smoother", config), damaged_ticks(short, p, tail_s=0.5))
