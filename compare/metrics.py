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

``score_run`` puts everything together into a JSON-serialisable dict. It
excludes a warm-up period (default ``DEFAULT_WARMUP_S`` = 5 s from the log
start) from the accuracy and consistency statistics: estimators start from a
vague prior and need their first absolute fix.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from compare.runner import RunResult, check_finite_run
from fusion.alignment import apply_lever_arm, horn_align_2d
from fusion.angles import unwrap_angle, wrap_angle
from fusion.config import RobotConfig, Transform2D
from fusion.errors import LogError
from fusion.measurements import GnssModel
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import S
from fusion.types import Innovation

#: Seconds from the log start excluded from accuracy statistics by default.
DEFAULT_WARMUP_S = 5.0
#: Pose dimension of the NEES (X, Y, psi).
POSE_DOF = 3

LeverArm = Callable[[np.ndarray, np.ndarray], np.ndarray] | tuple[float, float] | None
EstimateLike = Trajectory | RunResult | tuple
ReferenceLike = Trajectory | SourceSeries


# --------------------------------------------------------------------------- statistics


def _num(value: Any) -> float | None:
    """A JSON-safe float: NaN and infinities become None."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class ErrorStats:
    """Named statistics of an error array (units of the errors): rmse, mean, median, p95, max, count.

    Non-finite entries are ignored; with no finite entry every statistic is NaN and count 0.
    """

    rmse: float
    mean: float
    median: float
    p95: float
    max: float
    count: int

    @classmethod
    def from_errors(cls, errors: Any) -> ErrorStats:
        e = np.asarray(errors, dtype=float).reshape(-1)
        e = e[np.isfinite(e)]
        if e.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0)
        return cls(
            rmse=float(np.sqrt(np.mean(e**2))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            p95=float(np.percentile(e, 95)),
            max=float(np.max(e)),
            count=int(e.size),
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: (v if k == "count" else _num(v)) for k, v in asdict(self).items()}


# --------------------------------------------------------------------------- inputs


def estimate_trajectory(run: RunResult) -> Trajectory:
    """The run's causal pose estimate per tick as a Trajectory (t, [X, Y], psi)."""
    x = np.asarray(run.x, dtype=float)
    return Trajectory(np.asarray(run.t, dtype=float), x[:, [S.X, S.Y]], x[:, S.PSI])


def _as_trajectory(estimate: EstimateLike) -> Trajectory:
    if isinstance(estimate, Trajectory):
        return estimate
    if isinstance(estimate, RunResult):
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


def _as_reference(reference: ReferenceLike) -> _Reference:
    if isinstance(reference, Trajectory):
        if len(reference) == 0:
            raise LogError("reference trajectory is empty")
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
    ref = _as_reference(reference)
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
    ref = _as_reference(reference)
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
        return {"t0": _num(self.t0 - t_origin), "t1": _num(self.t1 - t_origin),
                "t_eval": _num(self.t_eval - t_origin), "distance_m": _num(self.distance_m),
                "drift_m": _num(self.drift_m), "yaw_drift_deg": _num(self.yaw_drift_deg),
                "error_t0_m": _num(self.error_t0_m), "yaw_error_t0_deg": _num(self.yaw_error_t0_deg)}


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
    ref = _as_reference(reference)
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


# --------------------------------------------------------------------------- coherency (E2)


@dataclass(frozen=True)
class CoherencyCheck:
    """The paper's E2 coherency check (Section VI-B, Fig. 6), per tick from the start index.

    s_pose_m: cumulative distance of the estimated positions; s_vel_m: integral
    of |v| of the estimated state; distance_error_m = s_pose - s_vel.
    yaw_pose_rad: unwrapped estimated yaw minus its initial value; yaw_vel_rad:
    integral of the estimated yaw rate; yaw_error_rad = yaw_pose - yaw_vel.
    All (K,), t (K,) [s].
    """

    t: np.ndarray
    s_pose_m: np.ndarray
    s_vel_m: np.ndarray
    distance_error_m: np.ndarray
    yaw_pose_rad: np.ndarray
    yaw_vel_rad: np.ndarray
    yaw_error_rad: np.ndarray

    @property
    def final_distance_error_m(self) -> float:
        return float(self.distance_error_m[-1]) if self.t.size else float("nan")

    @property
    def final_yaw_error_deg(self) -> float:
        return float(np.degrees(self.yaw_error_rad[-1])) if self.t.size else float("nan")


def _model(model: DiffDriveModel | RobotGeometry | RobotConfig) -> DiffDriveModel:
    if isinstance(model, DiffDriveModel):
        return model
    if isinstance(model, RobotGeometry):
        return DiffDriveModel(model)
    if isinstance(model, RobotConfig):
        return model.model
    raise LogError(f"need a DiffDriveModel, RobotGeometry or RobotConfig, got {type(model).__name__}")


def coherency_check(run: RunResult | tuple[np.ndarray, np.ndarray],
                    model: DiffDriveModel | RobotGeometry | RobotConfig,
                    t_from: float | None = None) -> CoherencyCheck:
    """Compare the estimated poses with the integral of the estimated velocities (paper E2).

    Velocities come from the state through ``DiffDriveModel.body_velocity``
    (v = (wR RR + wL RL) / 2, r = (wR RR - wL RL) / T, paper eq. 2) and are
    integrated by the model's own rule: the state at tick k moves the pose
    to tick k+1 (forward Euler, ``increment_k = v_k (t_{k+1} - t_k)``).
    The distance integrates |v| to compare with the unsigned path length.
    run: a RunResult or (t (K,), x (K, 8)); t_from: start the integration at
    the first tick >= t_from [s] (default: the first tick).
    """
    if isinstance(run, RunResult):
        t, x = np.asarray(run.t, dtype=float), np.asarray(run.x, dtype=float)
    else:
        t, x = (np.asarray(a, dtype=float) for a in run)
    if t_from is not None:
        keep = t >= t_from
        t, x = t[keep], x[keep]
    if t.size == 0:
        e = np.zeros(0)
        return CoherencyCheck(e, e, e, e, e, e, e)
    v, r = _model(model).body_velocity(x.T)
    v, r = np.asarray(v, dtype=float), np.asarray(r, dtype=float)
    dt = np.diff(t)
    s_pose = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x[:, [S.X, S.Y]], axis=0), axis=1))])
    s_vel = np.concatenate([[0.0], np.cumsum(np.abs(v[:-1]) * dt)])
    psi = unwrap_angle(x[:, S.PSI])
    yaw_pose = psi - psi[0]
    yaw_vel = np.concatenate([[0.0], np.cumsum(r[:-1] * dt)])
    return CoherencyCheck(t, s_pose, s_vel, s_pose - s_vel, yaw_pose, yaw_vel, yaw_pose - yaw_vel)


# --------------------------------------------------------------------------- consistency


def chi2_band(dof: int, n_runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square band of an averaged NEES/NIS: chi2(n_runs*dof) quantiles / n_runs."""
    if dof < 1 or n_runs < 1 or not 0.0 < confidence < 1.0:
        raise LogError(f"chi-square band needs dof >= 1, n_runs >= 1 and 0 < confidence < 1, "
                       f"got {dof}, {n_runs}, {confidence}")
    tail = 0.5 * (1.0 - confidence)
    lo, hi = chi2.ppf([tail, 1.0 - tail], n_runs * dof)
    return float(lo) / n_runs, float(hi) / n_runs


@dataclass(frozen=True)
class NeesResult:
    """Pose NEES per tick: t (K,) [s], nees (K,) of e = [dX, dY, wrap(dpsi)] with P[:3, :3].

    mean: mean NEES (expected 3 for a consistent estimator); band: the
    single-run 95 % chi2(3) band; fraction_in_band: ticks with NEES inside it.
    """

    t: np.ndarray
    nees: np.ndarray
    mean: float
    band: tuple[float, float]
    fraction_in_band: float
    dof: int = POSE_DOF


def _quadratic_forms(e: np.ndarray, P: np.ndarray) -> np.ndarray:
    """e_k' P_k^-1 e_k for (K, m) and (K, m, m); NaN where P_k is singular."""
    out = np.full(e.shape[0], np.nan)
    try:
        out = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    except np.linalg.LinAlgError:
        for k in range(e.shape[0]):
            try:
                out[k] = float(e[k] @ np.linalg.solve(P[k], e[k]))
            except np.linalg.LinAlgError:
                out[k] = np.nan
    return out


def pose_nees(run: RunResult | tuple[np.ndarray, np.ndarray, np.ndarray], truth: Trajectory, *,
              t_min: float | None = None, confidence: float = 0.95) -> NeesResult:
    """NEES of the pose (X, Y, psi) against ground truth at each tick inside truth's span.

    run: a RunResult or (t (K,), x (K, 8), P (K, 8, 8)); the truth is
    interpolated at the ticks; the yaw error is wrapped.
    """
    if isinstance(run, RunResult):
        t, x, P = (np.asarray(a, dtype=float) for a in (run.t, run.x, run.P))
    else:
        t, x, P = (np.asarray(a, dtype=float) for a in run)
    keep = (t >= truth.t[0]) & (t <= truth.t[-1])
    if t_min is not None:
        keep &= t >= t_min
    t, x, P = t[keep], x[keep], P[keep]
    xy, yaw = truth.interpolate(t)
    e = np.column_stack([x[:, S.X] - xy[:, 0], x[:, S.Y] - xy[:, 1], wrap_angle(x[:, S.PSI] - yaw)])
    idx = np.array([S.X, S.Y, S.PSI])
    nees = _quadratic_forms(e, P[:, idx[:, None], idx[None, :]]) if t.size else np.zeros(0)
    band = chi2_band(POSE_DOF, 1, confidence)
    finite = nees[np.isfinite(nees)]
    mean = float(np.mean(finite)) if finite.size else float("nan")
    frac = float(np.mean((finite >= band[0]) & (finite <= band[1]))) if finite.size else float("nan")
    return NeesResult(t, nees, mean, band, frac)


@dataclass(frozen=True)
class AveragedNees:
    """NEES averaged over N runs per tick: average (K,), band chi2(N*dof)/N, fraction of ticks inside."""

    average: np.ndarray
    n_runs: int
    dof: int
    band: tuple[float, float]
    fraction_in_band: float


def averaged_nees(nees_runs: Sequence[np.ndarray] | np.ndarray, dof: int = POSE_DOF,
                  confidence: float = 0.95) -> AveragedNees:
    """Average NEES over N Monte Carlo runs (each (K,), same ticks) and its two-sided chi-square test."""
    arr = np.asarray(nees_runs, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[0] < 1:
        raise LogError(f"averaged NEES needs an (N runs, K ticks) array, got shape {arr.shape}")
    n = arr.shape[0]
    avg = np.mean(arr, axis=0)
    band = chi2_band(dof, n, confidence)
    finite = avg[np.isfinite(avg)]
    frac = float(np.mean((finite >= band[0]) & (finite <= band[1]))) if finite.size else float("nan")
    return AveragedNees(avg, n, dof, band, frac)


@dataclass(frozen=True)
class NisStats:
    """NIS of one source: count (used), gated (rejected by the gate), mean NIS, mean dof,
    fraction of innovations whose NIS lies in the two-sided chi-square band of its own dof."""

    source: str
    count: int
    gated: int
    mean_nis: float
    mean_dof: float
    fraction_in_band: float

    def to_dict(self) -> dict[str, Any]:
        return {"count": self.count, "gated": self.gated, "mean_nis": _num(self.mean_nis),
                "mean_dof": _num(self.mean_dof), "fraction_in_band": _num(self.fraction_in_band)}


def nis_by_source(innovations: Iterable[Innovation], *, t_min: float | None = None, confidence: float = 0.95,
                  include_gated: bool = False) -> dict[str, NisStats]:
    """Per-source NIS statistics from ``fusion.types.Innovation`` records.

    The dof of a record is ``nu.size`` (several samples of one source at one
    tick stack). Gated records are counted but, unless include_gated, left
    out of the statistics.
    """
    groups: dict[str, list[Innovation]] = {}
    gated: dict[str, int] = {}
    for inn in innovations:
        if t_min is not None and inn.t < t_min:
            continue
        groups.setdefault(inn.source, [])
        gated.setdefault(inn.source, 0)
        if inn.gated:
            gated[inn.source] += 1
            if not include_gated:
                continue
        groups[inn.source].append(inn)
    out = {}
    for source, items in groups.items():
        nis = np.array([float(i.nis) for i in items])
        dof = np.array([int(np.asarray(i.nu).size) for i in items])
        inside = []
        for d in np.unique(dof):
            lo, hi = chi2_band(int(d), 1, confidence)
            sel = nis[dof == d]
            inside.append(np.count_nonzero((sel >= lo) & (sel <= hi)))
        n = len(items)
        out[source] = NisStats(source, n, gated[source], float(np.mean(nis)) if n else float("nan"),
                               float(np.mean(dof)) if n else float("nan"),
                               float(sum(inside)) / n if n else float("nan"))
    return out


# --------------------------------------------------------------------------- runtime


@dataclass(frozen=True)
class RuntimeStats:
    """Per-tick step time [us] (mean, p50, p99, max), total step time [s],
    real-time factor (log duration / total step time; > 1 is faster than real time),
    total process CPU time [s], number of ticks."""

    mean_us: float
    p50_us: float
    p99_us: float
    max_us: float
    total_step_s: float
    realtime_factor: float
    cpu_time_s: float
    ticks: int

    def step_time_dict(self) -> dict[str, float | None]:
        return {"mean": _num(self.mean_us), "p50": _num(self.p50_us), "p99": _num(self.p99_us),
                "max": _num(self.max_us)}


def runtime_stats(step_ns: np.ndarray, duration_s: float, cpu_time_s: float = float("nan")) -> RuntimeStats:
    """Runtime statistics from per-tick wall times step_ns (K,) [ns] over a log of duration_s [s]."""
    us = np.asarray(step_ns, dtype=float).reshape(-1) / 1e3
    if us.size == 0:
        nan = float("nan")
        return RuntimeStats(nan, nan, nan, nan, 0.0, nan, float(cpu_time_s), 0)
    total = float(np.sum(us)) / 1e6
    rtf = float(duration_s) / total if total > 0 else float("inf")
    return RuntimeStats(float(np.mean(us)), float(np.percentile(us, 50)), float(np.percentile(us, 99)),
                        float(np.max(us)), total, rtf, float(cpu_time_s), int(us.size))


# --------------------------------------------------------------------------- calibration


CALIBRATION_NAMES = ("RR", "RL", "b")


@dataclass(frozen=True)
class CalibrationErrors:
    """Estimated minus true calibration [RR m, RL m, b rad/s] over time.

    t (K,) [s], error (K, 3); final (3,) at the last tick; rms_last (3,) RMS
    over the last ``last_fraction`` of the ticks.
    """

    t: np.ndarray
    error: np.ndarray
    final: np.ndarray
    rms_last: np.ndarray
    last_fraction: float

    def to_dict(self) -> dict[str, Any]:
        return {name: {"final": _num(self.final[i]), "rms_last": _num(self.rms_last[i])}
                for i, name in enumerate(CALIBRATION_NAMES)} | {"last_fraction": self.last_fraction}


def calibration_errors(run: RunResult | tuple[np.ndarray, np.ndarray], truth: CalibrationTruth,
                       last_fraction: float = 0.25) -> CalibrationErrors:
    """Calibration error of the estimate against the true values at each tick inside truth's span."""
    if not 0.0 < last_fraction <= 1.0:
        raise LogError(f"last_fraction must lie in (0, 1], got {last_fraction!r}")
    if isinstance(run, RunResult):
        t, x = np.asarray(run.t, dtype=float), np.asarray(run.x, dtype=float)
    else:
        t, x = (np.asarray(a, dtype=float) for a in run)
    keep = (t >= truth.t[0]) & (t <= truth.t[-1])
    t, x = t[keep], x[keep]
    if t.size == 0:
        nan3 = np.full(3, np.nan)
        return CalibrationErrors(t, np.zeros((0, 3)), nan3, nan3, last_fraction)
    err = x[:, [S.RR, S.RL, S.B]] - truth.at(t)
    n_last = max(1, int(math.ceil(last_fraction * t.size)))
    rms = np.sqrt(np.mean(err[-n_last:] ** 2, axis=0))
    return CalibrationErrors(t, err, err[-1].copy(), rms, last_fraction)


# --------------------------------------------------------------------------- everything


def _gnss_lever_arm(reference: ReferenceLike, robot_config: RobotConfig | None) -> tuple[float, float] | None:
    if robot_config is None or not isinstance(reference, SourceSeries) or reference.kind != "gnss":
        return None
    cfg = robot_config.sources.get(reference.name)
    if cfg is None:
        gnss = [c for c in robot_config.sources.values() if isinstance(c.model, GnssModel)]
        cfg = gnss[0] if len(gnss) == 1 else None
    if cfg is None or not isinstance(cfg.model, GnssModel):
        return None
    return cfg.model.lever_arm_d_m, cfg.model.lever_arm_alpha_rad


def score_run(run: RunResult, log: Log, reference: ReferenceLike | None = None,
              outage_windows: Iterable[tuple[float, float]] = (), robot_config: RobotConfig | None = None, *,
              warmup_s: float = DEFAULT_WARMUP_S, align: bool = False, rpe_delta_m: float = 10.0,
              confidence: float = 0.95, t_origin: float | None = None) -> dict[str, Any]:
    """Score one run; returns a JSON-serialisable dict (NaN/inf become None).

    run: the estimator's run on ``log`` (the scenario-applied input log).
    reference: ground truth (Trajectory) or a withheld source (SourceSeries);
    None: ``log.reference``. outage_windows: absolute (t0, t1), e.g.
    ``Scenario.outage_windows(original_log)``. robot_config: gives the GNSS
    lever arm (for a GNSS reference) and the geometry for the coherency
    check (omitted without it).
    warmup_s: seconds after the time origin excluded from the accuracy,
    RPE, NEES, NIS and coherency statistics (outage drift is not affected).
    t_origin: origin of relative times; default ``log.metadata['t_origin']``
    (set by ``Scenario.apply``: the original log's start) or ``log.t_start``.

    Keys: reference, warmup_s, position_rmse_m, position_final_m,
    yaw_rmse_deg, yaw_final_deg (None without a yaw reference), position
    and yaw_deg (ErrorStats dicts), alignment, distance_m, rpe, outage (list
    of OutageDrift dicts with times relative to t_origin), nees_mean,
    nees_fraction_in_band (None without ground truth), nis, coherency,
    calibration, step_time_us {mean, p50, p99, max}, realtime_factor,
    cpu_time_s, ticks.
    """
    if not (math.isfinite(warmup_s) and warmup_s >= 0):
        raise LogError(f"warm-up must be a non-negative number of seconds, got {warmup_s!r}")
    if reference is None:
        reference = log.reference
    if reference is None:
        raise LogError(f"log {log.name!r} has no ground truth; give a reference (e.g. a withheld source)")
    check_finite_run(run)  # non-finite estimates fail the case; they are never skipped in the statistics
    if t_origin is None:
        t_origin = float(log.metadata.get("t_origin", log.t_start)) if log.metadata else log.t_start
    t_min = t_origin + warmup_s
    est = estimate_trajectory(run)
    lever = _gnss_lever_arm(reference, robot_config)

    errors = pose_errors(est, reference, lever_arm=lever, align=align, t_min=t_min)
    yaw_stats = errors.yaw_deg
    ref = _as_reference(reference)
    result: dict[str, Any] = {
        "estimator": run.estimator,
        "log": run.log,
        "reference": ref.label,
        "warmup_s": float(warmup_s),
        "position_rmse_m": _num(errors.position.rmse),
        "position_final_m": _num(errors.final_position_m),
        "yaw_rmse_deg": None if yaw_stats is None else _num(yaw_stats.rmse),
        "yaw_final_deg": _num(errors.final_yaw_deg),
        "position": errors.position.to_dict(),
        "yaw_deg": None if yaw_stats is None else yaw_stats.to_dict(),
        "alignment": None if errors.alignment is None else {
            "x_m": errors.alignment.x_m, "y_m": errors.alignment.y_m,
            "yaw_deg": math.degrees(errors.alignment.yaw_rad)},
    }
    s = ref.path_length()
    t_lo = max(t_min, float(ref.t[0]))
    t_hi = min(float(est.t[-1]), float(ref.t[-1]))
    result["distance_m"] = _num(np.interp(t_hi, ref.t, s) - np.interp(t_lo, ref.t, s)) if t_hi > t_lo else 0.0
    result["rpe"] = rpe(est, reference, rpe_delta_m, t_min=t_min).to_dict() if ref.yaw is not None else None
    result["outage"] = [d.to_dict(t_origin) for d in outage_drift(est, reference, outage_windows, lever_arm=lever)]

    if log.reference is not None:
        nees = pose_nees(run, log.reference, t_min=t_min, confidence=confidence)
        result["nees_mean"] = _num(nees.mean)
        result["nees_fraction_in_band"] = _num(nees.fraction_in_band)
    else:
        result["nees_mean"] = None
        result["nees_fraction_in_band"] = None
    result["nis"] = {k: v.to_dict() for k, v in
                     nis_by_source(run.innovations or [], t_min=t_min, confidence=confidence).items()}
    if robot_config is not None:
        coh = coherency_check(run, robot_config, t_from=t_min)
        result["coherency"] = {"distance_final_m": _num(coh.final_distance_error_m),
                               "yaw_final_deg": _num(coh.final_yaw_error_deg)}
    else:
        result["coherency"] = None
    result["calibration"] = (calibration_errors(run, log.calibration_truth).to_dict()
                             if log.calibration_truth is not None else None)

    rt = runtime_stats(run.step_ns, log.duration_s, run.cpu_s)
    result["step_time_us"] = rt.step_time_dict()
    result["realtime_factor"] = _num(rt.realtime_factor)
    result["cpu_time_s"] = _num(rt.cpu_time_s)
    result["ticks"] = rt.ticks
    return result

