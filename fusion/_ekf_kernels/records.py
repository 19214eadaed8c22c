"""Innovation records: what a correction writes per gated measurement and per fused source (``layout``'s rec_*)."""

from __future__ import annotations

import numpy as np

from .jit import jit, jit_inline
from .layout import REC_ICOLS
from .linalg import nis_of


@jit_inline
def write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, dim, gated, fresh, nu_off, S_off, nis, t, nu, S):
    """Store innovation record ``rec``: source row si, its dim rows of nu and the dim x dim S."""
    rec_i[rec, 0] = si
    rec_i[rec, 1] = dim
    rec_i[rec, 2] = gated
    rec_i[rec, 3] = nu_off
    rec_i[rec, 4] = S_off
    rec_i[rec, 5] = fresh
    rec_f[rec, 0] = nis
    rec_f[rec, 1] = t
    for r in range(dim):
        rec_nu[nu_off + r] = nu[r]
        for c in range(dim):
            rec_S[S_off + dim * r + c] = S[r, c]


@jit_inline
def source_records(Sr, nus, row_src, row_fresh, r0, r1, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off,
                   idx, Ss, Ls, nu_s, w, counts):
    """Per-source innovation records of stacked rows r0..r1-1 (Sr their S, rows indexed from r0).

    Sources in order of first appearance; a record is fresh when any of its rows is. Advances
    counts[0..2] (records, nu entries, S entries) and returns the next record index and offsets.
    """
    for a0 in range(r0, r1):
        done = False
        for r in range(r0, a0):
            if row_src[r] == row_src[a0]:
                done = True
                break
        if done:
            continue
        si = row_src[a0]
        k = np.int64(0)  # not the literal 0, which numba would pass on to nis_of (see entry.online_n)
        fresh = np.int64(0)
        for r in range(a0, r1):
            if row_src[r] == si:
                idx[k] = r
                k += 1
                if row_fresh[r] != 0:
                    fresh = np.int64(1)
        for a in range(k):
            nu_s[a] = nus[idx[a]]
            for b in range(k):
                Ss[a, b] = Sr[idx[a] - r0, idx[b] - r0]
        nis = nis_of(Ss, k, Ls, nu_s, w)
        write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, k, np.int64(0), fresh, nu_off, S_off, nis, t, nu_s, Ss)
        nu_off += k
        S_off += k * k
        counts[0] += 1
        counts[1] += k
        counts[2] += k * k
        rec += 1
    return rec, nu_off, S_off


@jit
def keep_fresh_records(rec_i, rec_f, rec, n):
    """Keep records rec..rec+n-1 that are fresh (describe a measurement seen for the first time), moved to
    the front in order; returns the record index after the kept ones."""
    keep = rec
    for r in range(rec, rec + n):
        if rec_i[r, 5] != 0:
            for c in range(REC_ICOLS):
                rec_i[keep, c] = rec_i[r, c]
            rec_f[keep, 0] = rec_f[r, 0]
            rec_f[keep, 1] = rec_f[r, 1]
            keep += 1
    return keep
