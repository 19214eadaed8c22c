"""Dead reckoning: what a robot without fusion does (a reference, not an estimator of the paper).

From the ``PoseInitializer``'s pose, it integrates the shared model
(``DiffDriveModel.f``, paper eq. 2) with the latest encoder sample and the
NOMINAL radii, but takes the yaw rate from the gyro minus the nominal bias
("wheels for distance, gyro for heading"; without a gyro the wheels give it).
Inputs are held between samples: each tick integrates the previous tick's
inputs over Ts, then takes this tick's samples. Absolute measurements only
initialize. The covariance goes through the shared F and Q, so it grows
without bound, as it should.

Inputs pass the reference front end (``baselines.admission``: guards,
non-finite and late drops). It estimates no calibration, whatever
``estimator.calibrate`` says, and always returns the paper's 8-state layout
with the configured track; it refuses any robust loss on the encoders or the
gyro and any constructor option (``CAPABILITIES``).
"""

from __future__ import annotations

from collections.abc import Sequence

from baselines.admission import MeasurementAdmission
from fusion.angles import wrap_angle
from fusion.capabilities import Capabilities
from fusion.config import RobotConfig
from fusion.initialization import PoseInitializer, prior_state
from fusion.model_kernels import symmetrized
from fusion.plausibility import check_estimate
from fusion.state import CALIBRATION, S
from fusion.types import Estimate, Measurement, tick_interval
from fusion.warm_up import warm_up

# it integrates the encoders and the gyro; absolute sources only give the initial pose
CAPABILITIES = Capabilities(late_policies=frozenset({"apply", "drop"}), fused_kinds=frozenset({"encoders", "gyro"}))


class DeadReckoning:
    """Odometry from encoders (nominal radii) and gyro (nominal bias); ``Estimator`` interface."""

    name = "dead-reckoning"
    capabilities = CAPABILITIES

    def __init__(self, config: RobotConfig, **options) -> None:
        self.capabilities.check_options(self.name, options)
        self.capabilities.check(self.name, config.with_calibration(False))  # never calibrates (see above)
        config = config.without_track_state()  # nominal everything: the track is the geometry's
        self.config = config
        self.model = config.model
        self._nominal = config.geometry.nominal_calibration()
        self._kinds = {name: src.model.kind for name, src in config.sources.items()}
        self._has_gyro = "gyro" in self._kinds.values()
        self._admission = MeasurementAdmission(self.name, {name: src.model for name, src in config.sources.items()},
                                               drop_late=config.estimator.late_measurements == "drop")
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
        self.initialized_at_s: float | None = None
        self._gyro_rate: float | None = None
        self._initializer.reset()
        self._admission.reset()

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        t = float(t)
        t_previous = self.t
        Ts = tick_interval(self.name, t_previous, t)
        if Ts > 0 and self.initialized:
            self._predict(Ts)
        self.t = t
        usable = self._admission.admit(measurements, t_previous)
        if not self.initialized:
            found = self._initializer.offer(t, usable)
            if found is not None:
                found.apply_to(self.x, self.P)
                self.initialized = True
                self.initialized_at_s = t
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

    @property
    def dropped(self) -> dict[str, int]:
        """{reason: count} of the measurements not used since the last reset (``HasDropCounts``)."""
        return self._admission.dropped

    def _predict(self, Ts: float) -> None:
        # the covariance over the model's F at the previous state (the shared prediction), then the mean
        P = self.model.propagate_covariance(self.x, self.P, Ts)
        x_next = self.model.f(self.x, Ts)
        if self._has_gyro and self._gyro_rate is not None:
            x_next[S.PSI] = self.x[S.PSI] + (self._gyro_rate - self._nominal[2]) * Ts
        self.x = x_next
        self.P = symmetrized(P)
