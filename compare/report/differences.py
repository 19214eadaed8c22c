"""Markdown of the EKF-against-smoother tables (``compare.harness.differences``): late measurements,
multipath at RTK sigma, unknown heading."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from compare.harness.differences import EARLY_WINDOW_S, HeadingRow, LateRow, MultipathRow
from compare.metrics.convergence import CONVERGED_YAW_DEG
from compare.report.markdown import estimator_label, fmt, markdown_table


def late_table(rows: Sequence[LateRow]) -> str:
    """Late RMSE against on-time RMSE per estimator and policy."""
    return markdown_table(
        ["estimator", "late policy", "pos RMSE late [m]", "pos RMSE on time [m]", "late / on time",
         "late samples not fused"],
        [[estimator_label(r.estimator), r.policy] + (["FAILED: " + r.error, "-", "-", "-"] if r.error else
         [fmt(r.rmse_late_m, 4), fmt(r.rmse_on_time_m, 4), fmt(r.ratio, 2), r.dropped]) for r in rows])


def multipath_table(rows: Sequence[MultipathRow]) -> str:
    """Maximum error and rejections per estimator on the multipath scenario."""
    def gated(r: MultipathRow) -> str:
        return ", ".join(f"{k}: {v}" for k, v in sorted(r.gated.items())) or "0"

    return markdown_table(
        ["estimator", "pos RMSE [m]", "max pos error [m]", "samples rejected by the gates"],
        [[estimator_label(r.estimator)] + (["FAILED: " + r.error, "-", "-"] if r.error else
         [fmt(r.rmse_m, 4), fmt(r.max_error_m, 3), gated(r)]) for r in rows])


def _seconds(value: float | None) -> str:
    if value is not None and math.isinf(value):
        return "never"
    return fmt(value, 1)


def heading_table(rows: Sequence[HeadingRow]) -> str:
    """Time to converge and first-window errors per estimator and estimate."""
    w = f"{EARLY_WINDOW_S:g}"
    return markdown_table(
        ["estimator", "estimate", f"time to yaw error < {CONVERGED_YAW_DEG:g} deg for good [s]",
         f"yaw RMSE first {w} s [deg]", f"yaw max first {w} s [deg]", f"pos RMSE first {w} s [m]"],
        [[estimator_label(r.estimator), r.estimate] + (["FAILED: " + r.error, "-", "-", "-"] if r.error else
         [_seconds(r.converge_s), fmt(r.yaw_rmse_deg, 2), fmt(r.yaw_max_deg, 1), fmt(r.position_rmse_m, 3)])
         for r in rows])


def rows_document(rows: Sequence[Any]) -> list[dict[str, Any]]:
    """Rows as JSON-safe dicts (for results.json): infinities and NaN become None."""
    out = []
    for r in rows:
        d = dict(vars(r))
        if hasattr(r, "ratio"):
            d["ratio"] = r.ratio
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
    return out
