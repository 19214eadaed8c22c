"""What an estimator accepts as input and refuses to output: one rule for every estimator.

The log readers check physical ranges before any estimator runs; these
guards are the estimators' own, for the Python API where no reader runs (the
EKF's compiled kernels apply the same rules and bounds,
``fusion._ekf_kernels.validation.check_rows``):

- a sample whose value or covariance is not finite is **dropped** and counted
  (``dropped["non-finite"]``): a sensor that glitches once should not stop a robot;
- a stamp or arrival that is not a finite time, a value beyond any physical
  sensor (``MagnitudeLimits``) or a covariance that is not symmetric positive
  definite is an ``EstimatorError`` naming the estimator, source, stamp and
  field: it means a unit or frame mistake upstream (the estimator is left as
  it was before the tick, so a caller may catch the error and go on);
- an estimate that is not finite is an ``EstimatorError`` with the time.

The bounds are far outside what any robot does and far inside where the
arithmetic breaks down; they do not depend on the robot config, so every
estimator applies the same bounds to the same sample. Positive definite, not
semi-definite: a zero variance claims a perfect sensor, which a factor graph
cannot invert and an EKF should not believe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .errors import ConfigError, EstimatorError
from .types import Measurement

# |C - C'| <= rtol * max |C| for a covariance to count as symmetric
COVARIANCE_SYMMETRY_RTOL = 1e-9
_SYMMETRY_TOLERANCE = COVARIANCE_SYMMETRY_RTOL  # the name the smoother's first version used


@dataclass(frozen=True)
class MagnitudeLimits:
    """The largest plausible |value| of each component of the built-in measurement kinds, in SI units.

    wheel_speed_rad_s: encoders (1e3 rad/s: 125 m/s on a 0.125 m wheel);
    yaw_rate_rad_s: gyro (1e2 rad/s: three times a 2000 deg/s MEMS gyro's
    full scale); position_m: GNSS and pose X, Y (1e7 m from the working
    frame's origin, a quarter of the Earth's circumference: a latitude or
    longitude taken for metres, or ECEF coordinates, trip it far sooner than
    any local frame); angle_rad: pose yaw (an unwrapped heading of 1e4 rad
    still has 1e-12 rad resolution); other_kinds: every component of any
    other kind (a user's own measurement model).
    """

    wheel_speed_rad_s: float = 1e3
    yaw_rate_rad_s: float = 1e2
    position_m: float = 1e7
    angle_rad: float = 1e4
    other_kinds: float = 1e9

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f"MagnitudeLimits.{f.name} must be a positive number, got {value!r}")

    def bounds(self, kind: str, dim: int) -> tuple[tuple[float, ...], tuple[str, ...]]:
        """(bound per component (dim,), the MagnitudeLimits field behind each) for a measurement kind."""
        per_kind = {
            "encoders": ("wheel_speed_rad_s", "wheel_speed_rad_s"),
            "gyro": ("yaw_rate_rad_s",),
            "gnss": ("position_m", "position_m"),
            "pose": ("position_m", "position_m", "angle_rad"),
        }
        names = per_kind.get(kind)
        if names is None or len(names) != dim:
            names = ("other_kinds",) * dim
        return tuple(float(getattr(self, n)) for n in names), names


DEFAULT_MAGNITUDE_LIMITS = MagnitudeLimits()
# the default bound per component of each built-in kind (what InputGuard applies unless told otherwise)
PLAUSIBLE_MAGNITUDE: dict[str, tuple[float, ...]] = {
    kind: DEFAULT_MAGNITUDE_LIMITS.bounds(kind, dim)[0] for kind, dim in (("encoders", 2), ("gyro", 1), ("gnss", 2),
                                                                       ("pose", 3))
}
PLAUSIBLE_MAGNITUDE_OTHER = DEFAULT_MAGNITUDE_LIMITS.other_kinds


def plausible_bounds(kind: str, dim: int, limits: MagnitudeLimits | None = None) -> tuple[float, ...]:
    """The per-component magnitude bound (dim,) for a measurement kind."""
    return (limits or DEFAULT_MAGNITUDE_LIMITS).bounds(kind, dim)[0]


# -- the messages (one wording for every estimator) ---------------------------------------------------------


def absurd_value_message(estimator: str, source: str, kind: str, t: float, component: int, value: float,
                         bound: float, field: str) -> str:
    return (f"{estimator}: source {source!r} at t={t:.6f} s: value[{component}] = {value!r} is beyond any physical "
            f"{kind} measurement (|value| <= {bound:g}, MagnitudeLimits.{field})")


def bad_covariance_message(estimator: str, source: str, t: float, problem: str, cov=None) -> str:
    tail = f": {np.asarray(cov).tolist()}" if cov is not None else ""
    return f"{estimator}: source {source!r} at t={t:.6f} s: covariance is not {problem}{tail}"


def bad_time_message(estimator: str, source: str, t, t_arrival) -> str:
    return (f"{estimator}: source {source!r} gave a measurement with stamp {t!r} and arrival {t_arrival!r}: "
            "both must be finite times [s]")


def covariance_problem(cov: np.ndarray) -> str | None:
    """None for a (finite) symmetric positive definite covariance, else what it is not."""
    scale = float(np.max(np.abs(cov))) if cov.size else 0.0
    if not scale > 0 or np.max(np.abs(cov - cov.T)) > COVARIANCE_SYMMETRY_RTOL * scale:
        return "symmetric with a positive diagonal"
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return "positive definite"
    return None


class InputGuard:
    """Checks one estimator's measurements against the rules above.

    estimator: its name (for messages); sources: {source name: measurement
    model}; limits: the bounds (default ``DEFAULT_MAGNITUDE_LIMITS``).
    ``check(m)`` returns True for a usable sample, False for a non-finite
    one (the caller drops and counts it), and raises ``EstimatorError`` for
    an unknown source, a wrong shape, a stamp that is not a finite time, an
    absurd value or a covariance that is not symmetric positive definite.
    """

    def __init__(self, estimator: str, sources, limits: MagnitudeLimits | None = None) -> None:
        if limits is not None and not isinstance(limits, MagnitudeLimits):
            raise ConfigError(f"{estimator}: input limits must be a fusion.plausibility.MagnitudeLimits, "
                              f"got {limits!r}")
        self.estimator = estimator
        self.limits = limits or DEFAULT_MAGNITUDE_LIMITS
        self._models = dict(sources)
        self._bounds = {name: self.limits.bounds(m.kind, m.dim) for name, m in self._models.items()}
        self._good_covariances: dict[bytes, bool] = {}

    def check(self, m: Measurement) -> bool:
        model = self._models.get(m.source)
        if model is None:
            raise EstimatorError(f"{self.estimator}: measurement from unknown source {m.source!r}; "
                                 f"configured: {', '.join(self._models)}")
        try:
            value = m.value if type(m.value) is np.ndarray else np.asarray(m.value, dtype=float)
        except (TypeError, ValueError):
            value = None
        if value is None or value.shape != (model.dim,):
            shape = np.shape(m.value) if value is None else value.shape
            raise EstimatorError(f"{self.estimator}: source {m.source!r} gave a value of shape {shape}, "
                                 f"expected ({model.dim},)")
        raw_cov = m.covariance
        cov = None
        if raw_cov is not None:
            try:
                cov = np.asarray(raw_cov, dtype=float)
            except (TypeError, ValueError):
                cov = None
            if cov is None or cov.shape != (model.dim, model.dim):
                raise EstimatorError(f"{self.estimator}: source {m.source!r} gave a covariance of shape "
                                     f"{np.shape(raw_cov)}, expected ({model.dim}, {model.dim})")
        values = value.tolist()
        if not all(map(math.isfinite, values)) or (cov is not None and not np.isfinite(cov).all()):
            return False
        if not _finite_time(m.t) or (m.t_arrival is not None and not _finite_time(m.t_arrival)):
            raise EstimatorError(bad_time_message(self.estimator, m.source, m.t, m.t_arrival))
        bounds, names = self._bounds[m.source]
        for i, (v, bound) in enumerate(zip(values, bounds)):
            if abs(v) > bound:
                raise EstimatorError(absurd_value_message(self.estimator, m.source, model.kind, m.t, i, v, bound,
                                                          names[i]))
        if cov is not None:
            self._check_covariance(m, model.dim, cov)
        return True

    def _check_covariance(self, m: Measurement, dim: int, cov: np.ndarray) -> None:
        key = cov.tobytes()
        if self._good_covariances.get(key):
            return
        problem = covariance_problem(cov)
        if problem is not None:
            raise EstimatorError(bad_covariance_message(self.estimator, m.source, m.t, problem, cov))
        if len(self._good_covariances) > 4096:
            self._good_covariances.clear()
        self._good_covariances[key] = True


def _finite_time(t) -> bool:
    try:
        return math.isfinite(t)
    except TypeError:
        return False


_sum_all = np.add.reduce  # (a, None): the sum of every entry


def check_estimate(estimator: str, t: float, x: np.ndarray, P: np.ndarray) -> None:
    """EstimatorError when the estimate at t [s] is not finite (x (n,), P (n, n))."""
    # one sum each: cheap on every tick, and inf/NaN whenever an entry is (or the magnitudes overflow). The
    # ufunc's reduce is np.sum's own sum, without its Python-level dispatch: 2.0 us per estimate, not 3.8
    if math.isfinite(_sum_all(x, None)) and math.isfinite(_sum_all(P, None)):
        return
    if not np.isfinite(x).all():
        what = f"state {np.asarray(x).tolist()}"
    elif not np.isfinite(P).all():
        what = "covariance not finite"
    else:
        what = "magnitudes overflow"
    raise EstimatorError(f"{estimator}: the estimate became non-finite at t={t:.6f} s ({what})")
