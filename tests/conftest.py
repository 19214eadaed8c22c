"""Fixtures shared by the suites under tests/ (unit/, integration/, conformance/).

Helpers that are not fixtures are modules of the ``tests`` package, imported by
their full name (``from tests.synthetic import synthetic_log``): data_paths
(where the real logs are), oracles, states, synthetic, real_log_figures,
regression_baseline.
"""

from __future__ import annotations

import pytest

from compare.io.config import load_robot_config
from fusion.config import RobotConfig
from tests.data_paths import skip_summary


@pytest.fixture(scope="session")
def robot() -> RobotConfig:
    """The built-in Yape robot config (configs/robots/yape.yaml); immutable, so one per session."""
    return load_robot_config()


def pytest_terminal_summary(terminalreporter) -> None:
    """In the closing summary, above pytest's short summary and its counts: how many real-log tests were
    skipped, why, and how to run them."""
    reasons = [rep.longrepr[2] for rep in terminalreporter.stats.get("skipped", [])
               if isinstance(rep.longrepr, tuple) and len(rep.longrepr) == 3]
    line = skip_summary(reasons)
    if line:
        terminalreporter.write_line(line, yellow=True)
