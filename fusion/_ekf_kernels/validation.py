"""The checks of a tick (its time and its measurement rows by ``fusion.plausibility``'s rules), before the tick changes anything."""

from __future__ import annotations

import math

from .jit import jit, jit_inline
from .layout import (
    COV_SYMMETRY_RTOL,
    ERR_ABSURD_VALUE,
    ERR_BACKWARDS,
    ERR_BAD_COVARIANCE,
    ERR_BAD_TIME,
    ERR_FAILED,
    ERR_NONFINITE_TIME,
    EV_NONFINITE,
    F_T_PREV,
    I_C_NONFINITE,
    I_ERR_COMP,
    I_ERR_INDEX,
    I_EVENTS,
    I_FAILED,
    I_HAS_PREV,
    MEAS_COV,
    MEAS_HAS_COV,
    MEAS_T,
    MEAS_VAL,
    OK,
    SRC_DIM,
    SRC_LIM,
)
from .linalg import cholesky


@jit
def row_finite(sources, meas_src, meas_f, q):
    """True when row q's value and covariance (if it has one) are all finite (its stamp is checked apart)."""
    si = meas_src[q]
    dim = int(sources[si, SRC_DIM])
    finite = True
    for r in range(dim):
        finite = finite and math.isfinite(meas_f[q, MEAS_VAL + r])
    if meas_f[q, MEAS_HAS_COV] != 0.0:
        for r in range(dim):
            for c in range(dim):
                finite = finite and math.isfinite(meas_f[q, MEAS_COV + 3 * r + c])
    return finite


@jit
def check_rows(sources, meas_src, meas_f, lo, hi, out, C, L):
    """Check rows lo..hi-1 without changing them, by ``fusion.plausibility``'s rules: out[0] = how many
    have a non-finite value or covariance (to be dropped).

    Returns OK, or for the first other row that breaks a rule: ERR_BAD_TIME (its stamp is not
    finite), ERR_ABSURD_VALUE (a component beyond its source's limit; out[2] the component) or
    ERR_BAD_COVARIANCE (a covariance that is not symmetric to COV_SYMMETRY_RTOL of its largest
    entry, out[2] = -1, or not positive definite, out[2] = -2); out[1] the row. C, L: (3, 3) scratch.
    """
    out[0] = 0
    for q in range(lo, hi):
        si = meas_src[q]
        if si < 0:
            continue
        if not row_finite(sources, meas_src, meas_f, q):
            out[0] += 1
            continue
        out[1] = q
        if not math.isfinite(meas_f[q, MEAS_T]):
            out[2] = 0
            return ERR_BAD_TIME
        dim = int(sources[si, SRC_DIM])
        for r in range(dim):
            if abs(meas_f[q, MEAS_VAL + r]) > sources[si, SRC_LIM + r]:
                out[2] = r
                return ERR_ABSURD_VALUE
        if meas_f[q, MEAS_HAS_COV] != 0.0:
            status = check_covariance(meas_f, q, dim, C, L)
            if status != 0:
                out[2] = status
                return ERR_BAD_COVARIANCE
    return OK


@jit
def check_covariance(meas_f, q, dim, C, L):
    """0 when row q's covariance is symmetric (to COV_SYMMETRY_RTOL of its largest entry) and positive
    definite, else -1 (not symmetric) or -2 (not positive definite)."""
    scale = 0.0
    for r in range(dim):
        for c in range(dim):
            C[r, c] = meas_f[q, MEAS_COV + 3 * r + c]
            scale = max(scale, abs(C[r, c]))
    symmetric = scale > 0.0
    for r in range(dim):
        for c in range(r):
            if abs(C[r, c] - C[c, r]) > COV_SYMMETRY_RTOL * scale:
                symmetric = False
    if not symmetric:
        return -1
    # positive definite: its Cholesky factor exists (from the lower triangle, as LAPACK's)
    if not cholesky(C, dim, L):
        return -2
    return 0


@jit_inline
def check_tick(fbuf, ibuf, t, sources, meas_src, meas_f, lo, hi, vout, C, L):
    """OK when a tick at t [s] with rows lo..hi-1 may run, else its error status (the row and component of a
    row's error in ibuf[I_ERR_INDEX], ibuf[I_ERR_COMP]); vout[0] = the rows to drop (``check_rows``)."""
    if ibuf[I_FAILED] != 0:
        return ERR_FAILED
    if not math.isfinite(t):
        return ERR_NONFINITE_TIME
    if ibuf[I_HAS_PREV] != 0 and t < fbuf[F_T_PREV]:
        return ERR_BACKWARDS
    status = check_rows(sources, meas_src, meas_f, lo, hi, vout, C, L)
    if status != OK:
        ibuf[I_ERR_INDEX], ibuf[I_ERR_COMP] = vout[1], vout[2]
    return status


@jit
def drop_nonfinite(ibuf, sources, meas_src, meas_f, lo, hi, n_bad):
    """Mark the n_bad rows of rows lo..hi-1 with a non-finite value or covariance as skipped (meas_src -1),
    and count them (I_C_NONFINITE)."""
    for q in range(lo, hi):
        if meas_src[q] >= 0 and not row_finite(sources, meas_src, meas_f, q):
            meas_src[q] = -1
    if ibuf[I_C_NONFINITE] == 0:
        ibuf[I_EVENTS] |= EV_NONFINITE
    ibuf[I_C_NONFINITE] += n_bad
