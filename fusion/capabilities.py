"""What an estimator honours of the shared configuration, and the check that refuses the rest.

Every estimator reads the same robot config, but not every estimator can do
everything it asks for: dead reckoning cannot gate a source, a reference EKF
cannot calibrate wheel radii. A setting that would be silently ignored makes
a comparison lie, so each estimator class declares its ``Capabilities`` and
calls ``Capabilities.check(name, config)`` (and ``check_options`` for its
constructor options) when it is built: anything it cannot honour is a
``ConfigError`` naming the config key and the estimator.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

from .config import LATE_POLICIES, ROBUST_KERNELS, RobotConfig
from .errors import ConfigError
from .state import GROUP_NAMES


def _frozen(values: Iterable[str] | None, allowed: Iterable[str], what: str) -> frozenset[str]:
    out = frozenset(values or ())
    unknown = sorted(out - set(allowed))
    if unknown:
        raise ValueError(f"unknown {what}: {', '.join(unknown)}")
    return out


@dataclass(frozen=True)
class Capabilities:
    """The settings an estimator honours.

    robust_kernels: the ``RobustLoss`` kernels it applies to the sources it
    fuses ("none" is always honoured). late_policies: the values of
    ``estimator.late_measurements`` it honours (None in the config, "its own
    default", is always honoured). calibration_groups: the groups it can
    estimate online. fused_kinds: the measurement kinds it fuses (None: every
    kind); settings of sources of other kinds do not concern it. options: its
    constructor's keyword options. produces_smoothed: besides the causal
    estimate at each tick it returns a smoothed trajectory of past states (a
    smoother). has_lag: that smoothing looks a fixed window ahead, the
    ``lag_s`` option, so its result depends on the window (not the offline
    optimum, which has the whole log whatever its window).
    """

    # any set of names on input, frozensets once built
    robust_kernels: AbstractSet[str] = frozenset({"none"})
    late_policies: AbstractSet[str] = frozenset()
    calibration_groups: AbstractSet[str] = frozenset()
    fused_kinds: AbstractSet[str] | None = None
    options: AbstractSet[str] = frozenset()
    produces_smoothed: bool = False
    has_lag: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "robust_kernels",
                           _frozen(self.robust_kernels, ROBUST_KERNELS, "robust kernel(s)") | {"none"})
        object.__setattr__(self, "late_policies", _frozen(self.late_policies, LATE_POLICIES, "late policy(ies)"))
        object.__setattr__(self, "calibration_groups",
                           _frozen(self.calibration_groups, GROUP_NAMES, "calibration group(s)"))
        if self.fused_kinds is not None:
            object.__setattr__(self, "fused_kinds", frozenset(self.fused_kinds))
        object.__setattr__(self, "options", frozenset(self.options))
        if self.has_lag and not (self.produces_smoothed and "lag_s" in self.options):
            raise ValueError("has_lag needs produces_smoothed and a lag_s option")

    def fuses(self, kind: str) -> bool:
        return self.fused_kinds is None or kind in self.fused_kinds

    def check(self, estimator: str, config: RobotConfig) -> None:
        """ConfigError naming the first config key ``estimator`` cannot honour."""
        for name, src in config.sources.items():
            if not self.fuses(src.kind):
                continue
            kernel = src.loss.kernel
            if kernel not in self.robust_kernels:
                key = "gate_probability" if src.gate_probability is not None else "robust.kernel"
                raise ConfigError(f"sources.{name}.{key}: {estimator} cannot apply a {kernel!r} loss "
                                  f"(it supports: {', '.join(sorted(self.robust_kernels))})")
        policy = config.estimator.late_measurements
        if policy is not None and policy not in self.late_policies:
            supported = ", ".join(sorted(self.late_policies)) or "none"
            raise ConfigError(f"estimator.late_measurements: {estimator} cannot honour {policy!r} "
                              f"(it supports: {supported})")
        unsupported = [g for g in config.estimator.calibrate if g not in self.calibration_groups]
        if unsupported:
            supported = ", ".join(g for g in GROUP_NAMES if g in self.calibration_groups) or "none"
            raise ConfigError(f"estimator.calibrate: {estimator} cannot calibrate {', '.join(unsupported)} "
                              f"(it can calibrate: {supported})")

    def check_options(self, estimator: str, options: Mapping[str, Any]) -> None:
        """ConfigError naming the constructor options ``estimator`` does not have."""
        unknown = sorted(set(options) - self.options)
        if unknown:
            known = ", ".join(sorted(self.options)) or "none"
            raise ConfigError(f"{estimator}: unknown option(s) {', '.join(unknown)} (its options: {known})")


@runtime_checkable
class DeclaresCapabilities(Protocol):
    """An estimator class (or instance) that declares what it honours, as a class attribute."""

    capabilities: ClassVar[Capabilities]
