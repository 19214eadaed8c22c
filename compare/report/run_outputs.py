"""One run's outputs (``locbench run``): TUM trajectories (for evo) and the full-state CSV."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from compare.harness.runner import RunResult
from compare.io.files import write_text
from compare.io.output_sets import check_output_set, output_set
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


def check_run_outputs(out_dir: str | Path, stem: str, force: bool = False) -> None:
    """Before a run: LogError when its ``<stem>.tum``/``<stem>.csv`` may not go into out_dir (a file of the
    user's there, without force; see ``compare.io.output_sets.check_output_set``)."""
    check_output_set(out_dir, stem, [f"{stem}.tum", f"{stem}.csv"], force)


def write_run_outputs(out_dir: str | Path, run: RunResult, stem: str | None = None, *,
                      force: bool = False) -> dict[str, Path]:
    """Write ``<stem>.tum``, ``<stem>.csv`` (and ``<stem>.smoothed.tum`` for a smoother) into out_dir, all or none.

    The files are one output set named ``stem`` (``compare.io.output_sets.output_set``): a rerun with the
    same stem replaces the earlier run's files together, an interrupted one leaves them intact; a
    file of the same name that no such run wrote is a LogError unless ``force``. Returns the final paths.
    """
    stem = stem or run.estimator
    with output_set(out_dir, stem, force=force) as out:
        staged = {"tum": write_tum(out.path(f"{stem}.tum"), estimate_trajectory(run)),
                  "csv": write_estimate_csv(out.path(f"{stem}.csv"), run)}
        if run.smoothed is not None:
            x = run.smoothed.x
            smoothed = Trajectory(run.smoothed.t, x[:, [S.X, S.Y]], x[:, S.PSI])
            staged["smoothed_tum"] = write_tum(out.path(f"{stem}.smoothed.tum"), smoothed)
    return {kind: out.final(path) for kind, path in staged.items()}
