"""A tiny deterministic synthetic log generator for estimator tests.

A Yape-like robot drives a smooth known trajectory (forward speed and yaw
rate as sums of sines), integrated with the shared model at 1 kHz with TRUE
radii off nominal and a true gyro bias. Sensors at the usual rates with white
noise from a seeded generator: encoders and gyro 100 Hz, GNSS 10 Hz (with the
configured lever arm), map pose 20 Hz. Returns a ``compare.log.Log`` with the
reference trajectory and the calibration truth.
"""

from __future__ import annotations

import math

import numpy as np

from compare.log import CalibrationTruth, Log, SourceSeries, Trajectory
from fusion.config import RobotConfig
from fusion.model import DiffDriveModel
from fusion.state import STATE_DIM, S

TRUE_RR = 0.1262  # nominal 0.125
TRUE_RL = 0.1241
TRUE_BIAS = 0.012  # rad/s


def _speed_profile(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = 0.8 + 0.3 * np.sin(2 * math.pi * t / 37.0) + 0.1 * np.sin(2 * math.pi * t / 11.0)
    r = 0.25 * np.sin(2 * math.pi * t / 23.0) + 0.1 * np.sin(2 * math.pi * t / 7.0 + 1.0)
    return v, r


def synthetic_log(
    config: RobotConfig,
    duration_s: float = 30.0,
    seed: int = 0,
    true_radii: tuple[float, float] = (TRUE_RR, TRUE_RL),
    true_bias: float = TRUE_BIAS,
    outage: tuple[float, float] | None = None,
    name: str = "synthetic",
    initial_pose: tuple[float, float, float] = (2.0, -1.0, 0.3),
) -> Log:
    """A log of ``duration_s`` seconds; ``outage`` (t0, t1) removes gnss and map_pose samples in [t0, t1).

    initial_pose: the true (X [m], Y [m], psi [rad]) at t = 0 (a heading near pi makes the run cross +-pi).
    """
    rng = np.random.default_rng(seed)
    T = config.geometry.track_width_m
    RR, RL = true_radii
    true_geometry = type(config.geometry)(T, RR, RL, true_bias)
    model = DiffDriveModel(true_geometry, config.process_noise)
    dt = 1e-3
    n = int(round(duration_s / dt)) + 1
    t = np.arange(n) * dt
    v, r = _speed_profile(t)
    wR = (v + 0.5 * T * r) / RR
    wL = (v - 0.5 * T * r) / RL
    states = np.empty((n, STATE_DIM))
    x = np.array([*initial_pose, wR[0], wL[0], RR, RL, true_bias], dtype=float)
    for k in range(n):
        x[S.WR], x[S.WL] = wR[k], wL[k]
        states[k] = x
        x = model.f(x, dt)
    yaw_rate_true = (wR * RR - wL * RL) / T

    def sample(rate_hz: float, offset_s: float) -> np.ndarray:
        idx = np.arange(int(round(offset_s / dt)), n, int(round(1.0 / rate_hz / dt)))
        return idx

    sources = {}
    for name_, src in config.sources.items():
        m = src.model
        rate = src.rate_hz or 10.0
        if m.kind == "encoders":
            idx = sample(rate, 0.001)
            z = np.column_stack([wR[idx], wL[idx]]) + rng.normal(0, m.sigma_rad_s, (idx.size, 2))
        elif m.kind == "gyro":
            idx = sample(rate, 0.002)
            z = (yaw_rate_true[idx] + true_bias + rng.normal(0, m.sigma_rad_s, idx.size))[:, None]
        elif m.kind == "gnss":
            idx = sample(rate, 0.013)
            a = states[idx, S.PSI] + m.lever_arm_alpha_rad
            z = np.column_stack([
                states[idx, S.X] + m.lever_arm_d_m * np.cos(a),
                states[idx, S.Y] + m.lever_arm_d_m * np.sin(a),
            ]) + rng.normal(0, m.sigma_m, (idx.size, 2))
        elif m.kind == "pose":
            idx = sample(rate, 0.027)
            z = np.column_stack([
                states[idx, S.X] + rng.normal(0, m.sigma_xy_m, idx.size),
                states[idx, S.Y] + rng.normal(0, m.sigma_xy_m, idx.size),
                np.angle(np.exp(1j * (states[idx, S.PSI] + rng.normal(0, m.sigma_yaw_rad, idx.size)))),
            ])
        else:  # pragma: no cover
            continue
        ts = t[idx]
        if outage is not None and m.absolute:
            keep = (ts < outage[0]) | (ts >= outage[1])
            ts, z = ts[keep], z[keep]
        sources[name_] = SourceSeries(name_, m.kind, ts, z)
    every = 10  # reference at 100 Hz
    reference = Trajectory(t[::every], states[::every, :2], np.angle(np.exp(1j * states[::every, S.PSI])))
    calib = CalibrationTruth(t[[0, -1]], np.full(2, RR), np.full(2, RL), np.full(2, true_bias))
    return Log(name, sources, reference=reference, calibration_truth=calib)
