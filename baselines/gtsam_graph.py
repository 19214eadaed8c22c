"""The only module that speaks gtsam: a fixed-lag factor graph of vector states.

Everything gtsam-specific (camelCase API, symbols, noise models and robust
M-estimators, the CustomFactor callback protocol, the smoothers' parameters,
gtsam's exceptions) lives here, behind a small snake_case interface in plain
numpy:

- ``FactorSpec``: a factor on one or more states, given by a Python *error
  function* ``error(xs, want_jacobians) -> (e, [J_1, ...] or None)`` that
  returns the **unwhitened** error e (m,) -- "prediction minus measurement",
  the sign gtsam expects -- and its Jacobians de/dx_i (m, n_i), the error's
  covariance ((m, m), or (m,) variances for a diagonal one) and, optionally,
  a robust loss as a plain description ``("huber" | "cauchy", k)`` with k in
  whitened units (sigmas). The graph whitens with a gtsam noise model built
  once per distinct (covariance, loss) (cached by value), so factors that
  share a covariance share one noise model object.
- ``FixedLagGraph``: ``gtsam.IncrementalFixedLagSmoother`` (iSAM2) or
  ``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt over the window) over
  states indexed by integers (gtsam keys ``x0, x1, ...``), each with a
  timestamp [s]; keys older than the lag are marginalized by gtsam. With
  ``keep_all`` it also keeps every factor it was given, so ``solve_all`` can
  solve the whole problem (every state, no marginalization) at the end.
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
  read and keep them first;
- gtsam reports a singular or indeterminate system (and kin) as a bare
  ``RuntimeError``: every call into gtsam here turns it into an
  ``EstimatorError`` that says what was being done and at which time.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fusion.errors import EstimatorError

ErrorFunction = Callable[[list[np.ndarray], bool], tuple[np.ndarray, list[np.ndarray] | None]]

STATE_SYMBOL = "x"
ROBUST_LOSSES = ("huber", "cauchy")
# the window's batch solve: gtsam's default of 100 LM iterations is never reached on a warm start
BATCH_WINDOW_ITERATIONS = 10
# the whole-problem solve (solve_all): converged when the error stops moving at the 1e-12 level
FULL_SOLVE_ITERATIONS = 100
FULL_SOLVE_RELATIVE_TOLERANCE = 1e-12


@dataclass(frozen=True)
class FactorSpec:
    """A factor on the states ``indices``.

    error(xs, want_jacobians) -> (e (m,), [de/dx_i (m, n) for each index] or None);
    covariance: (m, m) covariance of e (SPD), or (m,) its variances when it is
    diagonal. robust: None (least squares) or (kind, k), kind one of
    ROBUST_LOSSES and k > 0 its width in sigmas. label: for debugging only.
    """

    indices: tuple[int, ...]
    error: ErrorFunction
    covariance: np.ndarray
    label: str = ""
    robust: tuple[str, float] | None = None


@dataclass
class GraphStats:
    """Where a ``FixedLagGraph``'s time goes (wall time, ns).

    callback_ns / callbacks: inside the Python error functions that gtsam
    calls back (CustomFactor); update_ns / updates: inside the smoother's
    ``update`` (includes the callbacks it triggers); query_ns / queries:
    estimate and marginal-covariance reads. gtsam's own share of an update is
    update_ns - callback_ns.
    """

    callback_ns: int = 0
    callbacks: int = 0
    update_ns: int = 0
    updates: int = 0
    query_ns: int = 0
    queries: int = 0

    def to_dict(self) -> dict[str, float]:
        return {"callback_s": self.callback_ns / 1e9, "callbacks": self.callbacks,
                "update_s": self.update_ns / 1e9, "updates": self.updates,
                "gtsam_in_update_s": (self.update_ns - self.callback_ns) / 1e9, "query_s": self.query_ns / 1e9,
                "queries": self.queries}


_KEY_BASE = gtsam.symbol(STATE_SYMBOL, 0)  # a symbol's key is its character's bits plus its index


def state_key(index: int) -> int:
    """The gtsam key of state ``index`` (gtsam.symbol(STATE_SYMBOL, index), without the call into gtsam)."""
    return _KEY_BASE + index


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class _NoiseCache:
    """One gtsam noise model per distinct (covariance or variances, robust loss), by value."""

    def __init__(self) -> None:
        self._cache: dict[tuple, gtsam.noiseModel.Base] = {}

    def get(self, covariance: np.ndarray, robust: tuple[str, float] | None = None) -> gtsam.noiseModel.Base:
        cov = np.ascontiguousarray(covariance, dtype=float)
        key = (cov.shape, cov.tobytes(), robust)
        model = self._cache.get(key)
        if model is None:
            if cov.ndim == 1:  # (Sigmas, not Variances: a zero sigma, e.g. a frozen state's Q, becomes a constraint)
                model = gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(cov))
            elif not np.any(cov - np.diag(np.diag(cov))):
                model = gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(cov)))
            else:
                model = gtsam.noiseModel.Gaussian.Covariance(cov)
            if robust is not None:
                model = gtsam.noiseModel.Robust.Create(_m_estimator(*robust), model)
            if len(self._cache) > 4096:  # per-sample covariances: do not grow without bound
                self._cache.clear()
            self._cache[key] = model
        return model


def _m_estimator(kind: str, k: float):
    if kind == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(float(k))
    if kind == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(float(k))
    raise ValueError(f"unknown robust loss {kind!r}; known: {', '.join(ROBUST_LOSSES)}")


def _asked(jacobians: list[np.ndarray] | None) -> list[np.ndarray]:
    """The Jacobians an error function returned when gtsam asked for them (its contract: never None then)."""
    if jacobians is None:
        raise EstimatorError("a factor's error function returned no Jacobians although gtsam asked for them")
    return jacobians


def _custom_factor(spec: FactorSpec, noise: gtsam.noiseModel.Base, stats: GraphStats | None = None,
                   clock: Callable[[], int] = time.perf_counter_ns) -> gtsam.CustomFactor:
    keys = [state_key(i) for i in spec.indices]
    error = spec.error
    if len(keys) == 1:
        (k0,) = keys

        def callback(this, values, jacobians):  # gtsam's CustomFactor protocol
            start = clock()
            e, Js = error([values.atVector(k0)], jacobians is not None)
            if jacobians is not None:
                jacobians[0] = _asked(Js)[0]
            if stats is not None:
                stats.callback_ns += clock() - start
                stats.callbacks += 1
            return e
    elif len(keys) == 2:  # a state factor (x_i, x_j): the common case, without the loops
        k0, k1 = keys

        def callback(this, values, jacobians):
            start = clock()
            e, Js = error([values.atVector(k0), values.atVector(k1)], jacobians is not None)
            if jacobians is not None:
                J0, J1 = _asked(Js)
                jacobians[0] = J0
                jacobians[1] = J1
            if stats is not None:
                stats.callback_ns += clock() - start
                stats.callbacks += 1
            return e
    else:
        def callback(this, values, jacobians):
            start = clock()
            e, Js = error([values.atVector(k) for k in keys], jacobians is not None)
            if jacobians is not None:
                for i, J in enumerate(_asked(Js)):
                    jacobians[i] = J
            if stats is not None:
                stats.callback_ns += clock() - start
                stats.callbacks += 1
            return e

    return gtsam.CustomFactor(noise, keys, callback)


def linearize_factor(spec: FactorSpec, xs: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Linearize ``spec`` with gtsam at states xs: (whitened Jacobian blocks, whitened error).

    gtsam's linear factor is ||A dx - b||^2 with A = W J and b = -W e, W the
    noise model's square-root information; this returns ([W J_i], W e). With
    a robust loss both are also scaled by the square root of the M-estimator's
    weight at this error (gtsam's reweighting).
    """
    factor = _custom_factor(spec, _NoiseCache().get(spec.covariance, spec.robust))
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
    model = _NoiseCache().get(covariance)
    if not isinstance(model, gtsam.noiseModel.Gaussian):  # without a robust loss it is Gaussian or Diagonal
        raise TypeError(f"expected a Gaussian noise model, got {type(model).__name__}")
    return model.R()


def robust_weight(kind: str, k: float, whitened_norm: float) -> float:
    """gtsam's M-estimator weight w(r) at a whitened error norm r (1 inside the kernel's quadratic part)."""
    return float(_m_estimator(kind, k).weight(float(whitened_norm)))


#: how gtsam factors the linearized window (``FixedLagGraph``)
FACTORIZATIONS = ("cholesky", "qr")


class FixedLagGraph:
    """A fixed-lag smoother over vector states (iSAM2 by default, or batch LM).

    lag_s: window length [s]. relinearize_threshold: (n,) per-component
    thresholds in state units (iSAM2 only). relinearize_skip: relinearize
    every this many updates (iSAM2 only). keep_all: also keep every factor
    and every state's first value, for ``solve_all`` (the whole problem).
    factorization: "cholesky" (gtsam's default) or "qr", slower but stable
    when one direction of the problem has almost no information next to
    very confident ones (an unobservable heading beside the calibration
    random walks).
    clock_ns: the clock of ``stats``' times [ns] (a test injects a fake one).
    """

    def __init__(
        self,
        lag_s: float,
        state_dim: int,
        batch: bool = False,
        relinearize_threshold: np.ndarray | None = None,
        relinearize_skip: int = 1,
        keep_all: bool = False,
        factorization: str = "cholesky",
        clock_ns: Callable[[], int] = time.perf_counter_ns,
    ) -> None:
        if factorization not in FACTORIZATIONS:
            raise ValueError(f"factorization must be one of {', '.join(FACTORIZATIONS)}, got {factorization!r}")
        self.lag_s = float(lag_s)
        self.factorization = factorization
        self.batch = bool(batch)
        self.state_dim = int(state_dim)
        self._noise = _NoiseCache()
        self._smoother: gtsam.BatchFixedLagSmoother | gtsam.IncrementalFixedLagSmoother
        if self.batch:
            lm_params = gtsam.LevenbergMarquardtParams()
            lm_params.setMaxIterations(BATCH_WINDOW_ITERATIONS)
            if factorization == "qr":
                lm_params.setLinearSolverType("MULTIFRONTAL_QR")
            self._smoother = gtsam.BatchFixedLagSmoother(self.lag_s, lm_params)
        else:
            isam = gtsam.ISAM2Params()
            if relinearize_threshold is not None:
                thresholds = gtsam.ISAM2ThresholdMap()
                thresholds.insert((STATE_SYMBOL, np.asarray(relinearize_threshold, dtype=float)))
                isam.setRelinearizeThreshold(thresholds)
            isam.relinearizeSkip = int(relinearize_skip)
            isam.findUnusedFactorSlots = True  # the smoother removes factors as keys leave the window
            if factorization == "qr":
                isam.setFactorization("QR")
            self._smoother = gtsam.IncrementalFixedLagSmoother(self.lag_s, isam)
        self._live: deque[tuple[int, float]] = deque()  # live states (index, t), oldest first
        self._t_newest = -np.inf
        self.keep_all = bool(keep_all)
        self._all_factors: list[gtsam.NonlinearFactor] = []
        self._all_first_values: dict[int, np.ndarray] = {}
        self.stats = GraphStats()
        self._clock_ns = clock_ns

    @property
    def live_indices(self) -> list[int]:
        """States still in the window (not yet marginalized), oldest first."""
        return [i for i, _ in self._live]

    @property
    def window_size(self) -> int:
        """Number of variables gtsam itself still holds (not yet marginalized)."""
        return int(self._smoother.getLinearizationPoint().size())

    def keys_leaving(self, t_new: float) -> list[int]:
        """States the next update with newest time t_new will marginalize (timestamp < t_new - lag)."""
        horizon = max(t_new, self._t_newest) - self.lag_s
        out = []
        for i, t in self._live:
            if t >= horizon:
                break
            out.append(i)
        return out

    def update(self, new_states: Mapping[int, tuple[float, np.ndarray]], factors: Iterable[FactorSpec]) -> None:
        """Add states {index: (t, initial x)} (in time order, after every live state) and factors, then let gtsam
        update and marginalize."""
        graph = gtsam.NonlinearFactorGraph()
        noise, stats = self._noise.get, self.stats
        for spec in factors:
            factor = _custom_factor(spec, noise(spec.covariance, spec.robust), stats, self._clock_ns)
            graph.add(factor)
            if self.keep_all:
                self._all_factors.append(factor)
        values = gtsam.Values()
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        for index, (t, x) in new_states.items():
            key = state_key(index)
            values.insert(key, x)
            stamps.insert((key, t))
            self._live.append((index, t))
            if t > self._t_newest:
                self._t_newest = t
            if self.keep_all:
                self._all_first_values[index] = np.array(x, dtype=float)
        start = self._clock_ns()
        try:
            self._smoother.update(graph, values, stamps)
        except RuntimeError as exc:  # gtsam's IndeterminantLinearSystemException and kin
            raise EstimatorError(f"gtsam could not solve the fixed-lag window at t={self._t_newest:.3f} s "
                                 f"({_first_line(exc)})") from exc
        stats.update_ns += self._clock_ns() - start
        stats.updates += 1
        horizon = self._t_newest - self.lag_s
        live = self._live
        while live and live[0][1] < horizon:
            live.popleft()

    def is_live(self, index: int) -> bool:
        """True while state ``index`` is in the window (added and not yet marginalized)."""
        return bool(self._live) and self._live[0][0] <= index <= self._live[-1][0]

    def _check_live(self, index: int) -> None:
        if not self.is_live(index):
            raise KeyError(f"state {index} is not in the window (marginalized or never added)")

    def estimate(self, index: int) -> np.ndarray:
        """Current estimate of a live state, (n,)."""
        self._check_live(index)
        start = self._clock_ns()
        try:
            x = self._smoother.calculateEstimateVector(state_key(index))
        except RuntimeError as exc:
            raise EstimatorError(f"gtsam could not read state {index} of the window at t={self._t_newest:.3f} s "
                                 f"({_first_line(exc)})") from exc
        self.stats.query_ns += self._clock_ns() - start
        self.stats.queries += 1
        return x

    def marginal_covariance(self, index: int) -> np.ndarray:
        """Marginal covariance (n, n) of a live state (see ``marginal_covariances``)."""
        smoother = self._smoother
        if not isinstance(smoother, gtsam.IncrementalFixedLagSmoother):  # batch: no marginals of its own
            return self.marginal_covariances([index])[0]
        self._check_live(index)
        start = self._clock_ns()
        try:
            P = smoother.marginalCovariance(_KEY_BASE + index)
        except RuntimeError as exc:
            raise EstimatorError(f"gtsam could not compute the marginal covariance of state(s) {index} at "
                                 f"t={self._t_newest:.3f} s ({_first_line(exc)})") from exc
        self.stats.query_ns += self._clock_ns() - start
        self.stats.queries += 1
        return P

    def marginal_covariances(self, indices: Sequence[int]) -> list[np.ndarray]:
        """Marginal covariances (n, n) of live states.

        iSAM2: from the Bayes tree (cheap for the newest state, which sits at
        the root, and for the oldest). Batch: gtsam's BatchFixedLagSmoother
        has none, so one ``gtsam.Marginals`` over the window's factors serves
        every index (costly: a full re-linearization and factorization).
        """
        for index in indices:
            self._check_live(index)
        start = self._clock_ns()
        try:
            smoother = self._smoother
            if isinstance(smoother, gtsam.IncrementalFixedLagSmoother):
                out = [smoother.marginalCovariance(state_key(i)) for i in indices]
            else:
                graph = gtsam.NonlinearFactorGraph()
                factors = self._smoother.getFactors()
                for i in range(factors.size()):
                    if factors.exists(i):
                        graph.add(factors.at(i))
                values = self._smoother.calculateEstimate()
                if self.factorization == "qr":  # gtsam.Marginals always factors by Cholesky
                    tree = graph.linearize(values).eliminateMultifrontal(None, gtsam.EliminateQR)
                    out = [tree.marginalCovariance(state_key(i)) for i in indices]
                else:
                    marginals = gtsam.Marginals(graph, values)
                    out = [marginals.marginalCovariance(state_key(i)) for i in indices]
        except RuntimeError as exc:
            raise EstimatorError(f"gtsam could not compute the marginal covariance of state(s) "
                                 f"{', '.join(map(str, indices))} at t={self._t_newest:.3f} s "
                                 f"({_first_line(exc)})") from exc
        self.stats.query_ns += self._clock_ns() - start
        self.stats.queries += len(indices)
        return out

    def solve_all(self, initial: Mapping[int, np.ndarray] | None = None) -> dict[int, np.ndarray]:
        """Solve the whole problem: every factor ever added, every state, nothing marginalized (``keep_all``).

        Levenberg-Marquardt from ``initial`` {index: x} (default: each state's
        value when it was added), to convergence (relative error change below
        FULL_SOLVE_RELATIVE_TOLERANCE). Returns {index: x (n,)}.
        """
        if not self.keep_all:
            raise ValueError("solve_all needs a FixedLagGraph made with keep_all=True")
        graph = gtsam.NonlinearFactorGraph()
        for factor in self._all_factors:
            graph.add(factor)
        values = gtsam.Values()
        start_values = self._all_first_values if initial is None else initial
        for index in self._all_first_values:
            values.insert(state_key(index), np.asarray(start_values.get(index, self._all_first_values[index]),
                                                       dtype=float))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(FULL_SOLVE_ITERATIONS)
        params.setRelativeErrorTol(FULL_SOLVE_RELATIVE_TOLERANCE)
        params.setAbsoluteErrorTol(0.0)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        except RuntimeError as exc:
            raise EstimatorError(f"gtsam could not solve the whole problem ({len(self._all_first_values)} states, "
                                 f"{len(self._all_factors)} factors): {_first_line(exc)}") from exc
        return {index: result.atVector(state_key(index)) for index in self._all_first_values}
