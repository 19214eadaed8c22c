"""The paper's multi-rate, observability-aware EKF (Sections II and IV).

At every tick (fixed rate, default 60 Hz) the filter predicts the full state
with the shared model and corrects with exactly the measurements that
arrived since the previous tick, stacked into one vector whose size changes
from tick to tick (0 to all sources; several samples of one source are
stacked too).

Observability (paper Section IV-D). When no absolute position or pose
measurement is among a tick's measurements, the pose and the calibration
states are unobservable from the tick; the paper then corrects only the
wheel speeds. We do this by **masking gain rows**: the Kalman gain
K = P H' S^-1 is computed as usual and every row outside the wheel speeds is
set to zero before the update. This is exactly the update restricted to the
wheel-speed sub-block (a Schmidt-Kalman "consider" update):

- the rows of K for the corrected states are the optimal gain for those
  states given that the others are not corrected (the trace of their
  posterior covariance depends only on their own gain rows, and is minimised
  by the same rows of the full gain);
- the Joseph form P+ = (I - K H) P (I - K H)' + K R K' is the exact error
  covariance for *any* gain, so with a masked K it stays the true covariance
  of this sub-optimal estimator: the uncorrected block P_uu is left exactly
  as predicted (so the calibration covariance keeps growing under Q), and the
  cross-covariances with the corrected states are updated consistently.

Calibration per group (``estimator.calibrate``: radii, bias, track). A
group that is not calibrated holds fixed parameters at their nominal values
(with calibration off, the paper's ablation, both radii and the bias): its
rows of K are masked at every tick, its process noise is zero
(``RobotConfig.model``) and its prior sigma tiny
(``initialization.FROZEN_CALIBRATION_SIGMA``), so it neither moves nor
discounts the gyro. The effective track T is a state (the 9-state layout)
only when "track" is calibrated; otherwise the model uses the configured
track width. Both backends run on either layout.

Optional chi-square gating per source rejects a measurement whose own
NIS exceeds the configured quantile (off by default, as in the paper).

Speed. The filter has two implementations of the same tick, chosen per
instance (``backend``):

- ``"compiled"`` (default when every source uses one of the four built-in
  measurement models): the predict and correct of a tick
  run as numba kernels (``fusion._ekf_kernels``) on preallocated buffers,
  with Cholesky solves instead of general-purpose LAPACK calls. ``step`` and
  ``tick`` (the online, streaming path) call the per-tick kernel;
  ``run_ticks`` / ``run_offline`` (the offline whole-log path) pack all ticks
  into flat arrays and run one compiled loop over them that calls the very
  same per-tick kernel, so both give the same estimates
  (``tests/test_fast_ekf.py`` checks 1e-9).
- ``"numpy"``: the reference implementation that calls the shared model's
  classes (``DiffDriveModel.f/F/Q``, ``MeasurementModel.h/H/residual``)
  directly. It is used for sources of any other model class (adding a
  source needs no kernel), and as the test oracle the compiled kernels are
  checked against.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from .config import RobotConfig
from .errors import ConfigError, EstimatorError
from .initialization import PoseInitializer, prior_state
from .measurements import EncoderModel, GnssModel, GyroModel, PoseModel
from .state import WHEEL_SPEEDS, S
from .types import Estimate, Innovation, Measurement, tick_interval

logger = logging.getLogger(__name__)

BACKENDS = ("auto", "compiled", "numpy")
# the built-in model classes, whose h/H are the compiled kernels (a subclass may override them)
_KERNEL_MODELS = (EncoderModel, GyroModel, GnssModel, PoseModel)


def _load_kernels():
    """fusion._ekf_kernels, imported on first use (compiling or loading its cached machine code takes time)."""
    from . import _ekf_kernels

    return _ekf_kernels


@dataclass(frozen=True)
class InnovationArrays:
    """Innovation records of a whole run, as flat arrays (what ``run_ticks`` returns).

    Record r: tick index tick[r], time t[r] [s], source sources[source[r]],
    gated[r], nis[r], innovation nu_flat[nu_offset[r] : nu_offset[r] + rows[r]]
    and its covariance S_flat[S_offset[r] : ...] as (rows, rows) row-major.
    Per tick, records come in the order of ``Ekf.last_innovations``.
    """

    sources: tuple[str, ...]
    tick: np.ndarray
    t: np.ndarray
    source: np.ndarray
    rows: np.ndarray
    gated: np.ndarray
    nis: np.ndarray
    nu_offset: np.ndarray
    S_offset: np.ndarray
    nu_flat: np.ndarray
    S_flat: np.ndarray

    def __len__(self) -> int:
        return int(self.tick.size)

    def record(self, r: int) -> Innovation:
        k, o, so = int(self.rows[r]), int(self.nu_offset[r]), int(self.S_offset[r])
        return Innovation(float(self.t[r]), self.sources[int(self.source[r])], self.nu_flat[o : o + k].copy(),
                          self.S_flat[so : so + k * k].reshape(k, k).copy(), float(self.nis[r]), bool(self.gated[r]))

    def to_list(self) -> list[Innovation]:
        """Every record as an ``Innovation`` (what the runner collects from ``last_innovations``)."""
        return [self.record(r) for r in range(len(self))]


@dataclass(frozen=True)
class OfflineRun:
    """What ``Ekf.run_ticks`` computed: t (K,) [s], x (K, n), P (K, n, n) after each tick (n the config's
    layout dimension), and the innovations."""

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    innovations: InnovationArrays


class Ekf:
    """The paper's EKF on the shared differential-drive model.

    Batch use: ``reset()`` then ``step(t, measurements)`` once per tick, or
    ``run_ticks(ticks)`` for a whole tick sequence at once (the offline fast
    path; same estimates). Streaming use (a robot program):
    ``push(measurement)`` as samples arrive, and ``tick(t)`` at the filter's
    rate to fuse what was pushed since the last tick. ``last_innovations``
    holds the per-source innovations of the last tick; ``dropped`` counts
    measurements that were not fused, by reason.

    backend: "auto" (compiled kernels when possible, see the module
    docstring), "compiled" (require them: ConfigError otherwise) or "numpy"
    (the reference implementation on the shared model's classes).
    """

    name = "ekf"

    def __init__(self, config: RobotConfig, corrected_without_absolute: Sequence[int] = tuple(WHEEL_SPEEDS),
                 backend: str = "auto") -> None:
        if backend not in BACKENDS:
            raise ConfigError(f"ekf: backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        self.config = config
        self.model = config.model
        self.layout = config.layout
        self.calibrate = config.calibrate
        self.calibration = config.estimator.calibration
        self._n = self.layout.dim
        self._models = {name: src.model for name, src in config.sources.items()}
        self._gates = {name: _gate_threshold(src.loss.probability if src.loss.kernel == "gate" else None, src.model.dim)
                       for name, src in config.sources.items()}
        self._R_default = {name: m.R for name, m in self._models.items()}
        frozen = config.frozen_states
        self._mask_relative = _row_mask(self._n, corrected_without_absolute, frozen)
        self._mask_absolute = _row_mask(self._n, range(self._n), frozen)
        self._initializer = PoseInitializer(config)
        self._pending: list[Measurement] = []
        self._kernels = None
        if backend != "numpy":
            unsupported = [n for n, m in self._models.items() if type(m) not in _KERNEL_MODELS]
            kernels = _load_kernels() if not unsupported else None
            if kernels is None and backend == "compiled":
                raise ConfigError(f"ekf: backend 'compiled' unavailable: source(s) {', '.join(unsupported)} "
                                  "use a measurement model without a compiled kernel")
            if kernels is not None:
                self._setup_kernels(kernels)
        self.backend = "compiled" if self._kernels is not None else "numpy"
        self.reset()

    # -- Estimator protocol -------------------------------------------------

    def reset(self) -> None:
        self.x, self.P = prior_state(self.config)
        self.t: float | None = None
        self.initialized = False
        self._initializer.reset()
        self._pending.clear()
        self._innovations: list[Innovation] | None = []
        self._last_records: tuple | None = None
        self.dropped: dict[str, int] = {}

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Predict to tick time t [s], then correct with ``measurements`` (those since the last tick)."""
        t = float(t)
        if self._kernels is not None:
            self.x = self.x.copy()  # the state arrays are replaced, never changed under a caller's feet
            self.P = self.P.copy()
        Ts = tick_interval("ekf", self.t, t)
        if Ts > 0:
            self._predict(Ts)
        self.t = t
        usable = self._usable(measurements)
        if not self.initialized:
            usable = self._initialize(t, usable)
        if self._kernels is not None:
            self._correct_compiled(t, usable)
        else:
            self._correct(t, usable)
        return Estimate(t, self.x.copy(), self.P.copy())

    @property
    def last_innovations(self) -> list[Innovation]:
        """Per-source innovations of the last tick (gated ones first, in measurement order)."""
        if self._innovations is None:  # compiled path: built on first access
            self._innovations = self._records_to_innovations(*self._last_records)
        return self._innovations

    # -- offline whole-log path ---------------------------------------------

    def run_ticks(self, ticks: Sequence) -> OfflineRun:
        """Reset, then run every tick (objects with ``.t`` and ``.measurements``, or (t, measurements) pairs).

        The same estimates as ``step`` tick by tick, in one compiled loop
        (ticks before the pose is initialized go through ``step``). Leaves
        the filter in the state after the last tick, as ``step`` would.
        """
        self.reset()
        pairs = [(float(tk.t), tk.measurements) if hasattr(tk, "measurements") else (float(tk[0]), tk[1])
                 for tk in ticks]
        K = len(pairs)
        t = np.array([p[0] for p in pairs], dtype=float)
        out_x = np.empty((K, self._n))
        out_P = np.empty((K, self._n, self._n))
        head: list[InnovationArrays] = []
        k = 0
        while k < K and (self._kernels is None or not self.initialized):
            est = self.step(*pairs[k])
            out_x[k], out_P[k] = est.x, est.P
            head.append(_innovations_to_arrays(self.last_innovations, k, tuple(self._models)))
            k += 1
        if k == K:
            return OfflineRun(t, out_x, out_P, _concat_innovations(head, tuple(self._models)))
        if np.any(np.diff(t[k - 1:]) < 0) if k > 0 else np.any(np.diff(t) < 0):
            bad = int(np.flatnonzero(np.diff(t) < 0)[0])
            raise EstimatorError(f"ekf: tick time went backwards ({t[bad + 1]:.6f} after {t[bad]:.6f})")
        tick_lo, meas_src, meas_f, cap_S = self._pack([p[1] for p in pairs[k:]])
        n_meas = int(meas_src.size)
        ker = self._kernels
        innov_i = np.empty((n_meas, 4), dtype=np.int64)
        innov_off_S = np.empty(n_meas, dtype=np.int64)
        innov_nis = np.empty(n_meas)
        innov_nu = np.empty(3 * n_meas)
        innov_S = np.empty(cap_S)
        innov_tick = np.empty(n_meas, dtype=np.int64)
        ws_n, wsi_n = ker.workspace_size(int(np.max(np.diff(tick_lo))) if tick_lo.size > 1 else 1, self._n)
        t_prev = self.t if self.t is not None else t[k]
        n_rec, n_gated = self._k_run_ticks(
            self.x, self.P, t_prev, t[k:], tick_lo, self._model_params, self._sources, self._masks, meas_src, meas_f,
            out_x[k:], out_P[k:], innov_i, innov_off_S, innov_nis, innov_nu, innov_S, innov_tick,
            np.empty(ws_n), np.empty(wsi_n, dtype=np.int64))
        recs = (innov_i[:n_rec], innov_off_S[:n_rec], innov_nis[:n_rec], innov_nu, innov_S)
        if n_gated:
            gated_src = innov_i[:n_rec][innov_i[:n_rec, 2] == 1, 0]
            for si, count in zip(*np.unique(gated_src, return_counts=True), strict=True):
                self._drop(f"gated:{self._names[int(si)]}", int(count))
        tail = InnovationArrays(
            tuple(self._models), innov_tick[:n_rec] + k, t[innov_tick[:n_rec] + k], innov_i[:n_rec, 0].copy(),
            innov_i[:n_rec, 1].copy(), innov_i[:n_rec, 2].astype(bool), innov_nis[:n_rec].copy(),
            innov_i[:n_rec, 3].copy(), innov_off_S[:n_rec].copy(), innov_nu, innov_S,
        )
        self.t = float(t[-1])
        self.x, self.P = out_x[-1].copy(), out_P[-1].copy()
        last = np.flatnonzero(tail.tick == K - 1)
        self._last_records = (self.t, recs[0][last], recs[1][last], recs[2][last], innov_nu, innov_S)
        self._innovations = None
        return OfflineRun(t, out_x, out_P, _concat_innovations(head + [tail], tuple(self._models)))

    # -- streaming API ------------------------------------------------------

    def push(self, measurement: Measurement) -> None:
        """Queue a measurement for the next tick (streaming use)."""
        self._pending.append(measurement)

    def tick(self, t: float) -> Estimate:
        """Fuse everything pushed since the last tick and return the estimate at t."""
        batch = [m for m in self._pending if m.t <= t]
        self._pending = [m for m in self._pending if m.t > t]
        batch.sort(key=lambda m: m.t)
        return self.step(t, batch)

    @property
    def estimate(self) -> Estimate:
        """The latest estimate (after the last tick)."""
        return Estimate(self.t if self.t is not None else math.nan, self.x.copy(), self.P.copy())

    # -- internals ----------------------------------------------------------

    def _setup_kernels(self, kernels) -> None:
        self._kernels = kernels
        self._names = tuple(self._models)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._dims = {name: m.dim for name, m in self._models.items()}
        sources = np.zeros((len(self._names), kernels.SRC_COLS))
        for i, (name, m) in enumerate(self._models.items()):
            sources[i, kernels.SRC_KIND] = m.kernel_kind
            sources[i, kernels.SRC_DIM] = m.dim
            sources[i, kernels.SRC_ABS] = float(m.absolute)
            gate = self._gates[name]
            sources[i, kernels.SRC_GATE] = np.inf if gate is None else gate
            sources[i, kernels.SRC_P0], sources[i, kernels.SRC_P1] = m.kernel_params
            R = np.zeros((3, 3))
            R[: m.dim, : m.dim] = m.R
            sources[i, kernels.SRC_R : kernels.SRC_R + 9] = R.reshape(-1)
        self._sources = sources
        self._model_params = np.concatenate([[self.model.geometry.track_width_m],
                                             self.model.process_noise.densities(self.layout)])
        self._masks = np.vstack([self._mask_relative, self._mask_absolute])
        self._xn = np.empty(self._n)
        self._F = np.empty((self._n, self._n))
        self._tmp = np.empty((self._n, self._n))
        self._counts = np.zeros(3, dtype=np.int64)
        # the kernels compiled for this layout (kernels.predict etc. would dispatch on x's length every call)
        self._k_predict, self._k_correct, self._k_run_ticks = kernels.LAYOUT_KERNELS[self._n]
        self._meas_columns = (kernels.MEAS_VAL, kernels.MEAS_COV, kernels.MEAS_HAS_COV)
        self._grow(8)

    def _grow(self, n: int) -> None:
        """Per-tick buffers for n measurements."""
        ker = self._kernels
        self._cap = n
        self._meas_src = np.empty(n, dtype=np.int64)
        self._meas_f = np.zeros((n, ker.MEAS_COLS))
        self._innov_i = np.empty((n, 4), dtype=np.int64)
        self._innov_off_S = np.empty(n, dtype=np.int64)
        self._innov_nis = np.empty(n)
        self._innov_nu = np.empty(3 * n)
        self._innov_S = np.empty(9 * n * n)
        ws_n, wsi_n = ker.workspace_size(n, self._n)
        self._ws = np.empty(ws_n)
        self._wsi = np.empty(wsi_n, dtype=np.int64)

    def _predict(self, Ts: float) -> None:
        if self._kernels is not None:
            self._k_predict(self.x, self.P, Ts, self._model_params, self._xn, self._F, self._tmp)
            return
        F = self.model.F(self.x, Ts)
        self.x = self.model.f(self.x, Ts)
        self.P = F @ self.P @ F.T + self.model.Q(Ts)

    def _usable(self, measurements: Iterable[Measurement]) -> list[Measurement]:
        usable = []
        isfinite = math.isfinite
        for m in measurements:
            model = self._models.get(m.source)
            if model is None:
                raise EstimatorError(
                    f"ekf: measurement from unknown source {m.source!r}; configured: {', '.join(self._models)}"
                )
            value = m.value if type(m.value) is np.ndarray else np.asarray(m.value, dtype=float)
            if value.shape != (model.dim,):
                raise EstimatorError(f"ekf: source {m.source!r} gave a value of shape {value.shape}, "
                                     f"expected ({model.dim},)")
            if not all(map(isfinite, value.tolist())) or (
                    m.covariance is not None and not np.all(np.isfinite(m.covariance))):
                self._drop("non-finite")
                continue
            usable.append(m)
        return usable

    def _drop(self, reason: str, count: int = 1) -> None:
        if reason not in self.dropped:
            logger.warning("ekf: dropping measurements (%s); counting them in Ekf.dropped", reason)
        self.dropped[reason] = self.dropped.get(reason, 0) + count

    def _initialize(self, t: float, usable: list[Measurement]) -> list[Measurement]:
        """Offer the tick to the initializer; fuse only relative sources until the pose is known."""
        found = self._initializer.offer(t, usable)
        if found is not None:
            found.apply_to(self.x, self.P)
            self.initialized = True
            logger.debug("ekf: initialized at t=%.3f pose=%s", t, found.pose)
        return [m for m in usable if not self._models[m.source].absolute]

    def _correct_compiled(self, t: float, usable: list[Measurement]) -> None:
        """The tick's correction by the compiled kernel (the same one ``run_ticks`` loops over)."""
        n = len(usable)
        if n == 0:
            self._innovations = []
            self._kernels.wrap_heading(self.x)
            return
        if n > self._cap:
            self._grow(max(n, 2 * self._cap))
        meas_src, meas_f, index = self._meas_src, self._meas_f, self._index
        val, cov0, has_cov = self._meas_columns
        for i, m in enumerate(usable):
            meas_src[i] = index[m.source]
            d = self._dims[m.source]
            meas_f[i, val : val + d] = m.value
            if m.covariance is None:
                meas_f[i, has_cov] = 0.0
            else:
                cov = np.zeros((3, 3))
                cov[:d, :d] = m.covariance
                meas_f[i, cov0 : cov0 + 9] = cov.reshape(-1)
                meas_f[i, has_cov] = 1.0
        n_gated = self._k_correct(self.x, self.P, self._sources, self._masks, meas_src, meas_f, 0, n,
                                  self._innov_i, self._innov_off_S, self._innov_nis, self._innov_nu,
                                  self._innov_S, 0, 0, 0, self._counts, self._ws, self._wsi)
        n_rec = int(self._counts[0])
        self._last_records = (t, self._innov_i[:n_rec].copy(), self._innov_off_S[:n_rec].copy(),
                              self._innov_nis[:n_rec].copy(), self._innov_nu[: self._counts[1]].copy(),
                              self._innov_S[: self._counts[2]].copy())
        self._innovations = None
        if n_gated:
            for r in range(n_rec):
                if self._innov_i[r, 2]:
                    self._drop(f"gated:{self._names[int(self._innov_i[r, 0])]}")

    def _records_to_innovations(self, t, innov_i, off_S, nis, nu_flat, S_flat) -> list[Innovation]:
        out = []
        for r in range(innov_i.shape[0]):
            si, k, gated, o = (int(v) for v in innov_i[r])
            so = int(off_S[r])
            out.append(Innovation(t, self._names[si], nu_flat[o : o + k].copy(),
                                  S_flat[so : so + k * k].reshape(k, k).copy(), float(nis[r]), bool(gated)))
        return out

    def _pack(self, tick_measurements: Sequence[Sequence[Measurement]]):
        """Flat measurement arrays for ``_ekf_kernels.run_ticks`` (validated like ``_usable``)."""
        ker = self._kernels
        counts = np.fromiter((len(ms) for ms in tick_measurements), dtype=np.int64, count=len(tick_measurements))
        tick_lo = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=tick_lo[1:])
        flat = [m for ms in tick_measurements for m in ms]
        N = len(flat)
        index = self._index
        try:
            meas_src = np.fromiter((index[m.source] for m in flat), dtype=np.int64, count=N)
        except KeyError as exc:
            raise EstimatorError(f"ekf: measurement from unknown source {exc.args[0]!r}; "
                                 f"configured: {', '.join(self._models)}") from None
        meas_f = np.zeros((N, ker.MEAS_COLS))
        finite = np.ones(N, dtype=bool)
        for si, name in enumerate(self._names):
            sel = np.flatnonzero(meas_src == si)
            if sel.size == 0:
                continue
            d = self._dims[name]
            values = [flat[i].value for i in sel]
            try:
                V = np.array(values, dtype=float)
            except ValueError:
                V = None
            if V is None or V.shape != (sel.size, d):
                for v in values:
                    shape = np.asarray(v).shape
                    if shape != (d,):
                        raise EstimatorError(f"ekf: source {name!r} gave a value of shape {shape}, expected ({d},)")
            meas_f[sel, ker.MEAS_VAL : ker.MEAS_VAL + d] = V
            finite[sel] &= np.isfinite(V).all(axis=1)
            with_cov = [i for i in sel if flat[i].covariance is not None]
            if with_cov:
                C = np.array([np.asarray(flat[i].covariance, dtype=float).reshape(d, d) for i in with_cov])
                full = np.zeros((len(with_cov), 3, 3))
                full[:, :d, :d] = C
                meas_f[with_cov, ker.MEAS_COV : ker.MEAS_COV + 9] = full.reshape(-1, 9)
                meas_f[with_cov, ker.MEAS_HAS_COV] = 1.0
                finite[with_cov] &= np.isfinite(C).all(axis=(1, 2))
        bad = int(N - np.count_nonzero(finite))
        if bad:
            self._drop("non-finite", bad)
            meas_src[~finite] = -1
        rows = 3 * counts
        cap_S = int(np.sum(rows * rows)) + 1
        return tick_lo, meas_src, meas_f, cap_S

    def _correct(self, t: float, usable: list[Measurement]) -> None:
        self._innovations = []
        if not usable:
            self._wrap_heading()
            return
        x, P = self.x, self.P
        rows_H, rows_nu, blocks_R, groups = [], [], [], []
        any_absolute = False
        for m in usable:
            model = self._models[m.source]
            H = model.H(x)
            nu = model.residual(m.value, model.h(x))
            R = self._R_default[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)
            gate = self._gates[m.source]
            if gate is not None:
                S_m = H @ P @ H.T + R
                nis = float(nu @ np.linalg.solve(S_m, nu))
                if nis > gate:
                    self._innovations.append(Innovation(t, m.source, nu, S_m, nis, gated=True))
                    self._drop(f"gated:{m.source}")
                    continue
            rows_H.append(H)
            rows_nu.append(nu)
            blocks_R.append(R)
            groups.append(m.source)
            any_absolute |= model.absolute
        if not rows_H:
            self._wrap_heading()
            return
        H = np.vstack(rows_H)
        nu = np.concatenate(rows_nu)
        R = block_diag(*blocks_R)
        PHt = P @ H.T
        S_all = H @ PHt + R
        S_inv = np.linalg.inv(S_all)
        K = PHt @ S_inv
        K *= (self._mask_absolute if any_absolute else self._mask_relative)[:, None]
        self.x = x + K @ nu
        self.x[S.PSI] = (self.x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
        A = np.eye(self._n) - K @ H
        P_new = A @ P @ A.T + K @ R @ K.T
        self.P = 0.5 * (P_new + P_new.T)
        self._record_innovations(t, groups, rows_nu, S_all)

    def _wrap_heading(self) -> None:
        """psi to [-pi, pi) when outside: a tick that fuses nothing returns the prediction as it is."""
        if not -math.pi <= self.x[S.PSI] < math.pi:
            self.x[S.PSI] = (self.x[S.PSI] + math.pi) % (2 * math.pi) - math.pi

    def _record_innovations(self, t: float, groups: list[str], rows_nu: list[np.ndarray], S_all: np.ndarray) -> None:
        """Per-source innovation, innovation covariance and NIS of this tick."""
        start = 0
        spans: dict[str, list[int]] = {}
        for source, nu in zip(groups, rows_nu, strict=True):
            spans.setdefault(source, []).extend(range(start, start + nu.size))
            start += nu.size
        nu_all = np.concatenate(rows_nu)
        for source, idx in spans.items():
            nu_s = nu_all[idx]
            S_s = S_all[np.ix_(idx, idx)]
            nis = float(nu_s @ np.linalg.solve(S_s, nu_s))
            self._innovations.append(Innovation(t, source, nu_s, S_s, nis))


def _row_mask(n: int, corrected: Iterable[int], frozen: np.ndarray) -> np.ndarray:
    """(n,) gain-row mask: 1 on the corrected states, 0 elsewhere and on the frozen calibration states."""
    mask = np.zeros(n)
    mask[list(corrected)] = 1.0
    mask[frozen] = 0.0
    return mask


def _gate_threshold(probability: float | None, dof: int) -> float | None:
    if probability is None:
        return None
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))



def _innovations_to_arrays(innovations: Sequence[Innovation], tick: int, sources: tuple[str, ...]) -> InnovationArrays:
    index = {name: i for i, name in enumerate(sources)}
    rows = np.array([i.nu.size for i in innovations], dtype=np.int64)
    nu_off = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64) if rows.size else rows
    S_off = np.concatenate([[0], np.cumsum(rows * rows)[:-1]]).astype(np.int64) if rows.size else rows
    return InnovationArrays(
        sources, np.full(rows.size, tick, dtype=np.int64), np.array([i.t for i in innovations], dtype=float),
        np.array([index[i.source] for i in innovations], dtype=np.int64), rows,
        np.array([i.gated for i in innovations], dtype=bool), np.array([i.nis for i in innovations], dtype=float),
        nu_off, S_off,
        np.concatenate([i.nu for i in innovations]) if innovations else np.empty(0),
        np.concatenate([i.S.reshape(-1) for i in innovations]) if innovations else np.empty(0),
    )


def _concat_innovations(parts: Sequence[InnovationArrays], sources: tuple[str, ...]) -> InnovationArrays:
    parts = [p for p in parts if len(p)]
    if not parts:
        return _innovations_to_arrays([], 0, sources)
    if len(parts) == 1:
        return parts[0]
    nu_shift = np.cumsum([0] + [p.nu_flat.size for p in parts[:-1]])
    S_shift = np.cumsum([0] + [p.S_flat.size for p in parts[:-1]])
    return InnovationArrays(
        sources, np.concatenate([p.tick for p in parts]), np.concatenate([p.t for p in parts]),
        np.concatenate([p.source for p in parts]), np.concatenate([p.rows for p in parts]),
        np.concatenate([p.gated for p in parts]), np.concatenate([p.nis for p in parts]),
        np.concatenate([p.nu_offset + s for p, s in zip(parts, nu_shift, strict=True)]),
        np.concatenate([p.S_offset + s for p, s in zip(parts, S_shift, strict=True)]),
        np.concatenate([p.nu_flat for p in parts]), np.concatenate([p.S_flat for p in parts]),
    )


def run_offline(config: RobotConfig, ticks: Sequence, **options) -> OfflineRun:
    """The offline fast path: a fresh ``Ekf(config, **options)`` run over a whole tick sequence (``Ekf.run_ticks``)."""
    return Ekf(config, **options).run_ticks(ticks)
