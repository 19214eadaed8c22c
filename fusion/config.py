"""Typed robot and estimator configuration, built from plain mappings.

``RobotConfig.from_mapping(data, where=...)`` validates a nested mapping (as
read from YAML by ``compare.config``) strictly: unknown keys, wrong types,
missing required fields and impossible values raise ``ConfigError`` naming
the file and the dotted key. No YAML here: ``fusion`` depends on numpy and
scipy only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any

import numpy as np

from .errors import ConfigError
from .measurements import MEASUREMENT_KINDS, GyroModel, MeasurementModel
from .model import DiffDriveModel, ProcessNoise, RobotGeometry
from .state import (
    CALIBRATION_GROUPS,
    DEFAULT_CALIBRATION,
    GROUP_NAMES,
    STATE_DIM,
    STATE_NAMES,
    TRACK_NAME,
    StateLayout,
    calibration_groups,
)


def _where(where: str, key: str) -> str:
    return f"{where}: {key}" if where else key


def as_float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    return float(value)


def as_bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where} must be true or false, got {value!r}")
    return value


def as_mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {type(value).__name__}")
    return value


def check_keys(data: Mapping[str, Any], allowed: set[str], required: set[str], where: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; allowed: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(data))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")


def build_flat_dataclass(cls: type, data: Any, where: str, extra: Mapping[str, Any] | None = None,
                         optional: Iterable[str] | None = None):
    """Build a frozen dataclass whose fields are floats/bools from a mapping.

    Fields without defaults are required; ``optional`` (when given) names the
    only fields that may be left out (taking their defaults), so a config can
    require a field the class itself defaults. Values are type-checked; the
    dataclass's own ``__post_init__`` checks ranges, and its ConfigError is
    re-raised with ``where`` in front.
    """
    data = as_mapping(data, where)
    names = {f.name: f for f in fields(cls) if f.init}
    extra = dict(extra or {})
    allowed = set(names) - set(extra)
    required = {
        n for n, f in names.items() if n not in extra and f.default is MISSING and f.default_factory is MISSING
    }
    if optional is not None:
        required = allowed - set(optional)
    check_keys(data, allowed, required, where)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = names[name].default
        if isinstance(default, bool):
            kwargs[name] = as_bool(value, f"{where}.{name}")
        else:
            kwargs[name] = as_float(value, f"{where}.{name}")
    kwargs.update(extra)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


ROBUST_KERNELS = ("none", "gate", "huber", "cauchy")
# default widths k of the M-estimators, in whitened units (sigmas): the 95 %-efficiency constants
DEFAULT_ROBUST_K = {"huber": 1.345, "cauchy": 2.3849}


@dataclass(frozen=True)
class RobustLoss:
    """How a source's residuals are weighted (one config, honoured by every estimator).

    kernel: "none" (plain least squares, the paper's choice), "gate" (reject a
    measurement whose NIS exceeds the chi-square quantile ``probability``),
    "huber" or "cauchy" (M-estimators of width ``k`` in whitened units,
    sigmas; defaults ``DEFAULT_ROBUST_K``). Estimators apply it per
    measurement; one that cannot must refuse the config (fusion.capabilities).
    """

    kernel: str = "none"
    probability: float | None = None
    k: float | None = None

    def __post_init__(self) -> None:
        if self.kernel not in ROBUST_KERNELS:
            raise ConfigError(f"robust.kernel must be one of {', '.join(ROBUST_KERNELS)}, got {self.kernel!r}")
        if self.kernel == "gate":
            p = self.probability
            if p is None or not (math.isfinite(p) and 0.0 < p < 1.0):
                raise ConfigError(f"robust.probability of a gate must lie in (0, 1), got {p!r}")
        elif self.probability is not None:
            raise ConfigError(f"robust.probability applies to kernel gate only, not {self.kernel!r}")
        if self.kernel in DEFAULT_ROBUST_K:
            if self.k is None:
                object.__setattr__(self, "k", DEFAULT_ROBUST_K[self.kernel])
            elif not (math.isfinite(self.k) and self.k > 0.0):
                raise ConfigError(f"robust.k must be a positive width in sigmas, got {self.k!r}")
        elif self.k is not None:
            raise ConfigError(f"robust.k applies to kernels huber and cauchy only, not {self.kernel!r}")

    @property
    def width(self) -> float:
        """k of a huber or cauchy loss [sigmas] (``__post_init__`` sets it, its default when not given)."""
        if self.k is None:
            raise ConfigError(f"robust.k applies to kernels huber and cauchy only, not {self.kernel!r}")
        return float(self.k)

    def to_mapping(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kernel": self.kernel}
        if self.probability is not None:
            out["probability"] = float(self.probability)
        if self.k is not None:
            out["k"] = float(self.k)
        return out


NO_ROBUST_LOSS = RobustLoss()
# a source clock offset beyond this is a wrong key or unit (ms for s), not a latency
MAX_TIME_OFFSET_S = 10.0


@dataclass(frozen=True)
class SourceConfig:
    """One configured source: its name, measurement model, nominal rate, robust loss and time offset.

    robust: the residual weighting (``RobustLoss``; none by default, the
    paper's choice). gate_probability: the short form of
    ``RobustLoss("gate", probability)`` (e.g. 0.997); give one or the other.
    Estimators read ``loss``, which resolves the two. time_offset_s: seconds
    ADDED to this source's stamps (and its arrival times, shifted equally)
    before any estimator sees them; negative for a source whose stamps are
    late (e.g. an odometry twist averaged over a trailing window).
    ``locbench tune`` estimates it; the harness applies it once, when it
    prepares a log (``compare.harness.time_offsets``).
    """

    name: str
    model: MeasurementModel
    rate_hz: float | None = None
    gate_probability: float | None = None
    robust: RobustLoss = NO_ROBUST_LOSS
    time_offset_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_offset_s) and abs(self.time_offset_s) <= MAX_TIME_OFFSET_S):
            raise ConfigError(f"sources.{self.name}.time_offset_s must be a finite number of seconds within "
                              f"+-{MAX_TIME_OFFSET_S:g}, got {self.time_offset_s!r}")
        if self.gate_probability is not None:
            p = self.gate_probability
            if not (math.isfinite(p) and 0.0 < p < 1.0):
                raise ConfigError(f"sources.{self.name}.gate_probability must lie in (0, 1), got {p!r}")
            if self.robust.kernel != "none":
                raise ConfigError(f"sources.{self.name}: give gate_probability (the short form of a gate) or "
                                  f"robust, not both")

    @property
    def kind(self) -> str:
        return self.model.kind

    @property
    def loss(self) -> RobustLoss:
        """The robust loss in force: ``robust``, or the gate that ``gate_probability`` stands for."""
        if self.gate_probability is not None:
            return RobustLoss("gate", probability=self.gate_probability)
        return self.robust


# What an estimator does with a measurement whose stamp lies before the previous tick (it arrived late):
# fuse it now as if current, discard it, or place it at its stamp (the EKF replays its history; a
# smoother attaches it to the state at its stamp). None in the config: each estimator's own default.
LATE_POLICIES = ("apply", "drop", "replay")
# how far back a replay may reach [s]: covers the transport delays of GNSS receivers and map-based
# localizers (0.1 to 1 s) with a margin
DEFAULT_HISTORY_S = 2.0
#: Where the initial heading comes from when GNSS initializes the pose (``fusion.initialization``):
#: "fixes", the direction between the first fixes (the default), or "prior", the configured prior
#: (heading 0 rad, sigma ``initial_sigma.psi``; sigma pi = no heading prior at all).
INITIAL_HEADINGS = ("fixes", "prior")

# default prior sigma of the effective track, as a fraction of the nominal track width (see EstimatorSettings)
TRACK_SIGMA_FRACTION = 0.1


@dataclass(frozen=True)
class EstimatorSettings:
    """Settings every estimator shares.

    rate_hz: tick rate (paper: 60 Hz). late_measurements: what to do with a
    measurement that arrives after the tick its stamp belongs to, one of
    LATE_POLICIES, or None for each estimator's own default; history_s: how
    far back a replay may reach [s]. calibrate: the calibration groups
    estimated online, in canonical order, any subset of ("radii", "bias",
    "track"); the paper's choice is ("radii", "bias"), and () is its ablation
    (everything held at nominal). A group not listed is frozen at its nominal
    value; the effective track T is a state only when "track" is listed.
    initial_heading: one of INITIAL_HEADINGS, how the shared initializer sets
    the heading when GNSS gives the first pose. initial_sigma: (8,) standard deviations of the initial belief of the
    paper's states, in state units. initial_sigma_track_m: that of T [m];
    None means TRACK_SIGMA_FRACTION (10 %) of the nominal track width, which
    covers the few per cent by which a wheeled robot's effective track
    differs from the measured one (tyre contact patches, compliance) at
    3 sigma, while keeping T ten sigmas away from zero, where the yaw rate
    (wR RR - wL RL) / T is singular. A skid-steer robot whose effective
    track is ~2x the physical one should configure the nominal track near
    the effective one (or a larger sigma).
    """

    rate_hz: float = 60.0
    calibrate: tuple[str, ...] = DEFAULT_CALIBRATION
    initial_sigma: np.ndarray = field(
        default_factory=lambda: np.array([10.0, 10.0, math.pi, 1.0, 1.0, 0.005, 0.005, 0.01])
    )
    initial_sigma_track_m: float | None = None
    late_measurements: str | None = None
    history_s: float = DEFAULT_HISTORY_S
    initial_heading: str = "fixes"

    def __post_init__(self) -> None:
        if self.initial_heading not in INITIAL_HEADINGS:
            raise ConfigError(f"estimator.initial_heading must be one of {', '.join(INITIAL_HEADINGS)}, "
                              f"got {self.initial_heading!r}")
        if self.late_measurements is not None and self.late_measurements not in LATE_POLICIES:
            raise ConfigError(f"estimator.late_measurements must be one of {', '.join(LATE_POLICIES)}, "
                              f"got {self.late_measurements!r}")
        if not (math.isfinite(self.history_s) and self.history_s > 0):
            raise ConfigError(f"estimator.history_s must be a positive number of seconds, got {self.history_s!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ConfigError(f"estimator.rate_hz must be positive, got {self.rate_hz!r}")
        object.__setattr__(self, "calibrate", calibration_groups(self.calibrate, "estimator.calibrate"))
        sigma = np.asarray(self.initial_sigma, dtype=float)
        if sigma.shape != (STATE_DIM,) or not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
            raise ConfigError("estimator.initial_sigma must give 8 positive finite standard deviations")
        track = self.initial_sigma_track_m
        if track is not None and not (math.isfinite(track) and track > 0):
            raise ConfigError(f"estimator.initial_sigma.T must be a positive standard deviation [m], got {track!r}")

    @property
    def calibration(self) -> bool:
        """True when any calibration group is estimated online (the short form ``estimator.calibration``)."""
        return bool(self.calibrate)

    @property
    def layout(self) -> StateLayout:
        """The state layout these groups need (9 states with the track, else the paper's 8)."""
        return StateLayout.for_groups(self.calibrate)

    @property
    def tick_s(self) -> float:
        return 1.0 / self.rate_hz

    def track_sigma_m(self, track_width_m: float) -> float:
        """The prior sigma of T [m] for a nominal track width [m]."""
        if self.initial_sigma_track_m is not None:
            return float(self.initial_sigma_track_m)
        return TRACK_SIGMA_FRACTION * float(track_width_m)

    def to_mapping(self) -> dict[str, Any]:
        """The ``estimator`` section of a robot config that loads back to these settings."""
        sigma = dict(zip(STATE_NAMES, np.asarray(self.initial_sigma, dtype=float).tolist()))
        if self.initial_sigma_track_m is not None:
            sigma[TRACK_NAME] = float(self.initial_sigma_track_m)
        out: dict[str, Any] = {"rate_hz": float(self.rate_hz), "calibrate": list(self.calibrate),
                               "initial_sigma": sigma, "history_s": float(self.history_s)}
        if self.late_measurements is not None:
            out["late_measurements"] = self.late_measurements
        if self.initial_heading != "fixes":
            out["initial_heading"] = self.initial_heading
        return out


# A ground robot faster than this is outside what locbench models; the default wheel-speed limit
# (when the robot config states none) is this speed over the smaller nominal wheel radius.
DEFAULT_MAX_SPEED_M_S = 10.0


@dataclass(frozen=True)
class LogLimits:
    """What a robot's log may hold and a run may cover (the robot config's optional ``limits`` section).

    Log readers drop a sample beyond them, with a count in the warning and in
    ``Log.metadata["dropped"]`` (as they drop NaN), and reject a whole topic
    when more than ``max_dropped_fraction`` of its messages are out of range;
    the harness refuses a tick rate or a log span beyond them. Every key has
    a default (below), because each is a bound on what is physically
    possible, not a property the estimators use:

    - max_wheel_speed_rad_s: the fastest the robot's wheels turn [rad/s];
      None: ``DEFAULT_MAX_SPEED_M_S`` over the smaller nominal radius.
    - wheel_speed_factor: a wheel speed beyond this multiple of the maximum
      is dropped (the margin covers spinning wheels and encoder noise).
    - gyro_range_rad_s: the gyro's full scale [rad/s]: a larger yaw rate is
      not a reading (default 2000 deg/s, the widest range of common MEMS gyros).
    - quaternion_norm_tolerance: an orientation whose quaternion norm differs
      from 1 by more is not a rotation (an all-zero quaternion, a garbled message).
    - max_position_m: |x| or |y| of a position beyond this [m], in the working
      frame, is dropped (a local planar frame spans kilometres, not thousands of them).
    - max_stamp_offset_s: a message whose header stamp differs from its bag
      record time by more than this [s], beyond the topic's typical offset, is
      an isolated far-off stamp (a zero stamp, a clock glitch): dropped and counted.
    - max_dropped_fraction: more than this fraction of a topic out of range
      -> the topic is implausible (wrong units, wrong field): LogError.
    - min_rate_hz, max_rate_hz: the band of tick rates [Hz] an estimator may run at.
    - max_span_s: the longest log span [s] a run may cover (a day; split longer logs).
    - max_ticks: the most ticks a run may have (each stores an estimate and its
      covariance, about 0.6 kB: 1e7 ticks hold about 6 GB).
    """

    max_wheel_speed_rad_s: float | None = None
    wheel_speed_factor: float = 3.0
    gyro_range_rad_s: float = 34.9
    quaternion_norm_tolerance: float = 0.01
    max_position_m: float = 1.0e5
    max_stamp_offset_s: float = 60.0
    max_dropped_fraction: float = 0.5
    min_rate_hz: float = 1.0
    max_rate_hz: float = 1000.0
    max_span_s: float = 86400.0
    max_ticks: float = 1.0e7

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "max_wheel_speed_rad_s":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"limits.{f.name} must be a positive number, got {value!r}")
        if not self.max_dropped_fraction <= 1.0:
            raise ConfigError(f"limits.max_dropped_fraction must lie in (0, 1], got {self.max_dropped_fraction!r}")
        if not self.wheel_speed_factor >= 1.0:
            raise ConfigError(f"limits.wheel_speed_factor must be at least 1, got {self.wheel_speed_factor!r}")
        if not self.min_rate_hz < self.max_rate_hz:
            raise ConfigError(f"limits.min_rate_hz ({self.min_rate_hz!r}) must be below max_rate_hz "
                              f"({self.max_rate_hz!r})")

    def wheel_speed_limit_rad_s(self, geometry: RobotGeometry) -> float:
        """The largest plausible wheel speed [rad/s]: the factor times the stated (or default) maximum."""
        top = self.max_wheel_speed_rad_s
        if top is None:
            top = DEFAULT_MAX_SPEED_M_S / min(geometry.wheel_radius_right_m, geometry.wheel_radius_left_m)
        return self.wheel_speed_factor * top

    def check_rate(self, rate_hz: float, where: str = "estimator.rate_hz") -> float:
        """rate_hz if it lies in [min_rate_hz, max_rate_hz], else ConfigError."""
        if not (math.isfinite(rate_hz) and self.min_rate_hz <= rate_hz <= self.max_rate_hz):
            raise ConfigError(f"{where} {rate_hz:g} Hz is outside the sane band {self.min_rate_hz:g} to "
                              f"{self.max_rate_hz:g} Hz (limits.min_rate_hz / limits.max_rate_hz)")
        return rate_hz

    def to_mapping(self) -> dict[str, Any]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self) if getattr(self, f.name) is not None}


DEFAULT_LOG_LIMITS = LogLimits()


@dataclass(frozen=True)
class Transform2D:
    """A planar rigid transform target <- source: p_target = R(yaw) p_source + [x, y]."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0

    @property
    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s], [s, c]])

    @property
    def translation(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (N, 2) or (2,) points."""
        return np.asarray(points) @ self.rotation.T + self.translation

    def inverse(self) -> Transform2D:
        t = -self.rotation.T @ self.translation
        return Transform2D(float(t[0]), float(t[1]), -self.yaw_rad)


@dataclass(frozen=True)
class RobotConfig:
    """Everything an estimator needs to know about a robot and its sources.

    ``T_work_enu`` maps GNSS ENU positions into the working frame of the
    estimators (the map frame when a map-based localizer is fused; the
    identity otherwise); ``locbench align`` estimates it.
    """

    name: str
    geometry: RobotGeometry
    process_noise: ProcessNoise
    estimator: EstimatorSettings
    sources: dict[str, SourceConfig]
    T_work_enu: Transform2D = field(default_factory=Transform2D)
    limits: LogLimits = DEFAULT_LOG_LIMITS

    def __post_init__(self) -> None:
        self.limits.check_rate(self.estimator.rate_hz)

    @property
    def calibrate(self) -> tuple[str, ...]:
        """The calibration groups estimated online (canonical order; see ``EstimatorSettings``)."""
        return self.estimator.calibrate

    @property
    def layout(self) -> StateLayout:
        """The state layout of this robot's estimators (with T only when the track is calibrated)."""
        return self.estimator.layout

    @property
    def frozen_states(self) -> np.ndarray:
        """Indices of the layout's calibration states held at nominal (the groups not calibrated)."""
        return self.layout.frozen(self.calibrate)

    @property
    def model(self) -> DiffDriveModel:
        """The shared model for this robot, in its state layout.

        A calibration group that is not estimated holds fixed parameters,
        not random walks: its states' spectral densities are zero (with
        calibration off, the paper's ablation, the radii and the bias).
        """
        noise = self.process_noise
        frozen = [g for g in GROUP_NAMES if g not in self.calibrate]
        if frozen:
            noise = replace(noise, **{_STATE_NAME[i]: 0.0 for g in frozen for i in CALIBRATION_GROUPS[g]})
        return DiffDriveModel(self.geometry, noise, self.layout)

    def with_sources(self, names) -> RobotConfig:
        """A copy that keeps only the named sources (in the given order)."""
        missing = [n for n in names if n not in self.sources]
        if missing:
            raise ConfigError(f"unknown source(s) {', '.join(missing)}; configured: {', '.join(self.sources)}")
        return _replace(self, sources={n: self.sources[n] for n in names})

    def with_calibration(self, calibrate: bool | Iterable[str]) -> RobotConfig:
        """A copy estimating these calibration groups: True = the paper's (radii, bias), False = none,
        or an iterable of group names (ConfigError for an unknown or repeated one)."""
        if isinstance(calibrate, (bool, np.bool_)):
            groups = DEFAULT_CALIBRATION if calibrate else ()
        else:
            groups = calibration_groups(calibrate, "calibrate")
        return _replace(self, estimator=_replace(self.estimator, calibrate=groups))

    def without_track_state(self) -> RobotConfig:
        """A copy in the paper's 8-state layout: the track, if calibrated, held at the geometry's width
        (the other groups as they are). For estimators that estimate no calibration (the references)."""
        if not self.layout.track:
            return self
        return self.with_calibration([g for g in self.calibrate if g != "track"])

    def with_rate(self, rate_hz: float) -> RobotConfig:
        return _replace(self, estimator=_replace(self.estimator, rate_hz=float(rate_hz)))

    @classmethod
    def from_mapping(cls, data: Any, where: str = "") -> RobotConfig:
        """Validate and build from a nested mapping (see configs/robots/yape.yaml)."""
        data = as_mapping(data, where or "robot config")
        check_keys(
            data,
            {"name", "geometry", "process_noise", "estimator", "sources", "frames", "limits"},
            {"name", "geometry", "process_noise", "sources"},
            where or "robot config",
        )
        name = data["name"]
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{_where(where, 'name')} must be a non-empty string")
        geometry = build_flat_dataclass(RobotGeometry, data["geometry"], _where(where, "geometry"),
                                        optional=OPTIONAL_KEYS["geometry"])
        estimator = _estimator_from_mapping(data.get("estimator", {}), _where(where, "estimator"))
        process_noise = build_flat_dataclass(ProcessNoise, data["process_noise"], _where(where, "process_noise"),
                                             optional=OPTIONAL_KEYS["process_noise"])
        limits = DEFAULT_LOG_LIMITS
        if "limits" in data:
            limits = _limits_from_mapping(data["limits"], _where(where, "limits"))
        sources_map = as_mapping(data["sources"], _where(where, "sources"))
        if not sources_map:
            raise ConfigError(f"{_where(where, 'sources')} must name at least one source")
        sources = {
            str(src_name): _source_from_mapping(str(src_name), spec, geometry, _where(where, f"sources.{src_name}"))
            for src_name, spec in sources_map.items()
        }
        T_work_enu = Transform2D()
        if "frames" in data:
            frames = as_mapping(data["frames"], _where(where, "frames"))
            check_keys(frames, {"T_work_enu"}, set(), _where(where, "frames"))
            if "T_work_enu" in frames:
                T_work_enu = build_flat_dataclass(Transform2D, frames["T_work_enu"], _where(where, "frames.T_work_enu"))
        try:
            return cls(name, geometry, process_noise, estimator, sources, T_work_enu, limits)
        except ConfigError as exc:
            raise ConfigError(f"{where or 'robot config'}: {exc}") from None


def _replace(obj, **changes):
    return replace(obj, **changes)


#: The only keys of a robot config's numeric sections that may be left out, each with a default
#: documented where it is defined: the nominal gyro bias (0, the neutral start of its online
#: estimate), the track's process noise (used only when the track is calibrated; its default is
#: derived in ``fusion.model.ProcessNoise``), and every limit
#: (bounds of the physically possible, ``LogLimits``). Everything else that describes the robot
#: or its sensors' noise must be given: a silent default there is a silently wrong estimator.
OPTIONAL_KEYS: dict[str, tuple[str, ...]] = {
    "geometry": ("gyro_bias_rad_s",),
    "process_noise": (TRACK_NAME,),
    "source": (),
}


def _limits_from_mapping(data: Any, where: str) -> LogLimits:
    data = as_mapping(data, where)
    names = [f.name for f in fields(LogLimits)]
    check_keys(data, set(names), set(), where)
    kwargs = {k: as_float(v, f"{where}.{k}") for k, v in data.items() if v is not None}
    try:
        return LogLimits(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


_STATE_NAME = {i: name for i, name in enumerate((*STATE_NAMES, TRACK_NAME))}


def _estimator_from_mapping(data: Any, where: str) -> EstimatorSettings:
    data = as_mapping(data, where)
    check_keys(data, {"rate_hz", "calibration", "calibrate", "initial_sigma", "late_measurements", "history_s",
                      "initial_heading"}, set(), where)
    kwargs: dict[str, Any] = {}
    if "initial_heading" in data:
        heading = data["initial_heading"]
        if heading not in INITIAL_HEADINGS:
            raise ConfigError(f"{where}.initial_heading must be one of {', '.join(INITIAL_HEADINGS)}, got {heading!r}")
        kwargs["initial_heading"] = heading
    if "late_measurements" in data:
        policy = data["late_measurements"]
        if policy not in LATE_POLICIES:
            raise ConfigError(f"{where}.late_measurements must be one of {', '.join(LATE_POLICIES)}, got {policy!r}")
        kwargs["late_measurements"] = policy
    if "history_s" in data:
        kwargs["history_s"] = as_float(data["history_s"], f"{where}.history_s")
    if "rate_hz" in data:
        kwargs["rate_hz"] = as_float(data["rate_hz"], f"{where}.rate_hz")
    if "calibration" in data and "calibrate" in data:
        raise ConfigError(f"{where}: give either calibrate (a list of groups) or calibration (true/false), not both")
    if "calibration" in data:  # the short form: true = the paper's radii and bias, false = none
        kwargs["calibrate"] = DEFAULT_CALIBRATION if as_bool(data["calibration"], f"{where}.calibration") else ()
    if "calibrate" in data:
        value = data["calibrate"]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}.calibrate must be a list of calibration groups "
                              f"(any of {', '.join(GROUP_NAMES)}), got {value!r}")
        kwargs["calibrate"] = calibration_groups(value, f"{where}.calibrate")
    if "initial_sigma" in data:
        sig = as_mapping(data["initial_sigma"], f"{where}.initial_sigma")
        check_keys(sig, {*STATE_NAMES, TRACK_NAME}, set(), f"{where}.initial_sigma")
        values = EstimatorSettings().initial_sigma.copy()
        for key, value in sig.items():
            v = as_float(value, f"{where}.initial_sigma.{key}")
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{where}.initial_sigma.{key} must be a positive standard deviation, got {v!r}")
            if key == TRACK_NAME:
                kwargs["initial_sigma_track_m"] = v
            else:
                values[STATE_NAMES.index(key)] = v
        kwargs["initial_sigma"] = values
    try:
        return EstimatorSettings(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _source_from_mapping(name: str, spec: Any, geometry: RobotGeometry, where: str) -> SourceConfig:
    spec = dict(as_mapping(spec, where))
    if "kind" not in spec:
        raise ConfigError(f"{where}: missing required key kind (one of {', '.join(MEASUREMENT_KINDS)})")
    kind = spec.pop("kind")
    if kind not in MEASUREMENT_KINDS:
        raise ConfigError(f"{where}.kind: unknown source kind {kind!r}; known: {', '.join(MEASUREMENT_KINDS)}")
    rate_hz = spec.pop("rate_hz", None)
    if rate_hz is not None:
        rate_hz = as_float(rate_hz, f"{where}.rate_hz")
        if rate_hz <= 0:
            raise ConfigError(f"{where}.rate_hz must be positive, got {rate_hz!r}")
    gate = spec.pop("gate_probability", None)
    if gate is not None:
        gate = as_float(gate, f"{where}.gate_probability")
        if not 0.0 < gate < 1.0:
            raise ConfigError(f"{where}.gate_probability must lie in (0, 1), got {gate!r}")
    time_offset_s = as_float(spec.pop("time_offset_s", 0.0), f"{where}.time_offset_s")
    if not (math.isfinite(time_offset_s) and abs(time_offset_s) <= MAX_TIME_OFFSET_S):
        raise ConfigError(f"{where}.time_offset_s must be a finite number of seconds within "
                          f"+-{MAX_TIME_OFFSET_S:g}, got {time_offset_s!r}")
    robust = NO_ROBUST_LOSS
    if "robust" in spec:
        if gate is not None:
            raise ConfigError(f"{where}: give gate_probability (the short form of a gate) or robust, not both")
        robust = _robust_from_mapping(spec.pop("robust"), f"{where}.robust")
    cls = MEASUREMENT_KINDS[kind]
    extra = {"track_width_m": geometry.track_width_m} if cls is GyroModel else None
    model = build_flat_dataclass(cls, spec, where, extra=extra, optional=OPTIONAL_KEYS["source"])
    return SourceConfig(name=name, model=model, rate_hz=rate_hz, gate_probability=gate, robust=robust,
                        time_offset_s=time_offset_s)


def _robust_from_mapping(data: Any, where: str) -> RobustLoss:
    data = as_mapping(data, where)
    check_keys(data, {"kernel", "probability", "k"}, {"kernel"}, where)
    kernel = data["kernel"]
    if kernel not in ROBUST_KERNELS:
        raise ConfigError(f"{where}.kernel must be one of {', '.join(ROBUST_KERNELS)}, got {kernel!r}")
    probability = as_float(data["probability"], f"{where}.probability") if "probability" in data else None
    k = as_float(data["k"], f"{where}.k") if "k" in data else None
    try:
        return RobustLoss(kernel, probability=probability, k=k)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
