"""The estimator registry: every estimator the harness can run, by name, with its factory and plot style.

Names: ``ekf`` (the paper's filter), ``smoother`` (iSAM2 fixed-lag),
``smoother-batch`` (batch fixed-lag), ``dead-reckoning`` and ``generic-ekf``
(the references) are the compared estimators (``ESTIMATOR_NAMES``);
``smoother-offline`` (``baselines.smoother.OfflineSmoother``: the fixed-lag
smoother online, and the whole-log optimum as its smoothed trajectory) is
the offline optimum, not a causal estimator (``offline``; in
``OFFLINE_NAMES``, runnable by ``locbench compare`` and ``run`` but left out
of sweeps, soak and bench); ``filterpy-ekf`` is a peer for timing only
(``locbench bench``). An entry's
class is imported when it is first used, so gtsam is imported only for a
smoother and filterpy only for its peer.

Whether an estimator can calibrate (estimate radii, bias or track online) is
read from its class's declared ``capabilities`` (``fusion.capabilities``);
every registered class must declare them.

Adding an estimator is adding its class (``baselines/``) and one
``EstimatorEntry`` to ``ENTRIES`` here; the CLI, the comparison, sweeps,
the soak, the bench and the figures take it from this list.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fusion.capabilities import Capabilities, DeclaresCapabilities
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.types import Estimator


@dataclass(frozen=True)
class EstimatorEntry:
    """One registered estimator.

    name: the registry name (CLI, results.json); module, class_name: where
    its class lives; options: fixed constructor options (``smoother-batch``:
    batch=True); label: for plots and tables; colour, colour_off: its line
    colour with and without model-uncertainty estimation (green-ish with,
    red-ish without, as the paper draws them); line_style: matplotlib's;
    peer: a peer implementation for timing, not one of the compared
    estimators; offline: its
    score that matters is of the whole log after the run (the offline
    optimum), not what it knew at each tick.
    """

    name: str
    module: str
    class_name: str
    label: str
    colour: str
    colour_off: str
    line_style: str = "--"
    options: Mapping[str, Any] = field(default_factory=dict)
    peer: bool = False
    offline: bool = False

    @property
    def display_name(self) -> str:
        """The name for tables: marked when it is the offline optimum."""
        return f"{self.name} (offline optimum, not causal)" if self.offline else self.name

    @property
    def estimator_class(self) -> type:
        """The estimator's class (imported now)."""
        return getattr(importlib.import_module(self.module), self.class_name)

    @property
    def capabilities(self) -> Capabilities:
        """The class's declared ``fusion.capabilities.Capabilities`` (a class attribute, read from the class)."""
        cls = self.estimator_class
        if not isinstance(cls, DeclaresCapabilities) or not isinstance(cls.capabilities, Capabilities):
            raise ConfigError(f"estimator {self.name!r}: its class {self.module}.{self.class_name} declares no "
                              "`capabilities` (a fusion.capabilities.Capabilities class attribute)")
        return cls.capabilities

    @property
    def calibration_groups(self) -> frozenset[str]:
        """The calibration groups (radii, bias, track) it can estimate online."""
        return frozenset(self.capabilities.calibration_groups)

    @property
    def can_calibrate(self) -> bool:
        return bool(self.calibration_groups)

    def colour_for(self, calibration: bool) -> str:
        return self.colour if calibration else self.colour_off

    def calibration_modes(self, requested: Iterable[bool]) -> tuple[bool, ...]:
        """The calibration settings to run: the requested ones, or only off for an estimator that cannot
        calibrate (its runs with calibration on and off would be identical)."""
        modes = tuple(dict.fromkeys(bool(m) for m in requested))
        return modes if self.can_calibrate else (False,)

    def make(self, config: RobotConfig, **options: Any) -> Estimator:
        """A fresh estimator on ``config``; options go to its constructor after the entry's own."""
        return self.estimator_class(config, **{**dict(self.options), **options})


ENTRIES: tuple[EstimatorEntry, ...] = (
    EstimatorEntry("ekf", "fusion.ekf", "Ekf", "EKF (paper)", "tab:green", "tab:red", line_style="-"),
    EstimatorEntry("smoother", "baselines.smoother", "FixedLagSmoother", "fixed-lag smoother (iSAM2)", "tab:blue",
                   "tab:brown"),
    EstimatorEntry("smoother-batch", "baselines.smoother", "FixedLagSmoother", "fixed-lag smoother (batch)",
                   "tab:purple", "tab:pink", options={"batch": True}),
    EstimatorEntry("smoother-offline", "baselines.smoother", "OfflineSmoother", "batch smoother, whole log (offline)",
                   "darkcyan", "darkkhaki", line_style=":", offline=True),
    EstimatorEntry("dead-reckoning", "baselines.dead_reckoning", "DeadReckoning", "dead reckoning", "tab:gray",
                   "black"),
    EstimatorEntry("generic-ekf", "baselines.generic_ekf", "GenericEkf", "generic EKF (constant velocity)",
                   "tab:orange", "gold"),
    EstimatorEntry("filterpy-ekf", "baselines.filterpy_ekf", "FilterpyEkf", "EKF with filterpy (peer)", "tab:olive",
                   "tab:cyan", peer=True),
)
REGISTRY: dict[str, EstimatorEntry] = {e.name: e for e in ENTRIES}
#: The compared estimators (peers left out), in the registry's order.
ESTIMATOR_NAMES: tuple[str, ...] = tuple(e.name for e in ENTRIES if not e.peer and not e.offline)
#: The offline optima (whole-log solutions, not causal), runnable beside the compared estimators.
OFFLINE_NAMES: tuple[str, ...] = tuple(e.name for e in ENTRIES if e.offline)
#: What ``locbench compare`` and ``run`` accept: the compared estimators and the offline optima.
RUNNABLE_NAMES: tuple[str, ...] = ESTIMATOR_NAMES + OFFLINE_NAMES


def estimator_entry(name: str) -> EstimatorEntry:
    """The registry entry of ``name`` (ConfigError naming the known ones)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ConfigError(f"unknown estimator {name!r}; known: {', '.join(REGISTRY)}") from None


def make_estimator(name: str, config: RobotConfig, **options: Any) -> Estimator:
    """A fresh estimator called ``name`` on ``config``; options go to its constructor."""
    return estimator_entry(name).make(config, **options)


def check_estimator_names(names: Sequence[str], known: Sequence[str] = RUNNABLE_NAMES) -> tuple[str, ...]:
    """names as a tuple; ConfigError when it is empty or names an estimator not in ``known``."""
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ConfigError(f"unknown estimator(s) {', '.join(unknown) or '(none)'}; known: {', '.join(known)}")
    return tuple(names)
