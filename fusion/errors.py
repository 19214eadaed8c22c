"""The package's own exceptions.

Library code raises these (never prints or exits); only the CLI turns them into
messages and exit codes.
"""

from __future__ import annotations


class LocbenchError(Exception):
    """Base class of every error locbench raises on purpose."""


class ConfigError(LocbenchError, ValueError):
    """A configuration file or value is wrong (unknown key, bad type, impossible value)."""


class LogError(LocbenchError, ValueError):
    """A log (bag, text dataset, measurement stream) cannot be used as it is."""


class EstimatorError(LocbenchError, RuntimeError):
    """An estimator was used wrongly (unknown source, time going backwards, ...)."""
