"""Dead reckoning: what a robot without fusion does (a reference, not an estimator of the paper).

From the ``PoseInitializer``'s initial pose, integrate the shared model
(``DiffDriveModel.f``, paper eq. 2) with the wheel speeds of the latest
encoder sample and the NOMINAL radii, but take the yaw rate from the gyro
minus the nominal bias (the usual "wheels for distance, gyro for heading"
odometry): psi+ = psi + (gyro - b_nominal) Ts. Without a gyro source the
wheels give the yaw rate too (the shared model as it is). Inputs are held
(zero-order) between samples: each tick integrates the previous tick's
inputs over Ts, then takes this tick's samples, as the EKF predicts and then
corrects. Absolute measurements are used only to initialize.

Input guards (``fusion.plausibility``, as every estimator here): a sample
with a non-finite value or covariance is skipped and counted in
``dropped["non-finite"]``; an absurd finite value (or a covariance that is
not SPD) is an ``EstimatorError`` naming the source and the stamp; so is a
non-finite estimate, with the time. Late samples (stamp before the previous
tick): used as they arrive (``estimator.late_measurements`` unset or
``apply``; odometry holds the latest input), or dropped and counted
(``drop``, ``dropped["late:SOURCE"]``); ``replay`` is refused.

The covariance is propagated with the shared F and Q (P+ = F P F' + Q(Ts)),
so it stays symmetric positive definite and grows without bound, as it should.

It estimates no calibration, whatever ``estimator.calibrate`` says (as with
``calibration: true``): it always works in, and returns, the paper's 8-state
layout, with the configured track width. That is what this reference is
for, so its capability check (``CAPABILITIES``) does not read
``estimator.calibrate``; it refuses any robust loss on the encoders or the
gyro (the only sources it integrates) and any constructor option.
"""

from __future__ import annotations

from collections.abc import Sequence

from fusion.angles import wrap_angle
from fusion.capabilities import Capabilities
from fusion.config import RobotConfig
from fusion.initialization import PoseInitializer, prior_state
from fusion.model_kernels import symmetrized
from fusion.plausibility import InputGuard, check_estimate
from fusion.state import CALIBRATION, S
from fusion.types import Estimate, Measurement, tick_interval
from fusion.warm_up import warm_up

# it integrates the encoders and the gyro; absolute sources only give the initial pose
CAPABILITIES = Capabilities(late_policies={"apply", "drop"}, fused_kinds={"encoders", "gyro"})


class DeadReckoning:
    """Odometry from encoders (nominal radii) and gyro (nominal bias); ``Estimator`` interface."""

    name = "dead-reckoning"
    capabilities = CAPABILITIES

    def __init__(self, config: RobotConfig, **options) -> None:
        self.capabilities.check_options(self.name, options)
        self.capabilities.check(self.name, config.with_calibration(False))  # never calibrates (see above)
        self._drop_late = config.estimator.late_measurements == "drop"
        config = config.without_track_state()  # nominal everything: the track is the geometry's
        self.config = config
        self.model = config.model
        self._nominal = config.geometry.nominal_calibration()
        self._kinds = {name: src.model.kind for name, src in config.sources.items()}
        self._has_gyro = "gyro" in self._kinds.values()
        self._guard = InputGuard(self.name, {name: src.model for name, src in config.sources.items()})
        self._initializer = PoseInitializer(config)
        self.reset()

    def warm_up(self) -> float:
        """Compile the shared model's kernels it integrates with on ``fusion.warm_up``'s drive."""
        return warm_up(DeadReckoning)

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
        t_previous = self.t
        Ts = tick_interval(self.name, t_previous, t)
        if Ts > 0 and self.initialized:
            self._predict(Ts)
        self.t = t
        usable = []
        for m in measurements:
            if not self._guard.check(m):
                self._drop("non-finite")
            elif self._drop_late and t_previous is not None and m.t <= t_previous:
                self._drop(f"late:{m.source}")
            else:
                usable.append(m)
        if not self.initialized:
            found = self._initializer.offer(t, usable)
            if found is not None:
                found.apply_to(self.x, self.P)
                self.initialized = True
        for m in usable:
            kind = self._kinds[m.source]
            if kind == "encoders":
                self.x[S.WR], self.x[S.WL] = m.value
            elif kind == "gyro":
                self._gyro_rate = float(m.value[0])
        x = self.x.copy()
        x[S.PSI] = wrap_angle(x[S.PSI])
        check_estimate(self.name, t, x, self.P)
        return Estimate(t, x, self.P.copy())

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _predict(self, Ts: float) -> None:
        # the covariance over the model's F at the previous state (the shared prediction), then the mean
        P = self.model.propagate_covariance(self.x, self.P, Ts)
        x_next = self.model.f(self.x, Ts)
        if self._has_gyro and self._gyro_rate is not None:
            x_next[S.PSI] = self.x[S.PSI] + (self._gyro_rate - self._nominal[2]) * Ts
        self.x = x_next
        self.P = symmetrized(P)
