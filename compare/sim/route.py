"""The simulated robot's routes: commanded body twists with acceleration limits, integrated exactly.

A ``Route`` is a start pose and a list of ``Segment``s (hold a twist for a
duration); ``commanded_twist`` turns it into rate-limited (v, yaw rate) per
integration step and ``integrate_arcs`` integrates piecewise-constant twists
exactly (arcs). ``ROUTES`` holds the main and the mapping runs; ``long_route``
the laps of the "long" run (soak tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusion.errors import LogError

RUNS = ("main", "mapping", "long")
#: Default length [s] of the "long" run (the main route driven again and again, for soak tests).
LONG_RUN_DEFAULT_S = 3600.0
#: Default lap length [s] of the "long" run (the main route, then standing until the lap ends).
LONG_RUN_LAP_S = 600.0


@dataclass(frozen=True)
class Segment:
    """Hold a commanded body twist (v [m/s], yaw rate [rad/s]) for duration_s (rate limits smooth the changes)."""

    duration_s: float
    v_m_s: float
    yaw_rate_rad_s: float
    label: str = ""


def stop(duration_s: float) -> Segment:
    return Segment(duration_s, 0.0, 0.0, "stop")


def straight(length_m: float, v_m_s: float = 0.55) -> Segment:
    return Segment(length_m / v_m_s, v_m_s, 0.0, "straight")


def arc(radius_m: float, angle_deg: float, v_m_s: float = 0.5) -> Segment:
    """Left (positive angle) or right arc of the given radius."""
    angle = math.radians(abs(angle_deg))
    return Segment(radius_m * angle / v_m_s, v_m_s, math.copysign(v_m_s / radius_m, angle_deg), "arc")


def turn(angle_deg: float, rate_rad_s: float = 0.5) -> Segment:
    """In-place turn (positive: left)."""
    return Segment(math.radians(abs(angle_deg)) / rate_rad_s, 0.0, math.copysign(rate_rad_s, angle_deg), "turn")


@dataclass(frozen=True)
class Route:
    """Start pose [X, Y, psi] in the map frame and the commanded segments."""

    start: tuple[float, float, float]
    segments: tuple[Segment, ...]

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)


# A courtyard-and-sidewalk tour: a standing start and a long first straight (so a
# GNSS-only filter finds its heading), arcs, in-place turns and stops; the
# paper's GNSS outage t = [220, 350] s covers ~70 m of it.
MAIN_ROUTE = Route(
    start=(3.0, -2.0, 0.4),
    segments=(
        stop(2.0), straight(8.0, 0.55), arc(6.0, 90, 0.5), straight(15.0, 0.6), stop(3.0), turn(-90, 0.5),
        straight(10.0, 0.5), arc(10.0, -45, 0.6), straight(12.0, 0.65), stop(4.0), turn(180, 0.6),
        straight(12.0, 0.45), arc(5.0, 120, 0.45), straight(10.0, 0.6), stop(3.0), turn(-60, 0.5),
        straight(6.0, 0.55), arc(8.0, -70, 0.55),
        straight(20.0, 0.6), arc(12.0, 60, 0.6), straight(10.0, 0.65), turn(90, 0.5),
        straight(12.0, 0.55), arc(7.0, -90, 0.5), stop(3.0),
        straight(10.0, 0.5), arc(6.0, 90, 0.45), straight(12.0, 0.5), stop(8.0),
    ),
)

# The mapping run: another part of the same site, ~120 s, GNSS and map pose good throughout.
MAPPING_ROUTE = Route(
    start=(-20.0, 25.0, -1.2),
    segments=(
        stop(2.0), straight(10.0, 0.55), arc(8.0, 90, 0.5), straight(12.0, 0.6), stop(2.0), turn(90, 0.5),
        straight(8.0, 0.5), arc(6.0, -90, 0.5), straight(8.0, 0.55), stop(3.0),
    ),
)

ROUTES = {"main": MAIN_ROUTE, "mapping": MAPPING_ROUTE}


#: the shortest lap of the long run [s]: 10 s of driving and 10 s standing
MIN_LAP_S = 20.0


def long_route(duration_s: float = LONG_RUN_DEFAULT_S, lap_s: float = LONG_RUN_LAP_S) -> Route:
    """Laps of exactly lap_s seconds of command for at least duration_s: each lap drives the main route
    (cut to lap_s - 10 s when longer) and then stands until the lap's end.

    Equal laps make equal windows of a soak test comparable (same manoeuvres,
    same sensor mix). The "long" run crops the commanded twist to exactly
    duration_s; same sensors, GNSS good throughout (no covered area).
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise LogError(f"long run: duration must be a positive number of seconds, got {duration_s!r}")
    if not (math.isfinite(lap_s) and lap_s >= MIN_LAP_S):
        raise LogError(f"long run: a lap must last at least {MIN_LAP_S:g} s, got {lap_s!r}")
    drive_s = min(MAIN_ROUTE.duration_s, lap_s - 10.0)
    lap: list[Segment] = []
    used = 0.0
    for seg in MAIN_ROUTE.segments:
        if used + seg.duration_s > drive_s:
            if drive_s - used > 0:
                lap.append(Segment(drive_s - used, seg.v_m_s, seg.yaw_rate_rad_s, seg.label))
            used = drive_s
            break
        lap.append(seg)
        used += seg.duration_s
    lap.append(stop(lap_s - used))
    laps = max(1, math.ceil(duration_s / lap_s))
    return Route(start=MAIN_ROUTE.start, segments=tuple(lap) * laps)


def commanded_twist(route: Route, rate_hz: float, max_accel: float, max_yaw_accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Rate-limited commanded (v, yaw rate) per integration step, each (N,), held over [t_i, t_i+1)."""
    dt = 1.0 / rate_hz
    v_parts, r_parts = [], []
    v0 = r0 = 0.0
    for seg in route.segments:
        n = int(round(seg.duration_s * rate_hz))
        if n <= 0:
            continue
        tk = dt * np.arange(n)
        v = v0 + np.sign(seg.v_m_s - v0) * np.minimum(max_accel * tk, abs(seg.v_m_s - v0))
        r = r0 + np.sign(seg.yaw_rate_rad_s - r0) * np.minimum(max_yaw_accel * tk, abs(seg.yaw_rate_rad_s - r0))
        v_parts.append(v)
        r_parts.append(r)
        v0 = float(v0 + np.sign(seg.v_m_s - v0) * min(max_accel * n * dt, abs(seg.v_m_s - v0)))
        r0 = float(r0 + np.sign(seg.yaw_rate_rad_s - r0) * min(max_yaw_accel * n * dt, abs(seg.yaw_rate_rad_s - r0)))
    return np.concatenate(v_parts), np.concatenate(r_parts)


def integrate_arcs(start: tuple[float, float, float], v: np.ndarray, r: np.ndarray, dt: float,
                   v_lat: np.ndarray | None = None) -> np.ndarray:
    """Exact integration of piecewise-constant twists: (N+1, 3) poses [X, Y, psi (unwrapped)].

    v, r: (N,) forward speed [m/s] and yaw rate [rad/s] held over each step;
    v_lat: (N,) optional lateral (leftward) body velocity [m/s] (a sliding robot).
    """
    psi = start[2] + np.concatenate([[0.0], np.cumsum(r * dt)])
    half = 0.5 * r * dt
    chord = v * dt * np.sinc(half / np.pi)  # 2 v/r sin(r dt / 2), exact also for r = 0
    heading = psi[:-1] + half
    c, s = np.cos(heading), np.sin(heading)
    if v_lat is None:
        dx, dy = chord * c, chord * s
    else:  # the body velocity (v, v_lat) rotates with the heading exactly as the forward one does
        side = v_lat * dt * np.sinc(half / np.pi)
        dx, dy = chord * c - side * s, chord * s + side * c
    x = start[0] + np.concatenate([[0.0], np.cumsum(dx)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(dy)])
    return np.column_stack([x, y, psi])
