"""Where the shared real logs are: $LOCBENCH_DATA, else <repo>/../shared/data (beside the clone).

Tests call ``require("husky_test1.bag")``: the path, or a pytest skip naming where it looked;
``real_log_skip_summary`` is the line the test session ends with when such tests were skipped.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: How every real-log skip reason starts (the session summary counts them by it).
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


def _skip_reason(report: pytest.TestReport) -> str:
    longrepr = report.longrepr
    # a skip's longrepr is (file, line, "Skipped: reason")
    return str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else ""


def real_log_skip_summary(skipped: Iterable[pytest.TestReport]) -> str | None:
    """One line: how many tests were skipped for want of the real logs, and how to run them (None: none)."""
    count = sum(1 for report in skipped if _skip_reason(report).removeprefix("Skipped: ").startswith(SKIP_REASON))
    if count == 0:
        return None
    return (f"{count} real-log test(s) skipped: no real logs in {data_dir()}; to run them, set "
            f"LOCBENCH_DATA=/path/to/shared/data (the folder of husky_test1.bag, mrclam/, ...) or put shared/data "
            f"beside the repository")
