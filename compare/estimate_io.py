"""Writing estimator outputs: TUM trajectories (for evo) and full-state CSVs."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from compare.io.files import output_set, write_text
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
    """Write ``<stem>.tum``, ``<stem>.csv`` (and ``<stem>.smoothed.tum``) into out_dir, all or none.

    The files are one output set named ``stem`` (``compare.io.files.output_set``): a rerun with the
    same stem replaces the earlier run's files together, an interrupted one leaves them intact.
    Returns the final paths.
    """
    stem = stem or run.estimator
    with output_set(out_dir, stem) as out:
        staged = {"tum": write_tum(out.path(f"{stem}.tum"), estimate_trajectory(run)),
                  "csv": write_estimate_csv(out.path(f"{stem}.csv"), run)}
        if run.smoothed is not None:
            smoothed = Trajectory(run.smoothed.t, run.smoothed.x[:, :2], run.smoothed.x[:, 2])
            staged["smoothed_tum"] = write_tum(out.path(f"{stem}.smoothed.tum"), smoothed)
    return {kind: out.final(path) for kind, path in staged.items()}
