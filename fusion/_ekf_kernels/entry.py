"""The entry points Python calls: the online step (one tick of packed measurements) and the whole-log loop.

Both borrow their array arguments first (``views.borrow``: no reference counting below them), then run
``tick.tick_n`` per tick.
"""

from __future__ import annotations

import numpy as np

from .jit import BASE_DIM, LAYOUT_DIMS, jit, per_layout
from .layout import (
    ERR_PACKING,
    EVENTS,
    I_F_RAW,
    I_NEED_IN,
    I_RAW_CAP,
    I_REC_N,
    MEAS_COV,
    MEAS_FLAGS,
    MEAS_HAS_COV,
    MEAS_T,
    MEAS_VAL,
    NEED_CAPACITY,
    OK,
    SRC_DIM,
)
from .tick import tick_dim8, tick_dim9
from .views import borrow, input_views, record_views, region, sources_view, state_views


@jit
def unpack_raw(raw, sources, in_src, in_f, ibuf):
    """Parse the packed measurements raw into the input rows in_src, in_f: (OK, how many), or (ERR_PACKING, 0)
    when they do not parse, or (NEED_CAPACITY, 0) with ibuf[I_NEED_IN] set when the rows are too few.

    Per measurement: [source row, has covariance (0/1), stamp [s], value (dim), covariance (dim x dim, when
    it has one)]."""
    n = np.int64(0)  # not the literal 0, which numba would pass on to tick_n (see online_n)
    o = 0
    N = raw.size
    while o < N:
        if n == in_src.size:
            ibuf[I_NEED_IN] = 2 * in_src.size
            return NEED_CAPACITY, n
        if o + 3 > N:
            return ERR_PACKING, n
        si = int(raw[o])
        if si < 0 or si >= sources.shape[0]:
            return ERR_PACKING, n
        has_cov = raw[o + 1] != 0.0
        dim = int(sources[si, SRC_DIM])
        size = 3 + dim + (dim * dim if has_cov else 0)
        if o + size > N:
            return ERR_PACKING, n
        in_src[n] = si
        in_f[n, MEAS_T] = raw[o + 2]
        in_f[n, MEAS_FLAGS] = 0.0
        for r in range(dim):
            in_f[n, MEAS_VAL + r] = raw[o + 3 + r]
        if has_cov:
            in_f[n, MEAS_HAS_COV] = 1.0
            for r in range(dim):
                for c in range(dim):
                    in_f[n, MEAS_COV + 3 * r + c] = raw[o + 3 + dim + dim * r + c]
        else:
            in_f[n, MEAS_HAS_COV] = 0.0
        o += size
        n += 1
    return OK, n


def _layout_online(n_x):
    @per_layout(n_x)
    def online_n(fbuf, ibuf, t, n_raw):
        """The online step: unpack one tick's measurements from the first n_raw floats of the raw region and
        run ``tick_n``.

        The raw region (fbuf from ibuf[I_F_RAW], ibuf[I_RAW_CAP] floats; the caller copies the tick's packed
        bytes there) holds the packed measurements ``unpack_raw`` reads. Records go to the last-tick record
        region. Returns tick_n's status (ERR_PACKING when the rows do not parse).
        """
        fbuf = borrow(fbuf)  # no reference counting below (see fusion._ekf_kernels.views)
        ibuf = borrow(ibuf)
        if n_raw < 0 or n_raw > ibuf[I_RAW_CAP]:
            return ERR_PACKING
        in_src, in_f = input_views(fbuf, ibuf)
        status, n = unpack_raw(region(fbuf, ibuf, I_F_RAW, n_raw), sources_view(fbuf, ibuf), in_src, in_f, ibuf)
        if status != OK:
            return status
        rec_i, rec_f, rec_nu, rec_S = record_views(fbuf, ibuf)
        # np.int64(0), not the literal 0: numba compiles a kernel once per literal argument it is called with,
        # and a caller's typing passes call its callees with the literals they see first (0 before the loop
        # that makes it an int64). Literal zeros here and in correct_n compiled correct_n six times and
        # update_n four: 78 s of a cold compile of one layout, 35 s without them.
        zero = np.int64(0)
        if n_x == BASE_DIM:
            return tick_dim8(fbuf, ibuf, t, in_src, in_f, zero, n, rec_i, rec_f, rec_nu, rec_S, zero, zero, zero)
        return tick_dim9(fbuf, ibuf, t, in_src, in_f, zero, n, rec_i, rec_f, rec_nu, rec_S, zero, zero, zero)

    return online_n


def _layout_run(n_x):
    @per_layout(n_x)
    def run_n(fbuf, ibuf, tick_t, tick_lo, meas_src, meas_f, k0, out_x, out_P, rec_i, rec_f, rec_nu, rec_S,
              rec_tick, progress):
        """The whole-log loop from tick k0: ``tick_n`` per tick, x, P after each into out_x (K, n), out_P.

        progress (4,) int64: [next tick, records, nu entries, S entries] written so far (the caller
        resumes from it after growing a capacity). Returns the first status that is not OK (the
        tick it stopped at is progress[0]), or OK when every tick ran.
        """
        fbuf, ibuf, tick_t, tick_lo = borrow(fbuf), borrow(ibuf), borrow(tick_t), borrow(tick_lo)
        meas_src, rec_nu, rec_S, rec_tick, progress = (borrow(meas_src), borrow(rec_nu), borrow(rec_S),
                                                       borrow(rec_tick), borrow(progress))
        x, P = state_views(fbuf, ibuf, n_x)
        for k in range(k0, tick_t.size):
            rec, nu_off, S_off = progress[1], progress[2], progress[3]
            if n_x == BASE_DIM:
                status = tick_dim8(fbuf, ibuf, tick_t[k], meas_src, meas_f, tick_lo[k], tick_lo[k + 1],
                                   rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off)
            else:
                status = tick_dim9(fbuf, ibuf, tick_t[k], meas_src, meas_f, tick_lo[k], tick_lo[k + 1],
                                   rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off)
            if status != OK and status != EVENTS:
                progress[0] = k
                return status
            n_rec = ibuf[I_REC_N]
            nu_end, S_end = nu_off, S_off
            for r in range(rec, rec + n_rec):
                rec_tick[r] = k
                nu_end = max(nu_end, rec_i[r, 3] + rec_i[r, 1])
                S_end = max(S_end, rec_i[r, 4] + rec_i[r, 1] * rec_i[r, 1])
            progress[1] = rec + n_rec
            progress[2] = nu_end
            progress[3] = S_end
            for i in range(n_x):
                out_x[k, i] = x[i]
                for j in range(n_x):
                    out_P[k, i, j] = P[i, j]
            progress[0] = k + 1
        return OK

    return run_n


online_dim8, online_dim9 = (_layout_online(n) for n in LAYOUT_DIMS)
run_dim8, run_dim9 = (_layout_run(n) for n in LAYOUT_DIMS)
