"""Where the shared real logs are: $LOCBENCH_DATA, else <repo>/../shared/data (beside the clone).

Tests call ``require("husky_test1.bag")``: the path, or a pytest skip naming where it looked.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: how a skip for a missing real log starts (the suite's summary counts them by it)
SKIP_REASON = "real log not available"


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
        pytest.skip(f"{SKIP_REASON}: {', '.join(missing)} (set LOCBENCH_DATA or put shared/data "
                    f"beside the repository)")
    return path


def skip_summary(reasons: Iterable[str]) -> str | None:
    """The suite's closing line on real-log skips: how many, why and how to run them; None when none."""
    n = sum(SKIP_REASON in r for r in reasons)
    if not n:
        return None
    where = "LOCBENCH_DATA=" + os.environ["LOCBENCH_DATA"] if os.environ.get("LOCBENCH_DATA") else str(data_dir())
    return (f"{n} real-log test{'s' if n != 1 else ''} skipped: the shared logs are not in {where}; to run them, "
            "set LOCBENCH_DATA to the folder holding husky_test1.bag, mrclam/ and the others, or put shared/data "
            "beside the repository")
