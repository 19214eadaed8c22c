"""The Kalman gain of a stacked update of up to CHUNK_MEASUREMENTS blocks: one stacked solve.

S = H P H' + R / w over the whole stack, K = P H' S^-1 with the gain's rows masked, and the per-source
innovation records from that S.
"""

from __future__ import annotations

import numpy as np

from .jit import BASE_DIM, LAYOUT_DIMS, jit_inline, per_layout
from .linalg import inverse_spd
from .records import source_records
from .views import take, take2d


def _layout_innovation_covariance(n_x):
    @per_layout(n_x, inline=True)
    def innovation_covariance_n(P, Hs, m, PHt, S):
        """PHt = P H' (n, m) and S = H PHt (m, m) of stack rows 0..m-1 (every entry a dot product in a local,
        see ``fusion.model_kernels.propagate_covariance``; S's upper triangle mirrored from the lower)."""
        for i in range(n_x):
            for r in range(m):
                s = 0.0
                for j in range(n_x):
                    s += P[i, j] * Hs[r, j]
                PHt[i, r] = s
        for r in range(m):
            for c in range(r + 1):
                s = 0.0
                for j in range(n_x):
                    s += Hs[r, j] * PHt[j, c]
                S[r, c] = s
            for c in range(r):
                S[c, r] = S[r, c]

    return innovation_covariance_n


@jit_inline
def add_block_noise(S, blk_R, blk_w, blk_start, b_lo, b_hi):
    """S += blk_R[b] / blk_w[b] on the diagonal block of each block b_lo..b_hi-1 (S's rows from blk_start[b_lo])."""
    a = blk_start[b_lo]
    for b in range(b_lo, b_hi):
        b0 = blk_start[b] - a
        d = blk_start[b + 1] - blk_start[b]
        for r in range(d):
            for c in range(d):
                S[b0 + r, b0 + c] += blk_R[b, r, c] / blk_w[b]


def _layout_masked_gain(n_x):
    @per_layout(n_x, inline=True)
    def masked_gain_n(PHt, S_inv, mask, m, K):
        """K = diag(mask) PHt S_inv (n, m); a masked row is zero (its sign of zero does not matter: see
        ``fusion.model_kernels.unit_row``) and not computed."""
        for i in range(n_x):
            g = mask[i]
            if g == 0.0:
                for c in range(m):
                    K[i, c] = 0.0
                continue
            for c in range(m):
                s = 0.0
                for r in range(m):
                    s += PHt[i, r] * S_inv[r, c]
                K[i, c] = s * g

    return masked_gain_n


innovation_covariance_dim8, innovation_covariance_dim9 = (_layout_innovation_covariance(n) for n in LAYOUT_DIMS)
masked_gain_dim8, masked_gain_dim9 = (_layout_masked_gain(n) for n in LAYOUT_DIMS)


def _layout_stacked_gain(n_x):
    @per_layout(n_x, inline=True)
    def stacked_gain_n(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src, row_fresh, t, rec_i, rec_f,
                       rec_nu, rec_S, rec, nu_off, S_off, counts, K, w, idx, ws):
        """K (n, m): the masked gain of the whole stack in one solve; the per-source records from its S
        (counts[0..2] advanced). ws: float scratch. Returns the next record and its nu and S offsets."""
        o = np.int64(0)
        PHt, o = take2d(ws, o, n_x, m)
        S_all, o = take2d(ws, o, m, m)
        if n_x == BASE_DIM:
            innovation_covariance_dim8(P_pred, Hs, m, PHt, S_all)
        else:
            innovation_covariance_dim9(P_pred, Hs, m, PHt, S_all)
        add_block_noise(S_all, blk_R, blk_w, blk_start, np.int64(0), nb)
        L, o = take2d(ws, o, m, m)
        Li, o = take2d(ws, o, m, m)
        S_inv, o = take2d(ws, o, m, m)
        inverse_spd(S_all, m, L, Li, S_inv)
        if n_x == BASE_DIM:
            masked_gain_dim8(PHt, S_inv, mask, m, K)
        else:
            masked_gain_dim9(PHt, S_inv, mask, m, K)
        Ss, o = take2d(ws, o, m, m)
        Ls, o = take2d(ws, o, m, m)
        nu_s, o = take(ws, o, m)
        return source_records(S_all, nus, row_src, row_fresh, np.int64(0), m, t, rec_i, rec_f, rec_nu, rec_S, rec,
                              nu_off, S_off, idx, Ss, Ls, nu_s, w, counts)

    return stacked_gain_n


stacked_gain_dim8, stacked_gain_dim9 = (_layout_stacked_gain(n) for n in LAYOUT_DIMS)
