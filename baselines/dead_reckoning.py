"""Dead reckoning: what a robot without fusion does (a reference, not an estimator of the paper).

From the ``PoseInitializer``'s initial pose, integrate the shared model
(``DiffDriveModel.f``, paper eq. 2) with the wheel speeds of the latest
encoder sample and the NOMINAL radii, but take the yaw rate from the gyro
minus the nominal bias (the usual "wheels for distance, gyro for heading"
odometry): psi+ = psi + (gyro - b_nominal) Ts. Without a gyro source the
wheels give the yaw rate too (the shared model as it is). Inputs are held
(zero-order) between samples: each tick integrates the previous tick's
inputs over Ts, then takes this tick's samples, as the EKF predicts and then
corrects. Absolute measurements are used only to initialize. Samples with a
non-finite value or covariance are skipped and counted in ``dropped``, as
every estimator here does.

The covariance is propagated with the shared F and Q (P+ = F P F' + Q(Ts)),
so it stays symmetric positive definite and grows without bound, as it should.

It estimates no calibration, whatever ``estimator.calibrate`` says (as with
``calibration: true``): it always works in, and returns, the paper's 8-state
layout, with the configured track width.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fusion.angles import wrap_angle
from fusion.config import RobotConfig
from fusion.errors import EstimatorError
from fusion.initialization import PoseInitializer, prior_state
from fusion.state import CALIBRATION, S
from fusion.types import Estimate, Measurement, tick_interval


class DeadReckoning:
    """Odometry from encoders (nominal radii) and gyro (nominal bias); ``Estimator`` interface."""

    name = "dead-reckoning"

    def __init__(self, config: RobotConfig) -> None:
        config = config.without_track_state()  # nominal everything: the track is the geometry's
        self.config = config
        self.model = config.model
        self._nominal = config.geometry.nominal_calibration()
        self._kinds = {name: src.model.kind for name, src in config.sources.items()}
        self._has_gyro = "gyro" in self._kinds.values()
        self._initializer = PoseInitializer(config)
        self.reset()

    def reset(self) -> None:
        self.x, self.P = prior_state(self.config)
        self.x[CALIBRATION] = self._nominal
        self.t: float | None = None
        self.initialized = False
        self._gyro_rate: float | None = None
        self._initializer.reset()
        self.dropped: dict[str, int] = {}

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        t = float(t)
        Ts = tick_interval("dead-reckoning", self.t, t)
        if Ts > 0 and self.initialized:
            self._predict(Ts)
        self.t = t
        for m in measurements:
            if m.source not in self._kinds:
                raise EstimatorError(f"dead-reckoning: measurement from unknown source {m.source!r}")
        if not self.initialized:
            found = self._initializer.offer(t, measurements)
            if found is not None:
                found.apply_to(self.x, self.P)
                self.initialized = True
        for m in measurements:
            value = np.asarray(m.value, dtype=float)
            if not np.isfinite(value).all() or (
                    m.covariance is not None and not np.isfinite(np.asarray(m.covariance, dtype=float)).all()):
                self.dropped["non-finite"] = self.dropped.get("non-finite", 0) + 1
                continue
            kind = self._kinds[m.source]
            if kind == "encoders":
                self.x[S.WR], self.x[S.WL] = value
            elif kind == "gyro":
                self._gyro_rate = float(value[0])
        x = self.x.copy()
        x[S.PSI] = wrap_angle(x[S.PSI])
        return Estimate(t, x, self.P.copy())

    def _predict(self, Ts: float) -> None:
        F = self.model.F(self.x, Ts)
        x_next = self.model.f(self.x, Ts)
        if self._has_gyro and self._gyro_rate is not None:
            x_next[S.PSI] = self.x[S.PSI] + (self._gyro_rate - self._nominal[2]) * Ts
        self.x = x_next
        P = F @ self.P @ F.T + self.model.Q(Ts)
        self.P = 0.5 * (P + P.T)
