"""Figures of comparison runs (matplotlib, Agg backend, PNG).

Every function takes results (``compare.harness.comparison.CaseResult`` /
``GroupResult``) and an output path, draws one figure with titles, axis
labels with units and a legend, writes it and returns the path. Times on the
x axes are relative to the log start [s].
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as mticker  # noqa: E402
import numpy as np  # noqa: E402

from compare.estimators import estimator_entry  # noqa: E402
from compare.harness.comparison import CaseResult, GroupResult  # noqa: E402
from compare.io.files import make_dir  # noqa: E402
from compare.metrics.consistency import CoherencyCheck  # noqa: E402
from fusion.state import S  # noqa: E402

logger = logging.getLogger(__name__)

DPI = 110


def case_color(case: CaseResult) -> str:
    """Green-ish with calibration, red-ish without (the paper's colours), one hue per estimator (the registry's)."""
    return estimator_entry(case.estimator).colour_for(bool(case.calibration))


def case_style(case: CaseResult) -> str:
    """The estimator's line style (the registry's: solid for the paper's EKF)."""
    return estimator_entry(case.estimator).line_style


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    make_dir(path.parent)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _plain_log_y(ax) -> None:
    """A log y axis labelled in plain numbers (0.005, 0.01, 0.02 rather than 5x10^-3), at 1-2-5 steps when
    it spans two decades or less, else at the decades; call it after the data are drawn."""
    ax.set_yscale("log")
    lo, hi = ax.get_ylim()
    subs = (1.0, 2.0, 5.0) if hi / lo <= 100 else (1.0,)
    ax.yaxis.set_major_locator(mticker.LogLocator(base=10, subs=subs))
    ax.yaxis.set_major_formatter(mticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(mticker.NullFormatter())


def _shade(ax, windows, t_origin: float, label: bool = True) -> None:
    for i, (a, b) in enumerate(windows):
        ax.axvspan(a - t_origin, b - t_origin, color="0.85", zorder=0,
                   label="all absolute sources out" if (label and i == 0) else None)
        ax.axvline(a - t_origin, color="k", ls="--", lw=0.8)


def _span(t: np.ndarray, a: float | None, b: float | None) -> np.ndarray:
    keep = np.ones(t.size, bool)
    if a is not None:
        keep &= t >= a
    if b is not None:
        keep &= t <= b
    return keep


def _ok(cases: Sequence[CaseResult]) -> list[CaseResult]:
    return [c for c in cases if c.error is None and c.t.size]


def _has_heading(cases: Sequence[CaseResult], key: str) -> bool:
    """Whether any case has yaw errors against reference key (GNSS carries no heading: then no yaw panel)."""
    for c in cases:
        e = c.errors.get(key)
        if e is not None and e.yaw_deg is not None and len(e.yaw_deg):
            return True
    return False


def plot_trajectories(group: GroupResult, path: str | Path, cases: Sequence[CaseResult] | None = None,
                      t_from: float | None = None, title: str | None = None, t_to: float | None = None) -> Path:
    """Estimated trajectories over the reference; outage windows drawn thick on the reference.

    t_from: only draw from this relative time on (E3: the trajectories after the loss), with a
    black dot at the start.
    """
    cases = _ok(group.cases if cases is None else cases)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    t0 = group.t_origin
    a_from = None if t_from is None else t0 + t_from
    a_to = None if t_to is None else t0 + t_to
    ref = group.reference
    if ref is not None:
        keep = _span(ref.t, a_from, a_to)
        ax.plot(ref.xy[keep, 0], ref.xy[keep, 1], color="k", lw=1.2, label="reference (ground truth)")
        for i, (a, b) in enumerate(group.outage_windows):
            w = (ref.t >= a) & (ref.t <= b) & keep
            ax.plot(ref.xy[w, 0], ref.xy[w, 1], color="orange", lw=5, alpha=0.45, zorder=1,
                    label="outage window (reference)" if i == 0 else None)
    else:
        for name, src in group.sources.items():
            keep = _span(src.t, a_from, a_to)
            ax.plot(src.z[keep, 0], src.z[keep, 1], ".", ms=1.5, color="0.4", label=f"{name} (source)")
    for c in cases:
        keep = _span(c.t, a_from, a_to)
        ax.plot(c.x[keep, S.X], c.x[keep, S.Y], case_style(c), color=case_color(c), lw=1.1, label=c.label)
    if a_from is not None and cases:
        k = int(np.searchsorted(cases[0].t, a_from))
        k = min(k, cases[0].t.size - 1)
        ax.plot(cases[0].x[k, S.X], cases[0].x[k, S.Y], "ko", ms=7, label="last absolute measurement", zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m] (working frame)")
    ax.set_ylabel("Y [m]")
    ax.set_title(title or f"Trajectories: {group.log_name}, scenario {group.scenario.name}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def plot_errors_vs_time(group: GroupResult, path: str | Path, cases: Sequence[CaseResult] | None = None,
                        key: str = "primary", title: str | None = None, t_range: tuple[float, float] | None = None,
                        log_scale: bool = False) -> Path:
    """Position (top) and yaw (bottom) error against time, outage windows shaded; without the yaw panel when
    the reference carries no heading (GNSS), which the title then says."""
    cases = _ok(group.cases if cases is None else cases)
    has_yaw = _has_heading(cases, key)
    if has_yaw:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    else:
        fig, ax1 = plt.subplots(figsize=(9, 3.6))
        ax2 = None
    t0 = group.t_origin
    ref_label = key
    for c in cases:
        e = c.errors.get(key)
        if e is None:
            continue
        ref_label = (c.metrics.reference or key) if key == "primary" and c.metrics is not None else key
        t = e.t - t0
        keep = np.ones(t.size, bool) if t_range is None else (t >= t_range[0]) & (t <= t_range[1])
        ax1.plot(t[keep], e.position_m[keep], case_style(c), color=case_color(c), lw=1.0, label=c.label)
        if ax2 is not None and e.yaw_deg is not None:
            ax2.plot(t[keep], e.yaw_deg[keep], case_style(c), color=case_color(c), lw=1.0, label=c.label)
    for ax in (ax1, ax2) if ax2 is not None else (ax1,):
        _shade(ax, group.outage_windows, t0)
        ax.grid(alpha=0.3)
        if log_scale:
            _plain_log_y(ax)
    ax1.set_ylabel("position error [m]")
    if ax2 is not None:
        ax2.set_ylabel("|yaw error| [deg]")
    (ax2 if ax2 is not None else ax1).set_xlabel("time since log start [s]")
    no_yaw = "" if has_yaw else f" (no yaw panel: {ref_label} carries no heading)"
    ax1.set_title((title or f"Errors against {ref_label}: {group.log_name}, scenario {group.scenario.name}") + no_yaw)
    ax1.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def plot_error_boxes(columns: Mapping[str, Sequence[CaseResult]], path: str | Path, key: str = "primary",
                     title: str = "Error distributions by fused inputs", yaw: bool = True) -> Path:
    """Box plots of position (and yaw) error; one x position per fused-inputs label, one box per run; without
    the yaw panel when the reference carries no heading (GNSS), which the title then says."""
    labels = list(columns)
    if yaw and not _has_heading([c for cases in columns.values() for c in _ok(cases)], key):
        yaw = False
        title += " (no yaw panel: the reference carries no heading)"
    run_labels: list[str] = []
    for cases in columns.values():
        for c in _ok(cases):
            if c.label not in run_labels:
                run_labels.append(c.label)
    n_rows = 2 if yaw else 1
    fig, axes = plt.subplots(n_rows, 1, figsize=(9, 3.4 * n_rows), squeeze=False)
    width = 0.8 / max(1, len(run_labels))
    for row, yaw_row in enumerate([False, True][:n_rows]):
        ax = axes[row, 0]
        handles = []
        for j, rl in enumerate(run_labels):
            data, pos, color = [], [], None
            for i, lab in enumerate(labels):
                for c in _ok(columns[lab]):
                    e = c.errors.get(key)
                    if c.label != rl or e is None:
                        continue
                    values = e.yaw_deg if yaw_row else e.position_m
                    if values is None or not len(values):
                        continue
                    data.append(np.asarray(values, dtype=float))
                    pos.append(i + (j - (len(run_labels) - 1) / 2) * width)
                    color = case_color(c)
            if not data:
                continue
            bp = ax.boxplot(data, positions=pos, widths=width * 0.85, patch_artist=True, showfliers=False,
                            whis=(5, 95))
            for b in bp["boxes"]:
                b.set_facecolor(color)
                b.set_alpha(0.6)
            for m in bp["medians"]:
                m.set_color("k")
            handles.append(plt.Rectangle((0, 0), 1, 1, color=color, alpha=0.6, label=rl))
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels)
        # log axis: the boxes sit near a few cm under whiskers of most of a metre (convergence, turns)
        _plain_log_y(ax)
        ax.set_ylabel("position error [m]" if not yaw_row else "|yaw error| [deg]")
        ax.grid(alpha=0.3, axis="y", which="both")
        if row == 0:
            ax.set_title(title)
            if handles:  # outside the data, right of the top panel
                ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                          borderaxespad=0.0)
    axes[-1, 0].set_xlabel("fused absolute inputs (whiskers: 5th-95th percentile, no outliers drawn; log axis)")
    return _save(fig, path)


def plot_calibration(group: GroupResult, path: str | Path, cases: Sequence[CaseResult] | None = None,
                     title: str | None = None) -> Path:
    """Wheel radii and gyro bias against time with 3-sigma bands, the true values and the outage start."""
    cases = _ok(group.cases if cases is None else cases)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    t0 = group.t_origin
    truth = group.calibration_truth
    specs = [(S.RR, "right radius R_R [mm]", 1e3), (S.RL, "left radius R_L [mm]", 1e3),
             (S.B, "gyro bias b [mrad/s]", 1e3)]
    uncalibrated = [c for c in cases if not c.calibration]
    for ax, (idx, label, scale) in zip(axes, specs):
        for c in cases:
            t = c.t - t0
            v = c.x[:, idx] * scale
            s = c.sigma[:, idx] * scale
            style = case_style(c)
            if c.calibration:
                ax.plot(t, v, style, color=case_color(c), lw=1.1, label=c.label, zorder=3)
                # each band light, its edges in the run's colour and style: two bands stay apart where they differ
                ax.fill_between(t, v - 3 * s, v + 3 * s, color=case_color(c), alpha=0.10, lw=0, zorder=1)
                for k, edge in enumerate((v - 3 * s, v + 3 * s)):
                    ax.plot(t, edge, style, color=case_color(c), lw=0.6, alpha=0.8, zorder=2,
                            label=f"{c.label} ±3σ" if k == 0 else None)
            else:
                # runs without estimation all hold the nominal value: wide to thin, so each one shows
                i = uncalibrated.index(c)
                ax.plot(t, v, style, color=case_color(c), lw=max(3.2 - 1.6 * i, 1.0), alpha=0.7 if i == 0 else 1.0,
                        label=f"{c.label}: nominal, held" if len(uncalibrated) > 1 else c.label, zorder=4 + i)
        if truth is not None:
            tv = {S.RR: truth.RR, S.RL: truth.RL, S.B: truth.b}[idx] * scale
            ax.plot(truth.t - t0, tv, color="k", lw=1.0, ls=":", label="true value")
        _shade(ax, group.outage_windows, t0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        values = [c.x[:, idx] * scale for c in cases if c.t.size]
        if values:  # ignore the vague prior's first seconds when choosing the axis range
            allv = np.concatenate([v[v.size // 20:] for v in values])
            if truth is not None:
                allv = np.concatenate([allv, tv])
            lo, hi = np.percentile(allv, [0.5, 99.5])
            pad = max(hi - lo, 1e-3 * max(abs(hi), 1e-3)) * 0.6
            ax.set_ylim(lo - pad, hi + pad)
    axes[0].set_title(title or f"Calibration states: {group.log_name}, scenario {group.scenario.name}")
    axes[-1].set_xlabel("time since log start [s]")
    # below the panels, off the data
    handles, labels = axes[0].get_legend_handles_labels()
    axes[-1].legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=3,
                    frameon=False)
    return _save(fig, path)


def plot_runtime(cases: Sequence[CaseResult], path: str | Path, title: str = "Step time per tick") -> Path:
    """Distributions of per-tick step times [us] per run (log scale), with mean and p99 marked."""
    cases = [c for c in _ok(cases) if c.measured]
    labels: list[str] = []
    data: dict[str, list[np.ndarray]] = {}
    colors: dict[str, str] = {}
    for c in cases:
        data.setdefault(c.label, []).append(c.step_ns / 1e3)
        colors[c.label] = case_color(c)
        if c.label not in labels:
            labels.append(c.label)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(labels) + 2), 4.5))
    arrays = [np.concatenate(data[lab]) for lab in labels]
    if arrays:
        bp = ax.boxplot(arrays, patch_artist=True, showfliers=False, whis=(1, 99))
        for b, lab in zip(bp["boxes"], labels):
            b.set_facecolor(colors[lab])
            b.set_alpha(0.6)
        for i, a in enumerate(arrays, start=1):
            ax.plot(i, np.mean(a), "k^", ms=6, label="mean" if i == 1 else None)
            ax.plot(i, np.percentile(a, 99), "kv", ms=6, label="p99" if i == 1 else None)
        ax.set_xticks(range(1, len(labels) + 1))
        ax.set_xticklabels(labels, rotation=15)
    ax.axhline(1e6 / 60.0, color="r", ls="--", lw=0.8, label="real-time budget at 60 Hz (16.7 ms)")
    ax.set_yscale("log")
    ax.set_ylabel("step time [us] (whiskers 1st-99th percentile)")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_coherency(series: Sequence[tuple[str, str, CoherencyCheck]], path: str | Path, t_origin: float = 0.0,
                   title: str = "E2: coherency of position and velocity states") -> Path:
    """The paper's Fig. 6: s_pose - s_vel (top) and yaw_pose - yaw_vel (bottom) against time.

    series: (label, colour, CoherencyCheck) per run.
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for label, color, coh in series:
        t = np.asarray(coh.t) - t_origin
        ls = "-" if label.startswith("ekf") else "--"
        ax1.plot(t, coh.distance_error_m, ls, color=color, lw=1.1, label=label)
        ax2.plot(t, np.degrees(coh.yaw_error_rad), ls, color=color, lw=1.1, label=label)
    ax1.set_ylabel("distance from poses -\nintegrated speed [m]")
    ax2.set_ylabel("yaw - integrated\nyaw rate [deg]")
    ax2.set_xlabel("time since log start [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.axhline(0, color="k", lw=0.6)
    ax1.set_title(title)
    ax1.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def plot_sensitivity(reference, curves: Sequence[tuple[str, np.ndarray, np.ndarray]], path: str | Path,
                     title: str) -> Path:
    """E4 (the paper's Fig. 3): odometric trajectories with perturbed parameters over the reference (left), and
    their position error against it over time (right, log axis: the perturbations differ by orders).

    reference: a Trajectory; curves: (label, t (N,) [s], xy (N, 2) [m]) per perturbation; the unperturbed
    one's label starts with "true".
    """
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(12, 5.4), gridspec_kw={"width_ratios": [1.15, 1.0]})
    # the truth as a wide grey band under everything, so the odometry with the true parameters shows on it
    ax.plot(reference.xy[:, 0], reference.xy[:, 1], color="0.75", lw=6.0, solid_capstyle="round",
            label="ground truth", zorder=1)
    cmap = plt.get_cmap("coolwarm")
    n_perturbed = sum(not label.startswith("true") for label, _, _ in curves)
    t0 = float(reference.t[0])
    i = 0
    for label, t, xy in curves:
        true_run = label.startswith("true")
        u = i / max(1, n_perturbed - 1)  # the colour map's pale middle left out: every curve stays visible
        color = "k" if true_run else cmap(0.7 * u if u < 0.5 else 0.3 + 0.7 * u)
        i += 0 if true_run else 1
        ls, lw = ("--", 1.2) if true_run else ("-", 1.3)
        ax.plot(xy[:, 0], xy[:, 1], ls, lw=lw, color=color, label=label, zorder=3 if true_run else 2)
        ax.plot(xy[-1, 0], xy[-1, 1], "o", ms=5, color=color, zorder=4)
        ref_xy, _ = reference.interpolate(t)
        error = np.linalg.norm(xy - ref_xy, axis=1)
        ax_err.plot(np.asarray(t) - t0, np.maximum(error, 1e-3), ls, lw=lw, color=color, label=label)
    ax.plot(reference.xy[0, 0], reference.xy[0, 1], "k^", ms=8, label="start", zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title("trajectories (dots: end points)", fontsize=10)
    ax.grid(alpha=0.3)
    ax_err.set_yscale("log")
    ax_err.set_ylim(bottom=1e-2)
    _plain_log_y(ax_err)
    ax_err.set_xlabel("time since log start [s]")
    ax_err.set_ylabel("position error against ground truth [m] (log)")
    ax_err.set_title("position error", fontsize=10)
    ax_err.grid(alpha=0.3)
    ax_err.grid(alpha=0.08, which="minor")
    fig.suptitle(title)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=len(labels), bbox_to_anchor=(0.5, -0.04),
               frameon=False)
    return _save(fig, path)


def plot_drift_bars(rows: Sequence[tuple[str, float, float]], path: str | Path,
                    title: str = "E3: final drift after the loss of all absolute sources") -> Path:
    """Grouped bars of final drift with / without estimation per estimator. rows: (estimator, on, off) [m]."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = np.arange(len(rows))
    on = [r[1] for r in rows]
    off = [r[2] for r in rows]
    ax.bar(x - 0.2, on, 0.4, color="tab:green", label="with model-uncertainty estimation")
    ax.bar(x + 0.2, off, 0.4, color="tab:red", label="without")
    for i, (a, b) in enumerate(zip(on, off)):
        ax.text(i - 0.2, a, f"{a:.2f}", ha="center", va="bottom", fontsize=8)
        ax.text(i + 0.2, b, f"{b:.2f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels([r[0] for r in rows])
    ax.set_ylabel("position drift at the end of the loss [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_lag_tradeoff(cases: Sequence[CaseResult], path: str | Path, title: str = "Fixed-lag window trade-off"
                      ) -> Path | None:
    """RMSE (causal and smoothed) and real-time factor against the smoother's lag; estimators without a
    window (the EKF) as horizontal lines. None when no run was given a window."""
    from compare.report.lags import lag_rows

    rows = lag_rows(cases)
    if not rows:
        return None
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    series: dict[tuple[str, bool | tuple[str, ...]], list] = {}
    for r in rows:
        if r.lag_s is not None:
            series.setdefault((r.estimator, r.calibration), []).append(r)
    for (name, cal), rs in series.items():
        entry = estimator_entry(name)
        colour = entry.colour_for(bool(cal))
        lags = [r.lag_s for r in rs]
        tag = f"{name} ({'cal on' if cal else 'cal off'})"
        ax1.plot(lags, [np.nan if r.causal_rmse_m is None else r.causal_rmse_m for r in rs], "o--", color=colour,
                 label=f"{tag}: causal")
        ax1.plot(lags, [np.nan if r.smoothed_rmse_m is None else r.smoothed_rmse_m for r in rs], "s-", color=colour,
                 label=f"{tag}: smoothed at its lag")
        ax2.plot(lags, [np.nan if r.realtime_factor is None else r.realtime_factor for r in rs], "o-", color=colour,
                 label=tag)
    for r in rows:
        if r.lag_s is None:
            colour = estimator_entry(r.estimator).colour_for(bool(r.calibration))
            tag = f"{r.estimator} ({'cal on' if r.calibration else 'cal off'})"
            if r.causal_rmse_m is not None:
                ax1.axhline(r.causal_rmse_m, color=colour, ls=":", label=f"{tag}: causal")
            if r.realtime_factor is not None:
                ax2.axhline(r.realtime_factor, color=colour, ls=":", label=tag)
    ax1.set_ylabel("position RMSE [m]")
    ax1.set_title(title)
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    ax2.set_yscale("log")
    ax2.set_ylabel("real-time factor")
    ax2.set_xlabel("smoother lag [s]")
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3, which="both")
    return _save(fig, path)


def comparison_figures(groups: Sequence[GroupResult], out_dir: str | Path) -> list[Path]:
    """The standard figures of a comparison: per group trajectories, errors, calibration; per log error
    boxes by scenario (fused inputs); one runtime figure."""
    out = Path(out_dir)
    written: list[Path] = []
    by_log: dict[str, list[GroupResult]] = {}
    for g in groups:
        by_log.setdefault(g.spec.log_label, []).append(g)
        stem = _slug(f"{g.log_name}_{g.scenario.name}")
        if not _ok(g.cases):
            continue
        written.append(plot_trajectories(g, out / f"trajectories_{stem}.png"))
        written.append(plot_errors_vs_time(g, out / f"errors_{stem}.png"))
        written.append(plot_calibration(g, out / f"calibration_{stem}.png"))
    for _log_label, gs in by_log.items():
        columns = {f"{g.scenario.name}\n[{', '.join(_absolute_inputs(g))}]": g.cases for g in gs}
        if any(_ok(c) for c in columns.values()):
            written.append(plot_error_boxes(columns, out / f"error_boxes_{_slug(gs[0].log_name)}.png",
                                            title=f"Error distributions by fused inputs: {gs[0].log_name}"))
    all_cases = [c for g in groups for c in g.cases]
    if _ok(all_cases):
        written.append(plot_runtime(all_cases, out / "runtime.png"))
    lag_groups = [g for g in groups if any(c.lag_s is not None for c in g.cases)]
    if lag_groups:  # the first (log, scenario) with windowed runs; the table has every group
        g = lag_groups[0]
        lag_fig = plot_lag_tradeoff(g.cases, out / "lag_tradeoff.png",
                                    title=f"Fixed-lag window trade-off: {g.log_name} / {g.scenario.name}")
        if lag_fig is not None:
            written.append(lag_fig)
    return written


def _absolute_inputs(group: GroupResult) -> list[str]:
    fused = group.cases[0].fused if group.cases else ()
    return [n for n in fused if n in group.sources] or ["none"]


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text)
