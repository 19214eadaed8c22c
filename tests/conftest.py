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
from tests.data_paths import real_log_skip_summary


@pytest.fixture(scope="session")
def robot() -> RobotConfig:
    """The built-in Yape robot config (configs/robots/yape.yaml); immutable, so one per session."""
    return load_robot_config()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Say how many real-log tests were skipped and how to point the suite at the logs."""
    line = real_log_skip_summary(terminalreporter.stats.get("skipped", []))
    if line is not None:
        terminalreporter.write_line(line, yellow=True)
