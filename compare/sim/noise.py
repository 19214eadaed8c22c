"""Random processes the simulated world draws its slow errors from."""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter


def gauss_markov(n: int, sigma: float, tau_s: float, dt: float, rng: np.random.Generator, dim: int = 1) -> np.ndarray:
    """(n, dim) samples every dt [s] of a stationary first-order Gauss-Markov process.

    Standard deviation sigma, correlation time tau_s [s]: the autocorrelation
    at a lag is exp(-lag / tau_s). Starts from the stationary distribution
    (x_0 ~ N(0, sigma^2)); x_k = phi x_{k-1} + sqrt(1 - phi^2) sigma n_k with
    phi = exp(-dt / tau_s).
    """
    phi = math.exp(-dt / tau_s)
    drive = rng.standard_normal((n, dim)) * sigma
    drive[1:] *= math.sqrt(1.0 - phi * phi)
    return lfilter([1.0], [1.0, -phi], drive, axis=0)
