"""Compiled (numba) kernels of the paper's EKF: one tick, late measurements, and a whole log of ticks.

This module is imported lazily by ``fusion.ekf`` (numba costs ~0.5 s to
import and compiles on first use; ``cache=True`` keeps the machine code in
``__pycache__`` so later processes only load it: ``fusion.ekf.load_kernels``
measures that warm-up).

The model maths is not here: it is the shared model's own compiled
definition in ``fusion.model_kernels`` (which ``fusion.model`` and
``fusion.measurements`` call too, and ``tests/test_model.py`` checks against
finite differences). A source whose model is not one of the four built-in
classes makes ``fusion.ekf.Ekf`` use its reference numpy path
(``fusion.ekf_reference``), which does the same inference on the model
classes' methods.

Every kernel works on either state layout (``fusion.state``): n = 8 states,
or 9 with the effective track T. Their bodies are written once
(``_layout_kernels``) and compiled per layout with n a compile-time
constant, so the loops are as fast as fixed-size ones.

What one tick does (``tick_n``; ``fusion.ekf`` documents the policies):

1. validate the tick's measurements by ``fusion.plausibility``'s rules: a
   non-finite value or covariance is dropped and counted; a non-finite
   stamp, a finite but absurd value (beyond the source's limits) or a
   covariance that is not symmetric positive definite stops the tick with an
   error code before anything changed;
2. with ``late_measurements: drop`` or ``replay``, find the late ones (stamp
   not after the previous tick): drop them, or insert each into the history
   tick its stamp belongs to, roll back to the tick before the earliest one,
   and re-run the ticks from there (the history keeps each tick's posterior
   and measurements for ``history_s``);
3. predict to the tick and correct with the rest (``correct_n``): each
   measurement linearized at the prediction, gated on its own NIS or
   reweighted by its robust loss (iteratively reweighted least squares that
   inflates R), all stacked into one update with masked gain rows, Joseph
   form; a tick of more than CHUNK_MEASUREMENTS measurements is processed in
   chunks whose sequential optimal gains make up the same stacked gain
   (memory linear in the tick's size, not quadratic);
4. check that x and P are finite.

A tick never allocates: it first checks the capacities it needs (workspace,
history, records) and returns a NEED_* status, changing nothing, when one is
short; the caller grows the buffers and calls again.

Packed layouts (float64 unless said):

- ``model_params`` (1 + n,): [track width T, q_X, ..., q_b (, q_T)] (Q(Ts) = diag(q) Ts).
- ``sources`` (n_sources, SRC_COLS): per configured source
  [kind, dim, absolute, gate (inf: none), p0, p1, R (3x3 row-major), loss, k, limits (3)],
  kind one of KIND_*; gyro: p0 = T; gnss: p0 = d, p1 = alpha; loss one of LOSS_*, k its width
  in sigmas; limits: the largest plausible |value| of each component (inf: none).
- ``masks`` (2, n): gain-row masks [without absolute source, with one].
- measurement rows: ``meas_src`` (N,) int64 source row (``-1``: skip), ``meas_f``
  (N, MEAS_COLS) [value (3), covariance (3x3 row-major), has covariance (0/1), stamp [s],
  flags (FLAG_COUNTED: already counted, e.g. a history row re-run by a replay)].
- innovation records: ``rec_i`` (M, REC_ICOLS) int64 [source row, rows, gated, offset into
  rec_nu, offset into rec_S, fresh (it describes a measurement seen for the first time)],
  ``rec_f`` (M, 2) [nis, time of the tick], ``rec_nu`` and ``rec_S`` flat.
- the filter state ``fbuf`` (float) and ``ibuf`` (int64): one buffer each, regions at the
  offsets in ``ibuf``'s header (slots I_*), laid out by ``fusion.ekf_packed.PackedState``: x, P,
  model_params, sources, masks, scratch, the workspace, the history ring (per tick: time,
  posterior x and P, its measurement rows in a row store), this tick's input rows, the
  last tick's innovation records, and the online step's raw packed measurements.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from .model_kernels import (  # noqa: F401 (the shared model, compiled once for both paths)
    KIND_ENCODERS,
    KIND_GNSS,
    KIND_GYRO,
    KIND_POSE,
    _njit_per_layout,  # one cache entry per layout (see there)
    measure,
    measure_dim8,
    measure_dim9,
    propagate_covariance_dim8,
    propagate_covariance_dim9,
    transition,
    transition_dim8,
    transition_dim9,
    transition_jacobian,
    transition_jacobian_dim8,
    transition_jacobian_dim9,
    wrap,
)
from .state import BASE_LAYOUT, TRACK_LAYOUT

SRC_KIND, SRC_DIM, SRC_ABS, SRC_GATE, SRC_P0, SRC_P1, SRC_R = 0, 1, 2, 3, 4, 5, 6
SRC_LOSS, SRC_K, SRC_LIM = 15, 16, 17
SRC_COLS = SRC_LIM + 3
LOSS_NONE, LOSS_GATE, LOSS_HUBER, LOSS_CAUCHY = 0, 1, 2, 3
MEAS_VAL, MEAS_COV, MEAS_HAS_COV, MEAS_T, MEAS_FLAGS = 0, 3, 12, 13, 14
MEAS_COLS = 15
FLAG_COUNTED = 1.0
REC_ICOLS = 6
TWO_PI = 2.0 * math.pi
_BASE_DIM = BASE_LAYOUT.dim

# A tick of more measurements than this is stacked in chunks (the same gain, memory linear in its size).
CHUNK_MEASUREMENTS = 32
# Iteratively reweighted least squares of the huber and cauchy losses: at most this many updates; stop
# when no weight changes by more than IRLS_WEIGHT_TOL.
IRLS_MAX_ITERATIONS = 10
IRLS_WEIGHT_TOL = 1e-4
# Relative tolerance of the covariance symmetry check.
COV_SYMMETRY_RTOL = 1e-9  # fusion.plausibility.COVARIANCE_SYMMETRY_RTOL

POLICY_APPLY, POLICY_DROP, POLICY_REPLAY = 0, 1, 2

# tick status (return value): 0 fine; errors (the tick changed nothing); capacities short (changed nothing)
OK = 0
ERR_BACKWARDS = 1
ERR_NONFINITE_TIME = 2
ERR_ABSURD_VALUE = 3
ERR_BAD_COVARIANCE = 4
ERR_NONFINITE_STATE = 5
ERR_PACKING = 6
ERR_FAILED = 7
ERR_BAD_TIME = 8
NEED_CAPACITY = 16
EVENTS = 32  # fine, and a counter left zero (ibuf[I_EVENTS] says which): the caller logs it once
# event bits (ibuf[I_EVENTS], set by a tick when a counter leaves zero: the caller logs it once)
EV_NONFINITE, EV_LATE_DROPPED, EV_TOO_OLD, EV_GATED, EV_TRUNCATED = 1, 2, 4, 8, 16

# ibuf header slots
I_NX, I_NSRC, I_POLICY, I_HISTORY_ON, I_HAS_PREV, I_FAILED = 0, 1, 2, 3, 4, 5
I_WS_MEAS, I_IN_CAP, I_REC_CAP, I_NU_CAP, I_S_CAP = 6, 7, 8, 9, 10
I_HR_CAP, I_HR_MAX, I_HR_HEAD, I_HR_COUNT, I_MS_CAP, I_MS_BASE, I_MS_END = 11, 12, 13, 14, 15, 16, 17
I_REC_N, I_ERR_INDEX, I_ERR_COMP, I_EVENTS = 18, 19, 20, 21
I_NEED_WS, I_NEED_REC, I_NEED_NU, I_NEED_S, I_NEED_STORE, I_NEED_HIST, I_NEED_IN = 22, 23, 24, 25, 26, 27, 28
I_C_NONFINITE, I_C_LATE_DROPPED, I_C_TOO_OLD, I_C_REPLAYED, I_C_LATE_APPLIED, I_C_TRUNCATED = 29, 30, 31, 32, 33, 34
I_C_ROLLBACKS, I_C_REPLAY_TICKS, I_C_IRLS = 35, 36, 37
I_O_WSI, I_O_HR_LO, I_O_HR_CNT, I_O_MS_SRC, I_O_IN_SRC, I_O_REC_I, I_O_GATED, I_O_ISCR = 38, 39, 40, 41, 42, 43, 44, 45
I_F_X, I_F_P, I_F_PARAMS, I_F_SOURCES, I_F_MASKS, I_F_SCR, I_F_WS = 46, 47, 48, 49, 50, 51, 52
I_F_HR_T, I_F_HR_X, I_F_HR_P, I_F_MS, I_F_IN, I_F_REC, I_F_NU, I_F_S = 53, 54, 55, 56, 57, 58, 59, 60
I_F_RAW, I_RAW_CAP = 61, 62
I_HEADER = 64
# fbuf header slots
F_T_PREV, F_HISTORY_S = 0, 1
F_HEADER = 8


# -- views of the flat buffers -----------------------------------------------------------------------------
# A tick works on views of the filter's two buffers. numba's ndarray.reshape goes through a runtime helper
# (numba_attempt_nocopy_reshape) and a shape normalization on every call, and every view, and every array
# passed to another kernel, increments and decrements its buffer's reference count with an atomic
# operation: together about half of a tick's time. Here the entry points (``online_n``, ``run_n``) first
# *borrow* their array arguments: a view without a reference count (NULL meminfo, so numba's reference
# counting of it and of everything sliced from it returns at once), valid while the call runs because the
# caller holds the arrays. A borrowed view must never outlive the call (none is stored or returned).


def _view_codegen(context, builder, signature, args):
    """A borrowed C-contiguous view of the 1D C-contiguous array args[0], with shape args[1:] (the array's
    own shape when there are none)."""
    aryty = signature.args[0]
    ary = make_array(aryty)(context, builder, args[0])
    if len(args) > 1:
        shape = [context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], signature.args[1:], strict=True)]
    else:
        shape = [ary.nitems]
    strides = [ary.itemsize]
    for dim in reversed(shape[1:]):
        strides.insert(0, builder.mul(strides[0], dim))
    out = make_array(signature.return_type)(context, builder)
    populate_array(out, data=ary.data, shape=shape, strides=strides, itemsize=ary.itemsize, meminfo=None,
                   parent=None)
    return out._getvalue()


def _flat_c(a):
    return isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"


# a call of an intrinsic leaves out typingctx, which numba passes; numba's stub types the call as the definition,
# hence the call-arg ignores at the calls


@intrinsic
def _borrow(typingctx, flat):
    """A borrowed view of the 1D C-contiguous array flat (see above)."""
    if not _flat_c(flat):
        return None
    return flat(flat), _view_codegen


@intrinsic
def _view2d_unchecked(typingctx, flat, rows, cols):
    if not _flat_c(flat):
        return None
    return flat.copy(ndim=2, layout="C")(flat, rows, cols), _view_codegen


@intrinsic
def _view3d_unchecked(typingctx, flat, a, b, c):
    if not _flat_c(flat):
        return None
    return flat.copy(ndim=3, layout="C")(flat, a, b, c), _view_codegen


@njit(cache=True)
def _as2d(flat, rows, cols):
    """flat.reshape(rows, cols), borrowed, for a 1D C-contiguous flat (a slice of a buffer) of rows * cols items."""
    if rows < 0 or cols < 0 or flat.size != rows * cols:
        raise ValueError("view: size does not match the shape")
    return _view2d_unchecked(flat, rows, cols)  # type: ignore[call-arg]


@njit(cache=True)
def _as3d(flat, a, b, c):
    """flat.reshape(a, b, c), borrowed, for a 1D C-contiguous flat of a * b * c items."""
    if a < 0 or b < 0 or c < 0 or flat.size != a * b * c:
        raise ValueError("view: size does not match the shape")
    return _view3d_unchecked(flat, a, b, c)  # type: ignore[call-arg]


# -- small dense linear algebra (SPD solves by Cholesky, no LAPACK calls) -------------------------------


@njit(cache=True)
def _cholesky(A, n, L):
    """Lower Cholesky factor of the SPD top-left n x n of A into L. False if not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def _quad_inv(L, n, v, w):
    """v' A^-1 v with A = L L' (forward substitution; w scratch (n,))."""
    acc = 0.0
    for i in range(n):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * w[k]
        w[i] = s / L[i, i]
        acc += w[i] * w[i]
    return acc


@njit(cache=True)
def _inverse_spd(A, n, L, Li, out):
    """out = A^-1 for SPD A (top-left n x n) via Cholesky (Li scratch); general LU when not positive definite."""
    if _cholesky(A, n, L):
        # invert L (lower), then A^-1 = L^-T L^-1
        for i in range(n):
            for j in range(i + 1, n):
                Li[i, j] = 0.0
        for i in range(n):
            Li[i, i] = 1.0 / L[i, i]
            for j in range(i):
                s = 0.0
                for k in range(j, i):
                    s -= L[i, k] * Li[k, j]
                Li[i, j] = s / L[i, i]
        for i in range(n):
            for j in range(i + 1):
                s = 0.0
                for k in range(i, n):
                    s += Li[k, i] * Li[k, j]
                out[i, j] = s
                out[j, i] = s
        return True
    out[:n, :n] = np.linalg.inv(A[:n, :n].copy())
    return False


@njit(cache=True)
def wrap_heading(x):
    """Wrap x[2] (psi) to [-pi, pi) when it is outside (a tick that fuses nothing returns the prediction)."""
    if x[2] >= math.pi or x[2] < -math.pi:
        x[2] = wrap(x[2])


@njit(cache=True)
def robust_weight(loss, k, u):
    """IRLS weight of a residual of whitened norm u [sigmas]: huber 1 or k/u, cauchy 1 / (1 + (u/k)^2)."""
    if loss == LOSS_HUBER:
        return 1.0 if u <= k else k / u
    if loss == LOSS_CAUCHY:
        return 1.0 / (1.0 + (u / k) * (u / k))
    return 1.0


@njit(cache=True)
def workspace_lengths(n_meas, n_x):
    """(float, int64) workspace lengths ``correct_n`` needs for ticks of up to n_meas measurements on n_x
    states: linear in n_meas (the stacked H, the gain), plus the square of one chunk's rows."""
    n_meas = max(n_meas, 1)
    r = 3 * n_meas
    rcc = 3 * min(n_meas, CHUNK_MEASUREMENTS)
    floats = r * (4 * n_x + 4 + rcc) + 11 * n_meas + 6 * n_x + 2 * n_x * rcc + 7 * rcc * rcc + 2 * rcc
    return floats + 6 * n_x * n_x + n_x + 64, 3 * r + 2 * n_meas + 8


def workspace_size(max_meas, n=8):
    """Lengths of the float and int workspaces for ticks of up to max_meas measurements on n states."""
    return workspace_lengths(int(max_meas), int(n))


def record_capacity(n_meas):
    """(records, nu entries, S entries) a correction of n_meas measurements may write at most."""
    n_meas = int(n_meas)
    return n_meas, 3 * n_meas, 9 * n_meas * min(n_meas, CHUNK_MEASUREMENTS)


@njit(cache=True)
def _record_need(n_meas):
    return n_meas, 3 * n_meas, 9 * n_meas * min(n_meas, CHUNK_MEASUREMENTS)


@njit(cache=True)
def _write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, dim, gated, fresh, nu_off, S_off, nis, t, nu, S):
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


@njit(cache=True)
def _row_finite(sources, meas_src, meas_f, q):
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


@njit(cache=True)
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
        if not _row_finite(sources, meas_src, meas_f, q):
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
                out[2] = -1
                return ERR_BAD_COVARIANCE
            # positive definite: its Cholesky factor exists (from the lower triangle, as LAPACK's)
            if not _cholesky(C, dim, L):
                out[2] = -2
                return ERR_BAD_COVARIANCE
    return OK


@njit(cache=True)
def drop_nonfinite(sources, meas_src, meas_f, lo, hi):
    """Mark rows lo..hi-1 with a non-finite value or covariance as skipped (meas_src -1)."""
    for q in range(lo, hi):
        if meas_src[q] >= 0 and not _row_finite(sources, meas_src, meas_f, q):
            meas_src[q] = -1


# -- one tick, and the whole-log loop, per layout ----------------------------------------------------------


def _layout_kernels(n_x):
    """The kernels for states of n_x components, n_x a compile-time constant.

    One definition for both layouts: numba compiles (and caches) each with
    its loop bounds known, as fast as hand-written 8-state loops.
    """
    # Only the int n_x may be captured: numba keys its cache on the closure's variables, and a captured
    # dispatcher gives a new key in every process (a recompile each time). So the n_x versions of the
    # kernels called here are chosen by module globals in branches on the constant n_x, which numba
    # prunes at compile time (no dispatch at run time).

    @_njit_per_layout(n_x)
    def predict_n(x, P, Ts, model_params, xn, F, tmp):
        """x, P <- f(x, Ts), F P F' + Q(Ts) in place (the shared model's); x (n,), P (n, n) (xn, F, tmp scratch
        of those sizes)."""
        T = model_params[0]
        if n_x == _BASE_DIM:
            transition_jacobian_dim8(x, Ts, T, F)
            transition_dim8(x, Ts, T, xn)
        else:
            transition_jacobian_dim9(x, Ts, T, F)
            transition_dim9(x, Ts, T, xn)
        for i in range(n_x):
            x[i] = xn[i]
        # xn (free now) is the scratch of the unit-row flags
        if n_x == _BASE_DIM:
            propagate_covariance_dim8(P, F, model_params[1:], Ts, xn, tmp)
        else:
            propagate_covariance_dim9(P, F, model_params[1:], Ts, xn, tmp)

    @_njit_per_layout(n_x)
    def records_n(Sr, nus, row_src, row_fresh, r0, r1, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off,
                  idx, Ss, Ls, nu_s, w, counts):
        """Per-source innovation records of stacked rows r0..r1-1 (Sr their S, rows indexed from r0).

        Sources in order of first appearance; a record is fresh when any of its rows is. Advances
        counts[0..2] (records, nu entries, S entries) and returns the next record index.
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
            k = 0
            fresh = 0
            for r in range(a0, r1):
                if row_src[r] == si:
                    idx[k] = r
                    k += 1
                    if row_fresh[r] != 0:
                        fresh = 1
            for a in range(k):
                nu_s[a] = nus[idx[a]]
                for b in range(k):
                    Ss[a, b] = Sr[idx[a] - r0, idx[b] - r0]
            if _cholesky(Ss, k, Ls):
                nis = _quad_inv(Ls, k, nu_s, w)
            else:
                nis = np.dot(nu_s[:k], np.linalg.solve(Ss[:k, :k].copy(), nu_s[:k]))
            _write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, k, np.int64(0), fresh, nu_off, S_off, nis, t,
                              nu_s, Ss)
            nu_off += k
            S_off += k * k
            counts[0] += 1
            counts[1] += k
            counts[2] += k * k
            rec += 1
        return rec, nu_off, S_off

    @_njit_per_layout(n_x)
    def update_n(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src, row_fresh, t,
                 rec_i, rec_f, rec_nu, rec_S, rec0, nu_off0, S_off0, counts, ws, wsi, dx):
        """One stacked update from (x_pred, P_pred) into (x, P) with the blocks' R divided by their weights.

        Rows 0..m-1 of Hs (m, n) and nus (m,), blocks b of rows blk_start[b]..blk_start[b+1]-1 with
        noise blk_R[b] / blk_w[b]. K = P H' S^-1 with rows masked, x = x_pred + K nu (psi wrapped,
        dx = K nu), Joseph form, symmetrized. Up to CHUNK_MEASUREMENTS blocks: one stacked solve.
        More: the chunks' sequential optimal gains give the same unmasked gain G = P H' S^-1 with
        O(n m) memory (G <- G + K_c (E_c - H_c G) per chunk c), masked as above. Records per source
        (per chunk for a chunked tick), S from P_pred. counts[0..2] receive what was written.
        """
        counts[0] = 0
        counts[1] = 0
        counts[2] = 0
        o = 0
        K = _as2d(ws[o : o + n_x * m], n_x, m)
        o += n_x * m
        KR = _as2d(ws[o : o + n_x * m], n_x, m)
        o += n_x * m
        A = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
        o += n_x * n_x
        AP = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
        o += n_x * n_x
        Pn = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
        o += n_x * n_x
        w = ws[o : o + m + 3]
        o += m + 3
        unit = ws[o : o + n_x]  # 1.0 where the gain's row is zero: A's row is e_i (see unit_row)
        o += n_x
        idx = wsi[0:m]
        rec, nu_off, S_off = rec0, nu_off0, S_off0
        if nb <= CHUNK_MEASUREMENTS:
            # PHt (n, m), S = H PHt + R (m, m); every entry a dot product in a local (see predict_n)
            PHt = _as2d(ws[o : o + n_x * m], n_x, m)
            o += n_x * m
            for i in range(n_x):
                for r in range(m):
                    s = 0.0
                    for j in range(n_x):
                        s += P_pred[i, j] * Hs[r, j]
                    PHt[i, r] = s
            S_all = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            for r in range(m):
                for c in range(r + 1):
                    s = 0.0
                    for j in range(n_x):
                        s += Hs[r, j] * PHt[j, c]
                    S_all[r, c] = s
                for c in range(r):
                    S_all[c, r] = S_all[r, c]
            for b in range(nb):
                b0 = blk_start[b]
                d = blk_start[b + 1] - b0
                for r in range(d):
                    for c in range(d):
                        S_all[b0 + r, b0 + c] += blk_R[b, r, c] / blk_w[b]
            L = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            Li = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            S_inv = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            _inverse_spd(S_all, m, L, Li, S_inv)
            for i in range(n_x):
                g = mask[i]
                if g == 0.0:  # a masked row is zero (its sign of zero does not matter: see unit_row)
                    for c in range(m):
                        K[i, c] = 0.0
                    continue
                for c in range(m):
                    s = 0.0
                    for r in range(m):
                        s += PHt[i, r] * S_inv[r, c]
                    K[i, c] = s * g
            Ss = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            Ls = _as2d(ws[o : o + m * m], m, m)
            o += m * m
            nu_s = ws[o : o + m]
            o += m
            rec, nu_off, S_off = records_n(S_all, nus, row_src, row_fresh, np.int64(0), m, t, rec_i, rec_f, rec_nu,
                                           rec_S, rec, nu_off, S_off, idx, Ss, Ls, nu_s, w, counts)
        else:
            G = K  # the unmasked gain, column blocks filled chunk by chunk
            for i in range(n_x):
                for c in range(m):
                    G[i, c] = 0.0
            Pc = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
            o += n_x * n_x
            KcH = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
            o += n_x * n_x
            rc_max = blk_start[min(nb, CHUNK_MEASUREMENTS)] if nb > 0 else 0
            for b in range(nb):  # the largest chunk's rows (blocks of up to 3 rows)
                if b + CHUNK_MEASUREMENTS <= nb:
                    rc_max = max(rc_max, blk_start[b + CHUNK_MEASUREMENTS] - blk_start[b])
            rc_max = min(rc_max, 3 * CHUNK_MEASUREMENTS)
            PHc = _as2d(ws[o : o + n_x * rc_max], n_x, rc_max)
            o += n_x * rc_max
            Kc = _as2d(ws[o : o + n_x * rc_max], n_x, rc_max)
            o += n_x * rc_max
            HG = _as2d(ws[o : o + rc_max * m], rc_max, m)
            o += rc_max * m
            Sc = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            Sr = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            L = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            Li = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            S_inv = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            Ss = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            Ls = _as2d(ws[o : o + rc_max * rc_max], rc_max, rc_max)
            o += rc_max * rc_max
            nu_s = ws[o : o + rc_max]
            o += rc_max
            for i in range(n_x):
                for j in range(n_x):
                    Pc[i, j] = P_pred[i, j]
            b_lo = 0
            while b_lo < nb:
                b_hi = min(nb, b_lo + CHUNK_MEASUREMENTS)
                a, e = blk_start[b_lo], blk_start[b_hi]
                rc = e - a
                for i in range(n_x):
                    for r in range(rc):
                        s = 0.0
                        for j in range(n_x):
                            if Hs[a + r, j] != 0.0:
                                s += Pc[i, j] * Hs[a + r, j]
                        PHc[i, r] = s
                for r in range(rc):
                    for c in range(r + 1):
                        s = 0.0
                        u = 0.0
                        for j in range(n_x):
                            if Hs[a + r, j] != 0.0:
                                s += Hs[a + r, j] * PHc[j, c]
                                for i in range(n_x):
                                    u += Hs[a + r, j] * P_pred[j, i] * Hs[a + c, i]
                        Sc[r, c] = s
                        Sc[c, r] = s
                        Sr[r, c] = u
                        Sr[c, r] = u
                for b in range(b_lo, b_hi):
                    b0 = blk_start[b] - a
                    d = blk_start[b + 1] - blk_start[b]
                    for r in range(d):
                        for c in range(d):
                            v = blk_R[b, r, c] / blk_w[b]
                            Sc[b0 + r, b0 + c] += v
                            Sr[b0 + r, b0 + c] += v
                _inverse_spd(Sc, rc, L, Li, S_inv)
                for i in range(n_x):
                    for c in range(rc):
                        s = 0.0
                        for r in range(rc):
                            s += PHc[i, r] * S_inv[r, c]
                        Kc[i, c] = s
                # G[:, :a] -= Kc (H_c G[:, :a]); G[:, a:e] = Kc
                if a > 0:
                    for r in range(rc):
                        for c in range(a):
                            s = 0.0
                            for j in range(n_x):
                                if Hs[a + r, j] != 0.0:
                                    s += Hs[a + r, j] * G[j, c]
                            HG[r, c] = s
                    for i in range(n_x):
                        for c in range(a):
                            s = 0.0
                            for r in range(rc):
                                s += Kc[i, r] * HG[r, c]
                            G[i, c] -= s
                for i in range(n_x):
                    for c in range(rc):
                        G[i, a + c] = Kc[i, c]
                if b_hi < nb:
                    # Pc <- (I - Kc Hc) Pc (I - Kc Hc)' + Kc Rc Kc' (the optimal filter's, for the next chunk)
                    for i in range(n_x):
                        for j in range(n_x):
                            s = 0.0
                            for r in range(rc):
                                s += Kc[i, r] * Hs[a + r, j]
                            KcH[i, j] = (1.0 if i == j else 0.0) - s
                    for i in range(n_x):
                        for j in range(n_x):
                            s = 0.0
                            for k in range(n_x):
                                s += KcH[i, k] * Pc[k, j]
                            AP[i, j] = s
                    for i in range(n_x):
                        for j in range(n_x):
                            s = 0.0
                            for k in range(n_x):
                                s += AP[i, k] * KcH[j, k]
                            Pn[i, j] = s
                    for b in range(b_lo, b_hi):
                        b0 = blk_start[b] - a
                        d = blk_start[b + 1] - blk_start[b]
                        for i in range(n_x):
                            for j in range(n_x):
                                s = 0.0
                                for r in range(d):
                                    for c in range(d):
                                        s += Kc[i, b0 + r] * blk_R[b, r, c] / blk_w[b] * Kc[j, b0 + c]
                                Pn[i, j] += s
                    for i in range(n_x):
                        for j in range(i, n_x):
                            v = 0.5 * (Pn[i, j] + Pn[j, i])
                            Pc[i, j] = v
                            Pc[j, i] = v
                rec, nu_off, S_off = records_n(Sr, nus, row_src, row_fresh, a, e, t, rec_i, rec_f, rec_nu, rec_S,
                                               rec, nu_off, S_off, idx, Ss, Ls, nu_s, w, counts)
                b_lo = b_hi
            for i in range(n_x):
                for c in range(m):
                    K[i, c] = G[i, c] * mask[i]
        for i in range(n_x):
            s = 0.0
            for r in range(m):
                s += K[i, r] * nus[r]
            dx[i] = s
            x[i] = x_pred[i] + s
        x[2] = wrap(x[2])
        # Joseph form: A = I - K H; P = A P A' + K R K' (the products with A's unit rows are copies)
        for i in range(n_x):
            unit[i] = 1.0
            for r in range(m):
                if K[i, r] != 0.0:
                    unit[i] = 0.0
                    break
        for i in range(n_x):
            if unit[i] != 0.0:
                for j in range(n_x):
                    A[i, j] = 1.0 if i == j else 0.0
                    AP[i, j] = P_pred[i, j]
                continue
            for j in range(n_x):
                s = 0.0
                for r in range(m):
                    s += K[i, r] * Hs[r, j]
                A[i, j] = (1.0 if i == j else 0.0) - s
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += A[i, k] * P_pred[k, j]
                AP[i, j] = s
        for b in range(nb):
            b0 = blk_start[b]
            d = blk_start[b + 1] - b0
            for i in range(n_x):
                if unit[i] != 0.0:  # K[i] = 0: KR[i] = +0, not read below
                    continue
                for c in range(d):
                    s = 0.0
                    for r in range(d):
                        s += K[i, b0 + r] * (blk_R[b, r, c] / blk_w[b])
                    KR[i, b0 + c] = s
        for i in range(n_x):
            for j in range(n_x):
                if unit[j] != 0.0:  # A[j] = e_j and K[j] = 0: s = AP[i, j], u = +-0
                    Pn[i, j] = AP[i, j] + 0.0
                    continue
                s = 0.0
                for k in range(n_x):
                    s += AP[i, k] * A[j, k]
                u = 0.0
                if unit[i] == 0.0:  # else K[i] = 0: its K R K' term is +0 exactly (and KR[i] was not computed)
                    for r in range(m):
                        u += KR[i, r] * K[j, r]
                Pn[i, j] = s + u
        for i in range(n_x):
            for j in range(i, n_x):
                v = 0.5 * (Pn[i, j] + Pn[j, i])
                P[i, j] = v
                P[j, i] = v

    @_njit_per_layout(n_x)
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
        n_meas = hi - lo
        rc = 3 * n_meas
        o = 0
        Hs = _as2d(ws[o : o + rc * n_x], rc, n_x)
        o += rc * n_x
        nus = ws[o : o + rc]
        o += rc
        blk_R = _as3d(ws[o : o + 9 * n_meas], n_meas, 3, 3)
        o += 9 * n_meas
        blk_w = ws[o : o + n_meas]
        o += n_meas
        blk_w_new = ws[o : o + n_meas]
        o += n_meas
        z_hat = ws[o : o + 3]
        o += 3
        Hm = _as2d(ws[o : o + 3 * n_x], 3, n_x)
        o += 3 * n_x
        Sm = _as2d(ws[o : o + 9], 3, 3)
        o += 9
        Lm = _as2d(ws[o : o + 9], 3, 3)
        o += 9
        nu = ws[o : o + 3]
        o += 3
        R = _as2d(ws[o : o + 9], 3, 3)
        o += 9
        w = ws[o : o + rc + 3]
        o += rc + 3
        x_pred = ws[o : o + n_x]
        o += n_x
        dx = ws[o : o + n_x]
        o += n_x
        P_pred = _as2d(ws[o : o + n_x * n_x], n_x, n_x)
        o += n_x * n_x
        row_src = wsi[0:rc]
        row_fresh = wsi[rc : 2 * rc]
        blk_start = wsi[2 * rc : 2 * rc + n_meas + 1]
        blk_loss = wsi[2 * rc + n_meas + 1 : 2 * rc + 2 * n_meas + 1]
        rec, nu_off, S_off = rec0, nu_off0, S_off0
        # counters start as np.int64(0), not 0: see the note on literal arguments (online_n)
        n_gated = np.int64(0)
        m = np.int64(0)  # stacked rows
        nb = np.int64(0)  # stacked blocks
        any_absolute = False
        robust = False
        for q in range(lo, hi):
            si = meas_src[q]
            if si < 0:
                continue
            kind = int(sources[si, SRC_KIND])
            if n_x == _BASE_DIM:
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
            fresh = 0 if meas_f[q, MEAS_FLAGS] == FLAG_COUNTED else 1
            gate = sources[si, SRC_GATE]
            if gate < np.inf:
                # S_m = H P H' + R of this measurement alone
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
                if _cholesky(Sm, dim, Lm):
                    nis = _quad_inv(Lm, dim, nu, w)
                else:
                    nis = np.dot(nu[:dim], np.linalg.solve(Sm[:dim, :dim].copy(), nu[:dim]))
                if nis > gate:
                    _write_innovation(rec_i, rec_f, rec_nu, rec_S, rec, si, dim, np.int64(1), fresh, nu_off, S_off,
                                      nis, t, nu, Sm)
                    nu_off += dim
                    S_off += dim * dim
                    rec += 1
                    n_gated += 1
                    if fresh:
                        gated_counts[si] += 1
                    continue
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
            if blk_loss[nb] >= 0:
                robust = True
            m += dim
            nb += 1
            if sources[si, SRC_ABS] != 0.0:
                any_absolute = True
        blk_start[nb] = m
        n_updates = 0
        if m > 0:
            for i in range(n_x):
                x_pred[i] = x[i]
                for j in range(n_x):
                    P_pred[i, j] = P[i, j]
            mask = masks[1] if any_absolute else masks[0]
            up = ws[o:]
            for it in range(IRLS_MAX_ITERATIONS):
                if n_x == _BASE_DIM:
                    update_dim8(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src,
                                row_fresh, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, up,
                                wsi[2 * rc + 2 * n_meas + 1 :], dx)
                else:
                    update_dim9(x_pred, P_pred, x, P, Hs, nus, blk_R, blk_w, blk_start, nb, m, mask, row_src,
                                row_fresh, t, rec_i, rec_f, rec_nu, rec_S, rec, nu_off, S_off, counts, up,
                                wsi[2 * rc + 2 * n_meas + 1 :], dx)
                n_updates += 1
                if not robust:
                    break
                # the weights of the linearized posterior residuals r_b = nu_b - H_b dx, whitened by R_b
                delta = 0.0
                for b in range(nb):
                    if blk_loss[b] < 0:
                        blk_w_new[b] = 1.0
                        continue
                    b0 = blk_start[b]
                    d = blk_start[b + 1] - b0
                    for r in range(d):
                        s = nus[b0 + r]
                        for j in range(n_x):
                            s -= Hs[b0 + r, j] * dx[j]
                        nu[r] = s
                        for c in range(d):
                            Sm[r, c] = blk_R[b, r, c]
                    if _cholesky(Sm, d, Lm):
                        u = math.sqrt(_quad_inv(Lm, d, nu, w))
                    else:
                        u = math.sqrt(max(np.dot(nu[:d], np.linalg.solve(Sm[:d, :d].copy(), nu[:d])), 0.0))
                    si = blk_loss[b]
                    blk_w_new[b] = robust_weight(int(sources[si, SRC_LOSS]), sources[si, SRC_K], u)
                    delta = max(delta, abs(blk_w_new[b] - blk_w[b]))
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

    @_njit_per_layout(n_x)
    def tick_n(fbuf, ibuf, t, meas_src, meas_f, lo, hi, rec_i, rec_f, rec_nu, rec_S, rec0, nu0, S0):
        """One initialized tick at time t [s] with measurement rows lo..hi-1 (see the module docstring).

        Records go to rec_* from record rec0 / offsets nu0, S0; ibuf[I_REC_N] and the NEED_* slots
        tell what was written or what capacity is short. Returns a status (OK, ERR_*, NEED_CAPACITY).
        """
        n_src = ibuf[I_NSRC]
        sources = _as2d(fbuf[ibuf[I_F_SOURCES] : ibuf[I_F_SOURCES] + n_src * SRC_COLS], n_src, SRC_COLS)
        x = fbuf[ibuf[I_F_X] : ibuf[I_F_X] + n_x]
        P = _as2d(fbuf[ibuf[I_F_P] : ibuf[I_F_P] + n_x * n_x], n_x, n_x)
        model_params = fbuf[ibuf[I_F_PARAMS] : ibuf[I_F_PARAMS] + 1 + n_x]
        masks = _as2d(fbuf[ibuf[I_F_MASKS] : ibuf[I_F_MASKS] + 2 * n_x], 2, n_x)
        scr = fbuf[ibuf[I_F_SCR] : ibuf[I_F_SCR] + 3 * n_x * n_x + n_x]
        xn = scr[0:n_x]
        F = _as2d(scr[n_x : n_x + n_x * n_x], n_x, n_x)
        tmp = _as2d(scr[n_x + n_x * n_x : n_x + 2 * n_x * n_x], n_x, n_x)
        C3 = _as2d(scr[n_x + 2 * n_x * n_x : n_x + 2 * n_x * n_x + 9], 3, 3)
        L3 = _as2d(scr[n_x + 2 * n_x * n_x + 9 : n_x + 2 * n_x * n_x + 18], 3, 3)
        ws_cap = ibuf[I_WS_MEAS]
        ws_n, wsi_n = workspace_lengths(ws_cap, n_x)
        ws = fbuf[ibuf[I_F_WS] : ibuf[I_F_WS] + ws_n]
        wsi = ibuf[ibuf[I_O_WSI] : ibuf[I_O_WSI] + wsi_n]
        gated_counts = ibuf[ibuf[I_O_GATED] : ibuf[I_O_GATED] + n_src]
        iscr = ibuf[ibuf[I_O_ISCR] : ibuf[I_O_ISCR] + 16]
        counts = iscr[0:8]
        vout = iscr[8:11]
        ibuf[I_REC_N] = 0
        if ibuf[I_FAILED] != 0:
            return ERR_FAILED
        if not math.isfinite(t):
            return ERR_NONFINITE_TIME
        t_prev = fbuf[F_T_PREV]
        if ibuf[I_HAS_PREV] != 0 and t < t_prev:
            return ERR_BACKWARDS
        status = check_rows(sources, meas_src, meas_f, lo, hi, vout, C3, L3)
        if status != OK:
            ibuf[I_ERR_INDEX] = vout[1]
            ibuf[I_ERR_COMP] = vout[2]
            return status
        n_bad = vout[0]
        policy = ibuf[I_POLICY]
        history = ibuf[I_HISTORY_ON] != 0 and policy == POLICY_REPLAY
        hr_cap = ibuf[I_HR_CAP]
        hr_t = fbuf[ibuf[I_F_HR_T] : ibuf[I_F_HR_T] + hr_cap]
        hr_x = _as2d(fbuf[ibuf[I_F_HR_X] : ibuf[I_F_HR_X] + hr_cap * n_x], hr_cap, n_x)
        hr_P = _as3d(fbuf[ibuf[I_F_HR_P] : ibuf[I_F_HR_P] + hr_cap * n_x * n_x], hr_cap, n_x, n_x)
        hr_lo = ibuf[ibuf[I_O_HR_LO] : ibuf[I_O_HR_LO] + hr_cap]
        hr_cnt = ibuf[ibuf[I_O_HR_CNT] : ibuf[I_O_HR_CNT] + hr_cap]
        ms_cap = ibuf[I_MS_CAP]
        ms_src = ibuf[ibuf[I_O_MS_SRC] : ibuf[I_O_MS_SRC] + ms_cap]
        ms_f = _as2d(fbuf[ibuf[I_F_MS] : ibuf[I_F_MS] + ms_cap * MEAS_COLS], ms_cap, MEAS_COLS)
        history_s = fbuf[F_HISTORY_S]
        head = ibuf[I_HR_HEAD]
        count = ibuf[I_HR_COUNT]
        # -- classify the late rows (not after the previous tick), changing nothing yet
        n_late = 0
        first_target = count  # ring position (from head) of the earliest tick a late row goes to
        if ibuf[I_HAS_PREV] != 0 and policy != POLICY_APPLY:
            if history:
                # forget ticks no replay may reach: keep the newest one at or before t - history_s
                while count >= 2 and hr_t[(head + 1) % hr_cap] < t - history_s:
                    head = (head + 1) % hr_cap
                    count -= 1
                ibuf[I_HR_HEAD] = head
                ibuf[I_HR_COUNT] = count
                ibuf[I_MS_BASE] = hr_lo[head] if count > 0 else ibuf[I_MS_END]
            for q in range(lo, hi):
                if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev:
                    n_late += 1
                    if history and t - meas_f[q, MEAS_T] <= history_s and count > 0 \
                            and meas_f[q, MEAS_T] > hr_t[head]:
                        # the first stored tick at or after the stamp
                        pos = count - 1
                        while pos > 0 and hr_t[(head + pos - 1) % hr_cap] >= meas_f[q, MEAS_T]:
                            pos -= 1
                        first_target = min(first_target, pos)
        # -- capacities this tick needs (a replay re-runs the stored ticks from first_target on)
        n_in = hi - lo
        need_meas = n_in
        rec_need, nu_need, S_need = _record_need(n_in)
        if first_target < count:
            for p in range(first_target, count):
                e = (head + p) % hr_cap
                need_meas = max(need_meas, hr_cnt[e] + n_late)
                a, b, c = _record_need(hr_cnt[e] + n_late)
                rec_need += a
                nu_need += b
                S_need += c
        short = False
        ibuf[I_NEED_WS] = 0
        ibuf[I_NEED_REC] = 0
        ibuf[I_NEED_STORE] = 0
        ibuf[I_NEED_HIST] = 0
        if need_meas > ws_cap:
            ibuf[I_NEED_WS] = need_meas
            short = True
        if rec0 + rec_need > rec_i.shape[0] or nu0 + nu_need > rec_nu.size or S0 + S_need > rec_S.size:
            ibuf[I_NEED_REC] = rec0 + rec_need
            ibuf[I_NEED_NU] = nu0 + nu_need
            ibuf[I_NEED_S] = S0 + S_need
            short = True
        if history:
            live = ibuf[I_MS_END] - ibuf[I_MS_BASE]
            if live + n_in > ms_cap:
                ibuf[I_NEED_STORE] = live + n_in
                short = True
            if count == hr_cap and hr_cap < ibuf[I_HR_MAX]:
                ibuf[I_NEED_HIST] = min(2 * hr_cap, ibuf[I_HR_MAX])
                short = True
        if short:
            return NEED_CAPACITY
        # -- from here on the tick changes the state
        g0 = 0
        for si in range(n_src):
            g0 += gated_counts[si]
        if n_bad > 0:
            drop_nonfinite(sources, meas_src, meas_f, lo, hi)
            if ibuf[I_C_NONFINITE] == 0:
                ibuf[I_EVENTS] |= EV_NONFINITE
            ibuf[I_C_NONFINITE] += n_bad
        rec, nu_off, S_off = rec0, nu0, S0
        if n_late > 0:
            if history and ibuf[I_MS_BASE] > 0 and ibuf[I_MS_END] + n_in > ms_cap:
                # compact the row store: the live rows to the front
                base = ibuf[I_MS_BASE]
                for r in range(ibuf[I_MS_END] - base):
                    ms_src[r] = ms_src[base + r]
                    for c in range(MEAS_COLS):
                        ms_f[r, c] = ms_f[base + r, c]
                for p in range(count):
                    hr_lo[(head + p) % hr_cap] -= base
                ibuf[I_MS_END] -= base
                ibuf[I_MS_BASE] = 0
            n_inserted = 0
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
                if not (history and t - s_q <= history_s and count > 0 and s_q > hr_t[head]):
                    if policy == POLICY_REPLAY:
                        if ibuf[I_C_TOO_OLD] == 0:
                            ibuf[I_EVENTS] |= EV_TOO_OLD
                        ibuf[I_C_TOO_OLD] += 1
                        meas_src[q] = -1
                    continue
                pos = count - 1
                while pos > 0 and hr_t[(head + pos - 1) % hr_cap] >= s_q:
                    pos -= 1
                e = (head + pos) % hr_cap
                # insert after the entry's rows stamped at or before s_q: shift the later rows by one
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
                meas_src[q] = -1
                n_inserted += 1
            ibuf[I_C_REPLAYED] += n_inserted
            if n_inserted > 0:
                # roll back to the tick before the earliest insertion and re-run the stored ticks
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
                    if Ts > 0.0:
                        if n_x == _BASE_DIM:
                            predict_dim8(x, P, Ts, model_params, xn, F, tmp)
                        else:
                            predict_dim9(x, P, Ts, model_params, xn, F, tmp)
                    t_last = hr_t[e]
                    e_lo, e_hi = hr_lo[e], hr_lo[e] + hr_cnt[e]
                    if e_hi > e_lo:
                        if n_x == _BASE_DIM:
                            correct_dim8(x, P, sources, masks, ms_src, ms_f, e_lo, e_hi, hr_t[e], rec_i, rec_f,
                                         rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws, wsi)
                        else:
                            correct_dim9(x, P, sources, masks, ms_src, ms_f, e_lo, e_hi, hr_t[e], rec_i, rec_f,
                                         rec_nu, rec_S, rec, nu_off, S_off, counts, gated_counts, ws, wsi)
                        ibuf[I_C_IRLS] += counts[4]
                        # keep the records of the inserted measurements only (the others were reported)
                        keep = rec
                        for r in range(rec, rec + counts[0]):
                            if rec_i[r, 5] != 0:
                                for c in range(REC_ICOLS):
                                    rec_i[keep, c] = rec_i[r, c]
                                rec_f[keep, 0] = rec_f[r, 0]
                                rec_f[keep, 1] = rec_f[r, 1]
                                keep += 1
                        rec = keep
                        nu_off += counts[1]
                        S_off += counts[2]
                        for r in range(e_lo, e_hi):
                            ms_f[r, MEAS_FLAGS] = FLAG_COUNTED
                    else:
                        wrap_heading(x)
                    for i in range(n_x):
                        hr_x[e, i] = x[i]
                        for j in range(n_x):
                            hr_P[e, i, j] = P[i, j]
                    ibuf[I_C_REPLAY_TICKS] += 1
        elif policy == POLICY_APPLY and ibuf[I_HAS_PREV] != 0:
            for q in range(lo, hi):
                if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev:
                    ibuf[I_C_LATE_APPLIED] += 1
        # -- this tick: predict, correct with the rest
        Ts = t - t_prev if ibuf[I_HAS_PREV] != 0 else 0.0
        if Ts > 0:
            if n_x == _BASE_DIM:
                predict_dim8(x, P, Ts, model_params, xn, F, tmp)
            else:
                predict_dim9(x, P, Ts, model_params, xn, F, tmp)
        if hi > lo:
            if n_x == _BASE_DIM:
                correct_dim8(x, P, sources, masks, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S,
                             rec, nu_off, S_off, counts, gated_counts, ws, wsi)
            else:
                correct_dim9(x, P, sources, masks, meas_src, meas_f, lo, hi, t, rec_i, rec_f, rec_nu, rec_S,
                             rec, nu_off, S_off, counts, gated_counts, ws, wsi)
            ibuf[I_C_IRLS] += counts[4]
            rec += counts[0]
        else:
            wrap_heading(x)
        g1 = 0
        for si in range(n_src):
            g1 += gated_counts[si]
        if g1 > g0:
            ibuf[I_EVENTS] |= EV_GATED
        ibuf[I_REC_N] = rec - rec0
        fbuf[F_T_PREV] = t
        ibuf[I_HAS_PREV] = 1
        # -- the guard: never a non-finite estimate
        finite = True
        for i in range(n_x):
            finite = finite and math.isfinite(x[i])
            for j in range(n_x):
                finite = finite and math.isfinite(P[i, j])
        if not finite:
            ibuf[I_FAILED] = 1
            return ERR_NONFINITE_STATE
        # -- remember the tick (its posterior and its usable rows) for replays
        if history:
            if n_x == _BASE_DIM:
                remember_dim8(fbuf, ibuf, t, meas_src, meas_f, lo, hi)
            else:
                remember_dim9(fbuf, ibuf, t, meas_src, meas_f, lo, hi)
        return EVENTS if ibuf[I_EVENTS] != 0 else OK

    @_njit_per_layout(n_x)
    def remember_n(fbuf, ibuf, t, meas_src, meas_f, lo, hi):
        """Append the tick at t [s] to the history: the posterior x, P in fbuf and rows lo..hi-1 not skipped.

        The caller made room (``tick_n`` checks the capacities first); at the ring's size limit the
        oldest tick is forgotten (counted: I_C_TRUNCATED).
        """
        x = fbuf[ibuf[I_F_X] : ibuf[I_F_X] + n_x]
        P = _as2d(fbuf[ibuf[I_F_P] : ibuf[I_F_P] + n_x * n_x], n_x, n_x)
        hr_cap = ibuf[I_HR_CAP]
        hr_t = fbuf[ibuf[I_F_HR_T] : ibuf[I_F_HR_T] + hr_cap]
        hr_x = _as2d(fbuf[ibuf[I_F_HR_X] : ibuf[I_F_HR_X] + hr_cap * n_x], hr_cap, n_x)
        hr_P = _as3d(fbuf[ibuf[I_F_HR_P] : ibuf[I_F_HR_P] + hr_cap * n_x * n_x], hr_cap, n_x, n_x)
        hr_lo = ibuf[ibuf[I_O_HR_LO] : ibuf[I_O_HR_LO] + hr_cap]
        hr_cnt = ibuf[ibuf[I_O_HR_CNT] : ibuf[I_O_HR_CNT] + hr_cap]
        ms_cap = ibuf[I_MS_CAP]
        ms_src = ibuf[ibuf[I_O_MS_SRC] : ibuf[I_O_MS_SRC] + ms_cap]
        ms_f = _as2d(fbuf[ibuf[I_F_MS] : ibuf[I_F_MS] + ms_cap * MEAS_COLS], ms_cap, MEAS_COLS)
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
        if ibuf[I_MS_END] + n_in > ms_cap:  # compact the row store: the live rows to the front
            base = ibuf[I_MS_BASE]
            for r in range(ibuf[I_MS_END] - base):
                ms_src[r] = ms_src[base + r]
                for c in range(MEAS_COLS):
                    ms_f[r, c] = ms_f[base + r, c]
            for p in range(count):
                hr_lo[(head + p) % hr_cap] -= base
            ibuf[I_MS_END] -= base
            ibuf[I_MS_BASE] = 0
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
        for i in range(n_x):
            hr_x[e, i] = x[i]
            for j in range(n_x):
                hr_P[e, i, j] = P[i, j]
        if count == 0:
            ibuf[I_MS_BASE] = end
        ibuf[I_HR_HEAD] = head
        ibuf[I_HR_COUNT] = count + 1

    @_njit_per_layout(n_x)
    def online_n(fbuf, ibuf, t, n_raw):
        """The online step: unpack one tick's measurements from the first n_raw floats of the raw region and
        run ``tick_n``.

        The raw region (fbuf from ibuf[I_F_RAW], ibuf[I_RAW_CAP] floats; the caller copies the tick's packed
        bytes there) holds per measurement [source row, has covariance (0/1), stamp [s], value (dim),
        covariance (dim x dim, when it has one)]. Records go to the last-tick record region. Returns
        tick_n's status (ERR_PACKING when the rows do not parse).
        """
        fbuf = _borrow(fbuf)  # type: ignore[call-arg]  # no reference counting below (the views section)
        ibuf = _borrow(ibuf)
        if n_raw < 0 or n_raw > ibuf[I_RAW_CAP]:
            return ERR_PACKING
        raw = fbuf[ibuf[I_F_RAW] : ibuf[I_F_RAW] + n_raw]
        n_src = ibuf[I_NSRC]
        sources = _as2d(fbuf[ibuf[I_F_SOURCES] : ibuf[I_F_SOURCES] + n_src * SRC_COLS], n_src, SRC_COLS)
        in_cap = ibuf[I_IN_CAP]
        in_src = ibuf[ibuf[I_O_IN_SRC] : ibuf[I_O_IN_SRC] + in_cap]
        in_f = _as2d(fbuf[ibuf[I_F_IN] : ibuf[I_F_IN] + in_cap * MEAS_COLS], in_cap, MEAS_COLS)
        n = 0
        o = 0
        N = raw.size
        while o < N:
            if n == in_cap:
                ibuf[I_NEED_IN] = 2 * in_cap
                return NEED_CAPACITY
            if o + 3 > N:
                return ERR_PACKING
            si = int(raw[o])
            if si < 0 or si >= n_src:
                return ERR_PACKING
            has_cov = raw[o + 1] != 0.0
            dim = int(sources[si, SRC_DIM])
            size = 3 + dim + (dim * dim if has_cov else 0)
            if o + size > N:
                return ERR_PACKING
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
        rec_cap = ibuf[I_REC_CAP]
        rec_i = _as2d(ibuf[ibuf[I_O_REC_I] : ibuf[I_O_REC_I] + rec_cap * REC_ICOLS], rec_cap, REC_ICOLS)
        rec_f = _as2d(fbuf[ibuf[I_F_REC] : ibuf[I_F_REC] + rec_cap * 2], rec_cap, 2)
        rec_nu = fbuf[ibuf[I_F_NU] : ibuf[I_F_NU] + ibuf[I_NU_CAP]]
        rec_S = fbuf[ibuf[I_F_S] : ibuf[I_F_S] + ibuf[I_S_CAP]]
        # np.int64(0), not the literal 0: numba compiles a kernel once per literal argument it is called with,
        # and a caller's typing passes call its callees with the literals they see first (0 before the loop
        # that makes it an int64). Literal zeros here and in correct_n compiled correct_n six times and
        # update_n four: 78 s of a cold compile of one layout, 35 s without them.
        zero = np.int64(0)
        if n_x == _BASE_DIM:
            return tick_dim8(fbuf, ibuf, t, in_src, in_f, zero, n, rec_i, rec_f, rec_nu, rec_S, zero, zero, zero)
        return tick_dim9(fbuf, ibuf, t, in_src, in_f, zero, n, rec_i, rec_f, rec_nu, rec_S, zero, zero, zero)

    @_njit_per_layout(n_x)
    def run_n(fbuf, ibuf, tick_t, tick_lo, meas_src, meas_f, k0, out_x, out_P, rec_i, rec_f, rec_nu, rec_S,
              rec_tick, progress):
        """The whole-log loop from tick k0: ``tick_n`` per tick, x, P after each into out_x (K, n), out_P.

        progress (4,) int64: [next tick, records, nu entries, S entries] written so far (the caller
        resumes from it after growing a capacity). Returns the first status that is not OK (the
        tick it stopped at is progress[0]), or OK when every tick ran.
        """
        fbuf, ibuf, tick_t, tick_lo = _borrow(fbuf), _borrow(ibuf), _borrow(tick_t), _borrow(tick_lo)  # type: ignore[call-arg]
        meas_src, rec_nu, rec_S, rec_tick, progress = (_borrow(meas_src), _borrow(rec_nu), _borrow(rec_S),
                                                       _borrow(rec_tick), _borrow(progress))
        x = fbuf[ibuf[I_F_X] : ibuf[I_F_X] + n_x]
        P = _as2d(fbuf[ibuf[I_F_P] : ibuf[I_F_P] + n_x * n_x], n_x, n_x)
        for k in range(k0, tick_t.size):
            rec, nu_off, S_off = progress[1], progress[2], progress[3]
            if n_x == _BASE_DIM:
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

    return predict_n, correct_n, update_n, tick_n, online_n, run_n, remember_n


# (predict, correct, update, tick, online, run) per state dimension; fusion.ekf calls those of its layout
LAYOUT_KERNELS = {layout.dim: _layout_kernels(layout.dim) for layout in (BASE_LAYOUT, TRACK_LAYOUT)}
predict_dim8, correct_dim8, update_dim8, tick_dim8, online_dim8, run_dim8, remember_dim8 = LAYOUT_KERNELS[8]
predict_dim9, correct_dim9, update_dim9, tick_dim9, online_dim9, run_dim9, remember_dim9 = LAYOUT_KERNELS[9]
