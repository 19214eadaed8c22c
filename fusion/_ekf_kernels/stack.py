"""The fusion stage: each of a tick's measurements linearized at the prediction, gated on its own NIS, and
the rest stacked (H, nu and the noise blocks) for one update.

A block is one measurement: rows blk_start[b]..blk_start[b+1]-1 of the stack, noise blk_R[b] / blk_w[b]
(the weight of its robust loss, 1 to start), blk_loss[b] its source row when that source has a huber or
cauchy loss (else -1); row_src and row_fresh say per row whose it is and whether it is seen for the first
time (not FLAG_COUNTED).
"""

from __future__ import annotations

import numpy as np

from ..model_kernels import KIND_POSE, measure_dim8, measure_dim9, wrap
from .jit import BASE_DIM, LAYOUT_DIMS, per_layout
from .layout import (
    FLAG_COUNTED,
    LOSS_CAUCHY,
    LOSS_HUBER,
    MEAS_COV,
    MEAS_FLAGS,
    MEAS_HAS_COV,
    MEAS_VAL,
    SRC_ABS,
    SRC_GATE,
    SRC_KIND,
    SRC_LOSS,
    SRC_P0,
    SRC_P1,
    SRC_R,
)
from .linalg import nis_of
from .records import write_innovation


def _layout_linearize(n_x):
    @per_layout(n_x, inline=True)
    def linearize_n(sources, meas_f, q, si, x, z_hat, Hm, nu, R):
        """Row q (of source si) linearized at x: z_hat = h(x), Hm = H(x) (dim, n), nu = z - z_hat (a pose's
        psi wrapped) and R its noise (the row's own covariance, else the source's). Returns dim."""
        kind = int(sources[si, SRC_KIND])
        if n_x == BASE_DIM:
            dim = measure_dim8(kind, sources[si, SRC_P0], sources[si, SRC_P1], x, z_hat, Hm)
        else:
            dim = measure_dim9(kind, sources[si, SRC_P0], sources[si, SRC_P1], x, z_hat, Hm)
        for r in range(dim):
            nu[r] = meas_f[q, MEAS_VAL + r] - z_hat[r]
        if kind == KIND_POSE:
            nu[2] = wrap(nu[2])
        has_cov = meas_f[q, MEAS_HAS_COV] != 0.0
        for r in range(dim):
            for c in range(dim):
                R[r, c] = meas_f[q, MEAS_COV + 3 * r + c] if has_cov else sources[si, SRC_R + 3 * r + c]
        return dim

    return linearize_n


def _layout_gate_nis(n_x):
    @per_layout(n_x, inline=True)
    def gate_nis_n(P, Hm, R, dim, nu, Sm, Lm, w):
        """The NIS of one linearized measurement alone, nu' S_m^-1 nu with S_m = H P H' + R (into Sm)."""
        for r in range(dim):
            for c in range(dim):
                s = 0.0
                for i in range(n_x):
                    if Hm[r, i] != 0.0:
                        t2 = 0.0
                        for j in range(n_x):
                            t2 += P[i, j] * Hm[c, j]
                        s += Hm[r, i] * t2
                Sm[r, c] = s + R[r, c]
        return nis_of(Sm, dim, Lm, nu, w)

    return gate_nis_n


def _layout_push_block(n_x):
    @per_layout(n_x, inline=True)
    def push_block_n(sources, si, fresh, dim, Hm, nu, R, m, nb, Hs, nus, blk_R, blk_w, blk_start, blk_loss,
                     row_src, row_fresh):
        """Append block nb (a measurement of source si: its dim rows of Hm and nu, noise R) at row m of the
        stack; True when its source has a robust loss."""
        blk_start[nb] = m
        for r in range(dim):
            for c in range(dim):
                blk_R[nb, r, c] = R[r, c]
            for j in range(n_x):
                Hs[m + r, j] = Hm[r, j]
            nus[m + r] = nu[r]
            row_src[m + r] = si
            row_fresh[m + r] = fresh
        blk_w[nb] = 1.0
        loss = int(sources[si, SRC_LOSS])
        blk_loss[nb] = si if (loss == LOSS_HUBER or loss == LOSS_CAUCHY) else -1
        return blk_loss[nb] >= 0

    return push_block_n


linearize_dim8, linearize_dim9 = (_layout_linearize(n) for n in LAYOUT_DIMS)
gate_nis_dim8, gate_nis_dim9 = (_layout_gate_nis(n) for n in LAYOUT_DIMS)
push_block_dim8, push_block_dim9 = (_layout_push_block(n) for n in LAYOUT_DIMS)


def _layout_stack(n_x):
    @per_layout(n_x, inline=True)
    def stack_n(x, P, sources, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off,
                gated_counts, Hs, nus, blk_R, blk_w, blk_start, blk_loss, row_src, row_fresh, one):
        """Linearize rows lo..hi-1 at x, P; record and count (gated_counts[si], fresh rows only) the gated ones;
        stack the rest (blk_start[nb] = m closes the stack). one: one measurement's scratch (z_hat, Hm, nu, R,
        Sm, Lm, w), a tuple because numba inlines no call of 30 arguments or more.

        Returns (m rows, nb blocks, gated, any absolute source fused, any robust loss, the next record and
        its nu and S offsets)."""
        z_hat, Hm, nu, R, Sm, Lm, w = one
        n_gated = np.int64(0)  # counters start as np.int64(0), not 0: see entry.online_n
        m = np.int64(0)
        nb = np.int64(0)
        any_absolute = False
        robust = False
        for q in range(lo, hi):
            si = meas_src[q]
            if si < 0:
                continue
            if n_x == BASE_DIM:
                dim = linearize_dim8(sources, meas_f, q, si, x, z_hat, Hm, nu, R)
            else:
                dim = linearize_dim9(sources, meas_f, q, si, x, z_hat, Hm, nu, R)
            fresh = 0 if meas_f[q, MEAS_FLAGS] == FLAG_COUNTED else 1
            gate = sources[si, SRC_GATE]
            if gate < np.inf:
                if n_x == BASE_DIM:
                    nis = gate_nis_dim8(P, Hm, R, dim, nu, Sm, Lm, w)
                else:
                    nis = gate_nis_dim9(P, Hm, R, dim, nu, Sm, Lm, w)
                if nis > gate:
                    write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, dim, np.int64(1), fresh, nu_off, S_off,
                                     nis, t, nu, Sm)
                    nu_off += dim
                    S_off += dim * dim
                    rec += 1
                    n_gated += 1
                    if fresh:
                        gated_counts[si] += 1
                    continue
            if n_x == BASE_DIM:
                robust_block = push_block_dim8(sources, si, fresh, dim, Hm, nu, R, m, nb, Hs, nus, blk_R, blk_w,
                                               blk_start, blk_loss, row_src, row_fresh)
            else:
                robust_block = push_block_dim9(sources, si, fresh, dim, Hm, nu, R, m, nb, Hs, nus, blk_R, blk_w,
                                               blk_start, blk_loss, row_src, row_fresh)
            robust = robust or robust_block
            m += dim
            nb += 1
            if sources[si, SRC_ABS] != 0.0:
                any_absolute = True
        blk_start[nb] = m
        return m, nb, n_gated, any_absolute, robust, rec, nu_off, S_off

    return stack_n


stack_dim8, stack_dim9 = (_layout_stack(n) for n in LAYOUT_DIMS)
