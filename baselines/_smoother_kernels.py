"""Compiled inner loops of the fixed-lag smoother (numba), on the shared model's kernels.

The arithmetic of f, F and h, H is ``fusion.model_kernels`` (the one
definition every estimator uses); these kernels only compose it the way
``baselines.smoother.StackedError`` and the causal prediction do in numpy
(the chain rule over the ticks of an interval, stacking, angle wrapping,
whitening), so that gtsam's callback into Python costs one kernel call.
``StackedError`` in numpy is the reference they are tested against.

``stacked_error`` reads a factor's description from two flat arrays built
once per factor (``pack``'s layout below): ints and floats.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fusion import model_kernels as mk

# ints: header, then ITEM_INTS per item, then the pin's state indices
I_ITEMS, I_MOTION_STEPS, I_MAX_STEPS, I_PIN_SLOT, I_PIN_N = 0, 1, 2, 3, 4
I_HEADER = 5
# per item: measurement kind, state slot (0 = x0, 1 = x1), prediction steps, rows, whitened (0/1), angle bits
ITEM_KIND, ITEM_SLOT, ITEM_STEPS, ITEM_DIM, ITEM_WHITEN, ITEM_ANGLES = range(6)
ITEM_INTS = 6
# floats: header, then ITEM_FLOATS per item, then the pin's nominal values
F_STEP_S, F_TRACK = 0, 1
F_HEADER = 2
# per item: the kernel's two parameters, z (up to 3), the whitening W = L^-1 (3 x 3, row-major)
ITEM_P0, ITEM_P1, ITEM_Z, ITEM_W = 0, 1, 2, 5
ITEM_FLOATS = 14
MAX_ITEM_DIM = 3


@njit(cache=True, inline="always")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def stacked_error(x0, x1, want, ints, floats, e, J0, J1):
    """Fill e (m,) and, when want, J0 and J1 (m, n) (zero on entry) for states x0, x1 (n,).

    Rows: the motion part (when ints[I_MOTION_STEPS] > 0: x1 - f^steps(x0),
    psi wrapped; J0 = -dx_steps/dx0, J1 = I), then each item (h(x_m) - z,
    angle components wrapped; J = H(x_m) dx_m/dx on its slot, x_m = f^steps(x0)
    for an item on slot 0 with steps > 0, else its slot's state; optionally
    whitened, rows W e and W J), then the pin (x_slot[idx] - nominal, J the
    selection rows). f composed over ints[I_MAX_STEPS] steps of floats[F_STEP_S].
    """
    n = x0.shape[0]
    n_items = ints[I_ITEMS]
    max_steps = ints[I_MAX_STEPS]
    xs = np.empty((max_steps + 1, n))
    Jc = np.empty((max_steps + 1, n, n))
    _propagate(x0, max_steps, floats[F_STEP_S], floats[F_TRACK], want, xs, Jc)
    row = _motion_rows(x1, xs, Jc, ints[I_MOTION_STEPS], want, e, J0, J1)
    z_hat = np.empty(MAX_ITEM_DIM)
    H = np.empty((MAX_ITEM_DIM, n))
    HJ = np.empty((MAX_ITEM_DIM, n))
    tmp = np.empty(MAX_ITEM_DIM)
    for r in range(n_items):
        row += _item_rows(r, row, x0, x1, xs, Jc, want, ints, floats, e, J0, J1, z_hat, H, HJ, tmp)
    _pin_rows(row, n_items, x0, x1, want, ints, floats, e, J0, J1)


@njit(cache=True)
def _propagate(x0, max_steps, step_s, track, want, xs, Jc):
    """xs[s] = f^s(x0) for s = 0..max_steps (steps of step_s) and, when want, Jc[s] = dx_s/dx0."""
    n = x0.shape[0]
    for c in range(n):
        xs[0, c] = x0[c]
    if want and max_steps > 0:
        F = np.empty((n, n))
        for a in range(n):
            for b in range(n):
                Jc[0, a, b] = 1.0 if a == b else 0.0
    for s in range(1, max_steps + 1):
        mk.transition(xs[s - 1], step_s, track, xs[s])
        if want:
            mk.transition_jacobian(xs[s - 1], step_s, track, F)
            # dx_s/dx0 = F(x_{s-1}) dx_{s-1}/dx0 (the chain rule, as IntervalPropagator)
            for a in range(n):
                for b in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += F[a, k] * Jc[s - 1, k, b]
                    Jc[s, a, b] = acc


@njit(cache=True)
def _motion_rows(x1, xs, Jc, motion_steps, want, e, J0, J1):
    """The motion rows (x1 - f^steps(x0), psi wrapped; J0 = -dx_steps/dx0, J1 = I); the rows written (0 or n)."""
    n = x1.shape[0]
    if motion_steps <= 0:
        return 0
    for c in range(n):
        e[c] = x1[c] - xs[motion_steps, c]
    e[2] = _wrap(e[2])
    if want:
        for a in range(n):
            for b in range(n):
                J0[a, b] = -Jc[motion_steps, a, b]
            J1[a, a] = 1.0
    return n


@njit(cache=True)
def _item_rows(r, row, x0, x1, xs, Jc, want, ints, floats, e, J0, J1, z_hat, H, HJ, tmp):
    """Item r's rows from ``row`` on (h(x_m) - z and its Jacobian, optionally whitened); the rows written.
    z_hat, H, HJ, tmp: scratch."""
    n = x0.shape[0]
    ib = I_HEADER + r * ITEM_INTS
    fb = F_HEADER + r * ITEM_FLOATS
    kind = ints[ib + ITEM_KIND]
    slot = ints[ib + ITEM_SLOT]
    steps = ints[ib + ITEM_STEPS]
    dim = ints[ib + ITEM_DIM]
    angles = ints[ib + ITEM_ANGLES]
    if slot == 0:
        x = xs[steps] if steps > 0 else x0
    else:
        x = x1
    mk.measure(kind, floats[fb + ITEM_P0], floats[fb + ITEM_P1], x, z_hat, H)
    for c in range(dim):
        res = floats[fb + ITEM_Z + c] - z_hat[c]
        if angles & (1 << c):
            res = _wrap(res)
        e[row + c] = -res
    if want:
        J = J0 if slot == 0 else J1
        if slot == 0 and steps > 0:
            for a in range(dim):
                for b in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += H[a, k] * Jc[steps, k, b]
                    HJ[a, b] = acc
        else:
            for a in range(dim):
                for b in range(n):
                    HJ[a, b] = H[a, b]
        if ints[ib + ITEM_WHITEN]:
            for a in range(dim):
                for b in range(n):
                    acc = 0.0
                    for k in range(dim):
                        acc += floats[fb + ITEM_W + 3 * a + k] * HJ[k, b]
                    J[row + a, b] = acc
        else:
            for a in range(dim):
                for b in range(n):
                    J[row + a, b] = HJ[a, b]
    if ints[ib + ITEM_WHITEN]:
        for a in range(dim):
            acc = 0.0
            for k in range(dim):
                acc += floats[fb + ITEM_W + 3 * a + k] * e[row + k]
            tmp[a] = acc
        for a in range(dim):
            e[row + a] = tmp[a]
    return dim


@njit(cache=True)
def _pin_rows(row, n_items, x0, x1, want, ints, floats, e, J0, J1):
    """The pin's rows from ``row`` on (x_slot[idx] - nominal, J the selection rows)."""
    pin_n = ints[I_PIN_N]
    if pin_n > 0:
        pin_slot = ints[I_PIN_SLOT]
        xp = x0 if pin_slot == 0 else x1
        ib = I_HEADER + n_items * ITEM_INTS
        fb = F_HEADER + n_items * ITEM_FLOATS
        for c in range(pin_n):
            idx = ints[ib + c]
            e[row + c] = xp[idx] - floats[fb + c]
            if want:
                if pin_slot == 0:
                    J0[row + c, idx] = 1.0
                else:
                    J1[row + c, idx] = 1.0
