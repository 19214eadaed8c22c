"""Angle helpers."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle_rad):
    """Wrap an angle (scalar or array) to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def unwrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Remove 2*pi jumps from a sampled yaw series."""
    return np.unwrap(np.asarray(angle_rad, dtype=float))
