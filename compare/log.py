"""The in-memory log every reader produces and every scenario transforms.

A ``Log`` holds one ``SourceSeries`` per configured source (stamps sorted,
SI units, positions already in the estimators' working frame), an optional
reference trajectory (ground truth), and for simulated logs the true
calibration states. Logs are immutable: scenarios return new ones.

Stamp and arrival. Each sample has its stamp ``t`` (when it was measured)
and, optionally, its arrival ``t_arrival_s`` (when it reached the estimator:
a bag's record time, a modelled transport delay). ``t_arrival_s is None``
means every sample arrived at its stamp. The harness delivers samples by
arrival (``compare.harness.runner.tick_schedule``); estimators place them by stamp.
Every operation on a series keeps the arrival of the samples it keeps:
``select``, ``take``, ``crop_log``. To change arrival only, stamps and values
untouched: ``with_arrival`` (set, or None for on time) and ``shift_arrival``
(add a delay, scalar or per sample). To move a source's clock (stamps and
arrivals together): ``shift``. To change stamps only (e.g. a stamp
latency), ``take(order, t=new_stamps)``: each sample keeps its arrival.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fusion.angles import unwrap_angle, wrap_angle
from fusion.errors import LogError
from fusion.types import Measurement


@dataclass(frozen=True)
class SourceSeries:
    """Samples of one source.

    t: (N,) stamps [s], strictly increasing; z: (N, m) values in SI units and
    the working frame; cov: (N, m, m) per-sample covariance, or None to use
    the configured noise; kind: the measurement-model kind; t_arrival_s: (N,)
    arrival time of each sample [s] on the same clock (any order: late
    samples may overtake), or None when every sample arrived at its stamp.
    """

    name: str
    kind: str
    t: np.ndarray
    z: np.ndarray
    cov: np.ndarray | None = None
    t_arrival_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        z = np.asarray(self.z, dtype=float)
        if z.ndim == 1:
            z = z[:, None]
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "z", z)
        where = f"source {self.name!r}"
        if t.ndim != 1 or z.shape[0] != t.shape[0]:
            raise LogError(f"{where}: {t.shape[0] if t.ndim == 1 else t.shape} stamps but values of shape {z.shape}")
        if not np.all(np.isfinite(t)):
            raise LogError(f"{where}: non-finite stamps")
        if t.size > 1:
            dt = np.diff(t)
            if np.any(dt < 0):
                i = int(np.argmax(dt < 0))
                raise LogError(f"{where}: stamps out of order at sample {i + 1} ({t[i + 1]:.6f} after {t[i]:.6f})")
            if np.any(dt == 0):
                i = int(np.argmax(dt == 0))
                raise LogError(f"{where}: duplicated stamp {t[i]:.6f} at sample {i + 1}")
        if not np.all(np.isfinite(z)):
            i = int(np.argmax(~np.all(np.isfinite(z), axis=1)))
            raise LogError(f"{where}: non-finite value at sample {i} (t={t[i]:.6f})")
        if self.cov is not None:
            cov = np.asarray(self.cov, dtype=float)
            m = z.shape[1]
            if cov.shape != (t.shape[0], m, m):
                raise LogError(f"{where}: covariance of shape {cov.shape}, expected {(t.shape[0], m, m)}")
            if not np.all(np.isfinite(cov)):
                raise LogError(f"{where}: non-finite covariance")
            object.__setattr__(self, "cov", cov)
        if self.t_arrival_s is not None:
            arrival = np.asarray(self.t_arrival_s, dtype=float)
            if arrival.shape != t.shape:
                raise LogError(f"{where}: arrival times of shape {arrival.shape}, expected {t.shape} (one per stamp)")
            if not np.all(np.isfinite(arrival)):
                i = int(np.argmax(~np.isfinite(arrival)))
                raise LogError(f"{where}: non-finite arrival time at sample {i} (t={t[i]:.6f})")
            object.__setattr__(self, "t_arrival_s", arrival)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def dim(self) -> int:
        return int(self.z.shape[1])

    @property
    def arrival(self) -> np.ndarray:
        """(N,) arrival time of each sample [s]: t_arrival_s, or the stamps when on time."""
        return self.t if self.t_arrival_s is None else self.t_arrival_s

    @property
    def delay(self) -> np.ndarray:
        """(N,) arrival minus stamp [s] (zeros when on time)."""
        return np.zeros_like(self.t) if self.t_arrival_s is None else self.t_arrival_s - self.t

    def select(self, keep: np.ndarray) -> SourceSeries:
        """A new series with only the samples where ``keep`` is True (their arrival kept)."""
        keep = np.asarray(keep, dtype=bool)
        return replace(self, t=self.t[keep], z=self.z[keep], cov=None if self.cov is None else self.cov[keep],
                       t_arrival_s=None if self.t_arrival_s is None else self.t_arrival_s[keep])

    def take(self, index: np.ndarray, t: np.ndarray | None = None) -> SourceSeries:
        """A new series of the samples at ``index`` (int array, in that order): values, covariances
        and arrivals move together. t: new stamps (len(index),) [s] for them (a stamp shift),
        default their own; the stamps must come out strictly increasing."""
        index = np.asarray(index, dtype=np.int64)
        return replace(self, t=self.t[index] if t is None else np.asarray(t, dtype=float), z=self.z[index],
                       cov=None if self.cov is None else self.cov[index],
                       t_arrival_s=None if self.t_arrival_s is None else self.t_arrival_s[index])

    def with_arrival(self, t_arrival_s: np.ndarray | None) -> SourceSeries:
        """The same samples (stamps, values, covariances) arriving at t_arrival_s (N,) [s]; None: on time."""
        return replace(self, t_arrival_s=None if t_arrival_s is None else np.asarray(t_arrival_s, dtype=float))

    def shift_arrival(self, delay_s) -> SourceSeries:
        """The same samples arriving delay_s later [s] (scalar or (N,)), from their current arrival."""
        delay = np.broadcast_to(np.asarray(delay_s, dtype=float), self.t.shape)
        return self.with_arrival(self.arrival + delay)

    def shift(self, dt_s: float) -> SourceSeries:
        """The same samples with ``dt_s`` [s] added to both stamps and arrivals: a clock offset moves
        when a sample was true and when it arrived together, so each sample's delay is unchanged."""
        return replace(self, t=self.t + float(dt_s),
                       t_arrival_s=None if self.t_arrival_s is None else self.t_arrival_s + float(dt_s))

    def measurement(self, i: int) -> Measurement:
        return Measurement(
            t=float(self.t[i]),
            source=self.name,
            value=self.z[i].copy(),
            covariance=None if self.cov is None else self.cov[i].copy(),
            t_arrival=None if self.t_arrival_s is None else float(self.t_arrival_s[i]),
        )

    def measurements(self) -> Iterator[Measurement]:
        for i in range(len(self)):
            yield self.measurement(i)


@dataclass(frozen=True)
class Trajectory:
    """A planar trajectory: t (N,) [s], xy (N, 2) [m], yaw (N,) [rad] in the working frame.

    yaw_known False: a position-only reference (e.g. a total station); its yaw
    is only the direction of travel, for drawing, and it is scored on position only.
    """

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    yaw_known: bool = True

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        xy = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        yaw = np.asarray(self.yaw, dtype=float).reshape(-1)
        if not (t.ndim == 1 and xy.shape[0] == t.size == yaw.size):
            raise LogError(f"trajectory: {t.size} stamps, {xy.shape[0]} positions, {yaw.size} yaws")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise LogError("trajectory: stamps must be strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "yaw", yaw)

    def __len__(self) -> int:
        return int(self.t.size)

    def interpolate(self, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation of position and (unwrapped) yaw at t_query; NaN outside the span."""
        t_query = np.asarray(t_query, dtype=float)
        x = np.interp(t_query, self.t, self.xy[:, 0], left=np.nan, right=np.nan)
        y = np.interp(t_query, self.t, self.xy[:, 1], left=np.nan, right=np.nan)
        yaw = np.interp(t_query, self.t, unwrap_angle(self.yaw), left=np.nan, right=np.nan)
        return np.column_stack([x, y]), wrap_angle(yaw)

    def path_length(self) -> np.ndarray:
        """Cumulative distance travelled [m], (N,)."""
        step = np.linalg.norm(np.diff(self.xy, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(step)])


@dataclass(frozen=True)
class CalibrationTruth:
    """True model parameters over time (simulated logs): t (N,), RR, RL [m], b [rad/s] (N,)."""

    t: np.ndarray
    RR: np.ndarray
    RL: np.ndarray
    b: np.ndarray

    def at(self, t_query) -> np.ndarray:
        """(len(t_query), 3) of [RR, RL, b] interpolated at t_query."""
        t_query = np.atleast_1d(np.asarray(t_query, dtype=float))
        return np.column_stack([np.interp(t_query, self.t, v) for v in (self.RR, self.RL, self.b)])


@dataclass(frozen=True)
class Log:
    """One recording: sources by name, optional reference and calibration truth."""

    name: str
    sources: Mapping[str, SourceSeries]
    reference: Trajectory | None = None
    calibration_truth: CalibrationTruth | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.sources or all(len(s) == 0 for s in self.sources.values()):
            raise LogError(f"log {self.name!r}: no measurements")
        for key, series in self.sources.items():
            if key != series.name:
                raise LogError(f"log {self.name!r}: source stored as {key!r} is named {series.name!r}")

    @property
    def t_start(self) -> float:
        return min(float(s.t[0]) for s in self.sources.values() if len(s))

    @property
    def t_end(self) -> float:
        return max(float(s.t[-1]) for s in self.sources.values() if len(s))

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    def source(self, name: str) -> SourceSeries:
        try:
            return self.sources[name]
        except KeyError:
            raise LogError(f"log {self.name!r} has no source {name!r}; it has {', '.join(self.sources)}") from None

    def with_sources(self, sources: Mapping[str, SourceSeries]) -> Log:
        return replace(self, sources=dict(sources))

    @property
    def has_arrival(self) -> bool:
        """True when some source carries arrival times (``SourceSeries.t_arrival_s``)."""
        return any(s.t_arrival_s is not None for s in self.sources.values())

    def measurements(self) -> list[Measurement]:
        """All measurements of all sources, sorted by stamp (ties by source name), arrival kept."""
        items = [m for s in self.sources.values() for m in s.measurements()]
        items.sort(key=lambda m: (m.t, m.source))
        return items


def crop_log(log: Log, duration_s: float) -> Log:
    """The first duration_s seconds of a log (sources, reference, calibration truth), for quick runs.

    Samples are kept by stamp (their arrival kept with them)."""
    if not duration_s > 0:
        raise LogError(f"crop duration must be positive, got {duration_s!r}")
    t_end = log.t_start + float(duration_s)
    sources = {n: s.select(s.t <= t_end) for n, s in log.sources.items()}
    ref = log.reference
    if ref is not None:
        keep = ref.t <= t_end + 1.0
        ref = replace(ref, t=ref.t[keep], xy=ref.xy[keep], yaw=ref.yaw[keep])
    cal = log.calibration_truth
    if cal is not None:
        keep = cal.t <= t_end + 1.0
        cal = CalibrationTruth(cal.t[keep], cal.RR[keep], cal.RL[keep], cal.b[keep])
    return replace(log, sources=sources, reference=ref, calibration_truth=cal,
                   metadata=dict(log.metadata) | {"cropped_s": float(duration_s)})
