"""The Kalman gain of a stacked update of more than CHUNK_MEASUREMENTS blocks, chunk by chunk.

The chunks' sequential optimal gains make up the same unmasked gain G = P H' S^-1 as one stacked solve,
with O(n m) memory instead of O(m^2): per chunk c of rows a..e-1, K_c from the covariance P_c after the
chunks before it, then G[:, :a] -= K_c (H_c G[:, :a]) and G[:, a:e] = K_c, and P_c <- the optimal
filter's posterior for the next chunk. The records of a chunk's sources use S from P_pred.
"""

from __future__ import annotations

import numpy as np

from .gain import add_block_noise
from .jit import BASE_DIM, LAYOUT_DIMS, jit, per_layout
from .layout import CHUNK_MEASUREMENTS
from .linalg import inverse_spd
from .records import source_records
from .views import take, take2d


@jit
def chunk_rows_max(blk_start, nb):
    """The rows of the largest chunk of CHUNK_MEASUREMENTS consecutive blocks (blocks of up to 3 rows)."""
    rc_max = blk_start[min(nb, CHUNK_MEASUREMENTS)] if nb > 0 else 0
    for b in range(nb):
        if b + CHUNK_MEASUREMENTS <= nb:
            rc_max = max(rc_max, blk_start[b + CHUNK_MEASUREMENTS] - blk_start[b])
    return min(rc_max, 3 * CHUNK_MEASUREMENTS)


def _layout_chunk_covariances(n_x):
    @per_layout(n_x)
    def chunk_covariances_n(Pc, P_pred, Hs, a, rc, PHc, Sc, Sr):
        """For the chunk's rows a..a+rc-1 of Hs: PHc = Pc H_c', Sc = H_c PHc (the chunk's S for its gain) and
        Sr = H_c P_pred H_c' (for its records), noise not yet added."""
        for i in range(n_x):
            for r in range(rc):
                s = 0.0
                for j in range(n_x):
                    if Hs[a + r, j] != 0.0:
                        s += Pc[i, j] * Hs[a + r, j]
                PHc[i, r] = s
        for r in range(rc):
            for c in range(r + 1):
                s = 0.0
                u = 0.0
                for j in range(n_x):
                    if Hs[a + r, j] != 0.0:
                        s += Hs[a + r, j] * PHc[j, c]
                        for i in range(n_x):
                            u += Hs[a + r, j] * P_pred[j, i] * Hs[a + c, i]
                Sc[r, c] = s
                Sc[c, r] = s
                Sr[r, c] = u
                Sr[c, r] = u

    return chunk_covariances_n


def _layout_chunk_gain(n_x):
    @per_layout(n_x)
    def chunk_gain_n(PHc, S_inv, rc, Kc):
        """Kc = PHc S_inv (n, rc): the chunk's optimal gain."""
        for i in range(n_x):
            for c in range(rc):
                s = 0.0
                for r in range(rc):
                    s += PHc[i, r] * S_inv[r, c]
                Kc[i, c] = s

    return chunk_gain_n


def _layout_fold_chunk_gain(n_x):
    @per_layout(n_x)
    def fold_chunk_gain_n(G, Kc, Hs, a, rc, HG):
        """G[:, :a] -= Kc (H_c G[:, :a]); G[:, a:a+rc] = Kc (HG scratch (rc, a))."""
        if a > 0:
            for r in range(rc):
                for c in range(a):
                    s = 0.0
                    for j in range(n_x):
                        if Hs[a + r, j] != 0.0:
                            s += Hs[a + r, j] * G[j, c]
                    HG[r, c] = s
            for i in range(n_x):
                for c in range(a):
                    s = 0.0
                    for r in range(rc):
                        s += Kc[i, r] * HG[r, c]
                    G[i, c] -= s
        for i in range(n_x):
            for c in range(rc):
                G[i, a + c] = Kc[i, c]

    return fold_chunk_gain_n


def _layout_chunk_posterior(n_x):
    @per_layout(n_x)
    def chunk_posterior_n(Pc, Kc, Hs, a, rc, blk_R, blk_w, blk_start, b_lo, b_hi, KcH, AP, Pn):
        """Pc <- (I - Kc Hc) Pc (I - Kc Hc)' + Kc Rc Kc', symmetrized: the optimal filter's covariance after the
        chunk of blocks b_lo..b_hi-1 (rows a..a+rc-1), for the next chunk (KcH, AP, Pn scratch (n, n))."""
        for i in range(n_x):
            for j in range(n_x):
                s = 0.0
                for r in range(rc):
                    s += Kc[i, r] * Hs[a + r, j]
                KcH[i, j] = (1.0 if i == j else 0.0) - s
        for i in range(n_x):
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += KcH[i, k] * Pc[k, j]
                AP[i, j] = s
        for i in range(n_x):
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += AP[i, k] * KcH[j, k]
                Pn[i, j] = s
        for b in range(b_lo, b_hi):
            b0 = blk_start[b] - a
            d = blk_start[b + 1] - blk_start[b]
            for i in range(n_x):
                for j in range(n_x):
                    s = 0.0
                    for r in range(d):
                        for c in range(d):
                            s += Kc[i, b0 + r] * blk_R[b, r, c] / blk_w[b] * Kc[j, b0 + c]
                    Pn[i, j] += s
        for i in range(n_x):
            for j in range(i, n_x):
                v = 0.5 * (Pn[i, j] + Pn[j, i])
                Pc[i, j] = v
                Pc[j, i] = v

    return chunk_posterior_n


chunk_covariances_dim8, chunk_covariances_dim9 = (_layout_chunk_covariances(n) for n in LAYOUT_DIMS)
chunk_gain_dim8, chunk_gain_dim9 = (_layout_chunk_gain(n) for n in LAYOUT_DIMS)
fold_chunk_gain_dim8, fold_chunk_gain_dim9 = (_layout_fold_chunk_gain(n) for n in LAYOUT_DIMS)
chunk_posterior_dim8, chunk_posterior_dim9 = (_layout_chunk_posterior(n) for n in LAYOUT_DIMS)


def _layout_chunked_gain(n_x):
    @per_layout(n_x)
    def chunked_gain_n(P_pred, Hs, nus, blk_R, blk_w, blk_start, nb, m, row_src, row_fresh, t, rec_i, rec_f,
                       rec_nu, rec_S, rec, nu_off, S_off, counts, G, AP, Pn, w, idx, ws):
        """G (n, m): the unmasked gain of the whole stack, chunk by chunk; the records per chunk and source
        (counts[0..2] advanced). AP, Pn: (n, n) scratch; ws: float scratch. Returns the next record and its
        nu and S offsets."""
        for i in range(n_x):
            for c in range(m):
                G[i, c] = 0.0
        o = np.int64(0)
        Pc, o = take2d(ws, o, n_x, n_x)
        KcH, o = take2d(ws, o, n_x, n_x)
        rc_max = chunk_rows_max(blk_start, nb)
        PHc, o = take2d(ws, o, n_x, rc_max)
        Kc, o = take2d(ws, o, n_x, rc_max)
        HG, o = take2d(ws, o, rc_max, m)
        Sc, o = take2d(ws, o, rc_max, rc_max)
        Sr, o = take2d(ws, o, rc_max, rc_max)
        L, o = take2d(ws, o, rc_max, rc_max)
        Li, o = take2d(ws, o, rc_max, rc_max)
        S_inv, o = take2d(ws, o, rc_max, rc_max)
        Ss, o = take2d(ws, o, rc_max, rc_max)
        Ls, o = take2d(ws, o, rc_max, rc_max)
        nu_s, o = take(ws, o, rc_max)
        for i in range(n_x):
            for j in range(n_x):
                Pc[i, j] = P_pred[i, j]
        b_lo = np.int64(0)
        while b_lo < nb:
            b_hi = min(nb, b_lo + CHUNK_MEASUREMENTS)
            a, e = blk_start[b_lo], blk_start[b_hi]
            rc = e - a
            if n_x == BASE_DIM:
                chunk_covariances_dim8(Pc, P_pred, Hs, a, rc, PHc, Sc, Sr)
            else:
                chunk_covariances_dim9(Pc, P_pred, Hs, a, rc, PHc, Sc, Sr)
            add_block_noise(Sc, blk_R, blk_w, blk_start, b_lo, b_hi)
            add_block_noise(Sr, blk_R, blk_w, blk_start, b_lo, b_hi)
            inverse_spd(Sc, rc, L, Li, S_inv)
            if n_x == BASE_DIM:
                chunk_gain_dim8(PHc, S_inv, rc, Kc)
                fold_chunk_gain_dim8(G, Kc, Hs, a, rc, HG)
                if b_hi < nb:
                    chunk_posterior_dim8(Pc, Kc, Hs, a, rc, blk_R, blk_w, blk_start, b_lo, b_hi, KcH, AP, Pn)
            else:
                chunk_gain_dim9(PHc, S_inv, rc, Kc)
                fold_chunk_gain_dim9(G, Kc, Hs, a, rc, HG)
                if b_hi < nb:
                    chunk_posterior_dim9(Pc, Kc, Hs, a, rc, blk_R, blk_w, blk_start, b_lo, b_hi, KcH, AP, Pn)
            rec, nu_off, S_off = source_records(Sr, nus, row_src, row_fresh, a, e, t, rec_i, rec_f, rec_nu, rec_S,
                                                rec, nu_off, S_off, idx, Ss, Ls, nu_s, w, counts)
            b_lo = b_hi
        return rec, nu_off, S_off

    return chunked_gain_n


chunked_gain_dim8, chunked_gain_dim9 = (_layout_chunked_gain(n) for n in LAYOUT_DIMS)
