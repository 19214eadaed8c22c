"""The only module that speaks gtsam: a fixed-lag factor graph of vector states.

Everything gtsam-specific (camelCase API, symbols, noise models, the
CustomFactor callback protocol, the smoothers' parameters) lives here, behind
a small snake_case interface in plain numpy:

- ``FactorSpec``: a factor on one or more states, given by a Python *error
  function* ``error(xs, want_jacobians) -> (e, [J_1, ...] or None)`` that
  returns the **unwhitened** error e (m,) -- "prediction minus measurement",
  the sign gtsam expects -- and its Jacobians de/dx_i (m, n_i), and the
  error's covariance (m, m). The graph whitens with a gtsam noise model built
  once per distinct covariance (cached by value), so factors that share a
  covariance share one noise model object.
- ``FixedLagGraph``: ``gtsam.IncrementalFixedLagSmoother`` (iSAM2) or
  ``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt over the window) over
  states indexed by integers (gtsam keys ``x0, x1, ...``), each with a
  timestamp [s]; keys older than the lag are marginalized by gtsam.
- ``linearize_factor``: the whitened Jacobian blocks and whitened error of a
  spec at given states, as gtsam computes them (used by the tests to check
  the factors against the shared model's F and H).

Known gtsam pitfalls handled here:

- one scalar relinearization threshold cannot suit metres, radians and rad/s
  at once: iSAM2 gets a per-component threshold vector for the state symbol
  (``ISAM2ThresholdMap``);
- timestamps go through ``FixedLagSmootherKeyTimestampMap``; a key is
  marginalized once its timestamp is older than ``latest - lag``. The caller
  (``baselines.smoother``) keeps no separate calibration keys (calibration
  lives inside every state vector), so nothing can leave the window by a
  stale timestamp;
- marginalized keys cannot be read any more: ``keys_leaving(t_new)`` tells
  the caller which states will be marginalized by the next update, so it can
  read and keep them first.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fusion.errors import EstimatorError

ErrorFunction = Callable[[list[np.ndarray], bool], tuple[np.ndarray, list[np.ndarray] | None]]

STATE_SYMBOL = "x"


@dataclass(frozen=True)
class FactorSpec:
    """A factor on the states ``indices``.

    error(xs, want_jacobians) -> (e (m,), [de/dx_i (m, n) for each index] or None);
    covariance: (m, m) covariance of e (SPD). label: for debugging only.
    """

    indices: tuple[int, ...]
    error: ErrorFunction
    covariance: np.ndarray
    label: str = ""


@dataclass
class GraphStats:
    """Where a ``FixedLagGraph``'s time goes (wall time, ns).

    callback_ns / callbacks: inside the Python error functions that gtsam
    calls back (CustomFactor); update_ns / updates: inside the smoother's
    ``update`` (includes the callbacks it triggers); query_ns: estimate and
    marginal-covariance reads. gtsam's own share of an update is
    update_ns - callback_ns.
    """

    callback_ns: int = 0
    callbacks: int = 0
    update_ns: int = 0
    updates: int = 0
    query_ns: int = 0

    def to_dict(self) -> dict[str, float]:
        return {"callback_s": self.callback_ns / 1e9, "callbacks": self.callbacks,
                "update_s": self.update_ns / 1e9, "updates": self.updates,
                "gtsam_in_update_s": (self.update_ns - self.callback_ns) / 1e9, "query_s": self.query_ns / 1e9}


def state_key(index: int) -> int:
    """The gtsam key of state ``index``."""
    return gtsam.symbol(STATE_SYMBOL, index)


class _NoiseCache:
    """One gtsam noise model per distinct covariance (by value)."""

    def __init__(self) -> None:
        self._cache: dict[tuple[tuple[int, ...], bytes], gtsam.noiseModel.Base] = {}

    def get(self, covariance: np.ndarray) -> gtsam.noiseModel.Base:
        cov = np.ascontiguousarray(covariance, dtype=float)
        key = (cov.shape, cov.tobytes())
        model = self._cache.get(key)
        if model is None:
            off_diagonal = cov - np.diag(np.diag(cov))
            if not np.any(off_diagonal):
                model = gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(cov)))
            else:
                model = gtsam.noiseModel.Gaussian.Covariance(cov)
            if len(self._cache) > 4096:  # per-sample covariances: do not grow without bound
                self._cache.clear()
            self._cache[key] = model
        return model


def _custom_factor(spec: FactorSpec, noise: gtsam.noiseModel.Base, stats: GraphStats | None = None
                   ) -> gtsam.CustomFactor:
    keys = [state_key(i) for i in spec.indices]
    error = spec.error
    clock = time.perf_counter_ns

    def callback(this, values, jacobians):  # gtsam's CustomFactor protocol
        start = clock()
        xs = [values.atVector(k) for k in keys]
        e, Js = error(xs, jacobians is not None)
        if jacobians is not None:
            for i, J in enumerate(Js):
                jacobians[i] = J
        if stats is not None:
            stats.callback_ns += clock() - start
            stats.callbacks += 1
        return e

    return gtsam.CustomFactor(noise, keys, callback)


def linearize_factor(spec: FactorSpec, xs: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Linearize ``spec`` with gtsam at states xs: (whitened Jacobian blocks, whitened error).

    gtsam's linear factor is ||A dx - b||^2 with A = W J and b = -W e, W the
    noise model's square-root information; this returns ([W J_i], W e).
    """
    factor = _custom_factor(spec, _NoiseCache().get(spec.covariance))
    values = gtsam.Values()
    for i, x in zip(spec.indices, xs, strict=True):
        values.insert(state_key(i), np.asarray(x, dtype=float))
    linear = factor.linearize(values)
    A, b = linear.jacobian()
    blocks, col = [], 0
    for x in xs:
        n = np.asarray(x).size
        blocks.append(A[:, col : col + n])
        col += n
    return blocks, -b


def whitening(covariance: np.ndarray) -> np.ndarray:
    """The square-root information W (W' W = covariance^-1) gtsam's noise model applies."""
    return _NoiseCache().get(covariance).R()


class FixedLagGraph:
    """A fixed-lag smoother over vector states (iSAM2 by default, or batch LM).

    lag_s: window length [s]. relinearize_threshold: (n,) per-component
    thresholds in state units (iSAM2 only). relinearize_skip: relinearize
    every this many updates (iSAM2 only).
    """

    def __init__(
        self,
        lag_s: float,
        state_dim: int,
        batch: bool = False,
        relinearize_threshold: np.ndarray | None = None,
        relinearize_skip: int = 1,
    ) -> None:
        self.lag_s = float(lag_s)
        self.batch = bool(batch)
        self.state_dim = int(state_dim)
        self._noise = _NoiseCache()
        if self.batch:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(10)
            self._smoother = gtsam.BatchFixedLagSmoother(self.lag_s, params)
        else:
            params = gtsam.ISAM2Params()
            if relinearize_threshold is not None:
                thresholds = gtsam.ISAM2ThresholdMap()
                thresholds.insert((STATE_SYMBOL, np.asarray(relinearize_threshold, dtype=float)))
                params.setRelinearizeThreshold(thresholds)
            params.relinearizeSkip = int(relinearize_skip)
            params.findUnusedFactorSlots = True  # the smoother removes factors as keys leave the window
            self._smoother = gtsam.IncrementalFixedLagSmoother(self.lag_s, params)
        self._timestamps: dict[int, float] = {}  # live states: index -> t
        self.stats = GraphStats()

    @property
    def live_indices(self) -> list[int]:
        """States still in the window (not yet marginalized), oldest first."""
        return list(self._timestamps)

    @property
    def window_size(self) -> int:
        """Number of variables gtsam itself still holds (not yet marginalized)."""
        return int(self._smoother.getLinearizationPoint().size())

    def keys_leaving(self, t_new: float) -> list[int]:
        """States the next update with newest time t_new will marginalize (timestamp < t_new - lag)."""
        horizon = t_new - self.lag_s
        return [i for i, t in self._timestamps.items() if t < horizon]

    def update(self, new_states: Mapping[int, tuple[float, np.ndarray]], factors: Iterable[FactorSpec]) -> None:
        """Add states {index: (t, initial x)} and factors, then let gtsam update and marginalize."""
        graph = gtsam.NonlinearFactorGraph()
        for spec in factors:
            graph.add(_custom_factor(spec, self._noise.get(spec.covariance), self.stats))
        values = gtsam.Values()
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        for index, (t, x) in new_states.items():
            values.insert(state_key(index), np.asarray(x, dtype=float))
            stamps.insert((state_key(index), float(t)))
            self._timestamps[index] = float(t)
        start = time.perf_counter_ns()
        try:
            self._smoother.update(graph, values, stamps)
        except RuntimeError as exc:  # gtsam's IndeterminantLinearSystemException and kin
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise EstimatorError(
                f"gtsam could not solve the fixed-lag window at t={max(self._timestamps.values()):.3f} s "
                f"({first})"
            ) from exc
        self.stats.update_ns += time.perf_counter_ns() - start
        self.stats.updates += 1
        if self._timestamps:
            horizon = max(self._timestamps.values()) - self.lag_s
            for index in [i for i, t in self._timestamps.items() if t < horizon]:
                del self._timestamps[index]

    def estimate(self, index: int) -> np.ndarray:
        """Current estimate of a live state, (n,)."""
        if index not in self._timestamps:
            raise KeyError(f"state {index} is not in the window (marginalized or never added)")
        start = time.perf_counter_ns()
        x = np.array(self._smoother.calculateEstimateVector(state_key(index)), dtype=float)
        self.stats.query_ns += time.perf_counter_ns() - start
        return x

    def marginal_covariance(self, index: int) -> np.ndarray:
        """Marginal covariance (n, n) of a live state.

        iSAM2: from the Bayes tree (cheap for the newest state, which sits at
        the root). Batch: gtsam's BatchFixedLagSmoother has none, so a
        ``gtsam.Marginals`` over the window's factors (costly: a full
        re-linearization and factorization).
        """
        if index not in self._timestamps:
            raise KeyError(f"state {index} is not in the window (marginalized or never added)")
        key = state_key(index)
        if not self.batch:
            start = time.perf_counter_ns()
            P = np.array(self._smoother.marginalCovariance(key), dtype=float)
            self.stats.query_ns += time.perf_counter_ns() - start
            return P
        graph = gtsam.NonlinearFactorGraph()
        factors = self._smoother.getFactors()
        for i in range(factors.size()):
            if factors.exists(i):
                graph.add(factors.at(i))
        marginals = gtsam.Marginals(graph, self._smoother.calculateEstimate())
        return np.array(marginals.marginalCovariance(key), dtype=float)
