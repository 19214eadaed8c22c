"""Late measurements (stamped at or before the previous tick) under the drop and replay policies: which
are late and where the replay would start, then each dropped, or inserted into the remembered tick its
stamp belongs to (``history``), for ``replay`` to re-run."""

from __future__ import annotations

import numpy as np

from .history import compact_row_store
from .jit import jit, jit_inline
from .layout import (
    EV_LATE_DROPPED,
    EV_TOO_OLD,
    I_C_LATE_DROPPED,
    I_C_REPLAYED,
    I_C_TOO_OLD,
    I_EVENTS,
    I_HR_COUNT,
    I_HR_HEAD,
    I_MS_BASE,
    I_MS_END,
    MEAS_COLS,
    MEAS_FLAGS,
    MEAS_T,
    POLICY_DROP,
    POLICY_REPLAY,
)


@jit_inline
def replayable(history, t, s_q, history_s, count, hr_t, head):
    """A late row stamped s_q can be replayed at tick t: the history is kept, the stamp is at most history_s
    old and after the oldest remembered tick."""
    return history and t - s_q <= history_s and count > 0 and s_q > hr_t[head]


@jit
def history_position(hr_t, head, count, s_q):
    """The ring position (from head) of the first remembered tick at or after the stamp s_q."""
    pos = count - 1
    while pos > 0 and hr_t[(head + pos - 1) % hr_t.size] >= s_q:
        pos -= 1
    return pos


@jit
def forget_old_ticks(ibuf, hr_t, hr_lo, t, history_s):
    """Forget the remembered ticks no replay from t may reach: keep the newest one at or before t - history_s.
    Returns the ring's (head, count)."""
    hr_cap = hr_t.size
    head = ibuf[I_HR_HEAD]
    count = ibuf[I_HR_COUNT]
    while count >= 2 and hr_t[(head + 1) % hr_cap] < t - history_s:
        head = (head + 1) % hr_cap
        count -= 1
    ibuf[I_HR_HEAD] = head
    ibuf[I_HR_COUNT] = count
    ibuf[I_MS_BASE] = hr_lo[head] if count > 0 else ibuf[I_MS_END]
    return head, count


@jit
def count_late(meas_src, meas_f, lo, hi, t_prev):
    """How many of rows lo..hi-1 (not skipped) are stamped at or before t_prev."""
    n_late = np.int64(0)
    for q in range(lo, hi):
        if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev:
            n_late += 1
    return n_late


@jit
def classify_late(meas_src, meas_f, lo, hi, t_prev, t, history, history_s, hr_t, head, count):
    """Rows lo..hi-1 stamped at or before t_prev, without changing them: (how many, the ring position of the
    earliest remembered tick one of them goes to; count when none can be replayed)."""
    n_late = np.int64(0)  # not the literal 0, which numba would pass on to the callees (see entry.online_n)
    first_target = count
    for q in range(lo, hi):
        if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev:
            n_late += 1
            if replayable(history, t, meas_f[q, MEAS_T], history_s, count, hr_t, head):
                first_target = min(first_target, history_position(hr_t, head, count, meas_f[q, MEAS_T]))
    return n_late, first_target


@jit
def insert_row(ibuf, ms_src, ms_f, hr_lo, hr_cnt, head, count, pos, meas_src, meas_f, q):
    """Insert row q into the remembered tick at ring position pos, after that tick's rows stamped at or before
    it (the later rows of the store shift by one), as a fresh row."""
    hr_cap = hr_lo.size
    s_q = meas_f[q, MEAS_T]
    e = (head + pos) % hr_cap
    at = hr_lo[e] + hr_cnt[e]
    while at > hr_lo[e] and ms_f[at - 1, MEAS_T] > s_q:
        at -= 1
    end = ibuf[I_MS_END]
    for r in range(end, at, -1):
        ms_src[r] = ms_src[r - 1]
        for c in range(MEAS_COLS):
            ms_f[r, c] = ms_f[r - 1, c]
    ms_src[at] = meas_src[q]
    for c in range(MEAS_COLS):
        ms_f[at, c] = meas_f[q, c]
    ms_f[at, MEAS_FLAGS] = 0.0
    ibuf[I_MS_END] = end + 1
    hr_cnt[e] += 1
    for p in range(pos + 1, count):
        hr_lo[(head + p) % hr_cap] += 1


@jit
def place_late(ibuf, policy, history, t, t_prev, history_s, meas_src, meas_f, lo, hi, hr_t, hr_lo, hr_cnt, ms_src,
               ms_f, head, count):
    """Take the late rows out of rows lo..hi-1 (meas_src -1): dropped under the drop policy, too old to
    replay (both counted), or inserted into the history (counted: I_C_REPLAYED; the row store compacted
    first when it could overflow). Returns how many were inserted."""
    if history and ibuf[I_MS_BASE] > 0 and ibuf[I_MS_END] + (hi - lo) > ms_src.size:
        compact_row_store(ibuf, ms_src, ms_f, hr_lo, head, count, hr_t.size)
    n_inserted = np.int64(0)
    for q in range(lo, hi):
        if meas_src[q] < 0 or meas_f[q, MEAS_T] > t_prev:
            continue
        s_q = meas_f[q, MEAS_T]
        if policy == POLICY_DROP:
            if ibuf[I_C_LATE_DROPPED] == 0:
                ibuf[I_EVENTS] |= EV_LATE_DROPPED
            ibuf[I_C_LATE_DROPPED] += 1
            meas_src[q] = -1
            continue
        if not replayable(history, t, s_q, history_s, count, hr_t, head):
            if policy == POLICY_REPLAY:
                if ibuf[I_C_TOO_OLD] == 0:
                    ibuf[I_EVENTS] |= EV_TOO_OLD
                ibuf[I_C_TOO_OLD] += 1
                meas_src[q] = -1
            continue
        pos = history_position(hr_t, head, count, s_q)
        insert_row(ibuf, ms_src, ms_f, hr_lo, hr_cnt, head, count, pos, meas_src, meas_f, q)
        meas_src[q] = -1
        n_inserted += 1
    ibuf[I_C_REPLAYED] += n_inserted
    return n_inserted
