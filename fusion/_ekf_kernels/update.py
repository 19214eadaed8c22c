"""One stacked update: the gain (one solve, or chunk by chunk for a large tick), then the Joseph form."""

from __future__ import annotations

import numpy as np

from .chunked_gain import chunked_gain_dim8, chunked_gain_dim9
from .gain import stacked_gain_dim8, stacked_gain_dim9
from .jit import BASE_DIM, LAYOUT_DIMS, per_layout
from .joseph import (
    apply_gain_dim8,
    apply_gain_dim9,
    joseph_covariance_dim8,
    joseph_covariance_dim9,
    joseph_rows_dim8,
    joseph_rows_dim9,
)
from .layout import CHUNK_MEASUREMENTS
from .views import take, take2d


def _layout_update(n_x):
    @per_layout(n_x)
    def update_n(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src, row_fresh, t,
                 rec_i, rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, ws, wsi, dx):
        """One stacked update from (x_pred, P_pred) into (x, P) with the blocks' R divided by their weights.

        Rows 0..m-1 of Hs (m, n) and nus (m,), blocks b of rows blk_start[b]..blk_start[b+1]-1 with
        noise blk_R[b] / blk_w[b]. K = P H' S^-1 with rows masked, x = x_pred + K nu (psi wrapped,
        dx = K nu), Joseph form, symmetrized. Up to CHUNK_MEASUREMENTS blocks: one stacked solve
        (``gain``); more: chunk by chunk (``chunked_gain``), masked as above. Records per source
        (per chunk for a chunked tick), S from P_pred. counts[0..2] receive what was written.
        """
        counts[0] = 0
        counts[1] = 0
        counts[2] = 0
        o = np.int64(0)
        K, o = take2d(ws, o, n_x, m)
        KR, o = take2d(ws, o, n_x, m)
        A, o = take2d(ws, o, n_x, n_x)
        AP, o = take2d(ws, o, n_x, n_x)
        Pn, o = take2d(ws, o, n_x, n_x)
        w, o = take(ws, o, m + 3)
        unit, o = take(ws, o, n_x)  # 1.0 where the gain's row is zero: A's row is e_i
        idx = wsi[0:m]
        rest = ws[o:]
        if nb <= CHUNK_MEASUREMENTS:
            if n_x == BASE_DIM:
                stacked_gain_dim8(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src, row_fresh, t, rec_i,
                                  rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, K, w, idx, rest)
            else:
                stacked_gain_dim9(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src, row_fresh, t, rec_i,
                                  rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, K, w, idx, rest)
        else:
            G = K  # the unmasked gain, then masked in place
            if n_x == BASE_DIM:
                chunked_gain_dim8(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, row_src, row_fresh, t, rec_i,
                                  rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, G, AP, Pn, w, idx, rest)
            else:
                chunked_gain_dim9(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, row_src, row_fresh, t, rec_i,
                                  rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, G, AP, Pn, w, idx, rest)
            for i in range(n_x):
                for c in range(m):
                    K[i, c] = G[i, c] * mask[i]
        if n_x == BASE_DIM:
            apply_gain_dim8(K, nus, m, x_pred, x, dx)
            joseph_rows_dim8(K, Hs, P_pred, m, unit, A, AP)
            joseph_covariance_dim8(K, m, blk_R, blk_w, blk_start, nb, unit, A, AP, KR, Pn, P)
        else:
            apply_gain_dim9(K, nus, m, x_pred, x, dx)
            joseph_rows_dim9(K, Hs, P_pred, m, unit, A, AP)
            joseph_covariance_dim9(K, m, blk_R, blk_w, blk_start, nb, unit, A, AP, KR, Pn, P)

    return update_n


update_dim8, update_dim9 = (_layout_update(n) for n in LAYOUT_DIMS)
