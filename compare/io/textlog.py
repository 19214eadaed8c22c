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

The reader is one column map of ``compare.io.csvlog`` (``mrclam_column_map``),
so parsing, cleaning, cropping and the pose sub-sampling are that module's.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

from compare.io.config import builtin_config, load_robot_config
from compare.io.csvlog import CsvLogMap, CsvSource, FromReference, TablePart, read_csv_log
from compare.log import Log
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
    stem = odo_path.name[: -len(ODOMETRY_SUFFIX)]
    cmap = mrclam_column_map(odo_path.parent / stem, encoders_source,
                             pose_source if pose_source in robot.sources else None, pose_rate_hz, pose_sigma_xy_m,
                             pose_sigma_yaw_rad, seed, crop)
    log = read_csv_log(odo_path.parent / stem, cmap, robot, name=f"mrclam_{stem}")
    metadata: dict[str, Any] = {
        "source": "mrclam", "path": str(odo_path.parent / stem), "odometry": str(odo_path),
        "groundtruth": str(gt_path), "pose_rate_hz": pose_rate_hz, "pose_sigma_xy_m": pose_sigma_xy_m,
        "pose_sigma_yaw_rad": pose_sigma_yaw_rad, "seed": seed,
    }
    if "dropped" in log.metadata:
        metadata["dropped"] = log.metadata["dropped"]
    return Log(log.name, log.sources, log.reference, None, metadata)


def mrclam_column_map(stem: Path, encoders_source: str = "encoders",
                      pose_source: str | None = "map_pose", pose_rate_hz: float = 5.0, pose_sigma_xy_m: float = 0.05,
                      pose_sigma_yaw_rad: float = 0.02, seed: int = 0, crop: bool = True) -> CsvLogMap:
    """The column map of one MRCLAM robot (``{log}`` = its stem): (v, w) commands as encoders, the
    ground truth as reference and, sub-sampled with noise, as the pose source (None: no pose source)."""
    odo = TablePart("{log}" + ODOMETRY_SUFFIX, 1, {"v": 2, "w": 3}, fields=3)
    gt = TablePart("{log}" + GROUNDTRUTH_SUFFIX, 1, {"x": 2, "y": 3, "yaw": 4}, fields=4)
    sources = {encoders_source: CsvSource(encoders_source, (odo,))}
    if pose_source is not None:
        sources[pose_source] = CsvSource(pose_source, from_reference=FromReference(pose_rate_hz, pose_sigma_xy_m,
                                                                                   pose_sigma_yaw_rad, seed))
    return CsvLogMap(sources, CsvSource("reference", (gt,)), crop, f"MRCLAM column map of {stem}")
