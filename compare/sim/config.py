"""The simulator's parameters (configs/sim/yape.yaml), strictly validated: errors name the file and key."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from compare.io.config import builtin_config, load_yaml_with_includes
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
class TransportConfig:
    """A source's transport delay: arrival = header stamp + delay_s + U[0, jitter_s) [s].

    The stamps stay true; the bag's record time is the arrival plus the clock's
    recorder latency. Default 0: on time.
    """

    delay_s: float = field(default=0.0, metadata=NONNEG)
    jitter_s: float = field(default=0.0, metadata=NONNEG)

    @property
    def on_time(self) -> bool:
        return self.delay_s == 0.0 and self.jitter_s == 0.0


#: The sensors a transport delay may be set for (the ``transport`` section's keys).
SENSORS = ("encoders", "gyro", "gnss", "map_pose")


@dataclass(frozen=True)
class RealismConfig:
    """Where the simulated world departs from the estimators' model; every effect is off at 0.

    The truth stays the simulator's own: the body twist is integrated exactly
    (arcs, with a lateral velocity when icr_offset_m is set) and the sensors
    sample that truth; none of this goes through ``fusion``'s model.

    longitudinal_slip_per_accel_s2_m: slip ratio of both wheels per m/s^2 of
      body acceleration (rim speed = ground speed * (1 + k a): the wheels spin
      ahead when accelerating, lag when braking) [s^2/m];
    track_excess, track_excess_per_rad_s: skid-steer lateral slip in turns: the
      wheels turn the body as if the track were T_eff = T (1 + track_excess +
      track_excess_per_rad_s * |yaw rate|) (effective track varying with turn rate) [-], [s/rad];
    icr_offset_m: the instantaneous centre of rotation lies this far ahead of
      the axle (skid-steer kinematics): lateral body velocity = -icr_offset_m * yaw rate [m];
    radius_variation_sigma, radius_variation_tau_s: each tyre's radius varies
      slowly (load, pressure) as R(t) = R_true (1 + e(t)), e a first-order
      Gauss-Markov process (stationary std sigma [-], correlation time tau [s]),
      independent per wheel; the calibration truth holds R(t);
    gyro_scale_factor_error: gyro z = (1 + error) * true yaw rate + bias + noise [-];
    gnss_correlated_sigma_m, gnss_correlated_tau_s: an SBAS-like GNSS position
      error correlated in time: a first-order Gauss-Markov process per horizontal
      axis (stationary std [m], correlation time [s]) added to every fix, and
      included in the covariance the receiver reports (as receivers do: the
      estimator is told its size, not its correlation);
    gnss_solution_latency_s: each fix describes the antenna this long BEFORE its
      stamp (a receiver that stamps its solution at output), rounded to the
      integration grid [s].
    """

    longitudinal_slip_per_accel_s2_m: float = field(default=0.0, metadata=NONNEG)
    track_excess: float = field(default=0.0, metadata=NONNEG)
    track_excess_per_rad_s: float = field(default=0.0, metadata=NONNEG)
    icr_offset_m: float = field(default=0.0)
    radius_variation_sigma: float = field(default=0.0, metadata=NONNEG)
    radius_variation_tau_s: float = field(default=300.0, metadata=POSITIVE)
    gyro_scale_factor_error: float = field(default=0.0, metadata=RADIUS_ERROR)
    gnss_correlated_sigma_m: float = field(default=0.0, metadata=NONNEG)
    gnss_correlated_tau_s: float = field(default=60.0, metadata=POSITIVE)
    gnss_solution_latency_s: float = field(default=0.0, metadata=NONNEG)

    @property
    def moves_differently(self) -> bool:
        """True when the wheels or the body do not follow the ideal no-slip kinematics with constant radii."""
        return any(v != 0.0 for v in (self.longitudinal_slip_per_accel_s2_m, self.track_excess,
                                      self.track_excess_per_rad_s, self.icr_offset_m, self.radius_variation_sigma))

    @property
    def active(self) -> tuple[str, ...]:
        """The names of the effects switched on (the keys set away from their off value)."""
        off = {"radius_variation_tau_s", "gnss_correlated_tau_s"}  # correlation times switch nothing on
        return tuple(f.name for f in fields(self) if f.name not in off and getattr(self, f.name) != 0.0)


IDEAL = RealismConfig()


@dataclass(frozen=True)
class SimConfig:
    """The simulator's parameters (configs/sim/yape.yaml; presets in ``PRESETS``).

    realism: the effects where the world departs from the estimators' model
    (absent: none, the ideal world); transport: the transport delay per
    sensor (absent: every sensor on time).
    """

    clock: ClockConfig
    truth: TruthConfig
    encoders: EncodersSimConfig
    gyro: GyroSimConfig
    gnss: GnssSimConfig
    map_pose: MapPoseSimConfig
    T_map_enu: Transform2D
    datum: Datum
    path: str = ""
    realism: RealismConfig = IDEAL
    transport: dict[str, TransportConfig] = field(default_factory=dict, hash=False)

    _SECTIONS = {"clock": ClockConfig, "truth": TruthConfig, "encoders": EncodersSimConfig,
                 "gyro": GyroSimConfig, "gnss": GnssSimConfig, "map_pose": MapPoseSimConfig}

    def transport_of(self, sensor: str) -> TransportConfig:
        return self.transport.get(sensor, TransportConfig())

    @classmethod
    def from_mapping(cls, data: Any, where: str = "sim config") -> SimConfig:
        data = as_mapping(data, where)
        required = set(cls._SECTIONS) | {"frames"}
        check_keys(data, required | {"realism", "transport"}, required, where)
        sections: dict[str, Any] = {}
        for key, section_cls in cls._SECTIONS.items():
            obj = build_flat_dataclass(section_cls, data[key], f"{where}: {key}")
            _check_ranges(obj, f"{where}: {key}")
            sections[key] = obj
        if data.get("realism") is not None:
            realism = build_flat_dataclass(RealismConfig, data["realism"], f"{where}: realism")
            _check_ranges(realism, f"{where}: realism")
            sections["realism"] = realism
        if data.get("transport") is not None:
            transport = as_mapping(data["transport"], f"{where}: transport")
            check_keys(transport, set(SENSORS), set(), f"{where}: transport")
            sections["transport"] = {}
            for sensor, spec in transport.items():
                obj = build_flat_dataclass(TransportConfig, spec, f"{where}: transport.{sensor}")
                _check_ranges(obj, f"{where}: transport.{sensor}")
                sections["transport"][sensor] = obj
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


#: The built-in simulator presets (``locbench simulate --preset``, ``simulated_log(preset=...)``), by file.
PRESETS = {"ideal": "yape.yaml", "realistic": "realistic.yaml"}


def load_sim_config(path: str | Path | None = None) -> SimConfig:
    """Load a simulator config file (default: the built-in configs/sim/yape.yaml, the ideal preset).

    A file may ``include`` others (their top-level keys; a key set twice is an
    error), as configs/sim/realistic.yaml includes yape.yaml.
    """
    path = Path(path) if path is not None else builtin_config("sim", "yape.yaml")
    return SimConfig.from_mapping(load_yaml_with_includes(path), where=str(path))


def preset_config(preset: str) -> SimConfig:
    """The built-in preset "ideal" (configs/sim/yape.yaml) or "realistic" (configs/sim/realistic.yaml)."""
    if preset not in PRESETS:
        raise ConfigError(f"simulator preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    return load_sim_config(builtin_config("sim", PRESETS[preset]))
