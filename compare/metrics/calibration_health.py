"""Calibration health of one run: is online calibration believable here, or likely harming?

Per run:

- the final radii, track and gyro bias with their 3-sigma bounds, and the
  values at the start of each outage window (what the outage freezes);
- the range each estimate took after the first ``warmup_s`` (``range``) and
  whether it stayed inside its PHYSICAL BOUNDS over the whole run
  (``HealthBounds``: radii within +-20 % of nominal, the effective track
  within a factor 2 of nominal, |b| below 10 mrad/s = 0.57 deg/s, the in-run
  bias of a poor MEMS gyro);
- the largest move of each estimate over 10 s in units of its own sigma
  (``max_step_sigma``): a slowly varying parameter the filter believes moves
  by a fraction of a sigma; repeated 10-sigma jumps mean something
  unmodelled drives it (as on the Husky log);
- per source, the NIS mean over the measurement dimension (1 when the
  filter's covariance matches its innovations) and the fraction of records
  outside the two-sided 95 % chi-square band (0.05 when consistent).

- the move of each settled estimate between the run's two halves, in its
  final sigma (``half_shift_sigma``).

These are information (``diagnostics``, in words): they fire on runs where
calibration helps as on runs where it harms. The verdict, ``likely_harming``
with its ``warnings``, is ``compare.metrics.calibration_verdict``'s: from the
position error at the return of the absolute sources compared with the
uncalibrated run when one is given (``uncalibrated_innovations``); without
one the run is not judged. Only calibrated groups are judged.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.metrics.calibration_verdict import VerdictThresholds, calibration_verdict, half_shift_sigma
from fusion.config import RobotConfig
from fusion.ekf import InnovationArrays
from fusion.state import S

#: largest 10-s move of a calibration estimate, in its sigmas, that is still believable
MAX_STEP_SIGMA = 5.0
#: NIS mean per dof outside this band, or more than this fraction outside the 95 % band: inconsistent
NIS_BAND = (0.5, 2.0)
MAX_OUTSIDE_95 = 0.15
STEP_S = 10.0


@dataclass(frozen=True)
class HealthBounds:
    """Physical bounds: radii within +-radius_fraction of nominal, track within a factor track_factor of
    nominal, |b| <= bias_rad_s."""

    radius_fraction: float = 0.20
    track_factor: float = 2.0
    bias_rad_s: float = 0.01

    def limits(self, robot: RobotConfig) -> dict[str, tuple[float, float]]:
        g = robot.geometry
        r = self.radius_fraction
        return {"RR": (g.wheel_radius_right_m * (1 - r), g.wheel_radius_right_m * (1 + r)),
                "RL": (g.wheel_radius_left_m * (1 - r), g.wheel_radius_left_m * (1 + r)),
                "b": (-self.bias_rad_s, self.bias_rad_s),
                "T": (g.track_width_m / self.track_factor, g.track_width_m * self.track_factor)}


_GROUP_STATES = {"radii": ("RR", "RL"), "bias": ("b",), "track": ("T",)}
#: per state, (scale from SI, unit) in which values, sigmas and bounds are written: one unit per row
STATE_UNITS = {"RR": (1e3, "mm"), "RL": (1e3, "mm"), "b": (1e3, "mrad/s"), "T": (1.0, "m")}


def in_unit(name: str, value: float, digits: int = 4) -> str:
    """value [SI] of state name in its display unit (``STATE_UNITS``), e.g. '-1.713 mrad/s'."""
    scale, unit = STATE_UNITS[name]
    return f"{value * scale:.{digits}g} {unit}"

_INDEX = {"RR": int(S.RR), "RL": int(S.RL), "b": int(S.B), "T": int(S.T)}


def _innovation_rows(innovations) -> Iterable[tuple[str, int, float, bool]]:
    """(source, rows, nis, gated) of a list of Innovation or an InnovationArrays."""
    if isinstance(innovations, InnovationArrays):
        for r in range(len(innovations)):
            yield (innovations.sources[int(innovations.source[r])], int(innovations.rows[r]),
                   float(innovations.nis[r]), bool(innovations.gated[r]))
        return
    for i in innovations:
        yield i.source, int(np.asarray(i.nu).size), float(i.nis), bool(i.gated)


def nis_consistency(innovations, t_min: float | None = None) -> dict[str, dict[str, Any]]:
    """{source: {records, mean_per_dof, outside_95}} over the non-gated innovation records."""
    from scipy.stats import chi2

    rows: dict[str, list[tuple[int, float]]] = {}
    times = None
    if t_min is not None:
        times = (np.asarray(innovations.t) if isinstance(innovations, InnovationArrays)
                 else np.array([i.t for i in innovations]))
    for k, (src, n, nis, gated) in enumerate(_innovation_rows(innovations)):
        if gated or (times is not None and times[k] < t_min):
            continue
        rows.setdefault(src, []).append((n, nis))
    out = {}
    for src, recs in rows.items():
        dof = np.array([r[0] for r in recs])
        nis_all = np.array([r[1] for r in recs])
        outside = (nis_all < chi2.ppf(0.025, dof)) | (nis_all > chi2.ppf(0.975, dof))
        out[src] = {"records": int(dof.size), "mean_per_dof": float(np.mean(nis_all / dof)),
                    "outside_95": float(np.mean(outside))}
    return out


def calibration_health(t: np.ndarray, x: np.ndarray, sigma: np.ndarray, robot: RobotConfig, innovations=(),
                       outage_windows: Sequence[tuple[float, float]] = (), bounds: HealthBounds | None = None,
                       warmup_s: float = 30.0, uncalibrated_innovations=None,
                       thresholds: VerdictThresholds | None = None) -> dict[str, Any]:
    """Health of one run: t (K,) [s], x (K, n), sigma (K, n) the estimate's standard deviations, the
    robot config it ran with (its calibrated groups), its innovations (list of Innovation or an
    InnovationArrays), outage windows (absolute [s]), and the innovations of the same estimator's run without
    calibration on the same ticks, when there is one. See the module docstring for the keys."""
    bounds = bounds or HealthBounds()
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    groups = robot.calibrate
    t_min = (t[0] + warmup_s) if t.size else None
    settled = t >= t_min if t.size else np.zeros(0, dtype=bool)
    th = thresholds or VerdictThresholds()
    states, diagnostics = _state_health(t, x, sigma, settled, robot, bounds, outage_windows, th.shift_sigma,
                                        warmup_s)
    nis = nis_consistency(innovations, t_min) if innovations is not None else {}
    inconsistent = [src for src, d in nis.items()
                    if not (NIS_BAND[0] <= d["mean_per_dof"] <= NIS_BAND[1]) or d["outside_95"] > MAX_OUTSIDE_95]
    if groups and inconsistent:
        diagnostics.append("NIS inconsistent for " + ", ".join(
            f"{s} (mean/dof {nis[s]['mean_per_dof']:.2f}, {100 * nis[s]['outside_95']:.0f} % outside the 95 % band)"
            for s in inconsistent) + ": the noise model does not fit, calibration may absorb the misfit")
    health: dict[str, Any] = {"calibrate": list(groups), "states": states, "nis": nis, "diagnostics": diagnostics,
                              "settled_after_s": warmup_s,
                              "bounds": {"radius_fraction": bounds.radius_fraction,
                                         "track_factor": bounds.track_factor, "bias_rad_s": bounds.bias_rad_s}}
    return with_verdict(health, robot, innovations, uncalibrated_innovations, th)


def with_verdict(health: dict[str, Any], robot: RobotConfig, innovations, uncalibrated_innovations=None,
                 thresholds: VerdictThresholds | None = None) -> dict[str, Any]:
    """``health`` with its verdict (``verdict``, ``likely_harming``, ``warnings``) decided afresh, e.g. once the
    uncalibrated run of the same ticks is known."""
    if not robot.calibrate:
        verdict: dict[str, Any] = {"likely_harming": False, "basis": "none", "reasons": [], "return_ratio": None,
                                   "returns": 0}
    else:
        verdict = calibration_verdict(robot, innovations, uncalibrated_innovations, thresholds)
    return health | {"verdict": verdict, "likely_harming": bool(verdict["likely_harming"]),
                     "warnings": list(verdict["reasons"])}


def _state_health(t: np.ndarray, x: np.ndarray, sigma: np.ndarray, settled: np.ndarray, robot: RobotConfig,
                  bounds: HealthBounds, outage_windows: Sequence[tuple[float, float]], shift_sigma: float,
                  warmup_s: float) -> tuple[dict[str, Any], list[str]]:
    """Per calibrated state its final value, bounds and moves (settled: after warmup_s [s]), and the
    diagnostics they raise."""
    limits = bounds.limits(robot)
    states: dict[str, Any] = {}
    diagnostics: list[str] = []
    for group in robot.calibrate:
        for name in _GROUP_STATES[group]:
            i = _INDEX[name]
            if x.ndim != 2 or i >= x.shape[1] or not t.size:
                continue
            lo, hi = limits[name]
            v, s = x[:, i], sigma[:, i]
            inside = bool(np.all((v[settled] > lo) & (v[settled] < hi))) if np.any(settled) else True
            step = _max_step_sigma(t, v, s, settled)
            at_outage = []
            for a, _ in outage_windows:
                k = int(np.searchsorted(t, a, side="right")) - 1
                if 0 <= k < t.size:
                    at_outage.append({"t": float(a - t[0]), "value": float(v[k]), "three_sigma": float(3 * s[k])})
            span = [float(np.min(v[settled])), float(np.max(v[settled]))] if np.any(settled) else None
            shift = half_shift_sigma(t, v, s, settled)
            states[name] = {"final": float(v[-1]), "three_sigma": float(3 * s[-1]), "bounds": [lo, hi],
                            "range": span, "stayed_inside": inside, "max_step_sigma": step,
                            "half_shift_sigma": shift, "at_outage_start": at_outage}
            if not inside and span is not None:
                diagnostics.append(f"{name} left its physical bounds {in_unit(name, lo)} to {in_unit(name, hi)} "
                                   f"(range after {warmup_s:g} s: {in_unit(name, span[0])} to {in_unit(name, span[1])})")
            if step is not None and step > MAX_STEP_SIGMA:
                diagnostics.append(f"{name} moved by {step:.0f} sigma within {STEP_S:g} s: something unmodelled "
                                   "may drive it")
            if shift is not None and shift > shift_sigma:
                diagnostics.append(f"{name} moved {shift:.1f} sigma between the run's halves: not a constant")
    return states, diagnostics


def _max_step_sigma(t: np.ndarray, v: np.ndarray, s: np.ndarray, settled: np.ndarray) -> float | None:
    """Largest |v(t + 10 s) - v(t)| / sigma(t + 10 s) over the settled part."""
    ts = t[settled]
    if ts.size < 2 or ts[-1] - ts[0] < STEP_S:
        return None
    grid = np.arange(ts[0], ts[-1] - STEP_S + 1e-9, 1.0)
    a = np.interp(grid, t, v)
    b = np.interp(grid + STEP_S, t, v)
    sb = np.interp(grid + STEP_S, t, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(b - a) / sb
    r = r[np.isfinite(r)]
    return float(np.max(r)) if r.size else None
