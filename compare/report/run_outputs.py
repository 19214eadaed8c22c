"""One run's outputs (``locbench run``): TUM trajectories (for evo) and the full-state CSV."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from compare.harness.runner import RunResult
from compare.io.files import make_dir, write_text
from compare.io.tum import write_tum
from compare.log import Trajectory
from compare.metrics.accuracy import estimate_trajectory
from fusion.state import S


def write_estimate_csv(path: str | Path, run: RunResult) -> Path:
    """CSV with t, the n states and their n covariance diagonal entries (``var_<state>``), one row per tick.

    The columns follow the run's state layout (8 states, or 9 with the track T).
    """
    names = run.layout.names
    header = ["t", *names, *(f"var_{n}" for n in names)]
    variances = np.diagonal(run.P, axis1=1, axis2=2)
    table = np.column_stack([run.t, run.x, variances])
    text = io.StringIO()
    np.savetxt(text, table, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    return write_text(path, text.getvalue())


def write_run_outputs(out_dir: str | Path, run: RunResult, stem: str | None = None) -> dict[str, Path]:
    """Write ``<stem>.tum`` and ``<stem>.csv`` (and ``<stem>.smoothed.tum`` for a smoother) into out_dir."""
    out_dir = make_dir(out_dir)
    stem = stem or run.estimator
    paths = {"tum": write_tum(out_dir / f"{stem}.tum", estimate_trajectory(run)),
             "csv": write_estimate_csv(out_dir / f"{stem}.csv", run)}
    if run.smoothed is not None:
        x = run.smoothed.x
        smoothed = Trajectory(run.smoothed.t, x[:, [S.X, S.Y]], x[:, S.PSI])
        paths["smoothed_tum"] = write_tum(out_dir / f"{stem}.smoothed.tum", smoothed)
    return paths
