"""``locbench tune``: identify source time offsets and noise from a log window, as an includable YAML.

The procedure, on the window [T0, T1) s of a log (data BEFORE any scored
window), in two steps:

1. **Source time offsets** (``estimate_time_offsets``). Every source that
   sees the yaw rate (the wheel odometry through the nominal geometry, the
   gyro, a pose source differentiated) is resampled on a common 100 Hz grid,
   low-passed alike (a 1 s moving average, which shifts neither), and
   cross-correlated with the anchor source: a pose source when there is one
   (it defines the time of the scores), else the gyro. The lag of the
   correlation peak (refined by a parabola through its three samples) is the
   offset ADDED to that source's stamps (``sources.<name>.time_offset_s``);
   the regression slope of anchor on source at that lag is reported too (a
   yaw-rate scale the model lacks: a track or gyro scale-factor error). A
   GNSS fix carries no yaw rate; its offset stays as configured.
2. **Noise** (``tune_noise``), with those offsets applied: maximum
   likelihood of the innovation sequence of the EKF run on the window, the
   prediction-error decomposition  sum_r log det S_r + nu_r' S_r^-1 nu_r
   over every innovation record r (per source and tick; the cross-source
   blocks of S are left out, a composite likelihood), minimized over the
   logarithms of the chosen parameters with Nelder-Mead (derivative-free:
   the EKF is the objective). Sources tuned this way use the configured
   sigma, not per-sample covariances from the log (the report says which
   ones carried them). Parameters: the measurement sigmas of the sources
   and the wheel-speed process noise; the random-walk densities of the
   calibration groups only when asked for (``default_parameters`` says
   why).

The result reports the NIS consistency of every source before and after (its
mean over the measurement dimension, 1 when consistent, and the fraction of
records outside the two-sided 95 % chi-square band) and
``TuneResult.includable`` gives the ``process_noise`` and ``sources``
sections of a robot config (``include:`` it from a config that holds name,
geometry and estimator).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from compare.harness.time_offsets import apply_time_offsets
from compare.log import Log, SourceSeries
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LogError

logger = logging.getLogger(__name__)

#: resampling step of the cross-correlation [s]
XCORR_STEP_S = 0.01
#: low-pass of both yaw-rate series before the correlation [s] (moving average)
XCORR_SMOOTH_S = 1.0
#: the least scored data [s] a tune window must hold after its settling time
MIN_SCORED_S = 10.0
#: a tuned noise parameter this many times larger or smaller than its start is worth a warning
LARGE_MOVE_FACTOR = 100.0
#: default search range of a time offset [s]
DEFAULT_MAX_LAG_S = 1.0
#: the sigma field of each measurement kind that tuning adjusts
SIGMA_FIELDS = {"encoders": ("sigma_rad_s",), "gyro": ("sigma_rad_s",), "gnss": ("sigma_m",),
                "pose": ("sigma_xy_m", "sigma_yaw_rad")}
#: process-noise parameters: name -> the ProcessNoise fields that share it
PROCESS_PARAMS = {"q_wheel": ("wR", "wL"), "q_radii": ("RR", "RL"), "q_bias": ("b",), "q_track": ("T",)}


# --------------------------------------------------------------------------- windows


def window_log(log: Log, t0_s: float, t1_s: float) -> Log:
    """The samples of every source with t0_s <= t - t_start < t1_s (seconds from the log start)."""
    if not (0.0 <= t0_s < t1_s):
        raise ConfigError(f"tune window {t0_s}:{t1_s}: need 0 <= T0 < T1 (seconds from the log start)")
    a, b = log.t_start + t0_s, log.t_start + t1_s
    sources = {n: s.select((s.t >= a) & (s.t < b)) for n, s in log.sources.items()}
    if sum(len(s) for s in sources.values()) == 0:
        raise LogError(f"log {log.name!r}: no samples in the tune window {t0_s}:{t1_s} s "
                       f"(the log lasts {log.duration_s:.1f} s)")
    return replace(log, sources=sources, reference=None, calibration_truth=None)


def checked_window(log: Log, window_s: tuple[float, float], settle_s: float) -> tuple[float, float]:
    """The tune window inside the log: clipped to its end with a warning giving both spans; ConfigError when
    it starts after the log ends or leaves less than ``settle_s + MIN_SCORED_S`` seconds of data."""
    t0, t1 = window_s
    span = f"{t0:g}:{t1:g}"
    if t0 >= log.duration_s:
        raise ConfigError(f"--window {span}: starts after the log ends (log {log.name!r} spans 0:{log.duration_s:.1f} s)")
    end = min(t1, log.duration_s)
    if end < t1:
        logger.warning("--window %s: log %r ends at %.1f s; tuning on %g:%.1f (%.1f s of the %g s asked for)",
                       span, log.name, log.duration_s, t0, end, end - t0, t1 - t0)
    minimum = settle_s + MIN_SCORED_S
    if end - t0 < minimum:
        raise ConfigError(f"--window {span}: {end - t0:.3g} s of log {log.name!r} is too short to tune; give at least "
                          f"{minimum:g} s ({settle_s:g} s for the filter to settle, left out of the likelihood, then "
                          f"{MIN_SCORED_S:g} s scored)")
    return t0, end


def parse_window(text: str) -> tuple[float, float]:
    """``T0:T1`` (seconds from the log start) -> (T0, T1)."""
    parts = str(text).split(":")
    try:
        t0, t1 = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--window {text!r}: expected T0:T1 in seconds from the log start") from None
    if not 0.0 <= t0 < t1:
        raise ConfigError(f"--window {text!r}: need 0 <= T0 < T1")
    return t0, t1


# --------------------------------------------------------------------------- time offsets


@dataclass(frozen=True)
class OffsetEstimate:
    """The time offset of one source against the anchor, from the yaw-rate cross-correlation.

    offset_s: seconds to ADD to the source's stamps; corr_zero, corr_peak:
    correlation at zero lag and at the peak; scale: the slope of the anchor's
    yaw rate regressed on the source's at the peak (1 when they agree).
    """

    source: str
    anchor: str
    offset_s: float
    corr_zero: float
    corr_peak: float
    scale: float

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "anchor": self.anchor, "offset_s": self.offset_s,
                "corr_zero": self.corr_zero, "corr_peak": self.corr_peak, "scale": self.scale}


def yaw_rate_series(series: SourceSeries, robot: RobotConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """(t (N,), yaw rate (N,) [rad/s]) that a source sees, or None when it sees none (GNSS).

    encoders: (RR wR - RL wL) / T with the nominal geometry; gyro: the rate
    minus the nominal bias; pose: the unwrapped yaw, differentiated.
    """
    g = robot.geometry
    if len(series) < 3:
        return None
    if series.kind == "encoders":
        rate = (g.wheel_radius_right_m * series.z[:, 0] - g.wheel_radius_left_m * series.z[:, 1]) / g.track_width_m
        return series.t, rate
    if series.kind == "gyro":
        return series.t, series.z[:, 0] - g.gyro_bias_rad_s
    if series.kind == "pose":
        return series.t, np.unwrap(series.z[:, 2])  # an angle: differentiated after resampling
    return None


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    kernel = np.ones(n)
    # normalized by the samples inside the series: no zero padding pulling the ends down
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones_like(x), kernel, mode="same")


def _resampled(t: np.ndarray, v: np.ndarray, grid: np.ndarray, is_angle: bool, smooth_n: int) -> np.ndarray:
    out = np.interp(grid, t, v)
    if is_angle:
        out = np.gradient(out, grid)
    return _moving_average(out, smooth_n)


def cross_correlation_offset(t_src: np.ndarray, v_src: np.ndarray, t_ref: np.ndarray, v_ref: np.ndarray,
                             max_lag_s: float = DEFAULT_MAX_LAG_S, src_angle: bool = False,
                             ref_angle: bool = False) -> tuple[float, float, float, float]:
    """(offset_s, corr_zero, corr_peak, scale): the shift d ADDED to the source's stamps that best
    aligns v_src(t - d) with v_ref(t), by normalized cross-correlation on a common grid.

    Angle series (src_angle / ref_angle) are differentiated after resampling.
    LogError when the overlap is too short for the lag range.
    """
    lo = max(t_src[0], t_ref[0]) + max_lag_s
    hi = min(t_src[-1], t_ref[-1]) - max_lag_s
    if hi - lo < 20 * max_lag_s:
        raise LogError(f"time offset: the sources overlap for {max(hi - lo, 0):.1f} s, too short for lags up to "
                       f"{max_lag_s} s")
    smooth_n = max(1, int(round(XCORR_SMOOTH_S / XCORR_STEP_S)))
    grid = np.arange(lo, hi, XCORR_STEP_S)
    ref = _resampled(t_ref, v_ref, grid, ref_angle, smooth_n)
    ref = ref - ref.mean()
    n_lag = int(round(max_lag_s / XCORR_STEP_S))
    lags = np.arange(-n_lag, n_lag + 1) * XCORR_STEP_S
    corr = np.empty(lags.size)
    # a wide grid for the source, so every lag reads inside its span
    wide = np.arange(lo - max_lag_s - 2 * XCORR_STEP_S, hi + max_lag_s + 2 * XCORR_STEP_S, XCORR_STEP_S)
    src_wide = _resampled(t_src, v_src, wide, src_angle, smooth_n)
    for i, d in enumerate(lags):
        s = np.interp(grid - d, wide, src_wide)
        s = s - s.mean()
        denom = math.sqrt(float(s @ s) * float(ref @ ref))
        corr[i] = float(s @ ref) / denom if denom > 0 else 0.0
    k = int(np.argmax(corr))
    offset = float(lags[k])
    if 0 < k < lags.size - 1:  # parabola through the peak and its neighbours
        c0, c1, c2 = corr[k - 1], corr[k], corr[k + 1]
        curv = c0 - 2 * c1 + c2
        if curv < 0:
            offset += 0.5 * (c0 - c2) / curv * XCORR_STEP_S
    if k in (0, lags.size - 1):
        logger.warning("time offset at the edge of the search range (%+.2f s): widen max_lag_s", offset)
    s = np.interp(grid - offset, wide, src_wide)
    s = s - s.mean()
    scale = float(s @ ref) / float(s @ s) if float(s @ s) > 0 else math.nan
    return offset, float(corr[n_lag]), float(corr[k]), scale


def anchor_source(log: Log, robot: RobotConfig) -> str | None:
    """The source whose clock the others are aligned to: a pose source, else the gyro, else None."""
    for kind in ("pose", "gyro"):
        for name, s in log.sources.items():
            if s.kind == kind and name in robot.sources and len(s) > 2:
                return name
    return None


def estimate_time_offsets(log: Log, robot: RobotConfig, max_lag_s: float = DEFAULT_MAX_LAG_S
                          ) -> list[OffsetEstimate]:
    """The time offset of every yaw-rate source against the anchor (see the module docstring).

    ``log`` is the window as read (no offsets applied). Returns one estimate
    per source other than the anchor that sees the yaw rate.
    """
    anchor = anchor_source(log, robot)
    if anchor is None:
        return []
    ref = yaw_rate_series(log.sources[anchor], robot)
    ref_angle = log.sources[anchor].kind == "pose"
    out = []
    for name, series in log.sources.items():
        if name == anchor or name not in robot.sources:
            continue
        src = yaw_rate_series(series, robot)
        if src is None:
            continue
        d, c0, c1, scale = cross_correlation_offset(src[0], src[1], ref[0], ref[1], max_lag_s,
                                                    src_angle=series.kind == "pose", ref_angle=ref_angle)
        # the anchor's own configured offset carries over: the estimate is relative to its corrected clock
        d += robot.sources[anchor].time_offset_s
        out.append(OffsetEstimate(name, anchor, float(d), c0, c1, scale))
    return out


def with_time_offsets(robot: RobotConfig, offsets: dict[str, float]) -> RobotConfig:
    """A copy of the robot config with these sources' time_offset_s replaced."""
    sources = dict(robot.sources)
    for name, dt in offsets.items():
        if name not in sources:
            raise ConfigError(f"time offset for unknown source {name!r}; configured: {', '.join(sources)}")
        sources[name] = replace(sources[name], time_offset_s=float(dt))
    return replace(robot, sources=sources)


# --------------------------------------------------------------------------- NIS and likelihood


@dataclass(frozen=True)
class NisSummary:
    """NIS consistency of one source: records, dof, mean NIS / dof (1 when consistent), fraction outside
    the two-sided 95 % chi-square band."""

    source: str
    records: int
    dof: int
    mean_per_dof: float
    outside_95: float

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "records": self.records, "dof": self.dof,
                "mean_per_dof": self.mean_per_dof, "outside_95": self.outside_95}


def nis_summary(innovations) -> dict[str, NisSummary]:
    """Per source NIS statistics of an ``InnovationArrays`` (gated records excluded)."""
    from scipy.stats import chi2

    out = {}
    keep = ~innovations.gated
    for i, name in enumerate(innovations.sources):
        sel = keep & (innovations.source == i)
        if not np.any(sel):
            continue
        # several samples of a source in one tick form one record of their stacked rows
        nis, rows = innovations.nis[sel], innovations.rows[sel]
        lo, hi = chi2.ppf(0.025, rows), chi2.ppf(0.975, rows)
        dof = int(np.median(rows))
        out[name] = NisSummary(name, int(sel.sum()), dof, float(np.mean(nis / rows)),
                               float(np.mean((nis < lo) | (nis > hi))))
    return out


def innovation_nll(innovations, t_min: float | None = None) -> float:
    """sum_r (log det S_r + NIS_r + k_r log 2 pi) / 2 over the non-gated records (with t >= t_min)."""
    keep = ~innovations.gated
    if t_min is not None:
        keep &= innovations.t >= t_min
    total = 0.0
    for k in (int(k) for k in np.unique(innovations.rows[keep])):
        sel = keep & (innovations.rows == k)
        if not np.any(sel):
            continue
        idx = innovations.S_offset[sel][:, None] + np.arange(k * k)[None, :]
        S = innovations.S_flat[idx].reshape(-1, k, k)
        sign, logdet = np.linalg.slogdet(S)
        if np.any(sign <= 0):
            return math.inf
        total += 0.5 * float(np.sum(logdet) + np.sum(innovations.nis[sel]) + sel.sum() * k * math.log(2 * math.pi))
    return total


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Parameter:
    """One tuned quantity: a source sigma (source, field) or a process-noise group (name)."""

    name: str
    source: str | None = None
    field_name: str | None = None

    def get(self, robot: RobotConfig) -> float:
        if self.source is not None:
            return float(getattr(robot.sources[self.source].model, self.field_name))
        return float(getattr(robot.process_noise, PROCESS_PARAMS[self.name][0]))

    def set(self, robot: RobotConfig, value: float) -> RobotConfig:
        if self.source is not None:
            src = robot.sources[self.source]
            model = replace(src.model, **{self.field_name: float(value)})
            return replace(robot, sources={**robot.sources, self.source: replace(src, model=model)})
        noise = replace(robot.process_noise, **{f: float(value) for f in PROCESS_PARAMS[self.name]})
        return replace(robot, process_noise=noise)


def default_parameters(robot: RobotConfig, log: Log) -> list[Parameter]:
    """Every source sigma of the sources in the log and the wheel-speed noise.

    Not the calibration random walks (q_radii, q_bias, q_track; ask for them by name): the one-step
    likelihood rewards a calibration state that TRACKS whatever the model misses (on the Husky it makes
    the bias, and with a time offset removed the radii, fast random walks), while an outage freezes the
    last value for minutes, so what helps the likelihood harms the outage. They keep the configured
    (slowly varying) densities."""
    params = []
    for name, src in robot.sources.items():
        if name in log.sources and len(log.sources[name]):
            for f in SIGMA_FIELDS.get(src.kind, ()):
                params.append(Parameter(f"{name}.{f}", name, f))
    params.append(Parameter("q_wheel"))
    return params


def parameters_from_names(names: Sequence[str], robot: RobotConfig) -> list[Parameter]:
    """Parameters from names: ``SOURCE.FIELD`` (a source sigma) or q_wheel, q_radii, q_bias, q_track."""
    out = []
    for name in names:
        if name in PROCESS_PARAMS:
            out.append(Parameter(name))
            continue
        src, _, f = name.partition(".")
        if src not in robot.sources or f not in SIGMA_FIELDS.get(robot.sources[src].kind, ()):
            choices = [f"{n}.{x}" for n, s in robot.sources.items() for x in SIGMA_FIELDS.get(s.kind, ())]
            raise ConfigError(f"tune parameter {name!r}: unknown; choose from {', '.join(choices + list(PROCESS_PARAMS))}")
        out.append(Parameter(name, src, f))
    return out


# --------------------------------------------------------------------------- tuning


@dataclass
class TuneResult:
    """What ``tune`` found. robot: the tuned config (offsets and noise); offsets: the cross-correlation
    estimates; values_before / values_after: {parameter: value}; nll_before / nll_after; nis_before /
    nis_after: per source NIS summaries; log_covariance: sources whose per-sample covariance from the log
    was set aside; evaluations and elapsed_s of the optimizer."""

    robot: RobotConfig
    window_s: tuple[float, float]
    offsets: list[OffsetEstimate]
    values_before: dict[str, float]
    values_after: dict[str, float]
    nll_before: float
    nll_after: float
    nis_before: dict[str, NisSummary]
    nis_after: dict[str, NisSummary]
    log_covariance: list[str] = field(default_factory=list)
    evaluations: int = 0
    elapsed_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """A plain mapping for YAML/JSON reports."""
        return {"window_s": list(self.window_s), "offsets": [o.to_dict() for o in self.offsets],
                "values_before": self.values_before, "values_after": self.values_after,
                "nll_before": self.nll_before, "nll_after": self.nll_after,
                "nis_before": {k: v.to_dict() for k, v in self.nis_before.items()},
                "nis_after": {k: v.to_dict() for k, v in self.nis_after.items()},
                "log_covariance_set_aside": self.log_covariance, "evaluations": self.evaluations,
                "elapsed_s": self.elapsed_s}

    def includable(self) -> dict[str, Any]:
        """The ``process_noise`` and ``sources`` sections of the tuned robot config."""
        from compare.io.config import robot_config_mapping

        full = robot_config_mapping(self.robot)
        return {"process_noise": full["process_noise"], "sources": full["sources"]}


def _without_covariance(log: Log, names: Sequence[str]) -> Log:
    return log.with_sources({n: replace(s, cov=None) if n in names else s for n, s in log.sources.items()})


def _evaluate(robot: RobotConfig, log: Log, rate_hz: float, t_min: float | None):
    from compare.harness.runner import tick_schedule
    from fusion.ekf import Ekf

    present = [n for n in robot.sources if n in log.sources and len(log.sources[n])]
    run = Ekf(robot.with_sources(present)).run_ticks(tick_schedule(log, rate_hz))
    return innovation_nll(run.innovations, t_min), run


def large_moves(before: dict[str, float], after: dict[str, float]) -> list[tuple[str, float, float, float]]:
    """(name, before, after, factor) of every parameter tuning moved by ``LARGE_MOVE_FACTOR`` or more, up
    or down (a likelihood that a degenerate source drives to a bound, not a noise level)."""
    out = []
    for name, b in before.items():
        a = after[name]
        if b > 0 and a > 0 and max(a / b, b / a) >= LARGE_MOVE_FACTOR:
            out.append((name, b, a, max(a / b, b / a)))
    return out


def large_move_text(name: str, before: float, after: float, factor: float) -> str:
    return f"{name} moved from {before:.4g} to {after:.4g} ({'up' if after > before else 'down'} {factor:.3g} times)"


def warn_large_moves(before: dict[str, float], after: dict[str, float]) -> list[str]:
    """Warn about every ``large_moves`` entry; returns their names."""
    moved = large_moves(before, after)
    for move in moved:
        logger.warning("tune: %s; check the source's data and units before including the result",
                       large_move_text(*move))
    return [name for name, *_ in moved]


def tune(log: Log, robot: RobotConfig, window_s: tuple[float, float], *, parameters: Sequence[str] | None = None,
         estimate_offsets: bool = True, max_lag_s: float = DEFAULT_MAX_LAG_S, max_evaluations: int = 300,
         settle_s: float = 20.0) -> TuneResult:
    """Tune time offsets, then noise, on ``window_s`` of ``log`` (see the module docstring).

    log: as read (no offsets applied); robot: the starting config (its
    ``estimator.calibrate`` decides which calibration random walks are
    tuned); parameters: names (``parameters_from_names``), default
    ``default_parameters``; settle_s: the first seconds of the window are
    run but left out of the likelihood (the filter's initial transient).
    """
    if not (math.isfinite(max_lag_s) and max_lag_s > 0):
        raise ConfigError(f"--max-lag must be a positive number of seconds, got {max_lag_s!r}")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int) or max_evaluations < 1:
        raise ConfigError(f"--evaluations must be a positive integer, got {max_evaluations!r}")
    t_start = time.perf_counter()
    window_s = checked_window(log, window_s, settle_s)
    window = window_log(log, *window_s)
    offsets = estimate_time_offsets(window, robot, max_lag_s) if estimate_offsets else []
    tuned = with_time_offsets(robot, {o.source: o.offset_s for o in offsets}) if offsets else robot
    shifted = apply_time_offsets(window, tuned)
    params = (parameters_from_names(parameters, tuned) if parameters is not None
              else default_parameters(tuned, shifted))
    sigma_sources = sorted({p.source for p in params if p.source is not None})
    with_cov = [n for n in sigma_sources if shifted.sources[n].cov is not None]
    if with_cov:
        logger.warning("tune: sources %s carry per-sample covariances in the log; they are tuned with the "
                       "configured sigma instead (set use_covariance: false in the topic map to run with it)",
                       ", ".join(with_cov))
    data = _without_covariance(shifted, with_cov)
    rate = tuned.estimator.rate_hz
    t_min = shifted.t_start + settle_s
    before = {p.name: p.get(tuned) for p in params}
    nll0, run0 = _evaluate(tuned, data, rate, t_min)
    if not math.isfinite(nll0):
        raise LogError("tune: the likelihood of the starting config is not finite")
    count = 0

    def build(theta: np.ndarray) -> RobotConfig:
        cfg = tuned
        for p, v in zip(params, np.exp(theta), strict=True):
            cfg = p.set(cfg, v)
        return cfg

    def objective(theta: np.ndarray) -> float:
        nonlocal count
        count += 1
        try:
            value, _ = _evaluate(build(theta), data, rate, t_min)
        except (ConfigError, np.linalg.LinAlgError, FloatingPointError):
            return 1e300
        return value if math.isfinite(value) else 1e300

    from scipy.optimize import minimize

    theta0 = np.log([max(v, 1e-300) for v in before.values()])
    if params:
        best = minimize(objective, theta0, method="Nelder-Mead",
                        options={"maxfev": max_evaluations, "xatol": 0.02, "fatol": 0.5, "adaptive": len(params) > 4})
        result_cfg = build(best.x)
    else:  # nothing to fit (--params none): the offsets alone, and the likelihood reported
        result_cfg = tuned
    nll1, run1 = _evaluate(result_cfg, data, rate, t_min)
    after = {p.name: p.get(result_cfg) for p in params}
    warn_large_moves(before, after)
    return TuneResult(result_cfg, tuple(window_s), offsets, before, after, nll0, nll1,
                      nis_summary(run0.innovations), nis_summary(run1.innovations), with_cov, count,
                      time.perf_counter() - t_start)
