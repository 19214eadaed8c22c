"""The reference estimators' front end: which of a tick's measurements they may use.

Dead reckoning and the generic EKF admit samples by one rule, kept here so it
cannot drift between them: a sample the input guard (``fusion.plausibility``)
finds non-finite is dropped and counted (``dropped["non-finite"]``); with the
``drop`` late policy, a sample stamped at or before the previous tick is dropped
and counted (``dropped["late:SOURCE"]``); an absurd sample raises the guard's
``EstimatorError``. The counts are the estimator's ``dropped``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from fusion.measurements import MeasurementModel
from fusion.plausibility import InputGuard
from fusion.types import Measurement


class MeasurementAdmission:
    """Guards a reference estimator's measurements and counts what it drops, by reason.

    estimator: its name (for messages); sources: {source name: measurement
    model}; drop_late: the ``drop`` late policy (else late samples are used as
    they arrive).
    """

    def __init__(self, estimator: str, sources: Mapping[str, MeasurementModel], drop_late: bool) -> None:
        self._guard = InputGuard(estimator, sources)
        self.drop_late = drop_late
        self.dropped: dict[str, int] = {}

    def reset(self) -> None:
        self.dropped = {}

    def admit(self, measurements: Sequence[Measurement], t_previous_s: float | None) -> list[Measurement]:
        """The usable samples of a tick whose previous tick was at ``t_previous_s`` (None: the first tick)."""
        usable = []
        for m in measurements:
            if not self._guard.check(m):  # a non-finite value or covariance would poison the estimate
                self.count("non-finite")
            elif self.drop_late and t_previous_s is not None and m.t <= t_previous_s:
                self.count(f"late:{m.source}")
            else:
                usable.append(m)
        return usable

    def count(self, reason: str) -> None:
        """Count one measurement not used, for ``reason``."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
