"""What any constant calibration could buy on a log: the hindsight bound behind a calibration target.

An estimator of constant calibration states can at best learn the constant
radii, gyro bias and track that suit the log. This module runs the EKF with
calibration off and the nominal geometry replaced by each point of a grid of
constant values (a gyro-bias offset [rad/s], a common radius scale, a
right/left radius asymmetry, a track scale), on the sliding outage windows
the report scores (``compare.studies.windows``), and gives each point's
drift ratio to the committed nominal, window by window.

The best point is picked with hindsight on the scored windows themselves, so
it is a bound, not a tuning, and no config may take its values: if no point
reaches a target median ratio, no estimator of constant calibration states
can reach it either, and what the outage drift is made of lies elsewhere
(the heading when the outage starts, effects that vary in time).
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from compare.log import Log
from compare.studies.windows import WindowSpec, sliding_window_drift
from fusion.config import RobotConfig
from fusion.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BoundGrid:
    """The constant values tried: every combination of the four axes (each must hold the identity value)."""

    bias_offsets_rad_s: tuple[float, ...] = (-6e-4, -4.5e-4, -3e-4, -1.5e-4, 0.0, 1.5e-4, 3e-4, 4.5e-4, 6e-4)
    radius_scales: tuple[float, ...] = (0.99, 1.0, 1.01)
    radius_asymmetries: tuple[float, ...] = (-0.005, 0.0, 0.005)
    track_scales: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        axes = {"bias_offsets_rad_s": (self.bias_offsets_rad_s, 0.0), "radius_scales": (self.radius_scales, 1.0),
                "radius_asymmetries": (self.radius_asymmetries, 0.0), "track_scales": (self.track_scales, 1.0)}
        for name, (values, identity) in axes.items():
            values = tuple(float(v) for v in values)
            if not values or not all(np.isfinite(values)):
                raise ConfigError(f"calibration bound: {name} must be finite numbers, got {values!r}")
            if identity not in values:
                raise ConfigError(f"calibration bound: {name} must hold the nominal's {identity:g} (the ratios' "
                                  f"denominator), got {values!r}")
            object.__setattr__(self, name, values)
        for name, values in (("radius_scales", self.radius_scales), ("track_scales", self.track_scales)):
            if min(values) <= 0.0:
                raise ConfigError(f"calibration bound: {name} must be positive, got {values!r}")
        if max(abs(a) for a in self.radius_asymmetries) >= 1.0:
            raise ConfigError(f"calibration bound: radius_asymmetries must lie in (-1, 1), got "
                              f"{self.radius_asymmetries!r}")

    def for_robot(self, robot: RobotConfig) -> BoundGrid:
        """This grid, its bias axis reduced to the nominal when ``robot`` has no gyro (nothing reads the bias:
        every offset would repeat the nominal's runs)."""
        if any(src.kind == "gyro" for src in robot.sources.values()) or self.bias_offsets_rad_s == (0.0,):
            return self
        logger.info("calibration bound: %s has no gyro; the bias offsets are not run", robot.name)
        return replace(self, bias_offsets_rad_s=(0.0,))

    def points(self) -> list[tuple[float, float, float, float]]:
        """(bias offset, radius scale, asymmetry, track scale) of every grid point, the nominal's first."""
        nominal = (0.0, 1.0, 0.0, 1.0)
        rest = [p for p in itertools.product(self.bias_offsets_rad_s, self.radius_scales, self.radius_asymmetries,
                                             self.track_scales) if p != nominal]
        return [nominal, *rest]


def geometry_variant(robot: RobotConfig, bias_offset_rad_s: float, radius_scale: float, asymmetry: float,
                     track_scale: float) -> RobotConfig:
    """``robot`` with its nominal geometry moved to one grid point (right radius scaled by (1 + asymmetry),
    left by (1 - asymmetry)), through the config mapping so every source that reads the geometry follows."""
    from compare.io.config import robot_config_mapping

    data = robot_config_mapping(robot)
    g = data["geometry"]
    g["gyro_bias_rad_s"] = float(g.get("gyro_bias_rad_s", 0.0)) + bias_offset_rad_s
    g["wheel_radius_right_m"] = g["wheel_radius_right_m"] * radius_scale * (1.0 + asymmetry)
    g["wheel_radius_left_m"] = g["wheel_radius_left_m"] * radius_scale * (1.0 - asymmetry)
    g["track_width_m"] = g["track_width_m"] * track_scale
    return RobotConfig.from_mapping(data, where=f"{robot.name} (calibration bound variant)")


@dataclass(frozen=True)
class BoundPoint:
    """One grid point and its drift ratio to the nominal: statistics over all windows, those starting
    before the tuning end and those at or after it (``None`` where there are no windows)."""

    bias_offset_rad_s: float
    radius_scale: float
    asymmetry: float
    track_scale: float
    drift_m: tuple[float | None, ...]
    ratio_median: float | None
    ratio_inside_tuning: float | None
    ratio_after_tuning: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"bias_offset_rad_s": self.bias_offset_rad_s, "radius_scale": self.radius_scale,
                "asymmetry": self.asymmetry, "track_scale": self.track_scale, "drift_m": list(self.drift_m),
                "ratio_median": self.ratio_median, "ratio_inside_tuning": self.ratio_inside_tuning,
                "ratio_after_tuning": self.ratio_after_tuning}


@dataclass(frozen=True)
class CalibrationBound:
    """Every grid point's ratios on the same windows (starts_s), the nominal's drifts, and the best point."""

    log: str
    spec: WindowSpec
    starts_s: tuple[float, ...]
    nominal_drift_m: tuple[float | None, ...]
    points: tuple[BoundPoint, ...]

    @property
    def best(self) -> BoundPoint | None:
        scored = [p for p in self.points if p.ratio_median is not None]
        return min(scored, key=lambda p: p.ratio_median) if scored else None

    def to_dict(self) -> dict[str, Any]:
        best = self.best
        return {"log": self.log, "outage_s": self.spec.duration_s, "step_s": self.spec.step_s,
                "tuning_end_s": self.spec.tuning_end_s, "starts_s": list(self.starts_s),
                "nominal_drift_m": list(self.nominal_drift_m), "points": [p.to_dict() for p in self.points],
                "best": None if best is None else best.to_dict()}


def _median_ratio(drift: Sequence[float | None], nominal: Sequence[float | None], keep: Sequence[bool]
                  ) -> float | None:
    r = [d / n for d, n, k in zip(drift, nominal, keep, strict=True) if k and d is not None and n]
    return float(np.median(r)) if r else None


#: what the grid's worker processes read: set before they fork, so they inherit the opened log unpickled
_SHARED: dict[str, Any] = {}


def _point_drifts(point: tuple[float, float, float, float]) -> dict[float, float | None]:
    """{window start [s]: drift [m]} of one grid point, calibration off (the settings from ``_SHARED``)."""
    s = _SHARED
    variant = geometry_variant(s["robot"], *point)
    drifts = sliding_window_drift(s["log"], variant, [s["estimator"]], [()], s["spec"], topic_map=s["topic_map"])
    return {d.start_s: d.drift_m for d in drifts}


def calibration_bound(log: str | Log, robot: RobotConfig, spec: WindowSpec, grid: BoundGrid = BoundGrid(), *,
                      estimator: str = "ekf", topic_map=None, workers: int = 1, progress=None) -> CalibrationBound:
    """Run the grid of the module docstring on ``log``'s sliding windows (calibration off at every point; no
    bias offsets without a gyro; ``workers`` processes share the points; ``progress(done, total, label)`` after
    each point)."""
    from compare.harness.comparison import open_group_log
    from compare.harness.executors import check_workers, run_in_processes

    check_workers(workers)
    opened = open_group_log(log, robot, topic_map)
    points = grid.for_robot(robot).points()
    _SHARED.update(log=opened, robot=robot, spec=spec, estimator=estimator, topic_map=topic_map)
    results: list[dict[float, float | None] | None] = [None] * len(points)
    try:
        if workers > 1 and len(points) > 1 and "fork" in multiprocessing.get_all_start_methods():
            done = run_in_processes(_point_drifts, points, workers, start="fork", single_threaded=False)
        else:
            done = ((i, _point_drifts(p)) for i, p in enumerate(points))
        for k, (i, by_start) in enumerate(done, start=1):
            results[i] = by_start
            if progress is not None:
                progress(k, len(points), f"calibration bound {opened.name}")
    finally:
        _SHARED.clear()
    by_point = [r for r in results if r is not None]
    if len(by_point) != len(points):  # run_in_processes yields every job or raises: a bug otherwise
        raise RuntimeError(f"calibration bound: {len(points) - len(by_point)} grid points returned nothing")
    starts = sorted(by_point[0])  # never empty: sliding_window_drift refuses a log without a window
    nominal = tuple(by_point[0].get(s) for s in starts)
    inside = [s < spec.tuning_end_s for s in starts]
    after = [not k for k in inside]
    scored = []
    for point, by_start in zip(points, by_point, strict=True):
        drift = tuple(by_start.get(s) for s in starts)
        scored.append(BoundPoint(*point, drift_m=drift,
                                 ratio_median=_median_ratio(drift, nominal, [True] * len(starts)),
                                 ratio_inside_tuning=_median_ratio(drift, nominal, inside),
                                 ratio_after_tuning=_median_ratio(drift, nominal, after)))
    logger.info("calibration bound on %s: %d points, %d windows", opened.name, len(points), len(starts))
    return CalibrationBound(opened.name, spec, tuple(starts), nominal, tuple(scored))
