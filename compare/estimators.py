"""Build estimators by name, for the CLI and the harness.

Names: ``ekf`` (the paper's filter), ``smoother`` (iSAM2 fixed-lag),
``smoother-batch`` (batch fixed-lag), ``dead-reckoning`` and
``generic-ekf`` (the references). gtsam is imported only when a smoother is
asked for.
"""

from __future__ import annotations

from typing import Any

from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.types import Estimator

ESTIMATOR_NAMES = ("ekf", "smoother", "smoother-batch", "dead-reckoning", "generic-ekf")


def make_estimator(name: str, config: RobotConfig, **options: Any) -> Estimator:
    """A fresh estimator called ``name`` on ``config``; options go to its constructor."""
    if name == "ekf":
        from fusion.ekf import Ekf

        return Ekf(config, **options)
    if name in ("smoother", "smoother-batch"):
        from baselines.smoother import FixedLagSmoother

        return FixedLagSmoother(config, batch=(name == "smoother-batch"), **options)
    if name == "dead-reckoning":
        from baselines.dead_reckoning import DeadReckoning

        return DeadReckoning(config, **options)
    if name == "generic-ekf":
        from baselines.generic_ekf import GenericEkf

        return GenericEkf(config, **options)
    raise ConfigError(f"unknown estimator {name!r}; known: {', '.join(ESTIMATOR_NAMES)}")
