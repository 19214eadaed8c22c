"""What an estimator accepts as input, and what it refuses to output (issue 14: estimators guard themselves).

The converters check physical ranges with configurable limits before any
estimator runs; these guards are the estimators' own, for the Python API
where no converter runs. One rule for every estimator:

- a sample whose value or covariance is not finite (NaN, inf) is **dropped**
  and counted (``dropped["non-finite"]``): a sensor that glitches once
  should not stop a robot;
- a finite value beyond any physical sensor (``PLAUSIBLE_MAGNITUDE``: a
  wheel at 1e3 rad/s, a gyro at 100 rad/s, a position 1e7 m from the
  working frame's origin) or a covariance that is not symmetric positive
  definite is an ``EstimatorError`` naming the estimator, the source, the
  stamp and the field: such input means a unit or frame mistake upstream,
  and fusing it would give a silently wrong answer;
- an estimate that is not finite is an ``EstimatorError`` with the time.

The limits are far outside what any robot does (so a correct log never
trips them) and far inside the range where the arithmetic breaks down.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import EstimatorError
from .types import Measurement

# the largest plausible |value| per component of each built-in measurement kind, in its SI units
PLAUSIBLE_MAGNITUDE: dict[str, tuple[float, ...]] = {
    "encoders": (1e3, 1e3),  # rad/s: 125 m/s on a 0.125 m wheel
    "gyro": (1e2,),  # rad/s: three times a 2000 deg/s MEMS gyro's full scale
    "gnss": (1e7, 1e7),  # m from the working frame's origin (a quarter of the Earth's circumference)
    "pose": (1e7, 1e7, 1e4),  # m, m, rad (an unwrapped heading of 1e4 rad still has 1e-12 rad resolution)
}
# any other kind (a user's own measurement model): the same bound on every component
PLAUSIBLE_MAGNITUDE_OTHER = 1e9
# covariance symmetry tolerance, relative to its largest entry
_SYMMETRY_TOLERANCE = 1e-9


def plausible_bounds(kind: str, dim: int) -> tuple[float, ...]:
    """The per-component magnitude bound (dim,) for a measurement kind."""
    bounds = PLAUSIBLE_MAGNITUDE.get(kind)
    if bounds is None or len(bounds) != dim:
        return (PLAUSIBLE_MAGNITUDE_OTHER,) * dim
    return bounds


class InputGuard:
    """Checks one estimator's measurements against the rules above.

    estimator: its name (for messages); sources: {source name: measurement
    model}. ``check(m)`` returns True for a usable sample, False for a
    non-finite one (the caller drops and counts it), and raises
    ``EstimatorError`` for an unknown source, a wrong shape, an absurd value
    or a covariance that is not symmetric positive definite.
    """

    def __init__(self, estimator: str, sources) -> None:
        self.estimator = estimator
        self._models = dict(sources)
        self._bounds = {name: plausible_bounds(m.kind, m.dim) for name, m in self._models.items()}
        self._good_covariances: dict[bytes, bool] = {}

    def check(self, m: Measurement) -> bool:
        model = self._models.get(m.source)
        if model is None:
            raise EstimatorError(f"{self.estimator}: measurement from unknown source {m.source!r}; "
                                 f"configured: {', '.join(self._models)}")
        value = m.value if type(m.value) is np.ndarray else np.asarray(m.value, dtype=float)
        if value.shape != (model.dim,):
            raise EstimatorError(f"{self.estimator}: source {m.source!r} gave a value of shape {value.shape}, "
                                 f"expected ({model.dim},)")
        values = value.tolist()
        if not all(map(math.isfinite, values)):
            return False
        cov = m.covariance
        if cov is not None:
            cov = np.asarray(cov, dtype=float)
            if not np.isfinite(cov).all():
                return False
        if not _finite_time(m.t) or (m.t_arrival is not None and not _finite_time(m.t_arrival)):
            raise EstimatorError(f"{self.estimator}: source {m.source!r} gave a measurement with stamp {m.t!r} "
                                 f"and arrival {m.t_arrival!r}: both must be finite times [s]")
        for i, (v, bound) in enumerate(zip(values, self._bounds[m.source])):
            if abs(v) > bound:
                raise EstimatorError(f"{self.estimator}: source {m.source!r} at t={m.t:.6f} s: value[{i}] = {v!r} "
                                     f"is beyond any physical {model.kind} measurement (|value| <= {bound:g})")
        if cov is not None:
            self._check_covariance(m, model.dim, cov)
        return True

    def _check_covariance(self, m: Measurement, dim: int, cov: np.ndarray) -> None:
        where = f"{self.estimator}: source {m.source!r} at t={m.t:.6f} s"
        if cov.shape != (dim, dim):
            raise EstimatorError(f"{where}: covariance of shape {cov.shape}, expected ({dim}, {dim})")
        key = cov.tobytes()
        if self._good_covariances.get(key):
            return
        scale = float(np.max(np.abs(cov)))
        if not scale > 0 or np.max(np.abs(cov - cov.T)) > _SYMMETRY_TOLERANCE * scale:
            raise EstimatorError(f"{where}: covariance is not symmetric with a positive diagonal: {cov.tolist()}")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise EstimatorError(f"{where}: covariance is not positive definite: {cov.tolist()}") from None
        if len(self._good_covariances) > 4096:
            self._good_covariances.clear()
        self._good_covariances[key] = True


def _finite_time(t) -> bool:
    try:
        return math.isfinite(t)
    except TypeError:
        return False


def check_estimate(estimator: str, t: float, x: np.ndarray, P: np.ndarray) -> None:
    """EstimatorError when the estimate at t [s] is not finite (x (n,), P (n, n))."""
    # one sum each: cheap on every tick, and inf/NaN whenever an entry is (or the magnitudes overflow)
    if math.isfinite(float(np.sum(x))) and math.isfinite(float(np.sum(P))):
        return
    if not np.isfinite(x).all():
        what = f"state {np.asarray(x).tolist()}"
    elif not np.isfinite(P).all():
        what = "covariance not finite"
    else:
        what = "magnitudes overflow"
    raise EstimatorError(f"{estimator}: the estimate became non-finite at t={t:.6f} s ({what})")
