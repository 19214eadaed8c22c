"""The replay stage: after late rows were inserted into the history, roll back to the remembered tick before
the earliest of them and re-run the remembered ticks from there (each: predict, correct with its rows)."""

from __future__ import annotations

from .history import store_posterior
from .jit import BASE_DIM, LAYOUT_DIMS, per_layout
from .layout import FLAG_COUNTED, I_C_REPLAY_TICKS, I_C_ROLLBACKS, MEAS_FLAGS
from .records import keep_fresh_records
from .step import step_dim8, step_dim9


def _layout_replay(n_x):
    @per_layout(n_x)
    def replay_n(x, P, sources, masks, model_params, xn, F, tmp, ibuf, hr_t, hr_x, hr_P, hr_lo, hr_cnt, ms_src, ms_f,
                 head, count, first_target, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws,
                 wsi):
        """x, P <- the posterior of ring position first_target - 1, then the ticks first_target..count-1 re-run
        (their posteriors stored again, their rows flagged FLAG_COUNTED). Only the records of rows seen for
        the first time are kept (the others were reported); returns the next record and its nu and S
        offsets."""
        hr_cap = hr_t.size
        ibuf[I_C_ROLLBACKS] += 1
        e0 = (head + first_target - 1) % hr_cap
        for i in range(n_x):
            x[i] = hr_x[e0, i]
            for j in range(n_x):
                P[i, j] = hr_P[e0, i, j]
        t_last = hr_t[e0]
        for p in range(first_target, count):
            e = (head + p) % hr_cap
            Ts = hr_t[e] - t_last
            t_last = hr_t[e]
            e_lo, e_hi = hr_lo[e], hr_lo[e] + hr_cnt[e]
            if n_x == BASE_DIM:
                corrected = step_dim8(x, P, Ts, hr_t[e], model_params, xn, F, tmp, sources, masks, ms_src, ms_f, e_lo,
                                      e_hi, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws,
                                      wsi, ibuf)
            else:
                corrected = step_dim9(x, P, Ts, hr_t[e], model_params, xn, F, tmp, sources, masks, ms_src, ms_f, e_lo,
                                      e_hi, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws,
                                      wsi, ibuf)
            if corrected:
                rec = keep_fresh_records(rec_i, rec_f, rec, counts[0])
                nu_off += counts[1]
                S_off += counts[2]
                for r in range(e_lo, e_hi):
                    ms_f[r, MEAS_FLAGS] = FLAG_COUNTED
            store_posterior(hr_x, hr_P, e, x, P)
            ibuf[I_C_REPLAY_TICKS] += 1
        return rec, nu_off, S_off

    return replay_n


replay_dim8, replay_dim9 = (_layout_replay(n) for n in LAYOUT_DIMS)
