"""Calibration error of an estimate against the simulator's true radii and gyro bias."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.log import CalibrationTruth
from compare.metrics.accuracy import RunArrays
from compare.metrics.stats import json_float
from fusion.errors import LogError
from fusion.state import S

CALIBRATION_NAMES = ("RR", "RL", "b")


@dataclass(frozen=True)
class CalibrationErrors:
    """Estimated minus true calibration [RR m, RL m, b rad/s] over time.

    t (K,) [s], error (K, 3); final (3,) at the last tick; rms_last (3,) RMS
    over the last ``last_fraction`` of the ticks.
    """

    t: np.ndarray
    error: np.ndarray
    final: np.ndarray
    rms_last: np.ndarray
    last_fraction: float

    def to_dict(self) -> dict[str, Any]:
        return {name: {"final": json_float(self.final[i]), "rms_last": json_float(self.rms_last[i])}
                for i, name in enumerate(CALIBRATION_NAMES)} | {"last_fraction": self.last_fraction}


def calibration_errors(run: RunArrays | tuple[np.ndarray, np.ndarray], truth: CalibrationTruth,
                       last_fraction: float = 0.25) -> CalibrationErrors:
    """Calibration error of the estimate against the true values at each tick inside truth's span."""
    if not 0.0 < last_fraction <= 1.0:
        raise LogError(f"last_fraction must lie in (0, 1], got {last_fraction!r}")
    if isinstance(run, RunArrays):
        t, x = np.asarray(run.t, dtype=float), np.asarray(run.x, dtype=float)
    else:
        t, x = (np.asarray(a, dtype=float) for a in run)
    keep = (t >= truth.t[0]) & (t <= truth.t[-1])
    t, x = t[keep], x[keep]
    if t.size == 0:
        nan3 = np.full(3, np.nan)
        return CalibrationErrors(t, np.zeros((0, 3)), nan3, nan3, last_fraction)
    err = x[:, [S.RR, S.RL, S.B]] - truth.at(t)
    n_last = max(1, int(math.ceil(last_fraction * t.size)))
    rms = np.sqrt(np.mean(err[-n_last:] ** 2, axis=0))
    return CalibrationErrors(t, err, err[-1].copy(), rms, last_fraction)
