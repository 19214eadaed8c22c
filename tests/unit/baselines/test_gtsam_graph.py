"""The gtsam layer on its own: noise models keep what a covariance says, and GraphStats counts what it claims."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.gtsam_graph import FactorSpec, FixedLagGraph, whitening
from baselines.smoother import prior_error
from tests.clocks import FakeClock

# -- noise models: W' W = covariance^-1, correlations included -------------------------------------------


def test_a_correlated_covariance_keeps_its_correlation():
    cov = np.array([[2.5e-3, 1e-3], [1e-3, 4e-3]])  # a GNSS fix with correlated east/north errors
    W = whitening(cov)
    np.testing.assert_allclose(W.T @ W, np.linalg.inv(cov), rtol=1e-12)
    assert abs(W[0, 1]) > 1e-3 * abs(W[0, 0])  # not the whitening of its diagonal alone


def test_a_diagonal_covariance_and_a_variance_vector_whiten_alike():
    variances = np.array([4e-2, 1e-4, 9.0])
    expected = np.diag(1.0 / np.sqrt(variances))
    np.testing.assert_allclose(whitening(np.diag(variances)), expected, rtol=1e-12)
    np.testing.assert_allclose(whitening(variances), expected, rtol=1e-12)


# -- GraphStats: every update, callback and query counted once, times inside the wall time ---------------
# A fake clock (each read costs 1 ns, each factor evaluation 1 us): the times are exact, on any machine.

CALLBACK_WORK_NS = 1_000


def _two_state_graph(batch: bool, clock: FakeClock) -> FixedLagGraph:
    return FixedLagGraph(lag_s=10.0, state_dim=3, batch=batch, clock_ns=clock)


def _priors(values, calls, clock: FakeClock):
    """Prior factors whose error functions count their calls in calls[0] and take CALLBACK_WORK_NS each."""

    def counted(error):
        def wrapper(xs, want_jacobians):
            calls[0] += 1
            clock.advance(CALLBACK_WORK_NS)
            return error(xs, want_jacobians)
        return wrapper
    return [FactorSpec((i,), counted(prior_error(v)), np.array([1e-2, 1e-2, 1e-4])) for i, v in enumerate(values)]


@pytest.mark.parametrize("batch", [False, True], ids=["isam2", "batch"])
def test_graph_stats_count_updates_callbacks_and_queries(batch):
    clock = FakeClock(read_cost_ns=1)
    graph = _two_state_graph(batch, clock)
    x0, x1 = np.array([1.0, 2.0, 0.1]), np.array([1.5, 2.0, 0.2])
    calls = [0]
    factors = _priors([x0, x1], calls, clock)
    start = clock()
    graph.update({0: (0.0, x0), 1: (0.1, x1)}, factors)
    update_wall_ns = clock() - start
    stats = graph.stats
    assert stats.updates == 1 and stats.queries == 0 and stats.query_ns == 0
    assert stats.callbacks == calls[0] >= 2  # each factor is evaluated at least once
    # each callback's time is its own work (and the clock's reads around it), nothing of gtsam's
    assert CALLBACK_WORK_NS * calls[0] < stats.callback_ns <= (CALLBACK_WORK_NS + 1) * calls[0]
    assert stats.callback_ns < stats.update_ns <= update_wall_ns  # the update's time holds its callbacks

    start = clock()
    callbacks_before = calls[0]
    np.testing.assert_allclose(graph.estimate(1), x1, atol=1e-9)
    assert stats.queries == 1
    P = graph.marginal_covariance(0)
    np.testing.assert_allclose(np.diag(P), [1e-2, 1e-2, 1e-4], rtol=1e-6)
    assert stats.queries == 2
    assert len(graph.marginal_covariances([0, 1])) == 2
    query_wall_ns = clock() - start
    assert stats.queries == 4
    # every query timed (a read costs 1 ns) and within the wall time, with any factor evaluations it made
    assert CALLBACK_WORK_NS * (calls[0] - callbacks_before) + 3 <= stats.query_ns <= query_wall_ns
    assert stats.updates == 1 and stats.callbacks == calls[0]  # queries are not updates
    d = stats.to_dict()
    assert d["queries"] == 4 and d["updates"] == 1
    assert d["gtsam_in_update_s"] == pytest.approx((stats.update_ns - stats.callback_ns) / 1e9)
