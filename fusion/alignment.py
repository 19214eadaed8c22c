"""Frame alignment of two absolute localization sources (paper Section II).

The paper calibrates the roto-translation between the frames of two absolute
sources (GNSS in a local ENU frame and the map-based localizer's map frame)
from a mapping run: "the data can then be post-processed to extract the
trajectory segments in which both sources provide reliable measurements and
the corresponding trajectories get aligned by minimizing the point-to-point
mean squared error ... in closed form by means of the method by Horn"
(Horn, "Closed-form solution of absolute orientation using unit
quaternions", J. Opt. Soc. Am. A 4(4), 1987; and the orthonormal-matrix
form, J. Opt. Soc. Am. A 5(7), 1988).

This module provides the three steps and their composition:

- ``horn_align_2d`` / ``horn_align_3d``: the closed-form weighted
  least-squares rigid transform between corresponding point sets,
  ``argmin_{R,t} sum_i w_i |R p_i + t - q_i|^2`` with ``det R = +1``.
- ``associate``: time association of two sources sampled at different rates
  (the denser one is linearly interpolated at the sparser one's stamps).
- ``select_reliable``: keep the samples where both sources are reliable
  (horizontal position sigma below a threshold), optionally only within
  contiguous segments of a minimum duration.
- ``align_sources``: all of the above on two series with ``.t``, ``.z`` and
  ``.cov`` (duck-typed like ``compare.log.SourceSeries``).

Conventions: a transform ``T_target_source`` maps source-frame points into
the target frame, ``p_target = R p_source + t``. Positions in metres, angles
in radians, stamps in seconds. numpy/scipy only; no printing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .angles import unwrap_angle, wrap_angle
from .config import Transform2D
from .errors import LogError
from .measurements import lever_arm_offset

__all__ = [
    "AlignmentResult",
    "Association",
    "ResidualStats",
    "RigidFit2D",
    "RigidFit3D",
    "RigidTransform3D",
    "SegmentSelection",
    "align_sources",
    "apply_lever_arm",
    "associate",
    "horizontal_sigma",
    "horn_align_2d",
    "horn_align_3d",
    "select_reliable",
]

# Relative tolerance below which a point set's spread counts as degenerate.
_DEGENERATE_RTOL = 1e-10


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ResidualStats:
    """Point-to-point residual norms |R p_i + t - q_i| [m] after alignment.

    rms_m and max_m are unweighted over the ``count`` points used;
    weighted_rms_m is sqrt(sum w_i r_i^2 / sum w_i) (equal to rms_m when
    no weights were given).
    """

    rms_m: float
    max_m: float
    count: int
    weighted_rms_m: float

    @classmethod
    def from_residuals(cls, residual_m: np.ndarray, weights: np.ndarray | None = None) -> ResidualStats:
        r = np.asarray(residual_m, dtype=float).reshape(-1)
        if r.size == 0:
            return cls(float("nan"), float("nan"), 0, float("nan"))
        rms = float(np.sqrt(np.mean(r**2)))
        wrms = rms if weights is None else float(np.sqrt(np.sum(weights * r**2) / np.sum(weights)))
        return cls(rms_m=rms, max_m=float(np.max(r)), count=int(r.size), weighted_rms_m=wrms)


@dataclass(frozen=True)
class RigidTransform3D:
    """A 3-D rigid transform target <- source: p_target = rotation @ p_source + translation.

    rotation: (3, 3) proper orthonormal (det = +1); translation: (3,) [m].
    """

    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (N, 3) or (3,) points."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def inverse(self) -> RigidTransform3D:
        Rt = self.rotation.T
        return RigidTransform3D(Rt, -Rt @ self.translation)

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous matrix."""
        M = np.eye(4)
        M[:3, :3] = self.rotation
        M[:3, 3] = self.translation
        return M


@dataclass(frozen=True)
class RigidFit2D:
    """Result of ``horn_align_2d``: transform T_target_source, per-point residual norms (N,) [m], stats."""

    transform: Transform2D
    residual_m: np.ndarray
    residuals: ResidualStats


@dataclass(frozen=True)
class RigidFit3D:
    """Result of ``horn_align_3d``: transform T_target_source, per-point residual norms (N,) [m], stats.

    quaternion: the unit quaternion [w, x, y, z] of the rotation (Horn 1987), w >= 0.
    """

    transform: RigidTransform3D
    quaternion: np.ndarray
    residual_m: np.ndarray
    residuals: ResidualStats


# --------------------------------------------------------------------------- Horn


def _check_pair(source: Any, target: Any, dim: int, weights: Any, min_points: int, what: str):
    p = np.asarray(source, dtype=float)
    q = np.asarray(target, dtype=float)
    if p.ndim != 2 or p.shape[1] != dim:
        raise LogError(f"{what}: source points must have shape (N, {dim}), got {p.shape}")
    if q.shape != p.shape:
        raise LogError(f"{what}: source points {p.shape} and target points {q.shape} do not correspond one to one")
    if p.shape[0] < min_points:
        raise LogError(f"{what}: needs at least {min_points} corresponding points, got {p.shape[0]}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        bad = int(np.argmax(~(np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1))))
        raise LogError(f"{what}: non-finite coordinate (NaN or inf) at point {bad}")
    if weights is None:
        w = np.ones(p.shape[0])
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (p.shape[0],):
            raise LogError(f"{what}: weights must have shape ({p.shape[0]},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise LogError(f"{what}: weights must be finite and >= 0")
        if np.count_nonzero(w) < min_points:
            raise LogError(f"{what}: needs at least {min_points} points with positive weight, got {np.count_nonzero(w)}")
    return p, q, w


def _centre(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = (w @ p) / np.sum(w)
    return c, p - c


def horn_align_2d(source_xy: np.ndarray, target_xy: np.ndarray, weights: np.ndarray | None = None) -> RigidFit2D:
    """Closed-form planar rigid alignment (Horn's method specialised to SE(2)).

    Minimises ``sum_i w_i |R(yaw) p_i + t - q_i|^2`` over yaw and t. With
    centroids removed (weighted), the optimal rotation maximises
    ``sum_i w_i q_i' R p_i``, whose solution is
    ``yaw = atan2(sum w (p_x q_y - p_y q_x), sum w (p_x q_x + p_y q_y))``
    (the planar case of Horn 1987, Sec. 4: the quaternion is about the z
    axis), and ``t = q_bar - R p_bar``. The result is always a rotation,
    never a reflection.

    source_xy, target_xy: (N, 2) corresponding points [m], N >= 2.
    weights: (N,) non-negative, or None for equal weights.
    Returns RigidFit2D with ``transform`` = T_target_source.
    Raises LogError on shape mismatch, NaN/inf, fewer than 2 points, or when
    either set collapses to a single point (rotation undetermined).
    """
    p, q, w = _check_pair(source_xy, target_xy, 2, weights, 2, "2-D alignment")
    p_bar, pc = _centre(p, w)
    q_bar, qc = _centre(q, w)
    scale = max(float(np.max(np.abs(pc))), float(np.max(np.abs(qc))), 1.0)
    spread_p = float(np.sqrt(w @ np.sum(pc**2, axis=1) / np.sum(w)))
    spread_q = float(np.sqrt(w @ np.sum(qc**2, axis=1) / np.sum(w)))
    if spread_p <= _DEGENERATE_RTOL * scale or spread_q <= _DEGENERATE_RTOL * scale:
        raise LogError("2-D alignment: the (weighted) points coincide, so the rotation is undetermined; "
                       "the trajectory must move")
    s_cos = float(w @ (pc[:, 0] * qc[:, 0] + pc[:, 1] * qc[:, 1]))
    s_sin = float(w @ (pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0]))
    if math.hypot(s_cos, s_sin) <= _DEGENERATE_RTOL * np.sum(w) * spread_p * spread_q:
        raise LogError("2-D alignment: source and target are uncorrelated, so the rotation is undetermined")
    yaw = math.atan2(s_sin, s_cos)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    t = q_bar - R @ p_bar
    transform = Transform2D(float(t[0]), float(t[1]), float(wrap_angle(yaw)))
    residual = np.linalg.norm(p @ R.T + t - q, axis=1)
    return RigidFit2D(transform, residual, ResidualStats.from_residuals(residual, None if weights is None else w))


def _quaternion_to_matrix(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    return np.array([
        [qw * qw + qx * qx - qy * qy - qz * qz, 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qy * qx + qw * qz), qw * qw - qx * qx + qy * qy - qz * qz, 2 * (qy * qz - qw * qx)],
        [2 * (qz * qx - qw * qy), 2 * (qz * qy + qw * qx), qw * qw - qx * qx - qy * qy + qz * qz],
    ])


def horn_align_3d(source_xyz: np.ndarray, target_xyz: np.ndarray, weights: np.ndarray | None = None) -> RigidFit3D:
    """Closed-form 3-D rigid alignment by Horn's unit-quaternion method (Horn 1987).

    Minimises ``sum_i w_i |R p_i + t - q_i|^2``. With weighted centroids
    removed, form ``M = sum_i w_i p_i q_i'`` (3x3, entries S_ab) and Horn's
    symmetric 4x4 matrix

        N = [[Sxx+Syy+Szz, Syz-Szy,      Szx-Sxz,      Sxy-Syx     ],
             [Syz-Szy,     Sxx-Syy-Szz,  Sxy+Syx,      Szx+Sxz     ],
             [Szx-Sxz,     Sxy+Syx,     -Sxx+Syy-Szz,  Syz+Szy     ],
             [Sxy-Syx,     Szx+Sxz,      Syz+Szy,     -Sxx-Syy+Szz]];

    the unit quaternion of the optimal rotation is the eigenvector of N's
    largest eigenvalue (Horn 1987, Sec. 4), and ``t = q_bar - R p_bar``
    (Sec. 2.C). A quaternion always gives det R = +1, so a mirrored target
    yields the best proper rotation, not a reflection.

    source_xyz, target_xyz: (N, 3) corresponding points [m], N >= 3.
    weights: (N,) non-negative, or None for equal weights.
    Returns RigidFit3D with ``transform`` = T_target_source.
    Raises LogError on shape mismatch, NaN/inf, fewer than 3 points, or when
    either (weighted) set is collinear (rotation about that line undetermined).
    """
    p, q, w = _check_pair(source_xyz, target_xyz, 3, weights, 3, "3-D alignment")
    p_bar, pc = _centre(p, w)
    q_bar, qc = _centre(q, w)
    sw = np.sqrt(w)[:, None]
    for name, centred in (("source", pc), ("target", qc)):
        sv = np.linalg.svd(centred * sw, compute_uv=False)
        if sv[0] <= 0.0 or sv[1] <= _DEGENERATE_RTOL * max(sv[0], 1.0):
            raise LogError(f"3-D alignment: the {name} points are collinear or coincide (need 3 non-collinear "
                           "points), so the rotation is undetermined")
    M = (pc * w[:, None]).T @ qc
    Sxx, Sxy, Sxz = M[0]
    Syx, Syy, Syz = M[1]
    Szx, Szy, Szz = M[2]
    N = np.array([
        [Sxx + Syy + Szz, Syz - Szy, Szx - Sxz, Sxy - Syx],
        [Syz - Szy, Sxx - Syy - Szz, Sxy + Syx, Szx + Sxz],
        [Szx - Sxz, Sxy + Syx, -Sxx + Syy - Szz, Syz + Szy],
        [Sxy - Syx, Szx + Sxz, Syz + Szy, -Sxx - Syy + Szz],
    ])
    eigval, eigvec = np.linalg.eigh(N)  # ascending
    quat = eigvec[:, -1]
    quat = quat / np.linalg.norm(quat)
    if quat[0] < 0:
        quat = -quat
    R = _quaternion_to_matrix(*quat)
    # Re-orthonormalise against round-off (keeps det = +1).
    U, _, Vt = np.linalg.svd(R)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    t = q_bar - R @ p_bar
    residual = np.linalg.norm(p @ R.T + t - q, axis=1)
    return RigidFit3D(RigidTransform3D(R, t), quat, residual,
                      ResidualStats.from_residuals(residual, None if weights is None else w))


# --------------------------------------------------------------------------- time association


@dataclass(frozen=True)
class Association:
    """Time-associated samples of two sources.

    t: (K,) common stamps [s] (those of the sparser source that survived);
    source_z: (K, ms), target_z: (K, mt) values at t; source_cov (K, ms, ms)
    and target_cov (K, mt, mt), or None when the series had none;
    interpolated: "source" or "target", the series that was interpolated;
    n_source, n_target: samples in the inputs; n_dropped: stamps of the
    sparser source without both neighbours of the other within max_gap_s.
    """

    t: np.ndarray
    source_z: np.ndarray
    target_z: np.ndarray
    source_cov: np.ndarray | None
    target_cov: np.ndarray | None
    interpolated: str
    n_source: int
    n_target: int
    n_dropped: int

    def __len__(self) -> int:
        return int(self.t.size)


@runtime_checkable
class TimeSeries(Protocol):
    """What alignment reads of a source's samples (``compare.log.SourceSeries`` is one): t (N,) [s]
    strictly increasing, z (N, m), cov (N, m, m) or None."""

    @property
    def t(self) -> np.ndarray: ...

    @property
    def z(self) -> np.ndarray: ...

    @property
    def cov(self) -> np.ndarray | None: ...


def _series_arrays(series: TimeSeries, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    if not isinstance(series, TimeSeries):
        raise LogError(f"{what}: needs .t (N,), .z (N, m) and .cov (N, m, m) or None; got {type(series).__name__}")
    t = np.asarray(series.t, dtype=float)
    z = np.asarray(series.z, dtype=float)
    cov = series.cov
    if z.ndim == 1:
        z = z[:, None]
    if t.ndim != 1 or z.ndim != 2 or z.shape[0] != t.size:
        raise LogError(f"{what}: {t.shape} stamps but values of shape {z.shape}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise LogError(f"{what}: stamps must be strictly increasing")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(z)):
        raise LogError(f"{what}: non-finite stamps or values")
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape != (t.size, z.shape[1], z.shape[1]):
            raise LogError(f"{what}: covariance of shape {cov.shape}, expected {(t.size, z.shape[1], z.shape[1])}")
    return t, z, cov


def _default_angle_columns(z: np.ndarray) -> tuple[int, ...]:
    # The pose layout [X, Y, psi]: column 2 is a yaw.
    return (2,) if z.shape[1] == 3 else ()


def _interpolate(t: np.ndarray, z: np.ndarray, cov: np.ndarray | None, t_query: np.ndarray,
                 max_gap_s: float, angle_columns: tuple[int, ...]):
    """Linear interpolation of (t, z, cov) at t_query; mask of queries with both neighbours within max_gap_s."""
    hi = np.searchsorted(t, t_query, side="left")  # first index with t[hi] >= t_query
    exact = (hi < t.size) & (t[np.minimum(hi, t.size - 1)] == t_query)
    lo = hi - 1
    inside = (lo >= 0) & (hi < t.size)
    ok = exact.copy()
    lo_c = np.clip(lo, 0, t.size - 1)
    hi_c = np.clip(hi, 0, t.size - 1)
    gap_ok = inside & (t_query - t[lo_c] <= max_gap_s) & (t[hi_c] - t_query <= max_gap_s)
    ok |= gap_ok
    lo_c = np.where(exact, hi_c, lo_c)
    span = t[hi_c] - t[lo_c]
    alpha = np.where(span > 0, (t_query - t[lo_c]) / np.where(span > 0, span, 1.0), 0.0)
    zu = z.copy()
    for c in angle_columns:
        zu[:, c] = unwrap_angle(z[:, c])
    a = alpha[:, None]
    zq = (1.0 - a) * zu[lo_c] + a * zu[hi_c]
    for c in angle_columns:
        zq[:, c] = wrap_angle(zq[:, c])
    covq = None
    if cov is not None:
        covq = (1.0 - alpha)[:, None, None] * cov[lo_c] + alpha[:, None, None] * cov[hi_c]
    return zq, covq, ok


def _median_dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else math.inf


def associate(source_series: TimeSeries, target_series: TimeSeries, max_gap_s: float = 0.2, *,
              source_angle_columns: tuple[int, ...] | None = None,
              target_angle_columns: tuple[int, ...] | None = None) -> Association:
    """Associate two sources sampled at different rates (paper Section II: multi-rate sources).

    For each stamp of the sparser source (larger median sampling interval;
    the source series on a tie), the other series is linearly interpolated
    at that stamp when its neighbours before and after are each within
    ``max_gap_s`` [s] of it (an exact stamp match needs no neighbours);
    other stamps are dropped. Angle columns are interpolated on the unwrapped
    series and wrapped to [-pi, pi); by default column 2 of a 3-column
    series (the pose layout [X, Y, psi]). Covariances, when present, are
    interpolated linearly with the same weights.

    source_series, target_series: objects with ``.t`` (N,) [s] strictly
    increasing, ``.z`` (N, m) and ``.cov`` (N, m, m) or None.
    Raises LogError on malformed series, non-positive max_gap_s, or empty input.
    """
    if not (math.isfinite(max_gap_s) and max_gap_s > 0):
        raise LogError(f"association: max_gap_s must be a positive number of seconds, got {max_gap_s!r}")
    ts, zs, cs = _series_arrays(source_series, "association source")
    tt, zt, ct = _series_arrays(target_series, "association target")
    if ts.size == 0 or tt.size == 0:
        raise LogError(f"association: empty series (source {ts.size} samples, target {tt.size})")
    ang_s = _default_angle_columns(zs) if source_angle_columns is None else tuple(source_angle_columns)
    ang_t = _default_angle_columns(zt) if target_angle_columns is None else tuple(target_angle_columns)
    if _median_dt(ts) >= _median_dt(tt):
        zq, cq, ok = _interpolate(tt, zt, ct, ts, max_gap_s, ang_t)
        return Association(ts[ok], zs[ok], zq[ok], None if cs is None else cs[ok], None if cq is None else cq[ok],
                           "target", int(ts.size), int(tt.size), int(np.count_nonzero(~ok)))
    zq, cq, ok = _interpolate(ts, zs, cs, tt, max_gap_s, ang_s)
    return Association(tt[ok], zq[ok], zt[ok], None if cq is None else cq[ok], None if ct is None else ct[ok],
                       "source", int(ts.size), int(tt.size), int(np.count_nonzero(~ok)))


# --------------------------------------------------------------------------- reliable segments


def horizontal_sigma(cov: np.ndarray | None, n: int | None = None) -> np.ndarray:
    """Horizontal position sigma [m] per sample: sqrt of the largest eigenvalue of cov[:, :2, :2].

    cov: (N, m, m) with m >= 2, or None (then zeros of length n: no
    covariance means "trusted"). Returns (N,).
    """
    if cov is None:
        return np.zeros(0 if n is None else int(n))
    cov = np.asarray(cov, dtype=float)
    if cov.ndim != 3 or cov.shape[1] < 2 or cov.shape[2] < 2:
        raise LogError(f"horizontal sigma: covariance must have shape (N, m, m) with m >= 2, got {cov.shape}")
    block = cov[:, :2, :2]
    block = 0.5 * (block + np.swapaxes(block, 1, 2))
    lam = np.linalg.eigvalsh(block)[:, -1] if block.shape[0] else np.zeros(0)
    return np.sqrt(np.clip(lam, 0.0, None))


@dataclass(frozen=True)
class SegmentSelection:
    """Which associated samples both sources report as reliable.

    keep: (K,) bool; segments: ((t_start, t_end), ...) [s] of the kept
    contiguous segments; n_total: K; n_kept: count of keep;
    n_high_sigma: samples dropped for a sigma above the threshold;
    n_short: samples dropped because their segment was shorter than min_segment_s.
    """

    keep: np.ndarray
    segments: tuple[tuple[float, float], ...]
    n_total: int
    n_kept: int
    n_high_sigma: int
    n_short: int


def select_reliable(t: np.ndarray, source_cov: np.ndarray | None, target_cov: np.ndarray | None,
                    max_sigma_m: float = 0.1, min_segment_s: float = 0.0,
                    max_gap_s: float | None = None) -> SegmentSelection:
    """Keep the samples where both sources are reliable (paper Section II).

    A sample is reliable when, for both sources, its horizontal position
    sigma (sqrt of the largest eigenvalue of the 2x2 position block of its
    covariance, see ``horizontal_sigma``) is below ``max_sigma_m`` [m]; a
    source without covariances (None) counts as reliable everywhere. The
    reliable samples form contiguous segments, broken where a sample is
    unreliable or consecutive stamps are more than ``max_gap_s`` apart
    (default: 1.5 x the median sampling interval, at least 0.2 s); with
    ``min_segment_s`` > 0, segments lasting less than that (last minus first
    stamp) [s] are dropped too.

    t: (K,) associated stamps [s]; source_cov (K, ms, ms), target_cov (K, mt, mt) or None.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    k = t.size
    if not (math.isfinite(max_sigma_m) and max_sigma_m > 0):
        raise LogError(f"segment selection: max_sigma_m must be positive, got {max_sigma_m!r}")
    if not (math.isfinite(min_segment_s) and min_segment_s >= 0):
        raise LogError(f"segment selection: min_segment_s must be >= 0, got {min_segment_s!r}")
    good = np.ones(k, dtype=bool)
    for name, cov in (("source", source_cov), ("target", target_cov)):
        if cov is None:
            continue
        if np.asarray(cov).shape[0] != k:
            raise LogError(f"segment selection: {name} covariance has {np.asarray(cov).shape[0]} samples, expected {k}")
        good &= horizontal_sigma(cov) < max_sigma_m
    n_high = int(np.count_nonzero(~good))
    if max_gap_s is None:
        max_gap_s = max(0.2, 1.5 * _median_dt(t)) if k > 1 else 0.2
    keep = good.copy()
    segments: list[tuple[float, float]] = []
    n_short = 0
    i = 0
    while i < k:
        if not good[i]:
            i += 1
            continue
        j = i
        while j + 1 < k and good[j + 1] and t[j + 1] - t[j] <= max_gap_s:
            j += 1
        if t[j] - t[i] < min_segment_s:
            keep[i:j + 1] = False
            n_short += j + 1 - i
        else:
            segments.append((float(t[i]), float(t[j])))
        i = j + 1
    return SegmentSelection(keep, tuple(segments), k, int(np.count_nonzero(keep)), n_high, n_short)


# --------------------------------------------------------------------------- composition


def apply_lever_arm(xy: np.ndarray, yaw_rad: np.ndarray, d_m: float, alpha_rad: float) -> np.ndarray:
    """Antenna positions from reference-point positions (paper eq. 6).

    p_antenna = p + d [cos(yaw + alpha), sin(yaw + alpha)].
    xy: (N, 2) [m]; yaw_rad: (N,) [rad]; d_m [m], alpha_rad [rad] the
    antenna's offset in the body frame. Returns (N, 2).
    """
    return np.asarray(xy, dtype=float) + lever_arm_offset(yaw_rad, d_m, alpha_rad)


@dataclass(frozen=True)
class AlignmentResult:
    """Result of ``align_sources``.

    transform: T_target_source (p_target = R(yaw) p_source + t), as a
    Transform2D [m, m, rad]; residuals: statistics of |R p_s + t - p_t| [m]
    over the used points; residual_m (K_used,) and t_used (K_used,) [s] per
    point; association and selection: the intermediate steps (counts,
    segments); compared: which points were compared (e.g. "source xy vs
    target xy shifted by the lever arm (d=0.3 m, alpha=0 rad) with the
    target's yaw").
    """

    transform: Transform2D
    residuals: ResidualStats
    residual_m: np.ndarray
    t_used: np.ndarray
    association: Association
    selection: SegmentSelection
    compared: str
    weighted: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def n_used(self) -> int:
        return int(self.t_used.size)


def _lever_arm_points(z: np.ndarray, lever_arm: tuple[float, float] | None, which: str) -> tuple[np.ndarray, str]:
    xy = z[:, :2]
    if lever_arm is None:
        return xy, f"{which} xy"
    d_m, alpha_rad = (float(v) for v in lever_arm)
    if not (math.isfinite(d_m) and math.isfinite(alpha_rad)):
        raise LogError(f"alignment: {which} lever arm must be finite, got {lever_arm!r}")
    if d_m == 0.0:
        return xy, f"{which} xy"
    if z.shape[1] < 3:
        raise LogError(f"alignment: a lever arm on the {which} needs its yaw (z[:, 2], a pose source), "
                       f"but it has {z.shape[1]} columns")
    return (apply_lever_arm(xy, z[:, 2], d_m, alpha_rad),
            f"{which} xy shifted by the lever arm (d={d_m:g} m, alpha={alpha_rad:g} rad) with the {which}'s yaw")


def align_sources(source_series: TimeSeries, target_series: TimeSeries, *, max_gap_s: float = 0.2, max_sigma_m: float = 0.1,
                  min_segment_s: float = 0.0, source_lever_arm: tuple[float, float] | None = None,
                  target_lever_arm: tuple[float, float] | None = None, weighted: bool = False,
                  min_points: int = 3) -> AlignmentResult:
    """Estimate T_target_source between two absolute sources (paper Section II, Horn's method).

    Steps: ``associate`` the two series in time (max_gap_s [s]);
    ``select_reliable`` the samples where both horizontal sigmas are below
    max_sigma_m [m] in segments of at least min_segment_s [s]; compare the
    points in the plane and fit ``horn_align_2d``.

    What is compared: the first two columns of each series' z (x, y [m]).
    A GNSS receiver measures its antenna, while a pose source gives the
    robot's reference point; pass the antenna lever arm (d_m, alpha_rad) as
    ``target_lever_arm`` when the target is the pose source (GNSS -> map
    pose, the paper's case) or as ``source_lever_arm`` when the source is,
    and that series' points become antenna positions
    p + d [cos(psi + alpha), sin(psi + alpha)] using its own yaw z[:, 2]
    (paper eq. 6). Because yaw is in the pose's frame, the lever arm must sit
    on the pose series, not on the GNSS one. The GNSS positions must be the
    raw ENU ones (not already mapped into the working frame), or the result
    is the residual transform only.

    weighted: weight each pair by 1 / (sigma_s^2 + sigma_t^2) from the
    horizontal sigmas (needs a covariance on at least one side); default
    False, the paper's unweighted mean squared error.
    min_points: fewest reliable pairs accepted (>= 2).

    Returns AlignmentResult with ``transform`` = T_target_source; for
    source = GNSS ENU and target = map pose that is T_map_enu (the robot
    config's ``frames.T_work_enu``).
    Raises LogError when too few reliable pairs remain or inputs are degenerate.
    """
    association = associate(source_series, target_series, max_gap_s)
    selection = select_reliable(association.t, association.source_cov, association.target_cov,
                                max_sigma_m=max_sigma_m, min_segment_s=min_segment_s)
    keep = selection.keep
    n_min = max(int(min_points), 2)
    if selection.n_kept < n_min:
        raise LogError(
            f"alignment: only {selection.n_kept} reliable associated pairs (need {n_min}): "
            f"{association.n_source} source and {association.n_target} target samples, "
            f"{association.n_dropped} without a neighbour within {max_gap_s:g} s, "
            f"{selection.n_high_sigma} with horizontal sigma >= {max_sigma_m:g} m, "
            f"{selection.n_short} in segments shorter than {min_segment_s:g} s")
    p_src, what_src = _lever_arm_points(association.source_z[keep], source_lever_arm, "source")
    p_tgt, what_tgt = _lever_arm_points(association.target_z[keep], target_lever_arm, "target")
    weights = None
    if weighted:
        if association.source_cov is None and association.target_cov is None:
            raise LogError("alignment: weighted=True needs per-sample covariances on at least one source")
        var = np.zeros(selection.n_kept)
        for cov in (association.source_cov, association.target_cov):
            if cov is not None:
                var = var + horizontal_sigma(cov[keep]) ** 2
        if np.any(var <= 0):
            raise LogError("alignment: weighted=True but some pairs have zero horizontal variance")
        weights = 1.0 / var
    fit = horn_align_2d(p_src, p_tgt, weights)
    return AlignmentResult(
        transform=fit.transform,
        residuals=fit.residuals,
        residual_m=fit.residual_m,
        t_used=association.t[keep],
        association=association,
        selection=selection,
        compared=f"{what_src} vs {what_tgt}",
        weighted=bool(weighted),
    )
