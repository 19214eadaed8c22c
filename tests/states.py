"""Test helpers shared by the Jacobian suites: random states and central finite differences."""

import math

import numpy as np

from fusion import STATE_DIM, S


def random_states(n, seed=0):
    """(n, 8) states over a wide range: positions +-100 m, any yaw, wheel speeds +-8 rad/s,
    radii 0.10-0.15 m, bias +-0.05 rad/s."""
    rng = np.random.default_rng(seed)
    x = np.empty((n, STATE_DIM))
    x[:, [S.X, S.Y]] = rng.uniform(-100, 100, (n, 2))
    x[:, S.PSI] = rng.uniform(-math.pi, math.pi, n)
    x[:, [S.WR, S.WL]] = rng.uniform(-8, 8, (n, 2))
    x[:, [S.RR, S.RL]] = rng.uniform(0.1, 0.15, (n, 2))
    x[:, S.B] = rng.uniform(-0.05, 0.05, n)
    return x


def central_difference(fun, x, eps=1e-6):
    """Jacobian of fun at x by central differences with a step relative to each component's size."""
    x = np.asarray(x, dtype=float)
    y0 = np.asarray(fun(x))
    J = np.zeros((y0.size, x.size))
    for j in range(x.size):
        step = eps * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += step
        xm[j] -= step
        J[:, j] = (np.asarray(fun(xp)) - np.asarray(fun(xm))) / (2 * step)
    return J
