"""The simulator's parameters (configs/sim/yape.yaml), strictly validated: errors name the file and key."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from compare.io.config import builtin_config, load_yaml
from compare.io.converters import Datum
from fusion.config import Transform2D, as_mapping, build_flat_dataclass, check_keys
from fusion.errors import ConfigError

POSITIVE = {"check": "positive"}
NONNEG = {"check": "nonneg"}
NONNEG_INT = {"check": "nonneg", "integer": True}
POSITIVE_INT = {"check": "positive", "integer": True}
RADIUS_ERROR = {"check": "radius_error"}


@dataclass(frozen=True)
class ClockConfig:
    """epoch_unix_s: header stamp of the main run's first truth sample [s];
    mapping_offset_s: the mapping run's start relative to it; jitter and latency [s]."""

    epoch_unix_s: float = field(metadata=NONNEG)
    mapping_offset_s: float = field()
    jitter_sigma_s: float = field(metadata=NONNEG)
    latency_s: float = field(metadata=NONNEG)
    latency_jitter_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class TruthConfig:
    integration_rate_hz: float = field(metadata=POSITIVE)
    output_rate_hz: float = field(metadata=POSITIVE)
    wheel_radius_right_error: float = field(metadata=RADIUS_ERROR)
    wheel_radius_left_error: float = field(metadata=RADIUS_ERROR)
    gyro_bias_rad_s: float = field()
    gyro_bias_walk_rad_s_sqrt_s: float = field(metadata=NONNEG)
    max_accel_m_s2: float = field(metadata=POSITIVE)
    max_yaw_accel_rad_s2: float = field(metadata=POSITIVE)


@dataclass(frozen=True)
class EncodersSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    counts_per_rev: float = field(metadata=POSITIVE_INT)
    sigma_rad_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class GyroSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_rad_s: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class GnssSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_m: float = field(metadata=POSITIVE)
    sigma_up_m: float = field(metadata=NONNEG)
    antenna_height_m: float = field()
    degraded_duration_s: float = field(metadata=NONNEG)
    degraded_ramp_s: float = field(metadata=NONNEG)
    degraded_sigma_m: float = field(metadata=NONNEG)
    degraded_bias_sigma_m: float = field(metadata=NONNEG)
    degraded_bias_tau_s: float = field(metadata=POSITIVE)
    no_fix_count: float = field(metadata=NONNEG_INT)


@dataclass(frozen=True)
class MapPoseSimConfig:
    rate_hz: float = field(metadata=POSITIVE)
    sigma_xy_m: float = field(metadata=NONNEG)
    sigma_yaw_rad: float = field(metadata=NONNEG)


@dataclass(frozen=True)
class SimConfig:
    """The simulator's parameters (configs/sim/yape.yaml)."""

    clock: ClockConfig
    truth: TruthConfig
    encoders: EncodersSimConfig
    gyro: GyroSimConfig
    gnss: GnssSimConfig
    map_pose: MapPoseSimConfig
    T_map_enu: Transform2D
    datum: Datum
    path: str = ""

    _SECTIONS = {"clock": ClockConfig, "truth": TruthConfig, "encoders": EncodersSimConfig,
                 "gyro": GyroSimConfig, "gnss": GnssSimConfig, "map_pose": MapPoseSimConfig}

    @classmethod
    def from_mapping(cls, data: Any, where: str = "sim config") -> SimConfig:
        data = as_mapping(data, where)
        allowed = set(cls._SECTIONS) | {"frames"}
        check_keys(data, allowed, allowed, where)
        sections = {}
        for key, section_cls in cls._SECTIONS.items():
            obj = build_flat_dataclass(section_cls, data[key], f"{where}: {key}")
            _check_ranges(obj, f"{where}: {key}")
            sections[key] = obj
        frames = as_mapping(data["frames"], f"{where}: frames")
        check_keys(frames, {"T_map_enu", "datum"}, {"T_map_enu", "datum"}, f"{where}: frames")
        T = build_flat_dataclass(Transform2D, frames["T_map_enu"], f"{where}: frames.T_map_enu")
        datum = build_flat_dataclass(Datum, frames["datum"], f"{where}: frames.datum")
        if not -90.0 <= datum.lat_deg <= 90.0:
            raise ConfigError(f"{where}: frames.datum.lat_deg must lie in [-90, 90], got {datum.lat_deg!r}")
        cfg = cls(T_map_enu=T, datum=datum, path=where, **sections)
        cfg._check_rates(where)
        return cfg

    def _check_rates(self, where: str) -> None:
        base = self.truth.integration_rate_hz
        for key, rate in (("truth.output_rate_hz", self.truth.output_rate_hz),
                          ("encoders.rate_hz", self.encoders.rate_hz), ("gyro.rate_hz", self.gyro.rate_hz),
                          ("gnss.rate_hz", self.gnss.rate_hz), ("map_pose.rate_hz", self.map_pose.rate_hz)):
            ratio = base / rate
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ConfigError(f"{where}: {key} ({rate:g} Hz) must divide truth.integration_rate_hz ({base:g} Hz)")


def _check_ranges(obj: Any, where: str) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        key = f"{where}.{f.name}"
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {value!r}")
        check = f.metadata.get("check")
        if check == "positive" and not value > 0:
            raise ConfigError(f"{key} must be positive, got {value!r}")
        if check == "nonneg" and not value >= 0:
            raise ConfigError(f"{key} must not be negative, got {value!r}")
        if check == "radius_error" and not -0.5 < value < 0.5:
            raise ConfigError(f"{key} must be a relative error in (-0.5, 0.5), got {value!r}")
        if f.metadata.get("integer") and value != int(value):
            raise ConfigError(f"{key} must be a whole number, got {value!r}")


def load_sim_config(path: str | Path | None = None) -> SimConfig:
    """Load the simulator config (default: the built-in configs/sim/yape.yaml)."""
    path = Path(path) if path is not None else builtin_config("sim", "yape.yaml")
    return SimConfig.from_mapping(load_yaml(path), where=str(path))
