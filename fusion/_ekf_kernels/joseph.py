"""The update stage after the gain: x = x_pred + K nu (psi wrapped) and the Joseph-form covariance
P = A P_pred A' + K R K', A = I - K H, symmetrized.

The products with A's unit rows (the rows whose gain row is zero, the masked ones) are copies, the same to
the bit but for the sign of an exact zero (``fusion.model_kernels.unit_row``), and the K R K' term of such
a row is +0 exactly: neither is computed.
"""

from __future__ import annotations

from ..model_kernels import wrap
from .jit import LAYOUT_DIMS, per_layout


def _layout_apply_gain(n_x):
    @per_layout(n_x, inline=True)
    def apply_gain_n(K, nus, m, x_pred, x, dx):
        """dx = K nu and x = x_pred + dx, psi wrapped."""
        for i in range(n_x):
            s = 0.0
            for r in range(m):
                s += K[i, r] * nus[r]
            dx[i] = s
            x[i] = x_pred[i] + s
        x[2] = wrap(x[2])

    return apply_gain_n


def _layout_joseph_rows(n_x):
    @per_layout(n_x, inline=True)
    def joseph_rows_n(K, Hs, P_pred, m, unit, A, AP):
        """unit[i] = 1.0 where K's row i is zero; A = I - K H and AP = A P_pred (a unit row's AP row copied)."""
        for i in range(n_x):
            unit[i] = 1.0
            for r in range(m):
                if K[i, r] != 0.0:
                    unit[i] = 0.0
                    break
        for i in range(n_x):
            if unit[i] != 0.0:
                for j in range(n_x):
                    A[i, j] = 1.0 if i == j else 0.0
                    AP[i, j] = P_pred[i, j]
                continue
            for j in range(n_x):
                s = 0.0
                for r in range(m):
                    s += K[i, r] * Hs[r, j]
                A[i, j] = (1.0 if i == j else 0.0) - s
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += A[i, k] * P_pred[k, j]
                AP[i, j] = s

    return joseph_rows_n


def _layout_joseph_covariance(n_x):
    @per_layout(n_x, inline=True)
    def joseph_covariance_n(K, m, blk_R, blk_w, blk_start, nb, unit, A, AP, KR, Pn, P):
        """P = AP A' + K R K' (R the blocks' blk_R / blk_w), symmetrized (KR, Pn scratch)."""
        for b in range(nb):
            b0 = blk_start[b]
            d = blk_start[b + 1] - b0
            for i in range(n_x):
                if unit[i] != 0.0:  # K[i] = 0: KR[i] = +0, not read below
                    continue
                for c in range(d):
                    s = 0.0
                    for r in range(d):
                        s += K[i, b0 + r] * (blk_R[b, r, c] / blk_w[b])
                    KR[i, b0 + c] = s
        for i in range(n_x):
            for j in range(n_x):
                if unit[j] != 0.0:  # A[j] = e_j and K[j] = 0: s = AP[i, j], u = +-0
                    Pn[i, j] = AP[i, j] + 0.0
                    continue
                s = 0.0
                for k in range(n_x):
                    s += AP[i, k] * A[j, k]
                u = 0.0
                if unit[i] == 0.0:  # else K[i] = 0: its K R K' term is +0 exactly (and KR[i] was not computed)
                    for r in range(m):
                        u += KR[i, r] * K[j, r]
                Pn[i, j] = s + u
        for i in range(n_x):
            for j in range(i, n_x):
                v = 0.5 * (Pn[i, j] + Pn[j, i])
                P[i, j] = v
                P[j, i] = v

    return joseph_covariance_n


apply_gain_dim8, apply_gain_dim9 = (_layout_apply_gain(n) for n in LAYOUT_DIMS)
joseph_rows_dim8, joseph_rows_dim9 = (_layout_joseph_rows(n) for n in LAYOUT_DIMS)
joseph_covariance_dim8, joseph_covariance_dim9 = (_layout_joseph_covariance(n) for n in LAYOUT_DIMS)
