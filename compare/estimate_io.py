"""Writing estimator outputs: TUM trajectories (for evo) and full-state CSVs."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from compare.io.files import make_dir, write_text
from compare.io.tum import write_tum
from compare.log import Trajectory
from compare.runner import RunResult
from fusion.state import STATE_NAMES


def estimate_trajectory(run: RunResult) -> Trajectory:
    """The per-tick pose estimates as a Trajectory."""
    return Trajectory(run.t, run.x[:, :2], run.x[:, 2])


def write_estimate_csv(path: str | Path, run: RunResult) -> Path:
    """CSV with t, the 8 states and the 8 covariance diagonal entries (``var_<state>``), one row per tick."""
    path = Path(path)
    header = ["t", *STATE_NAMES, *(f"var_{n}" for n in STATE_NAMES)]
    variances = np.diagonal(run.P, axis1=1, axis2=2)
    table = np.column_stack([run.t, run.x, variances])
    text = io.StringIO()
    np.savetxt(text, table, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    return write_text(path, text.getvalue())


def write_run_outputs(out_dir: str | Path, run: RunResult, stem: str | None = None) -> dict[str, Path]:
    """Write ``<stem>.tum`` and ``<stem>.csv`` into out_dir (created); returns the paths."""
    out_dir = make_dir(out_dir)
    stem = stem or run.estimator
    paths = {"tum": write_tum(out_dir / f"{stem}.tum", estimate_trajectory(run)),
             "csv": write_estimate_csv(out_dir / f"{stem}.csv", run)}
    if run.smoothed is not None:
        smoothed = Trajectory(run.smoothed.t, run.smoothed.x[:, :2], run.smoothed.x[:, 2])
        paths["smoothed_tum"] = write_tum(out_dir / f"{stem}.smoothed.tum", smoothed)
    return paths
