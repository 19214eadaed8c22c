"""Where the shared real logs are: $LOCBENCH_DATA, else <repo>/../shared/data (beside the clone).

Tests call ``require("husky_test1.bag")``: the path, or a pytest skip naming where it looked.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    override = os.environ.get("LOCBENCH_DATA")
    return Path(override) if override else REPO.parent / "shared" / "data"


def require(*parts: str) -> Path:
    """Path of a shared data file (or a stem like mrclam/D6_R1 via its files), or skip the test."""
    path = data_dir().joinpath(*parts)
    candidates = [path] if path.suffix else [path.parent / f"{path.name}_Odometry.dat",
                                            path.parent / f"{path.name}_Groundtruth.dat"]
    missing = [str(c) for c in candidates if not c.exists()]
    if missing:
        pytest.skip(f"real log not available: {', '.join(missing)} (set LOCBENCH_DATA or put shared/data "
                    f"beside the repository)")
    return path
