"""The state layout of the uncertain kinematic differential-drive model (paper eq. 1).

    x = [X, Y, psi, wR, wL, RR, RL, b]

X, Y [m] position of the robot's reference point in the working frame, psi [rad]
yaw, wR, wL [rad/s] right and left wheel angular speeds, RR, RL [m] right and
left wheel radii, b [rad/s] gyro yaw-rate bias. The indices are named once,
here, and used everywhere else.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class S(IntEnum):
    """Indices into the state vector."""

    X = 0
    Y = 1
    PSI = 2
    WR = 3
    WL = 4
    RR = 5
    RL = 6
    B = 7


STATE_DIM = len(S)
STATE_NAMES: tuple[str, ...] = ("X", "Y", "psi", "wR", "wL", "RR", "RL", "b")
STATE_UNITS: tuple[str, ...] = ("m", "m", "rad", "rad/s", "rad/s", "m", "m", "rad/s")

POSE = np.array([S.X, S.Y, S.PSI])
WHEEL_SPEEDS = np.array([S.WR, S.WL])
# The model-uncertainty states of the paper: both wheel radii and the gyro bias.
CALIBRATION = np.array([S.RR, S.RL, S.B])
