"""Convergence of a heading estimate from an unknown start: when the yaw error falls below a bound for good.

``time_to_converge`` reads an error series (t, |yaw error|) and returns the
first time after which the error stays below the bound until the end;
``early_error`` summarizes the error over a first window (the first 30 s).
"""

from __future__ import annotations

import math

import numpy as np

from compare.metrics.accuracy import PoseErrors

#: converged when the yaw error is below 2 deg and stays there
CONVERGED_YAW_DEG = 2.0


def time_to_converge(t: np.ndarray, error: np.ndarray, bound: float, t_origin: float = 0.0) -> float:
    """Seconds after t_origin from which |error| < bound at every later sample (t (N,) [s], error (N,)).

    The time is that of the first sample of the final run below the bound;
    inf when the last sample is not below it (never converged), NaN for an
    empty series.
    """
    t = np.asarray(t, dtype=float)
    error = np.abs(np.asarray(error, dtype=float))
    if t.size == 0:
        return math.nan
    above = np.flatnonzero(~(error < bound))  # NaN counts as not converged
    if above.size == 0:
        return float(t[0] - t_origin)
    last = int(above[-1])
    if last == t.size - 1:
        return math.inf
    return float(t[last + 1] - t_origin)


def yaw_convergence(errors: PoseErrors, t_origin: float, bound_deg: float = CONVERGED_YAW_DEG) -> float:
    """``time_to_converge`` of a PoseErrors' yaw error [deg] (NaN without a yaw reference)."""
    if errors.yaw_rad is None:
        return math.nan
    return time_to_converge(errors.t, np.degrees(np.abs(errors.yaw_rad)), bound_deg, t_origin)


def early_error(t: np.ndarray, error: np.ndarray, t_origin: float, window_s: float) -> tuple[float, float]:
    """(RMSE, max) of |error| over samples with t - t_origin in [0, window_s] (NaN when there are none)."""
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(error, dtype=float))
    keep = (t - t_origin >= 0.0) & (t - t_origin <= window_s)
    if not np.any(keep):
        return math.nan, math.nan
    return float(np.sqrt(np.mean(e[keep] ** 2))), float(np.max(e[keep]))
