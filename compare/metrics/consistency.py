"""Consistency of an estimate: NEES, NIS and their chi-square bands, and the paper's E2 coherency check.

``coherency_check`` compares the estimated poses with the integral of the
estimated velocities (paper Section VI-B, Fig. 6); ``pose_nees`` and
``averaged_nees`` test the pose covariance against ground truth;
``nis_by_source`` the innovations an estimator reports
(``fusion.types.HasInnovations``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from compare.log import Trajectory
from compare.metrics.accuracy import RunArrays
from compare.metrics.stats import json_float
from fusion.angles import unwrap_angle, wrap_angle
from fusion.config import RobotConfig
from fusion.errors import LogError
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import S
from fusion.types import Innovation

#: Pose dimension of the NEES (X, Y, psi).
POSE_DOF = 3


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


def coherency_check(run: RunArrays | tuple[np.ndarray, np.ndarray],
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
    if isinstance(run, RunArrays):
        t, x = np.asarray(run.t, dtype=float), np.asarray(run.x, dtype=float)
    else:
        t, x = (np.asarray(a, dtype=float) for a in run)
    if t_from is not None:
        keep = t >= t_from
        t, x = t[keep], x[keep]
    if t.size == 0:
        e = np.zeros(0)
        return CoherencyCheck(e, e, e, e, e, e, e)
    v_ticks, r_ticks = _model(model).body_velocity(x.T)  # speed [m/s] and yaw rate [rad/s] per tick
    v, r = np.asarray(v_ticks, dtype=float), np.asarray(r_ticks, dtype=float)
    dt = np.diff(t)
    s_pose = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x[:, [S.X, S.Y]], axis=0), axis=1))])
    s_vel = np.concatenate([[0.0], np.cumsum(np.abs(v[:-1]) * dt)])
    psi = unwrap_angle(x[:, S.PSI])
    yaw_pose = psi - psi[0]
    yaw_vel = np.concatenate([[0.0], np.cumsum(r[:-1] * dt)])
    return CoherencyCheck(t, s_pose, s_vel, s_pose - s_vel, yaw_pose, yaw_vel, yaw_pose - yaw_vel)




# --------------------------------------------------------------------------- NEES and NIS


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


def pose_nees(run: RunArrays | tuple[np.ndarray, np.ndarray, np.ndarray], truth: Trajectory, *,
              t_min: float | None = None, confidence: float = 0.95) -> NeesResult:
    """NEES of the pose (X, Y, psi) against ground truth at each tick inside truth's span.

    run: a RunResult or (t (K,), x (K, 8), P (K, 8, 8)); the truth is
    interpolated at the ticks; the yaw error is wrapped.
    """
    if isinstance(run, RunArrays):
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
        return {"count": self.count, "gated": self.gated, "mean_nis": json_float(self.mean_nis),
                "mean_dof": json_float(self.mean_dof), "fraction_in_band": json_float(self.fraction_in_band)}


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
