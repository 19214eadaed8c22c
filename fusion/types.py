"""Measurement and estimate types, and the estimator interface.

Every estimator (the paper's EKF, the fixed-lag smoother, the references)
implements ``Estimator``: ``reset()`` and ``step(t, measurements) -> Estimate``,
called once per tick with exactly the measurements that arrived since the
previous tick. The harness drives every estimator through the identical
tick sequence.
"""

from __future__ import annotations

from collections.abc import Sequence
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
class Estimator(Protocol):
    """The interface every estimator implements."""

    name: str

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
