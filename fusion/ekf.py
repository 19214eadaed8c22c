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

With calibration switched off (the paper's ablation) the radii and bias
are fixed parameters at their nominal values: their rows of K are masked at
every tick, their process noise is zero (``RobotConfig.model``) and their
prior sigma tiny (``initialization.FROZEN_CALIBRATION_SIGMA``), so they
neither move nor discount the gyro.

Optional chi-square gating per source rejects a measurement whose own
NIS exceeds the configured quantile (off by default, as in the paper).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence

import numpy as np

from .config import RobotConfig
from .errors import EstimatorError
from .initialization import PoseInitializer, prior_state
from .state import CALIBRATION, POSE, STATE_DIM, WHEEL_SPEEDS, S
from .types import Estimate, Innovation, Measurement

logger = logging.getLogger(__name__)


class Ekf:
    """The paper's EKF on the shared differential-drive model.

    Batch use: ``reset()`` then ``step(t, measurements)`` once per tick.
    Streaming use (a robot program): ``push(measurement)`` as samples arrive,
    and ``tick(t)`` at the filter's rate to fuse what was pushed since the last
    tick. ``last_innovations`` holds the per-source innovations of the last
    tick; ``dropped`` counts measurements that were not fused, by reason.
    """

    name = "ekf"

    def __init__(self, config: RobotConfig, corrected_without_absolute: Sequence[int] = tuple(WHEEL_SPEEDS)) -> None:
        self.config = config
        self.model = config.model
        self.calibration = config.estimator.calibration
        self._models = {name: src.model for name, src in config.sources.items()}
        self._gates = {name: _gate_threshold(src.gate_probability, src.model.dim)
                       for name, src in config.sources.items()}
        self._R_default = {name: m.R for name, m in self._models.items()}
        self._mask_relative = _row_mask(corrected_without_absolute, not self.calibration)
        self._mask_absolute = _row_mask(range(STATE_DIM), not self.calibration)
        self._initializer = PoseInitializer(config)
        self._pending: list[Measurement] = []
        self.reset()

    # -- Estimator protocol -------------------------------------------------

    def reset(self) -> None:
        self.x, self.P = prior_state(self.config)
        self.t: float | None = None
        self.initialized = False
        self._initializer.reset()
        self._pending.clear()
        self.last_innovations: list[Innovation] = []
        self.dropped: dict[str, int] = {}

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Predict to tick time t [s], then correct with ``measurements`` (those since the last tick)."""
        t = float(t)
        if self.t is not None:
            Ts = t - self.t
            if Ts < 0:
                raise EstimatorError(f"ekf: tick time went backwards ({t:.6f} after {self.t:.6f})")
            if Ts > 0:
                self._predict(Ts)
        self.t = t
        usable = self._usable(measurements)
        if not self.initialized:
            usable = self._initialize(t, usable)
        self._correct(t, usable)
        return Estimate(t, self.x.copy(), self.P.copy())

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

    def _predict(self, Ts: float) -> None:
        F = self.model.F(self.x, Ts)
        self.x = self.model.f(self.x, Ts)
        self.P = F @ self.P @ F.T + self.model.Q(Ts)

    def _usable(self, measurements: Iterable[Measurement]) -> list[Measurement]:
        usable = []
        for m in measurements:
            model = self._models.get(m.source)
            if model is None:
                raise EstimatorError(
                    f"ekf: measurement from unknown source {m.source!r}; configured: {', '.join(self._models)}"
                )
            value = np.asarray(m.value, dtype=float)
            if value.shape != (model.dim,):
                raise EstimatorError(f"ekf: source {m.source!r} gave a value of shape {value.shape}, "
                                     f"expected ({model.dim},)")
            if not np.all(np.isfinite(value)) or (m.covariance is not None and not np.all(np.isfinite(m.covariance))):
                self._drop("non-finite")
                continue
            usable.append(m)
        return usable

    def _drop(self, reason: str) -> None:
        if reason not in self.dropped:
            logger.warning("ekf: dropping measurements (%s); counting them in Ekf.dropped", reason)
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _initialize(self, t: float, usable: list[Measurement]) -> list[Measurement]:
        """Offer the tick to the initializer; fuse only relative sources until the pose is known."""
        found = self._initializer.offer(t, usable)
        if found is not None:
            self.x[POSE] = found.pose
            self.P[POSE, :] = 0.0
            self.P[:, POSE] = 0.0
            self.P[np.ix_(POSE, POSE)] = found.covariance
            self.initialized = True
            logger.debug("ekf: initialized at t=%.3f pose=%s", t, found.pose)
        return [m for m in usable if not self._models[m.source].absolute]

    def _correct(self, t: float, usable: list[Measurement]) -> None:
        self.last_innovations = []
        if not usable:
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
                    self.last_innovations.append(Innovation(t, m.source, nu, S_m, nis, gated=True))
                    self._drop(f"gated:{m.source}")
                    continue
            rows_H.append(H)
            rows_nu.append(nu)
            blocks_R.append(R)
            groups.append(m.source)
            any_absolute |= model.absolute
        if not rows_H:
            return
        H = np.vstack(rows_H)
        nu = np.concatenate(rows_nu)
        R = _block_diag(blocks_R)
        PHt = P @ H.T
        S_all = H @ PHt + R
        S_inv = np.linalg.inv(S_all)
        K = PHt @ S_inv
        K *= (self._mask_absolute if any_absolute else self._mask_relative)[:, None]
        self.x = x + K @ nu
        self.x[S.PSI] = (self.x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
        A = np.eye(STATE_DIM) - K @ H
        P_new = A @ P @ A.T + K @ R @ K.T
        self.P = 0.5 * (P_new + P_new.T)
        self._record_innovations(t, groups, rows_nu, S_all)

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
            self.last_innovations.append(Innovation(t, source, nu_s, S_s, nis))


def _row_mask(corrected: Iterable[int], freeze_calibration: bool) -> np.ndarray:
    mask = np.zeros(STATE_DIM)
    mask[list(corrected)] = 1.0
    if freeze_calibration:
        mask[CALIBRATION] = 0.0
    return mask


def _gate_threshold(probability: float | None, dof: int) -> float | None:
    if probability is None:
        return None
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out
