"""The history of a replaying filter: a ring of remembered ticks (time, posterior x and P, its rows) and the
row store that holds those ticks' measurement rows in tick order (``views.history_views``).

The ring's live ticks are positions 0..count-1 from its head; tick e's rows are
ms rows hr_lo[e]..hr_lo[e]+hr_cnt[e]-1, and the store's live rows are I_MS_BASE..I_MS_END-1.
"""

from __future__ import annotations

from .jit import LAYOUT_DIMS, jit, per_layout
from .layout import (
    EV_TRUNCATED,
    FLAG_COUNTED,
    I_C_TRUNCATED,
    I_EVENTS,
    I_HR_COUNT,
    I_HR_HEAD,
    I_MS_BASE,
    I_MS_CAP,
    I_MS_END,
    MEAS_COLS,
    MEAS_FLAGS,
)
from .views import history_views, state_views


@jit
def compact_row_store(ibuf, ms_src, ms_f, hr_lo, head, count, hr_cap):
    """Move the store's live rows to its front (and the ring's row offsets with them)."""
    base = ibuf[I_MS_BASE]
    for r in range(ibuf[I_MS_END] - base):
        ms_src[r] = ms_src[base + r]
        for c in range(MEAS_COLS):
            ms_f[r, c] = ms_f[base + r, c]
    for p in range(count):
        hr_lo[(head + p) % hr_cap] -= base
    ibuf[I_MS_END] -= base
    ibuf[I_MS_BASE] = 0


@jit
def store_posterior(hr_x, hr_P, e, x, P):
    """The ring's tick e gets the posterior x, P."""
    for i in range(x.shape[0]):
        hr_x[e, i] = x[i]
        for j in range(x.shape[0]):
            hr_P[e, i, j] = P[i, j]


def _layout_remember(n_x):
    @per_layout(n_x)
    def remember_n(fbuf, ibuf, t, meas_src, meas_f, lo, hi):
        """Append the tick at t [s] to the history: the posterior x, P in fbuf and rows lo..hi-1 not skipped.

        The caller made room (``tick_n`` checks the capacities first); at the ring's size limit the
        oldest tick is forgotten (counted: I_C_TRUNCATED).
        """
        x, P = state_views(fbuf, ibuf, n_x)
        hr_t, hr_x, hr_P, hr_lo, hr_cnt, ms_src, ms_f = history_views(fbuf, ibuf, n_x)
        hr_cap = hr_t.size
        head = ibuf[I_HR_HEAD]
        count = ibuf[I_HR_COUNT]
        n_in = 0
        for q in range(lo, hi):
            if meas_src[q] >= 0:
                n_in += 1
        if count == hr_cap:  # at the ring's size limit: the oldest tick goes
            head = (head + 1) % hr_cap
            count -= 1
            if ibuf[I_C_TRUNCATED] == 0:
                ibuf[I_EVENTS] |= EV_TRUNCATED
            ibuf[I_C_TRUNCATED] += 1
            ibuf[I_MS_BASE] = hr_lo[head]
        if ibuf[I_MS_END] + n_in > ibuf[I_MS_CAP]:
            compact_row_store(ibuf, ms_src, ms_f, hr_lo, head, count, hr_cap)
        e = (head + count) % hr_cap
        end = ibuf[I_MS_END]
        hr_t[e] = t
        hr_lo[e] = end
        n_rows = 0
        for q in range(lo, hi):
            if meas_src[q] >= 0:
                ms_src[end + n_rows] = meas_src[q]
                for c in range(MEAS_COLS):
                    ms_f[end + n_rows, c] = meas_f[q, c]
                ms_f[end + n_rows, MEAS_FLAGS] = FLAG_COUNTED
                n_rows += 1
        hr_cnt[e] = n_rows
        ibuf[I_MS_END] = end + n_rows
        store_posterior(hr_x, hr_P, e, x, P)
        if count == 0:
            ibuf[I_MS_BASE] = end
        ibuf[I_HR_HEAD] = head
        ibuf[I_HR_COUNT] = count + 1

    return remember_n


remember_dim8, remember_dim9 = (_layout_remember(n) for n in LAYOUT_DIMS)
