"""The correction of one tick: its measurements stacked (``stack``), one update (``update``), repeated with
reweighted noise while a robust loss's weights move (``robust``)."""

from __future__ import annotations

import numpy as np

from .jit import BASE_DIM, LAYOUT_DIMS, jit_inline, per_layout
from .layout import IRLS_MAX_ITERATIONS, IRLS_WEIGHT_TOL
from .predict import wrap_heading
from .robust import irls_weights_dim8, irls_weights_dim9
from .stack import stack_dim8, stack_dim9
from .update import update_dim8, update_dim9
from .views import take, take2d, take3d


@jit_inline
def correction_workspace(ws, wsi, n_meas, n_x):
    """The correction's views of its float and int workspaces for n_meas rows, carved front to back (what
    ``layout.workspace_lengths`` counts): the stack (Hs, nus, blk_R, blk_w, blk_w_new), one measurement's
    (z_hat, Hm, Sm, Lm, nu, R), w, x_pred, dx, P_pred and the rest for the update; int: row_src, row_fresh,
    blk_start, blk_loss and the rest for the update."""
    rc = 3 * n_meas
    o = np.int64(0)
    Hs, o = take2d(ws, o, rc, n_x)
    nus, o = take(ws, o, rc)
    blk_R, o = take3d(ws, o, n_meas, 3, 3)
    blk_w, o = take(ws, o, n_meas)
    blk_w_new, o = take(ws, o, n_meas)
    z_hat, o = take(ws, o, 3)
    Hm, o = take2d(ws, o, 3, n_x)
    Sm, o = take2d(ws, o, 3, 3)
    Lm, o = take2d(ws, o, 3, 3)
    nu, o = take(ws, o, 3)
    R, o = take2d(ws, o, 3, 3)
    w, o = take(ws, o, rc + 3)
    x_pred, o = take(ws, o, n_x)
    dx, o = take(ws, o, n_x)
    P_pred, o = take2d(ws, o, n_x, n_x)
    oi = np.int64(0)
    row_src, oi = take(wsi, oi, rc)
    row_fresh, oi = take(wsi, oi, rc)
    blk_start, oi = take(wsi, oi, n_meas + 1)
    blk_loss, oi = take(wsi, oi, n_meas)
    return (Hs, nus, blk_R, blk_w, blk_w_new, z_hat, Hm, Sm, Lm, nu, R, w, x_pred, dx, P_pred, ws[o:], row_src,
            row_fresh, blk_start, blk_loss, wsi[oi:])


def _layout_correct(n_x):
    @per_layout(n_x)
    def correct_n(x, P, sources, masks, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S,
                  rec0, nu_off0, S_off0, counts, gated_counts, ws, wsi):
        """Correct x, P in place with measurement rows lo..hi-1 (the tick's), as ``fusion.ekf.Ekf`` describes.

        Every measurement is linearized at the predicted x; each is gated on its
        own NIS when its source has a gate; the rest are stacked into one update
        (``update_n``) with the Kalman gain's rows masked (wheel speeds only without an absolute
        source), psi wrapped (also when nothing is fused). Sources with a huber or cauchy loss
        are reweighted per measurement: the update is repeated from the prediction with R / w,
        w the loss's weight of the measurement's linearized posterior residual whitened by its R,
        from w = 1 until no weight moves by more than IRLS_WEIGHT_TOL (at most
        IRLS_MAX_ITERATIONS updates). Innovation records (time t) are written from record rec0 /
        offsets nu_off0, S_off0 on: gated ones in measurement order, then one per fused source in
        order of first appearance; counts (8,) int64 receives [records, nu entries, S entries,
        gated, updates]; gated_counts[si] counts the gated rows not flagged FLAG_COUNTED.
        ws, wsi: float and int64 scratch of at least ``workspace_size(hi - lo, n_x)``.
        """
        (Hs, nus, blk_R, blk_w, blk_w_new, z_hat, Hm, Sm, Lm, nu, R, w, x_pred, dx, P_pred, up, row_src, row_fresh,
         blk_start, blk_loss, upi) = correction_workspace(ws, wsi, hi - lo, n_x)
        if n_x == BASE_DIM:
            m, nb, n_gated, any_absolute, robust, rec, nu_off, S_off = stack_dim8(
                x, P, sources, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0,
                gated_counts, Hs, nus, blk_R, blk_w, blk_start, blk_loss, row_src, row_fresh, (z_hat, Hm, nu, R, Sm, Lm, w))
        else:
            m, nb, n_gated, any_absolute, robust, rec, nu_off, S_off = stack_dim9(
                x, P, sources, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0,
                gated_counts, Hs, nus, blk_R, blk_w, blk_start, blk_loss, row_src, row_fresh, (z_hat, Hm, nu, R, Sm, Lm, w))
        n_updates = 0
        if m > 0:
            for i in range(n_x):
                x_pred[i] = x[i]
                for j in range(n_x):
                    P_pred[i, j] = P[i, j]
            mask = masks[1] if any_absolute else masks[0]
            for it in range(IRLS_MAX_ITERATIONS):
                if n_x == BASE_DIM:
                    update_dim8(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src,
                                row_fresh, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, up, upi, dx)
                else:
                    update_dim9(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src,
                                row_fresh, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, up, upi, dx)
                n_updates += 1
                if not robust:
                    break
                if n_x == BASE_DIM:
                    delta = irls_weights_dim8(sources, Hs, nus, dx, blk_R, blk_w, blk_w_new, blk_start, blk_loss, nb,
                                              nu, Sm, Lm, w)
                else:
                    delta = irls_weights_dim9(sources, Hs, nus, dx, blk_R, blk_w, blk_w_new, blk_start, blk_loss, nb,
                                              nu, Sm, Lm, w)
                if delta <= IRLS_WEIGHT_TOL or it == IRLS_MAX_ITERATIONS - 1:
                    break
                for b in range(nb):
                    blk_w[b] = blk_w_new[b]
        else:
            wrap_heading(x)
            counts[0] = 0
            counts[1] = 0
            counts[2] = 0
        counts[0] += rec - rec0
        counts[1] += nu_off - nu_off0
        counts[2] += S_off - S_off0
        counts[3] = n_gated
        counts[4] = n_updates
        return n_gated

    return correct_n


correct_dim8, correct_dim9 = (_layout_correct(n) for n in LAYOUT_DIMS)
