"""Accuracy, consistency and runtime metrics of one estimator run (pure functions).

Inputs are an estimate (a ``compare.log.Trajectory``, a ``RunResult`` or a
tuple ``(t (K,), xy (K, 2), yaw (K,))``) and a reference: ground truth as a
``Trajectory``, or a withheld source as a ``SourceSeries`` (kind ``gnss``:
position of the antenna; kind ``pose``: position and yaw), as the paper
scores E1 against the source that was not fused.

Time association (one rule per reference type):

- ``Trajectory`` (dense ground truth): errors are evaluated at the
  estimator's ticks; the reference is linearly interpolated there (yaw on
  the unwrapped series). Ticks outside the reference's span are skipped.
- ``SourceSeries`` (sparse measurements): errors are evaluated at the
  measurement stamps, so every reference sample is used once and never
  interpolated; the estimate is linearly interpolated between its two ticks
  around the stamp (at most one tick, 1/60 s, of look-ahead). Stamps outside
  the estimate's span are skipped.

Against a GNSS source the estimate's predicted ANTENNA position
p + d [cos(psi + alpha), sin(psi + alpha)] (paper eq. 6) is compared when a
lever arm is given (``(d, alpha)`` or a callable ``(xy (N,2), yaw (N,)) -> (N,2)``).

Yaw errors are wrapped to [-pi, pi); statistics of yaw use |error| in
degrees. Positions in metres, times in seconds (absolute, on the log's clock,
unless a name says ``relative``).

``score_run`` puts everything together into a JSON-serialisable dict. Its
accuracy and consistency statistics start at the estimator's initialization
(when its pose became known; before it the estimate is the prior's) or after
a warm-up period (default ``DEFAULT_WARMUP_S`` = 5 s from the log start),
whichever is later.
"""


from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from compare.log import SourceSeries, Trajectory
from compare.metrics.stats import ErrorStats, json_float
from fusion.alignment import apply_lever_arm, horn_align_2d
from fusion.angles import unwrap_angle, wrap_angle
from fusion.config import RobotConfig, Transform2D
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel
from fusion.state import S

#: Seconds from the log start excluded from accuracy statistics by default.
DEFAULT_WARMUP_S = 5.0


@runtime_checkable
class RunArrays(Protocol):
    """What the metrics read of a run (``compare.harness.runner.RunResult``): per tick t (K,) [s],
    x (K, n) and P (K, n, n) in a ``fusion.state`` layout."""

    @property
    def t(self) -> np.ndarray: ...

    @property
    def x(self) -> np.ndarray: ...

    @property
    def P(self) -> np.ndarray: ...


LeverArm = Callable[[np.ndarray, np.ndarray], np.ndarray] | tuple[float, float] | None
EstimateLike = Trajectory | RunArrays | tuple
ReferenceLike = Trajectory | SourceSeries


# --------------------------------------------------------------------------- inputs


def estimate_trajectory(run: RunArrays) -> Trajectory:
    """The run's causal pose estimate per tick as a Trajectory (t, [X, Y], psi): the one conversion."""
    x = np.asarray(run.x, dtype=float)
    return Trajectory(np.asarray(run.t, dtype=float), x[:, [S.X, S.Y]], x[:, S.PSI])


def _as_trajectory(estimate: EstimateLike) -> Trajectory:
    if isinstance(estimate, Trajectory):
        return estimate
    if isinstance(estimate, RunArrays):
        return estimate_trajectory(estimate)
    if isinstance(estimate, tuple) and len(estimate) == 3:
        return Trajectory(*estimate)
    raise LogError(f"estimate must be a Trajectory, a RunResult or (t, xy, yaw), got {type(estimate).__name__}")


@dataclass(frozen=True)
class _Reference:
    """A reference in one shape: stamps, positions, yaw (or None), whether sampled sparsely."""

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray | None
    sampled: bool
    label: str
    is_gnss: bool

    def interpolate(self, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        traj = Trajectory(self.t, self.xy, self.yaw if self.yaw is not None else np.zeros(self.t.size))
        xy, yaw = traj.interpolate(t_query)
        return xy, (yaw if self.yaw is not None else None)

    def path_length(self) -> np.ndarray:
        step = np.linalg.norm(np.diff(self.xy, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(step)])


def as_reference(reference: ReferenceLike) -> _Reference:
    if isinstance(reference, Trajectory):
        if len(reference) == 0:
            raise LogError("reference trajectory is empty")
        if not reference.yaw_known:  # a position-only reference: scored on position, as a GNSS one is
            return _Reference(reference.t, reference.xy, None, False, "ground_truth (position only)", False)
        return _Reference(reference.t, reference.xy, reference.yaw, False, "ground_truth", False)
    if isinstance(reference, SourceSeries):
        if len(reference) == 0:
            raise LogError(f"reference source {reference.name!r} has no samples")
        if reference.kind == "gnss":
            return _Reference(reference.t, reference.z[:, :2], None, True, f"source:{reference.name}", True)
        if reference.kind == "pose":
            return _Reference(reference.t, reference.z[:, :2], reference.z[:, 2], True,
                              f"source:{reference.name}", False)
        raise LogError(f"reference source {reference.name!r} is of kind {reference.kind!r}; "
                       "only gnss and pose sources can serve as a position reference")
    raise LogError(f"reference must be a Trajectory or a SourceSeries, got {type(reference).__name__}")


def _lever_arm_fn(lever_arm: LeverArm) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
    if lever_arm is None:
        return None
    if callable(lever_arm):
        return lever_arm
    d, alpha = (float(v) for v in lever_arm)
    return lambda xy, yaw: apply_lever_arm(xy, yaw, d, alpha)


def _associate(est: Trajectory, ref: _Reference, t_min: float | None, t_max: float | None):
    """(t, est_xy, est_yaw, ref_xy, ref_yaw|None) at the association stamps (see the module docstring)."""
    if ref.sampled:
        t = ref.t
        keep = (t >= est.t[0]) & (t <= est.t[-1])
        if t_min is not None:
            keep &= t >= t_min
        if t_max is not None:
            keep &= t <= t_max
        t = t[keep]
        est_xy, est_yaw = est.interpolate(t)
        ref_xy, ref_yaw = ref.xy[keep], (None if ref.yaw is None else ref.yaw[keep])
        return t, est_xy, est_yaw, ref_xy, ref_yaw
    t = est.t
    keep = (t >= ref.t[0]) & (t <= ref.t[-1])
    if t_min is not None:
        keep &= t >= t_min
    if t_max is not None:
        keep &= t <= t_max
    t = t[keep]
    ref_xy, ref_yaw = ref.interpolate(t)
    return t, est.xy[keep], est.yaw[keep], ref_xy, ref_yaw


# --------------------------------------------------------------------------- absolute errors


@dataclass(frozen=True)
class PoseErrors:
    """Per-sample errors of an estimate against a reference (the APE series).

    t: (N,) association stamps [s]; delta_xy_m: (N, 2) estimate minus
    reference (antenna positions against a GNSS reference with a lever arm)
    [m]; position_m: (N,) its norm; yaw_rad: (N,) wrapped estimate-minus-
    reference yaw [rad], or None when the reference has no yaw (GNSS);
    alignment: the SE(2) transform applied to the estimate (reference <-
    estimate), or None; reference: a label ("ground_truth", "source:gnss").
    """

    t: np.ndarray
    delta_xy_m: np.ndarray
    position_m: np.ndarray
    yaw_rad: np.ndarray | None
    alignment: Transform2D | None
    reference: str

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def position(self) -> ErrorStats:
        return ErrorStats.from_errors(self.position_m)

    @property
    def yaw_deg(self) -> ErrorStats | None:
        return None if self.yaw_rad is None else ErrorStats.from_errors(np.degrees(np.abs(self.yaw_rad)))

    @property
    def final_position_m(self) -> float:
        return float(self.position_m[-1]) if len(self) else float("nan")

    @property
    def final_yaw_deg(self) -> float | None:
        if self.yaw_rad is None:
            return None
        return float(np.degrees(abs(self.yaw_rad[-1]))) if len(self) else float("nan")


def pose_errors(estimate: EstimateLike, reference: ReferenceLike, *, lever_arm: LeverArm = None,
                align: bool = False, t_min: float | None = None, t_max: float | None = None) -> PoseErrors:
    """Position and yaw error series of an estimate against a reference.

    lever_arm: used only against a GNSS SourceSeries: the estimate's antenna
    position is compared (``(d [m], alpha [rad])`` or a callable
    ``(xy (N,2), yaw (N,)) -> (N,2)``); without it, the reference point.
    align: first fit the SE(2) transform (Horn's closed form,
    ``fusion.alignment.horn_align_2d``) that best maps the estimate's compared
    points onto the reference's, and apply it to the estimate's positions
    and yaw (for evaluating estimates in an arbitrary frame, e.g. pure
    odometry). t_min, t_max: keep association stamps in [t_min, t_max] [s].
    """
    est = _as_trajectory(estimate)
    ref = as_reference(reference)
    t, est_xy, est_yaw, ref_xy, ref_yaw = _associate(est, ref, t_min, t_max)
    lever = _lever_arm_fn(lever_arm) if ref.is_gnss else None
    points = lever(est_xy, est_yaw) if lever is not None and t.size else est_xy
    transform = None
    if align:
        if t.size < 2:
            raise LogError(f"SE(2) alignment needs at least 2 associated samples, got {t.size}")
        transform = horn_align_2d(points, ref_xy).transform
        points = transform.apply(points)
        est_yaw = est_yaw + transform.yaw_rad
    delta = np.asarray(points, dtype=float).reshape(-1, 2) - ref_xy
    yaw_err = None if ref_yaw is None else wrap_angle(est_yaw - ref_yaw)
    return PoseErrors(t, delta, np.linalg.norm(delta, axis=1), yaw_err, transform, ref.label)


def ape(estimate: EstimateLike, reference: ReferenceLike, **kwargs) -> PoseErrors:
    """Absolute pose error: ``pose_errors`` (its ``.position`` and ``.yaw_deg`` are the APE statistics)."""
    return pose_errors(estimate, reference, **kwargs)


# --------------------------------------------------------------------------- relative errors


@dataclass(frozen=True)
class RelativeErrors:
    """Relative pose error (RPE) in SE(2) over segments of travelled distance delta_m.

    For every associated sample i (the start) the end j is the first sample
    whose reference path length is at least delta_m further. With
    ``D_i^j = P_i^-1 P_j`` the relative motion (estimate and reference), the
    error is ``E = (D_ref)^-1 D_est``: translation_m = |trans(E)| [m],
    rotation_rad = |angle(E)| [rad]. t: (M,) start stamps [s]; distance_m: (M,)
    the reference distance actually travelled per segment (>= delta_m).
    """

    delta_m: float
    t: np.ndarray
    distance_m: np.ndarray
    translation_m: np.ndarray
    rotation_rad: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def translation(self) -> ErrorStats:
        return ErrorStats.from_errors(self.translation_m)

    @property
    def rotation_deg(self) -> ErrorStats:
        return ErrorStats.from_errors(np.degrees(self.rotation_rad))

    @property
    def translation_pct(self) -> ErrorStats:
        """Relative error per travelled distance: 100 * translation / distance [%]."""
        return ErrorStats.from_errors(100.0 * self.translation_m / self.distance_m)

    def to_dict(self) -> dict[str, Any]:
        return {"delta_m": self.delta_m, "count": len(self), "translation_m": self.translation.to_dict(),
                "rotation_deg": self.rotation_deg.to_dict(), "translation_pct": self.translation_pct.to_dict()}


def _relative(xy: np.ndarray, yaw: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative motion P_i^-1 P_j: translation in frame i (M, 2), rotation (M,)."""
    d = xy[j] - xy[i]
    c, s = np.cos(yaw[i]), np.sin(yaw[i])
    local = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    return local, yaw[j] - yaw[i]


def rpe(estimate: EstimateLike, reference: ReferenceLike, delta_m: float = 10.0, *,
        t_min: float | None = None, t_max: float | None = None) -> RelativeErrors:
    """Relative pose error per delta_m metres of reference path (see ``RelativeErrors``).

    Needs a reference with yaw (a Trajectory or a pose source). Association as
    in ``pose_errors``; RPE needs no alignment (it is invariant to a rigid
    transform of either trajectory).
    """
    if not (math.isfinite(delta_m) and delta_m > 0):
        raise LogError(f"RPE delta must be a positive distance, got {delta_m!r}")
    est = _as_trajectory(estimate)
    ref = as_reference(reference)
    if ref.yaw is None:
        raise LogError(f"RPE needs a reference with yaw; {ref.label} has none")
    t, est_xy, est_yaw, ref_xy, ref_yaw = _associate(est, ref, t_min, t_max)
    if t.size < 2:
        empty = np.zeros(0)
        return RelativeErrors(float(delta_m), empty, empty, empty, empty)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref_xy, axis=0), axis=1))])
    start = np.arange(t.size)
    end = np.searchsorted(s, s + delta_m, side="left")
    ok = end < t.size
    i, j = start[ok], end[ok]
    d_est, r_est = _relative(est_xy, unwrap_angle(est_yaw), i, j)
    d_ref, r_ref = _relative(ref_xy, unwrap_angle(ref_yaw), i, j)
    # E = D_ref^-1 D_est: translation R(-r_ref) (d_est - d_ref), same norm as d_est - d_ref.
    translation = np.linalg.norm(d_est - d_ref, axis=1)
    rotation = np.abs(wrap_angle(r_est - r_ref))
    return RelativeErrors(float(delta_m), t[i], s[j] - s[i], translation, rotation)


# --------------------------------------------------------------------------- outage drift


@dataclass(frozen=True)
class OutageDrift:
    """Drift accumulated over one outage window.

    t0, t1: the window [s, absolute]; t_eval: the last estimator tick <= t1
    where the drift is read; distance_m: reference path length travelled in
    [t0, t1]; drift_m, yaw_drift_deg: |position| and |yaw| error at t_eval
    (yaw None without a yaw reference); error_t0_m, yaw_error_t0_deg: the same at
    the last tick <= t0, for context (NaN when there is no such tick).
    """

    t0: float
    t1: float
    t_eval: float
    distance_m: float
    drift_m: float
    yaw_drift_deg: float | None
    error_t0_m: float
    yaw_error_t0_deg: float | None

    def to_dict(self, t_origin: float = 0.0) -> dict[str, Any]:
        """JSON-safe, times relative to t_origin (the log start)."""
        return {"t0": json_float(self.t0 - t_origin), "t1": json_float(self.t1 - t_origin),
                "t_eval": json_float(self.t_eval - t_origin), "distance_m": json_float(self.distance_m),
                "drift_m": json_float(self.drift_m), "yaw_drift_deg": json_float(self.yaw_drift_deg),
                "error_t0_m": json_float(self.error_t0_m), "yaw_error_t0_deg": json_float(self.yaw_error_t0_deg)}


def _error_at(est: Trajectory, ref: _Reference, lever, t_query: float) -> tuple[float, float, float | None]:
    """(tick time, |position error|, |yaw error| deg) at the last tick <= t_query."""
    k = int(np.searchsorted(est.t, t_query, side="right")) - 1
    nan = float("nan")
    if k < 0:
        return nan, nan, (None if ref.yaw is None else nan)
    tk = float(est.t[k])
    ref_xy, ref_yaw = ref.interpolate(np.array([tk]))
    point = est.xy[k:k + 1]
    if lever is not None:
        point = lever(point, est.yaw[k:k + 1])
    pos = float(np.linalg.norm(np.asarray(point).reshape(2) - ref_xy[0]))
    yaw = None if ref_yaw is None else float(np.degrees(abs(wrap_angle(est.yaw[k] - ref_yaw[0]))))
    return tk, pos, yaw


def outage_drift(estimate: EstimateLike, reference: ReferenceLike, windows: Iterable[tuple[float, float]], *,
                 lever_arm: LeverArm = None) -> list[OutageDrift]:
    """Drift at the end of every outage window (absolute times, e.g. ``Scenario.outage_windows``).

    The estimate at the last tick <= t1 is compared with the reference
    interpolated at that tick (NaN when the reference does not cover it);
    distance_m is the reference path length between t0 and t1.
    """
    est = _as_trajectory(estimate)
    ref = as_reference(reference)
    lever = _lever_arm_fn(lever_arm) if ref.is_gnss else None
    s = ref.path_length()
    out = []
    for t0, t1 in windows:
        t0, t1 = float(t0), float(t1)
        t_eval, drift, yaw_drift = _error_at(est, ref, lever, t1)
        _, err0, yaw0 = _error_at(est, ref, lever, t0)
        distance = float(np.interp(t1, ref.t, s) - np.interp(t0, ref.t, s))
        out.append(OutageDrift(t0, t1, t_eval, distance, drift, yaw_drift, err0, yaw0))
    return out




# --------------------------------------------------------------------------- the GNSS antenna lever arm


def gnss_lever_arm(reference: ReferenceLike, robot_config: RobotConfig | None) -> tuple[float, float] | None:
    """(d [m], alpha [rad]) of a GNSS reference source, from the robot config's model of that source.

    The one lever-arm lookup of the harness (scoring and ``align_log``): the
    configured ``GnssModel`` of the source with the reference's name. None
    for a ground-truth Trajectory, a pose source, no robot config, or a zero
    lever arm. A GNSS source the config does not have is a ConfigError (its
    antenna offset is unknown, and scoring the reference point would be
    silently wrong by d).
    """
    if robot_config is None or not isinstance(reference, SourceSeries) or reference.kind != "gnss":
        return None
    cfg = robot_config.sources.get(reference.name)
    if cfg is None:
        raise ConfigError(f"robot config {robot_config.name}: no source {reference.name!r}, so the lever arm of "
                          f"that GNSS reference is unknown; configured: {', '.join(robot_config.sources)}")
    model = cfg.model
    if not isinstance(model, GnssModel) or model.lever_arm_d_m == 0.0:
        return None
    return float(model.lever_arm_d_m), float(model.lever_arm_alpha_rad)
