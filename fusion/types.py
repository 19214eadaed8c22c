"""Measurement and estimate types, and the estimator interface.

Every estimator (the paper's EKF, the fixed-lag smoother, the references)
implements ``Estimator``: ``reset()`` and ``step(t, measurements) -> Estimate``,
called once per tick with exactly the measurements that arrived since the
previous tick, and ``initialized_at_s``, when its pose became known (before
it the estimate is the prior's, so the harness scores from there). The harness drives every estimator through the identical
tick sequence.

Optional abilities are small protocols an estimator satisfies with public
members, so a harness can ask for them with ``isinstance`` (they are
``runtime_checkable``) instead of reading private attributes:
``HasInnovations`` (what each source's measurements did at the last tick),
``Smooths`` (a smoothed trajectory, ``SmoothedTrajectory``),
``HasGraphStats`` (a factor-graph estimator's window and time split) and
``HasRunInfo`` (how a run went: e.g. the prior it started from).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import EstimatorError
from .state import LAYOUTS

_VALID_DIMS = tuple(layout.dim for layout in LAYOUTS)


@dataclass(frozen=True)
class Measurement:
    """One sample of one source.

    t: stamp [s] on the log's clock; source: the source's name as configured
    (``"encoders"``, ``"gyro"``, ``"gnss"``, ``"map_pose"``, ...); value: (m,)
    in SI units and the working frame; covariance: (m, m), or None to use the
    source's configured noise; t_arrival: when it reached the estimator [s] on
    the same clock (the bag's record time, or a modelled transport delay),
    None meaning on time (= t). Ticks deliver measurements by arrival;
    estimators place them by stamp (``arrival``).
    """

    t: float
    source: str
    value: np.ndarray
    covariance: np.ndarray | None = None
    t_arrival: float | None = None

    @property
    def arrival(self) -> float:
        """The arrival time [s]: t_arrival, or the stamp when it arrived on time."""
        return self.t if self.t_arrival is None else self.t_arrival


@dataclass(frozen=True)
class Estimate:
    """The estimator's belief at time t [s]: mean x (n,) and covariance P (n, n).

    n is the size of a state layout (``fusion.state``): 8, the paper's
    states, or 9 with the effective track T.
    """

    t: float
    x: np.ndarray
    P: np.ndarray

    def __post_init__(self) -> None:
        n = self.x.shape[0] if self.x.ndim == 1 else -1
        if n not in _VALID_DIMS or self.P.shape != (n, n):
            raise ValueError(f"Estimate needs x of shape (n,) and P of (n, n) with n in {_VALID_DIMS} "
                             f"(the state layouts), got {self.x.shape} and {self.P.shape}")

    @property
    def layout(self):
        """The ``fusion.state.StateLayout`` of x."""
        return next(la for la in LAYOUTS if la.dim == self.x.shape[0])


@dataclass(frozen=True)
class Innovation:
    """What one source's measurements did to the estimate at one tick.

    nu: stacked residuals z - h(x_pred) (m,); S: innovation covariance (m, m);
    nis: nu' S^-1 nu; gated: True when the chi-square gate rejected it.
    """

    t: float
    source: str
    nu: np.ndarray
    S: np.ndarray
    nis: float
    gated: bool = False


@runtime_checkable
class TickLike(Protocol):
    """One tick as the harness builds it (``compare.harness.runner.Tick``): its time [s] and the
    measurements that arrived since the previous tick."""

    @property
    def t(self) -> float: ...

    @property
    def measurements(self) -> Sequence[Measurement]: ...


@runtime_checkable
class Estimator(Protocol):
    """The interface every estimator implements."""

    name: str

    @property
    def initialized_at_s(self) -> float | None:
        """The tick time [s] at which the estimator's pose became known (its initializer's decision,
        ``fusion.initialization``): None before that, and after ``reset``. Scoring starts there."""

    def reset(self) -> None:
        """Forget everything and return to the configured initial belief."""

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Advance to tick time t [s] and fuse the measurements that arrived since the last tick."""


def tick_interval(estimator: str, t_previous: float | None, t: float) -> float:
    """Seconds since the previous tick (0 on the first); EstimatorError when time goes backwards."""
    if t_previous is None:
        return 0.0
    Ts = t - t_previous
    if Ts < 0:
        raise EstimatorError(f"{estimator}: tick time went backwards ({t:.6f} after {t_previous:.6f})")
    return Ts


@dataclass(frozen=True)
class SmoothedTrajectory:
    """Smoothed states, in time order: t (N,) [s]; x (N, n) in a state layout's order (psi wrapped);
    sigma (N, n) their marginal standard deviations, or None when the smoother does not keep them;
    lag_s how much later data each state had at most [s] (math.inf: the whole log; NaN: not said)."""

    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray | None = None
    lag_s: float = math.nan

    def __len__(self) -> int:
        return int(self.t.size)


@runtime_checkable
class HasInnovations(Protocol):
    """An estimator that reports the innovations of its last tick (for NIS statistics)."""

    @property
    def last_innovations(self) -> Sequence[Innovation]:
        """The ``Innovation`` records of the last ``step`` (empty when it fused nothing)."""


@runtime_checkable
class WarmsUp(Protocol):
    """An estimator whose step calls compiled code (numba): the runner warms it up before the clock starts."""

    def warm_up(self) -> float:
        """Compile (or load from numba's cache) every kernel ``step`` can reach, by stepping a scratch copy
        over ``fusion.warm_up``'s drive; this estimator's own state is untouched. The seconds it took."""


@runtime_checkable
class Smooths(Protocol):
    """An estimator that also keeps a smoothed estimate of past states (a fixed-lag smoother)."""

    def smoothed_trajectory(self) -> SmoothedTrajectory:
        """Every state's smoothed estimate so far (as it left the window, or now), in time order."""


@runtime_checkable
class GraphStatistics(Protocol):
    """Where a graph estimator's time went, as named figures (seconds, counts)."""

    def to_dict(self) -> dict[str, float]:
        """e.g. callback_s, callbacks, update_s, updates, gtsam_in_update_s, query_s."""


@runtime_checkable
class HasDropCounts(Protocol):
    """An estimator that counts the measurements it did not fuse, by reason (non-finite, late, gated:SOURCE, ...)."""

    @property
    def dropped(self) -> Mapping[str, int]:
        """{reason: count} since the last reset (empty when every measurement was fused)."""


@runtime_checkable
class HasRunInfo(Protocol):
    """An estimator that says how its run went beyond the estimates (e.g. the prior it started from)."""

    @property
    def run_info(self) -> dict[str, object]:
        """Plain values, for results files and logs."""


@runtime_checkable
class HasGraphStats(Protocol):
    """A factor-graph estimator: the live states of its window and its time split."""

    @property
    def window_states(self) -> int:
        """States in the window now (0 before the first)."""

    @property
    def graph_stats(self) -> GraphStatistics | None:
        """Statistics of the current run, or None before the graph exists."""
