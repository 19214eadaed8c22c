"""The robust losses' weights: iteratively reweighted least squares of the huber and cauchy losses, which
inflate a measurement's R by the weight of its linearized posterior residual."""

from __future__ import annotations

import math

import numpy as np

from .jit import LAYOUT_DIMS, jit, per_layout
from .layout import LOSS_CAUCHY, LOSS_HUBER, SRC_K, SRC_LOSS
from .linalg import cholesky, quad_inv


@jit
def robust_weight(loss, k, u):
    """IRLS weight of a residual of whitened norm u [sigmas]: huber 1 or k/u, cauchy 1 / (1 + (u/k)^2)."""
    if loss == LOSS_HUBER:
        return 1.0 if u <= k else k / u
    if loss == LOSS_CAUCHY:
        return 1.0 / (1.0 + (u / k) * (u / k))
    return 1.0


def _layout_irls_weights(n_x):
    @per_layout(n_x)
    def irls_weights_n(sources, Hs, nus, dx, blk_R, blk_w, blk_w_new, blk_start, blk_loss, nb, nu, Sm, Lm, w):
        """blk_w_new: the loss's weight of each block's linearized posterior residual r_b = nu_b - H_b dx,
        whitened by R_b (1 without a robust loss). Returns the largest change from blk_w."""
        delta = 0.0
        for b in range(nb):
            if blk_loss[b] < 0:
                blk_w_new[b] = 1.0
                continue
            b0 = blk_start[b]
            d = blk_start[b + 1] - b0
            for r in range(d):
                s = nus[b0 + r]
                for j in range(n_x):
                    s -= Hs[b0 + r, j] * dx[j]
                nu[r] = s
                for c in range(d):
                    Sm[r, c] = blk_R[b, r, c]
            if cholesky(Sm, d, Lm):
                u = math.sqrt(quad_inv(Lm, d, nu, w))
            else:
                u = math.sqrt(max(np.dot(nu[:d], np.linalg.solve(Sm[:d, :d].copy(), nu[:d])), 0.0))
            si = blk_loss[b]
            blk_w_new[b] = robust_weight(int(sources[si, SRC_LOSS]), sources[si, SRC_K], u)
            delta = max(delta, abs(blk_w_new[b] - blk_w[b]))
        return delta

    return irls_weights_n


irls_weights_dim8, irls_weights_dim9 = (_layout_irls_weights(n) for n in LAYOUT_DIMS)
