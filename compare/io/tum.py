"""Truth files beside a bag: TUM trajectories and calibration CSVs.

TUM format: one pose per line, ``t x y z qx qy qz qw`` (t in seconds, written
as the shortest decimal that reads back to the same float,
position in metres, unit quaternion), ``#`` comments allowed. locbench's
trajectories are planar: z is written as 0 and only yaw is read back.

Calibration CSV: a ``t,RR,RL,b`` header, then one row per sample (t [s],
wheel radii [m], gyro yaw-rate bias [rad/s]).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from compare.io.converters import quaternion_from_yaw, yaw_from_quaternion
from compare.io.files import read_text, write_text
from compare.log import CalibrationTruth, Trajectory
from fusion.errors import LogError

CALIBRATION_COLUMNS = ("t", "RR", "RL", "b")


def write_tum(path: str | Path, trajectory: Trajectory) -> Path:
    """Write a planar trajectory as TUM text. Returns the path."""
    path = Path(path)
    q = quaternion_from_yaw(trajectory.yaw)
    lines = ["# t x y z qx qy qz qw"]
    for t, (x, y), (qx, qy, qz, qw) in zip(trajectory.t, trajectory.xy, q):
        lines.append(f"{float(t)!r} {x:.9f} {y:.9f} 0.0 {qx:.12f} {qy:.12f} {qz:.12f} {qw:.12f}")
    return write_text(path, "\n".join(lines) + "\n")


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory (x, y and yaw of the 3-D poses)."""
    path = Path(path)
    data = _read_table(path, 8, "t x y z qx qy qz qw")
    order = np.argsort(data[:, 0], kind="stable")
    data = data[order]
    if data.shape[0] > 1 and np.any(np.diff(data[:, 0]) <= 0):
        raise LogError(f"{path}: duplicated stamps")
    return Trajectory(data[:, 0], data[:, 1:3], yaw_from_quaternion(data[:, 4:8]))


def write_calibration_csv(path: str | Path, calibration: CalibrationTruth) -> Path:
    path = Path(path)
    lines = [",".join(CALIBRATION_COLUMNS)]
    for t, rr, rl, b in zip(calibration.t, calibration.RR, calibration.RL, calibration.b):
        lines.append(f"{float(t)!r},{rr:.15g},{rl:.15g},{b:.15g}")
    return write_text(path, "\n".join(lines) + "\n")


def read_calibration_csv(path: str | Path) -> CalibrationTruth:
    path = Path(path)
    text = read_text(path)
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines or tuple(c.strip() for c in lines[0].split(",")) != CALIBRATION_COLUMNS:
        raise LogError(f"{path}: expected a header line {','.join(CALIBRATION_COLUMNS)}")
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=float)
    except ValueError as exc:
        raise LogError(f"{path}: not a number ({exc})") from None
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != 4:
        raise LogError(f"{path}: expected rows of 4 values {','.join(CALIBRATION_COLUMNS)}")
    return CalibrationTruth(data[:, 0], data[:, 1], data[:, 2], data[:, 3])


def _read_table(path: Path, ncols: int, what: str) -> np.ndarray:
    text = read_text(path)
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != ncols:
            raise LogError(f"{path}:{lineno}: expected {ncols} values ({what}), got {len(parts)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise LogError(f"{path}:{lineno}: not a number in {line!r}") from None
    if not rows:
        raise LogError(f"{path}: no poses")
    data = np.array(rows, dtype=float)
    if not np.all(np.isfinite(data)):
        raise LogError(f"{path}: non-finite values")
    return data
