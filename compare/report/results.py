"""The results.json document of a comparison or of the paper, and the check of its schema."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from compare.harness.comparison import GroupResult
from fusion.errors import LogError


def results_document(groups: Sequence[GroupResult], metadata: dict[str, Any]) -> dict[str, Any]:
    """The results.json document: {"metadata": {...}, "runs": [one entry per run]}."""
    return {"metadata": metadata, "runs": [c.entry() for g in groups for c in g.cases]}


def check_results_entry(entry: dict[str, Any]) -> None:
    """Raise LogError if a results.json entry lacks a required key (the schema every results.json entry follows)."""
    for key in ("log", "scenario", "estimator", "calibration", "experiment", "metrics"):
        if key not in entry:
            raise LogError(f"results entry lacks {key!r}")
    m = entry["metrics"]
    if m is None:
        raise LogError(f"run {entry['estimator']} on {entry['log']} failed: {entry.get('error')}")
    for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "outage", "nees_mean",
                "step_time_us", "realtime_factor"):
        if key not in m:
            raise LogError(f"results entry metrics lack {key!r}")
    for key in ("mean", "p50", "p99", "max"):
        if key not in m["step_time_us"]:
            raise LogError(f"step_time_us lacks {key!r}")
    for w in m["outage"]:
        for key in ("t0", "t1", "distance_m", "drift_m", "yaw_drift_deg"):
            if key not in w:
                raise LogError(f"outage window lacks {key!r}")
