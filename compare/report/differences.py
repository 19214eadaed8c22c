"""Markdown of the EKF-against-smoother tables (``compare.studies.differences``): late measurements,
multipath at RTK sigma, unknown heading."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from compare.estimators import estimator_entry
from compare.metrics.convergence import CONVERGED_YAW_DEG
from compare.report.markdown import estimator_label, fmt, markdown_table
from compare.studies.differences import EARLY_WINDOW_S, HeadingRow, LateRow, MultipathRow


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
        if isinstance(r, LateRow):
            d["ratio"] = r.ratio
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
    return out


def _smooths(estimator: str) -> bool:
    """A smoother (the tables' other side), not a filter such as the EKF."""
    return estimator_entry(estimator).capabilities.produces_smoothed


def _has_lag(estimator: str) -> bool:
    return estimator_entry(estimator).capabilities.has_lag


def _cmp(a: float | None, b: float | None) -> str:
    if a is None or b is None or not b:
        return "n/a"
    return f"{a / b:.2f}x"


def ekf_vs_smoother_lines(cases: Sequence[Any], differences: Any = None, figures: Sequence[Path] = ()) -> list[str]:
    """The "EKF against smoother" section: the smoothed column of the given runs (e.g. the paper's E3),
    and with ``differences`` (``compare.studies.differences.Differences``) the lag trade-off, the
    late-measurement, multipath and unknown-heading tables, each with what it shows in plain words."""
    lines = ["## EKF against smoother", ""] + _smoothed_lines(cases)
    if differences is None:
        lines += ["(Run `locbench paper --ekf-vs-smoother` for the lag trade-off, late measurements, multipath "
                  "and unknown-heading tables.)", ""]
        return lines
    d = differences
    lines += [f"The runs below use the first {d.log_s:g} s of {d.log} (multipath: the first "
              f"{d.multipath_log_s:g} s), calibration on; they took {d.elapsed_s:.0f} s, apart from E1-E4.", ""]
    return lines + _lag_lines(d, figures) + _late_lines(d) + _multipath_lines(d) + _heading_lines(d)


def _smoothed_lines(cases: Sequence[Any]) -> list[str]:
    """The causal against smoothed table of the given runs, and what smoothing changes over the outage."""
    from compare.report.markdown import smoothed_table

    table = smoothed_table(cases)
    if not table:
        return []
    lines = ["What a fixed-lag smoother is for, measured. Causal = the estimate at each tick (what a robot "
             "uses); smoothed = each state as it left the smoother's window, with up to its lag of later "
             "data. On the E3 runs:", "", table, ""]
    sm = next((c for c in cases if _has_lag(c.estimator) and c.calibration and c.metrics
               and c.metrics.smoothed), None)
    if sm is not None and sm.metrics.smoothed.outage:  # the statement is about the outage
        m, s = sm.metrics, sm.metrics.smoothed
        drift_c, drift_s = m.last_outage_drift_m, (s.outage[-1].drift_m if s.outage else None)
        lines += [f"Smoothing at a {fmt(s.lag_s, 1)} s lag changes the position RMSE over the run from "
                  f"{fmt(m.position_rmse_m, 4)} to {fmt(s.position_rmse_m, 4)} m, and the error read at the end "
                  f"of the 130 s outage from {fmt(drift_c, 3)} (causal) to {fmt(drift_s, 3)} m (smoothed): the "
                  f"fixes that return lie within the window of the outage's last states and pull them back, "
                  f"while the states more than {fmt(s.lag_s, 1)} s before the fixes return get no later data, "
                  "which is why the RMSE barely moves. The smoothed estimate repairs the past only as far back "
                  "as its lag; in real time the robot drifts as much as with the EKF.", ""]
    return lines


def _lag_lines(d: Any, figures: Sequence[Path]) -> list[str]:
    """The lag trade-off table, its figure, and the best lag against the EKF."""
    from compare.report.lags import lag_rows, lag_table

    lt = lag_table(d.lag_cases)
    if not lt:
        return []
    lines = ["### Lag trade-off", "", lt, ""]
    lag_fig = next((p for p in figures if Path(p).name == "lag_tradeoff.png"), None)
    if lag_fig is not None:
        lines += [f"![lag trade-off](figures/{Path(lag_fig).name})", ""]
    rows = lag_rows(d.lag_cases)
    windowed = [r for r in rows if r.lag_s is not None and r.smoothed_rmse_m is not None]
    ekf = next((r for r in rows if r.lag_s is None and not _smooths(r.estimator)), None)
    if windowed and ekf is not None:
        # both are set in every windowed row (filtered above); inf only satisfies the type
        best = min(windowed, key=lambda r: math.inf if r.smoothed_rmse_m is None else r.smoothed_rmse_m)
        longest = max(windowed, key=lambda r: -math.inf if r.lag_s is None else r.lag_s)
        lines += [f"The smoothed estimate is best at a {best.lag_s:g} s lag ({fmt(best.smoothed_rmse_m, 4)} m "
                  f"against the EKF's causal {fmt(ekf.causal_rmse_m, 4)} m, {_cmp(best.smoothed_rmse_m, ekf.causal_rmse_m)}); "
                  f"the smoother's causal estimate is {fmt(windowed[0].causal_rmse_m, 4)} m whatever the lag. "
                  f"It costs: at {longest.lag_s:g} s the smoother runs at {fmt(longest.realtime_factor, 0)}x real "
                  f"time against the EKF's {fmt(ekf.realtime_factor, 0)}x.", ""]
    return lines


def _late_lines(d: Any) -> list[str]:
    """The late-measurement table, and apply against replay against the smoother."""
    if not d.late:
        return []
    lines = ["### Late measurements (`late_absolute`: GNSS and map pose 0.5 s late, 0.1 s jitter, stamps true)",
             "", late_table(d.late), ""]
    apply = next((r for r in d.late if not _smooths(r.estimator) and r.policy == "apply"), None)
    replay = next((r for r in d.late if not _smooths(r.estimator) and r.policy == "replay"), None)
    sm = next((r for r in d.late if _smooths(r.estimator)), None)
    if apply and replay and sm and not (apply.error or replay.error or sm.error):
        lines += [f"Fusing late fixes as if current (`apply`) costs {_cmp(apply.rmse_late_m, replay.rmse_late_m)} "
                  f"the RMSE of `replay`; `replay` ({fmt(replay.ratio, 2)}x its on-time RMSE) and the smoother "
                  f"({fmt(sm.ratio, 2)}x), which attaches each fix at its stamp, both handle the delay: here the "
                  "smoother does not beat an EKF that replays, it matches it.", ""]
    return lines


def _multipath_lines(d: Any) -> list[str]:
    """The multipath table, and whether every estimator's gates reject the jumps."""
    if not d.multipath:
        return []
    lines = ["### Multipath at RTK sigma (`multipath_rtk`: 7 m GNSS jumps, map pose present, gates on)", "",
             multipath_table(d.multipath), ""]
    ok = [r for r in d.multipath if not r.error]
    if ok:
        rejected = all(r.gated.get("gnss", 0) > 0 and r.max_error_m is not None and r.max_error_m <= 0.2
                       for r in ok) and len(ok) == len(d.multipath)
        verdict = ("every estimator's gates reject the jumps; neither wins" if rejected else
                   "not every estimator rejects the jumps (see the table)")
        lines += ["With gates on both sources, " + " and ".join(
            f"{r.estimator} keeps its maximum error at {fmt(r.max_error_m, 3)} m" for r in ok)
            + f": {verdict}.", ""]
    return lines


def _heading_lines(d: Any) -> list[str]:
    """The unknown-heading table, and when each estimator's heading converges (or why it failed)."""
    if not d.heading:
        return []
    lines = ["### Unknown heading (`unknown_heading`: no heading prior, noisy first fixes, no map pose)", "",
             heading_table(d.heading), ""]
    failed = [r.estimator for r in d.heading if r.error]
    ekf = next((r for r in d.heading if not _smooths(r.estimator) and r.estimate == "causal"), None)
    text = []
    if ekf is not None and not ekf.error:
        text.append(f"The EKF's heading converges after {_seconds(ekf.converge_s)} s")
    for r in d.heading:
        if _smooths(r.estimator) and not r.error:
            text.append(f"{r.estimator} ({r.estimate}) after {_seconds(r.converge_s)} s")
    if failed:
        text.append(f"{', '.join(failed)} failed (see the table): started at a standstill on GNSS alone, the "
                    "graph's heading is not yet determined and gtsam stops, where the EKF keeps its wide prior "
                    "until the motion reveals the heading. Here the EKF wins")
    return lines + ["; ".join(text) + ".", ""]
