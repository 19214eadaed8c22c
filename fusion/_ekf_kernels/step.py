"""One tick's own stages, for this tick and for each remembered tick a replay re-runs: predict, then correct
with the tick's rows (psi wrapped when it has none)."""

from __future__ import annotations

from .correct import correct_dim8, correct_dim9
from .jit import BASE_DIM, LAYOUT_DIMS, per_layout
from .layout import I_C_IRLS
from .predict import predict_dim8, predict_dim9, wrap_heading


def _layout_step(n_x):
    @per_layout(n_x, inline=True)
    def step_n(x, P, Ts, t, model_params, xn, F, tmp, sources, masks, meas_src, meas_f, lo, hi, rec_i, rec_f, rec_nu,
               rec_S, rec, nu_off, S_off, counts, gated_counts, ws, wsi, ibuf):
        """x, P predicted by Ts [s] (when it is positive) and corrected at time t with rows lo..hi-1, records from
        record rec / offsets nu_off, S_off on (``correct_n``: counts says what it wrote). True when there were
        rows to correct with."""
        if Ts > 0.0:
            if n_x == BASE_DIM:
                predict_dim8(x, P, Ts, model_params, xn, F, tmp)
            else:
                predict_dim9(x, P, Ts, model_params, xn, F, tmp)
        if hi > lo:
            if n_x == BASE_DIM:
                correct_dim8(x, P, sources, masks, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S, rec,
                             nu_off, S_off, counts, gated_counts, ws, wsi)
            else:
                correct_dim9(x, P, sources, masks, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S, rec,
                             nu_off, S_off, counts, gated_counts, ws, wsi)
            ibuf[I_C_IRLS] += counts[4]
            return True
        wrap_heading(x)
        return False

    return step_n


step_dim8, step_dim9 = (_layout_step(n) for n in LAYOUT_DIMS)
