"""The prediction stage: x, P <- f(x, Ts), F P F' + Q(Ts), the shared model's own kernels."""

from __future__ import annotations

import math

from ..model_kernels import (
    propagate_covariance_dim8,
    propagate_covariance_dim9,
    transition_dim8,
    transition_dim9,
    transition_jacobian_dim8,
    transition_jacobian_dim9,
    wrap,
)
from .jit import BASE_DIM, LAYOUT_DIMS, jit, per_layout


def _layout_predict(n_x):
    @per_layout(n_x)
    def predict_n(x, P, Ts, model_params, xn, F, tmp):
        """x, P <- f(x, Ts), F P F' + Q(Ts) in place (the shared model's); x (n,), P (n, n) (xn, F, tmp scratch
        of those sizes)."""
        T = model_params[0]
        if n_x == BASE_DIM:
            transition_jacobian_dim8(x, Ts, T, F)
            transition_dim8(x, Ts, T, xn)
        else:
            transition_jacobian_dim9(x, Ts, T, F)
            transition_dim9(x, Ts, T, xn)
        for i in range(n_x):
            x[i] = xn[i]
        # xn (free now) is the scratch of the unit-row flags
        if n_x == BASE_DIM:
            propagate_covariance_dim8(P, F, model_params[1:], Ts, xn, tmp)
        else:
            propagate_covariance_dim9(P, F, model_params[1:], Ts, xn, tmp)

    return predict_n


predict_dim8, predict_dim9 = (_layout_predict(n) for n in LAYOUT_DIMS)


@jit
def wrap_heading(x):
    """Wrap x[2] (psi) to [-pi, pi) when it is outside (a tick that fuses nothing returns the prediction)."""
    if x[2] >= math.pi or x[2] < -math.pi:
        x[2] = wrap(x[2])
