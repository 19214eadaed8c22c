"""One tick of the compiled EKF: the stages in order (see the package's docstring).

``tick_n`` validates the rows, classifies the late ones, checks every capacity it will need (returning
NEED_CAPACITY, changing nothing, when one is short), then changes the state: drops, late rows placed and
replayed, this tick's prediction and correction, the finite-state guard, and the tick remembered.
"""

from __future__ import annotations

import math

import numpy as np

from .history import remember_dim8, remember_dim9
from .jit import BASE_DIM, LAYOUT_DIMS, jit_inline, per_layout
from .late import classify_late, count_late, forget_old_ticks, place_late
from .layout import (
    ERR_NONFINITE_STATE,
    EV_GATED,
    EVENTS,
    F_HISTORY_S,
    F_T_PREV,
    I_C_LATE_APPLIED,
    I_EVENTS,
    I_F_MASKS,
    I_F_PARAMS,
    I_FAILED,
    I_HAS_PREV,
    I_HISTORY_ON,
    I_HR_COUNT,
    I_HR_HEAD,
    I_HR_MAX,
    I_MS_BASE,
    I_MS_CAP,
    I_MS_END,
    I_NEED_HIST,
    I_NEED_NU,
    I_NEED_REC,
    I_NEED_S,
    I_NEED_STORE,
    I_NEED_WS,
    I_NSRC,
    I_O_GATED,
    I_O_ISCR,
    I_POLICY,
    I_REC_N,
    I_WS_MEAS,
    NEED_CAPACITY,
    OK,
    POLICY_APPLY,
    POLICY_REPLAY,
    record_need,
)
from .replay import replay_dim8, replay_dim9
from .step import step_dim8, step_dim9
from .validation import check_tick, drop_nonfinite
from .views import history_views, region, region2d, scratch_views, sources_view, state_views, workspace_views


@jit_inline
def capacity_short(ibuf, hr_cnt, head, count, first_target, n_late, n_in, rec0, nu0, S0, rec_i, rec_nu, rec_S,
                   history):
    """True when a capacity the tick needs is short, with its NEED_* slots set: the workspace and records of
    this tick's n_in rows, and of each remembered tick a replay re-runs (from ring position first_target on,
    each with up to n_late more rows); with the history, the row store and the ring."""
    hr_cap = hr_cnt.size
    need_meas = n_in
    rec_need, nu_need, S_need = record_need(n_in)
    if first_target < count:
        for p in range(first_target, count):
            e = (head + p) % hr_cap
            need_meas = max(need_meas, hr_cnt[e] + n_late)
            a, b, c = record_need(hr_cnt[e] + n_late)
            rec_need += a
            nu_need += b
            S_need += c
    short = False
    ibuf[I_NEED_WS] = 0
    ibuf[I_NEED_REC] = 0
    ibuf[I_NEED_STORE] = 0
    ibuf[I_NEED_HIST] = 0
    if need_meas > ibuf[I_WS_MEAS]:
        ibuf[I_NEED_WS] = need_meas
        short = True
    if rec0 + rec_need > rec_i.shape[0] or nu0 + nu_need > rec_nu.size or S0 + S_need > rec_S.size:
        ibuf[I_NEED_REC] = rec0 + rec_need
        ibuf[I_NEED_NU] = nu0 + nu_need
        ibuf[I_NEED_S] = S0 + S_need
        short = True
    if history:
        live = ibuf[I_MS_END] - ibuf[I_MS_BASE]
        if live + n_in > ibuf[I_MS_CAP]:
            ibuf[I_NEED_STORE] = live + n_in
            short = True
        if count == hr_cap and hr_cap < ibuf[I_HR_MAX]:
            ibuf[I_NEED_HIST] = min(2 * hr_cap, ibuf[I_HR_MAX])
            short = True
    return short


@jit_inline
def total(counts):
    """The sum of an int64 array."""
    s = 0
    for i in range(counts.size):
        s += counts[i]
    return s


@jit_inline
def all_finite(x, P):
    finite = True
    for i in range(x.shape[0]):
        finite = finite and math.isfinite(x[i])
        for j in range(x.shape[0]):
            finite = finite and math.isfinite(P[i, j])
    return finite


def _layout_tick(n_x):
    @per_layout(n_x)
    def tick_n(fbuf, ibuf, t, meas_src, meas_f, lo, hi, rec_i, rec_f, rec_nu, rec_S, rec0, nu0, S0):
        """One initialized tick at time t [s] with measurement rows lo..hi-1 (see the module docstring). Records go
        to rec_* from record rec0 / offsets nu0, S0; ibuf[I_REC_N] and the NEED_* slots tell what was written or
        what capacity is short. Returns a status (OK, ERR_*, NEED_CAPACITY)."""
        sources, (x, P) = sources_view(fbuf, ibuf), state_views(fbuf, ibuf, n_x)
        model_params, masks = region(fbuf, ibuf, I_F_PARAMS, 1 + n_x), region2d(fbuf, ibuf, I_F_MASKS, 2, n_x)
        xn, F, tmp, C3, L3 = scratch_views(fbuf, ibuf, n_x)
        ws, wsi = workspace_views(fbuf, ibuf, n_x)
        gated_counts = region(ibuf, ibuf, I_O_GATED, ibuf[I_NSRC])
        iscr = region(ibuf, ibuf, I_O_ISCR, 16)
        counts, vout = iscr[0:8], iscr[8:11]
        ibuf[I_REC_N] = 0
        status = check_tick(fbuf, ibuf, t, sources, meas_src, meas_f, lo, hi, vout, C3, L3)
        if status != OK:
            return status
        t_prev, has_prev = fbuf[F_T_PREV], ibuf[I_HAS_PREV] != 0
        n_bad, policy, history_s = vout[0], ibuf[I_POLICY], fbuf[F_HISTORY_S]
        history = ibuf[I_HISTORY_ON] != 0 and policy == POLICY_REPLAY
        hr_t, hr_x, hr_P, hr_lo, hr_cnt, ms_src, ms_f = history_views(fbuf, ibuf, n_x)
        # -- classify the late rows (not after the previous tick), changing nothing yet but the forgotten ticks
        head, count = ibuf[I_HR_HEAD], ibuf[I_HR_COUNT]
        n_late, first_target = np.int64(0), count  # not the literal 0 (see entry.online_n)
        if has_prev and policy != POLICY_APPLY:
            if history:
                head, count = forget_old_ticks(ibuf, hr_t, hr_lo, t, history_s)
            n_late, first_target = classify_late(meas_src, meas_f, lo, hi, t_prev, t, history, history_s, hr_t, head,
                                                 count)
        n_in = hi - lo
        if capacity_short(ibuf, hr_cnt, head, count, first_target, n_late, n_in, rec0, nu0, S0, rec_i, rec_nu, rec_S,
                          history):
            return NEED_CAPACITY
        # -- from here on the tick changes the state
        g0 = total(gated_counts)
        if n_bad > 0:
            drop_nonfinite(ibuf, sources, meas_src, meas_f, lo, hi, n_bad)
        rec, nu_off, S_off = rec0, nu0, S0
        if n_late > 0:
            if place_late(ibuf, policy, history, t, t_prev, history_s, meas_src, meas_f, lo, hi, hr_t, hr_lo, hr_cnt,
                          ms_src, ms_f, head, count) > 0:
                if n_x == BASE_DIM:
                    rec, nu_off, S_off = replay_dim8(x, P, sources, masks, model_params, xn, F, tmp, ibuf, hr_t, hr_x,
                                                     hr_P, hr_lo, hr_cnt, ms_src, ms_f, head, count, first_target,
                                                     rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts,
                                                     gated_counts, ws, wsi)
                else:
                    rec, nu_off, S_off = replay_dim9(x, P, sources, masks, model_params, xn, F, tmp, ibuf, hr_t, hr_x,
                                                     hr_P, hr_lo, hr_cnt, ms_src, ms_f, head, count, first_target,
                                                     rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts,
                                                     gated_counts, ws, wsi)
        elif policy == POLICY_APPLY and has_prev:
            ibuf[I_C_LATE_APPLIED] += count_late(meas_src, meas_f, lo, hi, t_prev)
        # -- this tick: predict, correct with the rest
        Ts = t - t_prev if has_prev else 0.0
        if n_x == BASE_DIM:
            corrected = step_dim8(x, P, Ts, t, model_params, xn, F, tmp, sources, masks, meas_src, meas_f, lo, hi,
                                  rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws, wsi, ibuf)
        else:
            corrected = step_dim9(x, P, Ts, t, model_params, xn, F, tmp, sources, masks, meas_src, meas_f, lo, hi,
                                  rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws, wsi, ibuf)
        if corrected:
            rec += counts[0]
        if total(gated_counts) > g0:
            ibuf[I_EVENTS] |= EV_GATED
        ibuf[I_REC_N], ibuf[I_HAS_PREV], fbuf[F_T_PREV] = rec - rec0, 1, t
        # -- the guard: never a non-finite estimate
        if not all_finite(x, P):
            ibuf[I_FAILED] = 1
            return ERR_NONFINITE_STATE
        # -- remember the tick (its posterior and its usable rows) for replays
        if history:
            if n_x == BASE_DIM:
                remember_dim8(fbuf, ibuf, t, meas_src, meas_f, lo, hi)
            else:
                remember_dim9(fbuf, ibuf, t, meas_src, meas_f, lo, hi)
        return EVENTS if ibuf[I_EVENTS] != 0 else OK

    return tick_n


tick_dim8, tick_dim9 = (_layout_tick(n) for n in LAYOUT_DIMS)
