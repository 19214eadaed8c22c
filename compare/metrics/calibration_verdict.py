"""Is online calibration likely harming a run? A verdict from the run's own data, never from ground truth.

Calibration is for dead reckoning: it pays when the absolute sources are
lost. The diagnostics of ``compare.metrics.calibration_health`` (bounds,
sigma-jumps, NIS) fire on helpful and harmful runs alike, so the verdict
rests on a test of what calibration is for, comparing the calibrated run
with the uncalibrated run of the same estimator on the same ticks:

- *outage returns* (the verdict when there is any): every time an absolute
  source comes back after at least ``gap_s`` without a sample, the position
  part of its first innovation is how far the estimate dead-reckoned off.
  Calibration is likely harming when the RMS of those errors, calibrated,
  exceeds ``worse_ratio`` times the uncalibrated run's on the same returns.
- without such a return (no gap, or no uncalibrated run) the run is not
  judged (basis "none"): nothing in one run without a gap tells helping from
  harming. The half shift (``half_shift_sigma``: a settled estimate moving
  between the run's halves by more than ``shift_sigma`` of its final sigma)
  was tried as that fallback and fired on 21 of 21 TUC windows where
  calibration helped; it stays a diagnostic.

The thresholds are set a priori, not fitted to a log: ``worse_ratio`` 1.1 is
the ratio that already counts as harm when a study scores drift ratios, and
``shift_sigma`` 3 is the usual three-sigma test.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fusion.config import RobotConfig
from fusion.ekf import InnovationArrays


@dataclass(frozen=True)
class VerdictThresholds:
    """gap_s: a fix after this long without one tests dead reckoning [s]; worse_ratio: calibrated / uncalibrated
    RMS return error above which calibration is likely harming; shift_sigma: a settled estimate moving more
    than this many final sigmas between the run's halves is reported as not a constant (a diagnostic)."""

    gap_s: float = 10.0
    worse_ratio: float = 1.1
    shift_sigma: float = 3.0


def _position_rows(innovations) -> Iterable[tuple[float, str, np.ndarray]]:
    """(t, source, nu) of every record, gated or not: a gate may reject exactly the return that shows drift."""
    if isinstance(innovations, InnovationArrays):
        for r in range(len(innovations)):
            o, k = int(innovations.nu_offset[r]), int(innovations.rows[r])
            yield (float(innovations.t[r]), innovations.sources[int(innovations.source[r])],
                   innovations.nu_flat[o : o + k])
        return
    for i in innovations:
        yield float(i.t), i.source, np.asarray(i.nu, dtype=float)


def return_errors(innovations, absolute_sources: Iterable[str], gap_s: float) -> dict[tuple[str, float], float]:
    """{(source, t [s]): |position innovation| [m]} at the first record of each absolute source after a gap of at
    least gap_s since its previous record (the first record of the run is not a return)."""
    wanted = set(absolute_sources)
    last: dict[str, float] = {}
    out = {}
    for t, source, nu in _position_rows(innovations or ()):
        if source not in wanted or nu.size < 2:
            continue
        before = last.get(source)
        if before is not None and t - before >= gap_s:
            out[(source, round(t, 6))] = float(np.hypot(nu[0], nu[1]))
        last[source] = t
    return out


def return_ratio(calibrated, uncalibrated, absolute_sources: Iterable[str], gap_s: float
                 ) -> tuple[float | None, int]:
    """RMS return error calibrated / uncalibrated over the returns both runs have, and how many there were."""
    sources = tuple(absolute_sources)
    cal = return_errors(calibrated, sources, gap_s)
    off = return_errors(uncalibrated, sources, gap_s)
    common = sorted(set(cal) & set(off))
    if not common:
        return None, 0
    rms_cal = float(np.sqrt(np.mean([cal[k] ** 2 for k in common])))
    rms_off = float(np.sqrt(np.mean([off[k] ** 2 for k in common])))
    if rms_off == 0.0:
        return None, len(common)
    return rms_cal / rms_off, len(common)


def half_shift_sigma(t: np.ndarray, v: np.ndarray, s: np.ndarray, settled: np.ndarray) -> float | None:
    """|mean of the second settled half - mean of the first| / final sigma, or None without a settled span."""
    ts = t[settled]
    if ts.size < 4 or not s[-1] > 0:
        return None
    middle = 0.5 * (ts[0] + ts[-1])
    first, second = v[settled][ts < middle], v[settled][ts >= middle]
    return float(abs(np.mean(second) - np.mean(first)) / s[-1])


def absolute_source_names(robot: RobotConfig) -> tuple[str, ...]:
    return tuple(name for name, src in robot.sources.items() if src.model.absolute)


def calibration_verdict(robot: RobotConfig, calibrated_innovations, uncalibrated_innovations=None,
                        thresholds: VerdictThresholds | None = None) -> dict[str, Any]:
    """The verdict of the module docstring; uncalibrated_innovations: those of the same estimator without
    calibration on the same ticks, or None. Returns {likely_harming, basis ("outage_returns" or "none"),
    reasons, return_ratio, returns, and the thresholds}."""
    th = thresholds or VerdictThresholds()
    ratio, n = (None, 0)
    if uncalibrated_innovations is not None:
        ratio, n = return_ratio(calibrated_innovations, uncalibrated_innovations, absolute_source_names(robot),
                                th.gap_s)
    out: dict[str, Any] = {"return_ratio": ratio, "returns": n, "gap_s": th.gap_s, "worse_ratio": th.worse_ratio}
    if ratio is None:
        return out | {"likely_harming": False, "basis": "none", "reasons": []}
    harming = ratio > th.worse_ratio
    reasons = [f"after {n} gap(s) of the absolute sources (>= {th.gap_s:g} s) the position error at their "
               f"return is {ratio:.2f}x the uncalibrated run's"] if harming else []
    return out | {"likely_harming": harming, "basis": "outage_returns", "reasons": reasons}
