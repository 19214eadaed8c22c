"""The shared model's maths, defined once, compiled with numba.

Plain-scalar kernels of the uncertain kinematic differential-drive model
(paper eq. 2) and of the four measurement models (paper eqs. 5-7). The model
classes (``fusion.model.DiffDriveModel``, ``fusion.measurements.*``) call
these, and so does the compiled EKF (``fusion._ekf_kernels``): one
definition for every estimator. numba's cache keeps the machine code in
``__pycache__`` so only the first process compiles (``fusion.kernel_jit``:
stale when this file or ``fusion.state`` changes).

State layouts (fusion.state): x = [X, Y, psi, wR, wL, RR, RL, b] (8), or
x = [X, Y, psi, wR, wL, RR, RL, b, T] (9) with the effective track width T as
a calibration state. Every entry point (``transition``,
``transition_jacobian``, ``measure``, and ``predicted_covariance``: F P F' + Q,
which the EKF's prediction and the smoother's causal one share) takes
either: the layout is x's length,
and with 9 states T is x[8] instead of the configured track width argument.
Their bodies are written once (one factory ``_layout_*`` each) and compiled
per layout with the dimension a compile-time constant (``MODEL_KERNELS[n]``), so the
arithmetic of the 8-state layout is exactly what it was before the track
state existed (bit for bit). ``symmetrized`` is the estimators' one way of
keeping a covariance symmetric, 0.5 (P + P').
"""

from __future__ import annotations

import math

import numpy as np

from .kernel_jit import MODEL_SOURCES, kernel_jit, per_layout
from .state import BASE_LAYOUT, TRACK_LAYOUT, S

_jit = kernel_jit(MODEL_SOURCES)
_jit_inline = kernel_jit(MODEL_SOURCES, inline="always")


def _per_layout(n_x):
    return per_layout(n_x, MODEL_SOURCES)


TWO_PI = 2.0 * math.pi
_BASE_DIM = BASE_LAYOUT.dim  # the paper's layout; with one more state, the effective track T
_TRACK = int(S.T)  # index of T

KIND_ENCODERS = 0
KIND_GYRO = 1
KIND_GNSS = 2
KIND_POSE = 3


@_jit_inline
def wrap(a):
    """Wrap to [-pi, pi) exactly as fusion.angles.wrap_angle."""
    return (a + math.pi) % TWO_PI - math.pi


@_jit
def unit_row(M, i, n):
    """True when row i of the n x n M is the unit row e_i.

    A product with such a row is a copy: the dot product adds only +-0 to the one nonzero term, so the
    copy is the same to the bit (but for the sign of an exact zero). The covariance prediction skips those
    products (most rows of the motion Jacobian are unit rows); the EKF's Joseph form does the same for the
    rows of A = I - K H whose gain row is zero (the masked ones), which it finds from K."""
    for k in range(n):
        if M[i, k] != (1.0 if k == i else 0.0):
            return False
    return True


# Each factory below returns its kernel for states of n_x components, n_x a compile-time constant: written
# once for both layouts, compiled with its loop bounds known (as fast as fixed-size loops; the 8-state code
# is the pre-track one).


def _layout_transition(n_x):
    @_per_layout(n_x)
    def transition(x, Ts, T, out):
        """out = f(x, Ts) (paper eq. 2). x, out: (8,) or (9,); T track width [m], replaced by x[8] in the 9-state layout."""
        if n_x > _BASE_DIM:
            T = x[_TRACK]
        right = x[3] * x[5]
        left = x[4] * x[6]
        v = 0.5 * (right + left)
        for i in range(n_x):
            out[i] = x[i]
        out[0] = x[0] + v * math.cos(x[2]) * Ts
        out[1] = x[1] + v * math.sin(x[2]) * Ts
        out[2] = x[2] + (right - left) / T * Ts

    return transition


def _layout_transition_jacobian(n_x):
    @_per_layout(n_x)
    def transition_jacobian(x, Ts, T, J):
        """J = F(x, Ts) = df/dx, (n, n) for x (n,); with 9 states dpsi+/dT = -(wR RR - wL RL) / T^2 Ts."""
        if n_x > _BASE_DIM:
            T = x[_TRACK]
        psi, wR, wL, RR, RL = x[2], x[3], x[4], x[5], x[6]
        c, s = math.cos(psi), math.sin(psi)
        v = 0.5 * (wR * RR + wL * RL)
        hc, hs, k = 0.5 * c * Ts, 0.5 * s * Ts, Ts / T
        for i in range(n_x):
            for j in range(n_x):
                J[i, j] = 0.0
            J[i, i] = 1.0
        J[0, 2] = -v * s * Ts
        J[1, 2] = v * c * Ts
        J[0, 3], J[0, 4], J[0, 5], J[0, 6] = hc * RR, hc * RL, hc * wR, hc * wL
        J[1, 3], J[1, 4], J[1, 5], J[1, 6] = hs * RR, hs * RL, hs * wR, hs * wL
        J[2, 3], J[2, 4], J[2, 5], J[2, 6] = k * RR, -k * RL, k * wR, -k * wL
        if n_x > _BASE_DIM:
            J[2, _TRACK] = -(wR * RR - wL * RL) / (T * T) * Ts

    return transition_jacobian


def _layout_measure(n_x):
    @_per_layout(n_x)
    def measure(kind, p0, p1, x, z_hat, H):
        """z_hat = h(x) (dim,) and H = dh/dx (dim, n) of one source kind for x (n,) (rows 0..dim-1, columns 0..n-1 written)."""
        dim = 1 if kind == KIND_GYRO else (3 if kind == KIND_POSE else 2)
        for r in range(dim):
            for j in range(n_x):
                H[r, j] = 0.0
        if kind == KIND_ENCODERS:  # z = [wR, wL]
            z_hat[0] = x[3]
            z_hat[1] = x[4]
            H[0, 3] = 1.0
            H[1, 4] = 1.0
        elif kind == KIND_GYRO:  # z = (wR RR - wL RL) / T + b (paper eq. 7); T = p0, or x[8] with 9 states
            T = x[_TRACK] if n_x > _BASE_DIM else p0
            z_hat[0] = (x[3] * x[5] - x[4] * x[6]) / T + x[7]
            H[0, 3] = x[5] / T
            H[0, 4] = -x[6] / T
            H[0, 5] = x[3] / T
            H[0, 6] = -x[4] / T
            H[0, 7] = 1.0
            if n_x > _BASE_DIM:
                H[0, _TRACK] = -(x[3] * x[5] - x[4] * x[6]) / (T * T)
        elif kind == KIND_GNSS:  # z = [X + d cos(psi + alpha), Y + d sin(psi + alpha)] (paper eq. 6)
            d = p0
            a = x[2] + p1
            z_hat[0] = x[0] + d * math.cos(a)
            z_hat[1] = x[1] + d * math.sin(a)
            H[0, 0] = 1.0
            H[1, 1] = 1.0
            H[0, 2] = -d * math.sin(a)
            H[1, 2] = d * math.cos(a)
        else:  # pose: z = [X, Y, psi] (paper eq. 5), residual wraps psi
            z_hat[0] = x[0]
            z_hat[1] = x[1]
            z_hat[2] = x[2]
            H[0, 0] = 1.0
            H[1, 1] = 1.0
            H[2, 2] = 1.0
        return dim

    return measure


def _layout_propagate_covariance(n_x):
    @_per_layout(n_x)
    def propagate_covariance(P, F, q, Ts, unit, tmp):
        """P <- F P F' + diag(q) Ts in place (the covariance prediction of paper eq. 2's model); P, F, tmp
        (n, n), q (n,) the spectral densities, unit (n,) scratch.

        Every product entry is a dot product summed in a local (k ascending from 0.0): an accumulator in
        memory (out[i, :] += a[i, k] * b[k, :]) waits on its own store at each k, twice the time. The
        products with F's unit rows (most of them) are copies (see ``unit_row``).
        """
        for i in range(n_x):
            unit[i] = 1.0 if unit_row(F, i, n_x) else 0.0
        for i in range(n_x):  # tmp = F P
            if unit[i] != 0.0:
                for j in range(n_x):
                    tmp[i, j] = P[i, j]
                continue
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += F[i, k] * P[k, j]
                tmp[i, j] = s
        for i in range(n_x):  # P = tmp F' + Q
            for j in range(n_x):
                if unit[j] != 0.0:
                    P[i, j] = tmp[i, j]
                    continue
                s = 0.0
                for k in range(n_x):
                    s += tmp[i, k] * F[j, k]
                P[i, j] = s
            P[i, i] += q[i] * Ts

    return propagate_covariance


MODEL_KERNELS = {layout.dim: tuple(factory(layout.dim) for factory in (
    _layout_transition, _layout_transition_jacobian, _layout_measure, _layout_propagate_covariance))
    for layout in (BASE_LAYOUT, TRACK_LAYOUT)}
transition_dim8, transition_jacobian_dim8, measure_dim8, propagate_covariance_dim8 = MODEL_KERNELS[BASE_LAYOUT.dim]
transition_dim9, transition_jacobian_dim9, measure_dim9, propagate_covariance_dim9 = MODEL_KERNELS[TRACK_LAYOUT.dim]


# -- the entry points: either layout, by the length of x ---------------------------------------------------


@_jit
def transition(x, Ts, T, out):
    """out = f(x, Ts) (paper eq. 2). x, out: (8,) or (9,); T track width [m], replaced by x[8] in the 9-state layout."""
    if x.shape[0] == _BASE_DIM:
        transition_dim8(x, Ts, T, out)
    else:
        transition_dim9(x, Ts, T, out)


@_jit
def transition_jacobian(x, Ts, T, J):
    """J = F(x, Ts) = df/dx, (n, n) for x (n,); with 9 states dpsi+/dT = -(wR RR - wL RL) / T^2 Ts."""
    if x.shape[0] == _BASE_DIM:
        transition_jacobian_dim8(x, Ts, T, J)
    else:
        transition_jacobian_dim9(x, Ts, T, J)


@_jit
def measure(kind, p0, p1, x, z_hat, H):
    """z_hat = h(x) (dim,) and H = dh/dx (dim, n) of one source kind for x (n,); returns dim."""
    if x.shape[0] == _BASE_DIM:
        return measure_dim8(kind, p0, p1, x, z_hat, H)
    return measure_dim9(kind, p0, p1, x, z_hat, H)


@_jit
def symmetrized(P):
    """0.5 (P + P') as a new (n, n) array: how the estimators keep a covariance symmetric.

    The same numbers as numpy's ``0.5 * (P + P.T)`` (entry by entry the same sum and product), in one
    compiled call: numpy's three small-array operations cost 1.2 us hot and about 6 us inside a smoother
    tick, where gtsam's update has evicted numpy's code and data from the caches."""
    n = P.shape[0]
    if P.shape[1] != n:
        raise ValueError("symmetrized: P must be square")
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.5 * (P[i, j] + P[j, i])
    return out


@_jit
def predicted_covariance(x, P, Ts, T, q, out):
    """out = F P F' + diag(q) Ts, F = F(x, Ts) (n, n) for x (n,), P, out (n, n), q (n,) spectral densities."""
    n = x.shape[0]
    F = np.empty((n, n))
    tmp = np.empty((n, n))
    unit = np.empty(n)
    for i in range(n):
        for j in range(n):
            out[i, j] = P[i, j]
    if n == _BASE_DIM:
        transition_jacobian_dim8(x, Ts, T, F)
        propagate_covariance_dim8(out, F, q, Ts, unit, tmp)
    else:
        transition_jacobian_dim9(x, Ts, T, F)
        propagate_covariance_dim9(out, F, q, Ts, unit, tmp)
