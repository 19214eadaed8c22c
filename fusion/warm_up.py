"""A tiny drive that reaches every compiled kernel of an estimator, stepped before any step is timed.

numba compiles a kernel (or loads its cached machine code) at its first call:
seconds on a cold cache, which must never land inside a step statistic. The
first ticks of a log do not always reach every kernel (an estimator waits for
its first absolute fix, which may come after the runner's warm-up ticks), so
an estimator with compiled code steps a scratch copy of itself over this
drive (``fusion.types.WarmsUp``): both state layouts (with and without the
track), a pose to start from, wheel and gyro samples every tick, GNSS fixes
with and without their own covariance, and one late fix.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .config import RobotConfig
from .types import Estimator, Measurement

#: calibration groups of the two state layouts (8 states; 9 with the track)
LAYOUT_GROUPS: tuple[tuple[str, ...], ...] = (("radii", "bias"), ("radii", "bias", "track"))
RATE_HZ = 60.0
#: ticks of the drive: half a second at RATE_HZ, longer than WINDOW_S so a fixed-lag window marginalizes
TICKS = 30
#: a window short enough for the drive to fill it (a fixed-lag smoother's lag_s) [s]
WINDOW_S = 0.2


def warm_up_config(groups: Sequence[str]) -> RobotConfig:
    """A small robot calibrating ``groups``, with encoders, gyro, GNSS and a pose source."""
    return RobotConfig.from_mapping({
        "name": "warm-up",
        "geometry": {"track_width_m": 0.5, "wheel_radius_right_m": 0.1, "wheel_radius_left_m": 0.1},
        "process_noise": {"X": 1e-6, "Y": 1e-6, "psi": 1e-6, "wR": 1.0, "wL": 1.0, "RR": 1e-10, "RL": 1e-10,
                          "b": 1e-9},
        "estimator": {"calibrate": list(groups), "rate_hz": RATE_HZ},
        "sources": {"encoders": {"kind": "encoders", "sigma_rad_s": 0.1},
                    "gyro": {"kind": "gyro", "sigma_rad_s": 0.01},
                    "gnss": {"kind": "gnss", "sigma_m": 0.02, "lever_arm_d_m": 0.1, "lever_arm_alpha_rad": 0.0},
                    "map_pose": {"kind": "pose", "sigma_xy_m": 0.05, "sigma_yaw_rad": 0.01}},
    }, where="warm-up")


def warm_up_ticks() -> list[tuple[float, list[Measurement]]]:
    """The drive: (tick time [s], measurements) for TICKS ticks at RATE_HZ, the robot moving forward at 1 m/s."""
    ticks = []
    for k in range(TICKS):
        t = k / RATE_HZ
        ms = [Measurement(t, "encoders", np.array([10.0, 10.0])), Measurement(t, "gyro", np.zeros(1))]
        if k == 0:
            ms.insert(0, Measurement(t, "map_pose", np.zeros(3)))
        elif k % 6 == 0:
            cov = np.eye(2) * 1e-4 if k % 12 == 0 else None
            ms.append(Measurement(t, "gnss", np.array([t, 0.0]), cov))
        elif k == TICKS - 3:  # a fix stamped three ticks ago: a late measurement
            ms.append(Measurement((k - 3) / RATE_HZ, "gnss", np.array([(k - 3) / RATE_HZ, 0.0])))
        ticks.append((t, ms))
    return ticks


def warm_up(make: Callable[[RobotConfig], Estimator], layouts: Sequence[Sequence[str]] = LAYOUT_GROUPS) -> float:
    """Step a scratch estimator ``make(config)`` over the drive, once per layout; the seconds it took."""
    start = time.perf_counter()
    ticks = warm_up_ticks()
    for groups in layouts:
        estimator = make(warm_up_config(groups))
        for t, ms in ticks:
            estimator.step(t, ms)
    return time.perf_counter() - start
