"""Text datasets: the UTIAS MRCLAM robot files (Leung et al., IJRR 2011).

One robot of one dataset is two whitespace-separated text files with ``#``
header lines:

- ``<stem>_Odometry.dat``: ``time [s]  v [m/s]  w [rad/s]`` -- the velocity
  commands the robot executed (not encoder readings);
- ``<stem>_Groundtruth.dat``: ``time [s]  x [m]  y [m]  yaw [rad]`` from motion capture.

``read_mrclam(stem_or_odometry_path, robot_config)`` builds a ``Log`` with

- ``encoders``: (v, w) turned into nominal wheel speeds through the robot's
  geometry, wR, wL = (v +- w T / 2) / R (``DiffDriveModel.wheel_speeds_from_body``),
  so the calibration states absorb the command-vs-real speed error;
- ``map_pose``: a map-based-localiser-like absolute pose made by sub-sampling
  the ground truth at ``pose_rate_hz`` (default 5 Hz: the first ground-truth
  sample at or after each grid time) and adding seeded Gaussian noise
  (``pose_sigma_xy_m``, ``pose_sigma_yaw_rad``); its per-sample covariance is
  that noise;
- ``reference``: the full-rate ground truth.

The log is cropped to the span both files cover (``crop=True``). Times stay
Unix seconds. Reading rules as for bags: rows are sorted by stamp, exact
duplicate rows are dropped, a repeated stamp with another value keeps the
first row, non-finite rows are dropped -- each with a warning and a count in
``Log.metadata["dropped"]``; a malformed line is an error naming the file
and line.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.files import read_text
from compare.log import Log, SourceSeries, Trajectory
from fusion.config import RobotConfig
from fusion.errors import LogError

logger = logging.getLogger(__name__)

ODOMETRY_SUFFIX = "_Odometry.dat"
GROUNDTRUTH_SUFFIX = "_Groundtruth.dat"


def mrclam_paths(path: str | Path) -> tuple[Path, Path]:
    """(odometry, groundtruth) paths from a stem (".../D6_R1") or either file's path."""
    path = Path(path)
    name = path.name
    for suffix in (ODOMETRY_SUFFIX, GROUNDTRUTH_SUFFIX):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    stem = path.parent / name
    return stem.parent / (stem.name + ODOMETRY_SUFFIX), stem.parent / (stem.name + GROUNDTRUTH_SUFFIX)


def is_mrclam(path: str | Path) -> bool:
    """True when path names an MRCLAM robot (stem or one of its files) whose two files exist."""
    odo, gt = mrclam_paths(path)
    return odo.is_file() and gt.is_file()


def read_table(path: str | Path, columns: int, names: tuple[str, ...]) -> np.ndarray:
    """Numeric rows of a whitespace-separated text file, ``#`` lines skipped: (N, columns).

    A line with another number of fields, or a field that is not a number, is
    a LogError naming the file, the line and the field.
    """
    path = Path(path)
    text = read_text(path)
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split()
        if len(fields) != columns:
            raise LogError(f"{path}:{lineno}: expected {columns} fields ({', '.join(names)}), got {len(fields)}")
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            bad = next(i for i, f in enumerate(fields) if not _is_float(f))
            raise LogError(f"{path}:{lineno}: field {names[bad]} is not a number: {fields[bad]!r}") from None
    if not rows:
        raise LogError(f"{path}: no data rows")
    return np.asarray(rows, dtype=float)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def clean_rows(data: np.ndarray, where: str, names: tuple[str, ...]) -> tuple[np.ndarray, dict[str, int]]:
    """Sort by column 0, drop non-finite rows, exact duplicates and repeated stamps (keep first)."""
    dropped: dict[str, int] = {}
    finite = np.all(np.isfinite(data), axis=1)
    if not np.all(finite):
        bad_cols = [names[j] for j in range(data.shape[1]) if not np.all(np.isfinite(data[:, j]))]
        dropped["non-finite " + "/".join(bad_cols)] = int(np.count_nonzero(~finite))
        logger.warning("%s: field(s) %s: dropped %d rows with NaN or infinite values", where, ", ".join(bad_cols),
                       int(np.count_nonzero(~finite)))
        data = data[finite]
    order = np.argsort(data[:, 0], kind="stable")
    if np.any(order != np.arange(order.size)):
        logger.warning("%s: %d rows out of time order; sorted", where, int(np.count_nonzero(order != np.arange(order.size))))
        data = data[order]
    if data.shape[0] > 1:
        same = np.concatenate([[False], np.diff(data[:, 0]) == 0])
        if np.any(same):
            prev_equal = np.concatenate([[False], np.all(data[1:] == data[:-1], axis=1)])
            exact = int(np.count_nonzero(same & prev_equal))
            conflict = int(np.count_nonzero(same & ~prev_equal))
            if exact:
                dropped["duplicate row"] = exact
            if conflict:
                dropped["conflicting duplicate stamp"] = conflict
            logger.warning("%s: field %s: dropped %d rows repeating an earlier time (%d exact duplicates, %d with "
                           "other values; the first row of each time is kept)", where, names[0], exact + conflict,
                           exact, conflict)
            data = data[~same]
    if data.shape[0] == 0:
        raise LogError(f"{where}: no usable rows")
    return data, dropped


def subsample_times(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the first sample at or after each time of a rate_hz grid starting at t[0]."""
    if not rate_hz > 0:
        raise LogError(f"pose rate must be positive, got {rate_hz!r}")
    grid = t[0] + np.arange(0.0, t[-1] - t[0] + 1e-9, 1.0 / rate_hz)
    idx = np.unique(np.searchsorted(t, grid - 1e-9, side="left"))
    return idx[idx < t.size]


def read_mrclam(
    path: str | Path,
    robot_config: RobotConfig | None = None,
    *,
    pose_rate_hz: float = 5.0,
    pose_sigma_xy_m: float = 0.05,
    pose_sigma_yaw_rad: float = 0.02,
    seed: int = 0,
    crop: bool = True,
    encoders_source: str = "encoders",
    pose_source: str = "map_pose",
) -> Log:
    """An MRCLAM robot as a Log (see the module docstring).

    path: the stem (".../D6_R1") or either file. robot_config: default the
    built-in configs/robots/mrclam.yaml; it must configure ``encoders_source``
    (kind encoders); ``pose_source`` (kind pose) is produced when configured.
    The pose noise is drawn from ``numpy.random.default_rng(seed)``.
    """
    from compare.io.config import builtin_config, load_robot_config

    robot = robot_config if robot_config is not None else load_robot_config(builtin_config("robots", "mrclam.yaml"))
    odo_path, gt_path = mrclam_paths(path)
    for p in (odo_path, gt_path):
        if not p.is_file():
            raise LogError(f"{p}: no such file (an MRCLAM robot needs {odo_path.name} and {gt_path.name})")
    if encoders_source not in robot.sources or robot.sources[encoders_source].kind != "encoders":
        raise LogError(f"robot {robot.name}: needs an encoders source named {encoders_source!r} for {odo_path}")
    for a, b in (("pose_sigma_xy_m", pose_sigma_xy_m), ("pose_sigma_yaw_rad", pose_sigma_yaw_rad)):
        if not (math.isfinite(b) and b >= 0):
            raise LogError(f"{a} must be a non-negative number, got {b!r}")
    odo_names = ("time", "v", "w")
    gt_names = ("time", "x", "y", "yaw")
    odo, odo_dropped = clean_rows(read_table(odo_path, 3, odo_names), str(odo_path), odo_names)
    gt, gt_dropped = clean_rows(read_table(gt_path, 4, gt_names), str(gt_path), gt_names)
    if crop:
        t0, t1 = max(odo[0, 0], gt[0, 0]), min(odo[-1, 0], gt[-1, 0])
        if not t1 > t0:
            raise LogError(f"{odo_path} and {gt_path}: their time spans do not overlap")
        odo = odo[(odo[:, 0] >= t0) & (odo[:, 0] <= t1)]
        gt = gt[(gt[:, 0] >= t0) & (gt[:, 0] <= t1)]
    wR, wL = robot.model.wheel_speeds_from_body(odo[:, 1], odo[:, 2])
    sources: dict[str, SourceSeries] = {
        encoders_source: SourceSeries(encoders_source, "encoders", odo[:, 0], np.column_stack([wR, wL])),
    }
    reference = Trajectory(gt[:, 0], gt[:, 1:3], gt[:, 3])
    if pose_source in robot.sources:
        if robot.sources[pose_source].kind != "pose":
            raise LogError(f"robot {robot.name}: source {pose_source!r} must be of kind pose for {gt_path}")
        idx = subsample_times(gt[:, 0], pose_rate_hz)
        rng = np.random.default_rng(seed)
        sigma = np.array([pose_sigma_xy_m, pose_sigma_xy_m, pose_sigma_yaw_rad])
        z = gt[idx, 1:4] + rng.standard_normal((idx.size, 3)) * sigma
        z[:, 2] = (z[:, 2] + math.pi) % (2 * math.pi) - math.pi
        cov = None
        if np.all(sigma > 0):
            cov = np.broadcast_to(np.diag(sigma**2), (idx.size, 3, 3)).copy()
        sources[pose_source] = SourceSeries(pose_source, "pose", gt[idx, 0], z, cov)
    dropped = {k: v for k, v in ((encoders_source, odo_dropped), ("reference", gt_dropped)) if v}
    stem = odo_path.name[: -len(ODOMETRY_SUFFIX)]
    metadata: dict[str, Any] = {
        "source": "mrclam", "path": str(odo_path.parent / stem), "odometry": str(odo_path),
        "groundtruth": str(gt_path), "pose_rate_hz": pose_rate_hz, "pose_sigma_xy_m": pose_sigma_xy_m,
        "pose_sigma_yaw_rad": pose_sigma_yaw_rad, "seed": seed,
    }
    if dropped:
        metadata["dropped"] = dropped
    return Log(f"mrclam_{stem}", sources, reference, None, metadata)
