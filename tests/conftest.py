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


@pytest.fixture(scope="session")
def robot() -> RobotConfig:
    """The built-in Yape robot config (configs/robots/yape.yaml); immutable, so one per session."""
    return load_robot_config()
