"""The lag trade-off of a comparison run with ``--lags``: what each fixed-lag window buys and costs.

``lag_rows`` reads the runs that were given a window (``CaseResult.lag_s``)
and the runs without one (the EKF, ...) as reference lines; ``lag_table``
is its markdown table and ``compare.report.figures.plot_lag_tradeoff`` its
figure (figures/lag_tradeoff.png).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from compare.harness.comparison import CaseResult
from compare.report.markdown import estimator_label, fmt, markdown_table


@dataclass(frozen=True)
class LagRow:
    """One run of the trade-off: lag_s None for an estimator without a window (a reference line).

    causal_rmse_m, smoothed_rmse_m: position RMSE [m] of the causal and of
    the smoothed estimate (None without one); realtime_factor: log seconds
    per wall second; step_mean_us: mean step time [µs].
    """

    estimator: str
    calibration: bool | tuple[str, ...]  # as CaseResult.calibration
    lag_s: float | None
    causal_rmse_m: float | None
    smoothed_rmse_m: float | None
    realtime_factor: float | None
    step_mean_us: float | None


def lag_rows(cases: Sequence[CaseResult]) -> list[LagRow]:
    """The rows of the trade-off (empty when no run was given a window): windowed runs by estimator and lag,
    then the runs without a window (offline optima left out: their smoothed estimate has no lag)."""
    if not any(c.lag_s is not None for c in cases):
        return []
    rows = []
    for c in cases:
        m = c.metrics
        if m is None or (m.smoothed is not None and m.smoothed.offline):
            continue
        rows.append(LagRow(c.estimator, c.calibration, c.lag_s, m.position_rmse_m,
                           None if m.smoothed is None else m.smoothed.position_rmse_m, m.realtime_factor,
                           m.step_time_us.mean))
    windowed = sorted((r for r in rows if r.lag_s is not None), key=lambda r: (r.estimator, not r.calibration, r.lag_s))
    return windowed + [r for r in rows if r.lag_s is None]


def lag_table(cases: Sequence[CaseResult]) -> str | None:
    """The trade-off as a markdown table, or None without windowed runs."""
    rows = lag_rows(cases)
    if not rows:
        return None
    return markdown_table(
        ["estimator", "calibration", "lag [s]", "causal pos RMSE [m]", "smoothed pos RMSE [m]", "real-time factor",
         "step mean [us]"],
        [[estimator_label(r.estimator), fmt(r.calibration), "-" if r.lag_s is None else fmt(r.lag_s, 1),
          fmt(r.causal_rmse_m, 4), fmt(r.smoothed_rmse_m, 4), fmt(r.realtime_factor, 0), fmt(r.step_mean_us, 1)]
         for r in rows])
