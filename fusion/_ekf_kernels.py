"""Compiled (numba) kernels of the paper's EKF: one tick, and a whole log of ticks.

This module is imported lazily by ``fusion.ekf`` (numba costs ~0.5 s to
import and compiles on first use; ``cache=True`` keeps the machine code in
``__pycache__`` so later processes skip the compile).

The model maths is not here: it is the shared model's own compiled
definition in ``fusion.model_kernels`` (which ``fusion.model`` and
``fusion.measurements`` call too, and ``tests/test_model.py`` checks against
finite differences). A source whose model is not one of the four built-in
classes makes ``fusion.ekf.Ekf`` use its reference numpy path, which calls
the model classes' methods.

Every entry point (``predict``, ``correct``, ``run_ticks``) works on either
state layout (``fusion.state``): n = 8 states, or 9 with the effective track
T, told apart by the length of x. Their bodies are written once
(``_layout_kernels``) and compiled per layout with n a compile-time
constant, so the loops are as fast as fixed-size ones and the 8-state
arithmetic is the same, operation for operation, as before the track state
existed.

Packed layouts (all float64 unless said):

- ``model_params`` (1 + n,): [track width T, q_X, q_Y, q_psi, q_wR, q_wL, q_RR, q_RL, q_b (, q_T)]
  (the process-noise densities, so Q(Ts) = diag(q) Ts; with 9 states T comes from x).
- ``sources`` (n_sources, SRC_COLS): per configured source
  [kind, dim, absolute, gate (inf: none), p0, p1, R (3x3 row-major, top-left dim x dim)],
  kind one of KIND_*; gyro: p0 = T; gnss: p0 = d, p1 = alpha.
- ``masks`` (2, n): gain-row masks [without absolute source, with one].
- measurements: ``meas_src`` (N,) int64 source row (``-1``: skip), ``meas_f``
  (N, MEAS_COLS) [value (3), covariance (3x3 row-major), has covariance (0/1)].
- innovation records: ``innov_i`` (M, 4) int64 [source row, rows, gated, offset
  into innov_nu], ``innov_off_S`` (M,) int64 offset into innov_S, ``innov_nis`` (M,),
  ``innov_nu`` and ``innov_S`` flat (nu, then S row-major, per record).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .model_kernels import (  # noqa: F401 (the shared model, compiled once for both paths)
    KIND_ENCODERS,
    KIND_GNSS,
    KIND_GYRO,
    KIND_POSE,
    measure,
    measure_dim8,
    measure_dim9,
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
SRC_COLS = SRC_R + 9
MEAS_VAL, MEAS_COV, MEAS_HAS_COV = 0, 3, 12
MEAS_COLS = 13
TWO_PI = 2.0 * math.pi
_BASE_DIM = BASE_LAYOUT.dim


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


def workspace_size(max_meas, n=8):
    """Lengths of the float and int workspaces ``correct`` needs for ticks of up to max_meas measurements
    on n states (8: 6 r^2 + 40 r + 320 floats, r = 3 max_meas)."""
    r = 3 * max(int(max_meas), 1)
    n = int(n)
    return 6 * r * r + (4 * n + 8) * r + 4 * n * n + 64, 4 * r + 8


@njit(cache=True)
def _write_innovation(innov_i, innov_off_S, innov_nis, innov_nu, innov_S, rec, si, dim, gated, nu_off, S_off,
                      nis, nu, S):
    """Store innovation record ``rec``: source row si, its dim rows of nu and the dim x dim S."""
    innov_i[rec, 0] = si
    innov_i[rec, 1] = dim
    innov_i[rec, 2] = gated
    innov_i[rec, 3] = nu_off
    innov_off_S[rec] = S_off
    innov_nis[rec] = nis
    for r in range(dim):
        innov_nu[nu_off + r] = nu[r]
        for c in range(dim):
            innov_S[S_off + dim * r + c] = S[r, c]


# -- one tick, and the whole-log loop, per layout ----------------------------------------------------------


def _layout_kernels(n_x):
    """predict, correct and run_ticks for states of n_x components, n_x a compile-time constant.

    One definition for both layouts: numba compiles (and caches) each with
    its loop bounds known, as fast as hand-written 8-state loops, and the
    8-state machine code is that of the filter before the track state existed.
    """
    # Only the int n_x may be captured: numba keys its cache on the closure's variables, and a captured
    # dispatcher gives a new key in every process (a recompile each time). So the n_x versions of the
    # kernels called here are chosen by module globals in branches on the constant n_x, which numba
    # prunes at compile time (no dispatch at run time).

    @njit(cache=True)
    def predict_n(x, P, Ts, model_params, xn, F, tmp):
        """x, P <- f(x, Ts), F P F' + Q(Ts) in place; x (n,), P (n, n) (xn, F, tmp scratch of those sizes)."""
        T = model_params[0]
        if n_x == _BASE_DIM:
            transition_jacobian_dim8(x, Ts, T, F)
            transition_dim8(x, Ts, T, xn)
        else:
            transition_jacobian_dim9(x, Ts, T, F)
            transition_dim9(x, Ts, T, xn)
        for i in range(n_x):
            x[i] = xn[i]
        # tmp = F P
        for i in range(n_x):
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += F[i, k] * P[k, j]
                tmp[i, j] = s
        # P = tmp F' + Q
        for i in range(n_x):
            for j in range(n_x):
                s = 0.0
                for k in range(n_x):
                    s += tmp[i, k] * F[j, k]
                P[i, j] = s
            P[i, i] += model_params[1 + i] * Ts

    @njit(cache=True)
    def correct_n(x, P, sources, masks, meas_src, meas_f, lo, hi,
                innov_i, innov_off_S, innov_nis, innov_nu, innov_S, rec0, nu_off0, S_off0, counts, ws, wsi):
        """Correct x, P in place with measurements lo..hi-1 (the tick's), as ``fusion.ekf.Ekf`` describes.

        Every measurement is linearized at the predicted x; each is gated on its
        own NIS when its source has a gate; the rest are stacked into one update
        with the Kalman gain's rows masked (wheel speeds only without an absolute
        source), Joseph form, symmetrized, psi wrapped (also when nothing is fused). Innovation records are
        written from record rec0 / offsets nu_off0, S_off0 on: gated ones in
        measurement order, then one per fused source in order of first appearance.
        counts (3,) int64 receives [records, nu rows, S entries] written;
        the return value is the number of gated measurements. ws, wsi: float and
        int64 scratch of at least ``workspace_size(hi - lo, n_x)`` (no allocation here).
        """
        n_meas = hi - lo
        rc = 3 * n_meas
        o = 0
        Hs = ws[o : o + rc * n_x].reshape(rc, n_x)
        o += rc * n_x
        nus = ws[o : o + rc]
        o += rc
        blk_R = ws[o : o + 9 * n_meas].reshape(n_meas, 3, 3)
        o += 9 * n_meas
        z_hat = ws[o : o + 3]
        o += 3
        Hm = ws[o : o + 3 * n_x].reshape(3, n_x)
        o += 3 * n_x
        Sm = ws[o : o + 9].reshape(3, 3)
        o += 9
        Lm = ws[o : o + 9].reshape(3, 3)
        o += 9
        nu = ws[o : o + 3]
        o += 3
        R = ws[o : o + 9].reshape(3, 3)
        o += 9
        w = ws[o : o + rc + 3]
        o += rc + 3
        row_src = wsi[0:rc]
        blk_start = wsi[rc : rc + n_meas + 1]
        idx = wsi[rc + n_meas + 1 : 2 * rc + n_meas + 1]
        rec, nu_off, S_off = rec0, nu_off0, S_off0
        n_gated = 0
        m = 0  # stacked rows
        nb = 0  # stacked blocks
        any_absolute = False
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
            gate = sources[si, SRC_GATE]
            if gate < np.inf:
                # S_m = H P H' + R of this measurement alone
                for r in range(dim):
                    for c in range(dim):
                        s = 0.0
                        for i in range(n_x):
                            if Hm[r, i] != 0.0:
                                t = 0.0
                                for j in range(n_x):
                                    t += P[i, j] * Hm[c, j]
                                s += Hm[r, i] * t
                        Sm[r, c] = s + R[r, c]
                if _cholesky(Sm, dim, Lm):
                    nis = _quad_inv(Lm, dim, nu, w)
                else:
                    nis = np.dot(nu, np.linalg.solve(Sm[:dim, :dim].copy(), nu))
                if nis > gate:
                    _write_innovation(innov_i, innov_off_S, innov_nis, innov_nu, innov_S,
                                      rec, si, dim, 1, nu_off, S_off, nis, nu, Sm)
                    nu_off += dim
                    S_off += dim * dim
                    rec += 1
                    n_gated += 1
                    continue
            blk_start[nb] = m
            for r in range(dim):
                for c in range(dim):
                    blk_R[nb, r, c] = R[r, c]
                for j in range(n_x):
                    Hs[m + r, j] = Hm[r, j]
                nus[m + r] = nu[r]
                row_src[m + r] = si
            m += dim
            nb += 1
            if sources[si, SRC_ABS] != 0.0:
                any_absolute = True
        blk_start[nb] = m
        if m > 0:
            # PHt (n, m), S = H PHt + R (m, m)
            PHt = ws[o : o + n_x * m].reshape(n_x, m)
            o += n_x * m
            for i in range(n_x):
                for r in range(m):
                    s = 0.0
                    for j in range(n_x):
                        if Hs[r, j] != 0.0:
                            s += P[i, j] * Hs[r, j]
                    PHt[i, r] = s
            S_all = ws[o : o + m * m].reshape(m, m)
            o += m * m
            for r in range(m):
                for c in range(r + 1):
                    s = 0.0
                    for j in range(n_x):
                        if Hs[r, j] != 0.0:
                            s += Hs[r, j] * PHt[j, c]
                    S_all[r, c] = s
                    S_all[c, r] = s
            for b in range(nb):
                b0 = blk_start[b]
                d = blk_start[b + 1] - b0
                for r in range(d):
                    for c in range(d):
                        S_all[b0 + r, b0 + c] += blk_R[b, r, c]
            L = ws[o : o + m * m].reshape(m, m)
            o += m * m
            Li = ws[o : o + m * m].reshape(m, m)
            o += m * m
            S_inv = ws[o : o + m * m].reshape(m, m)
            o += m * m
            _inverse_spd(S_all, m, L, Li, S_inv)
            # K = PHt S^-1, rows masked
            mask = masks[1] if any_absolute else masks[0]
            K = ws[o : o + n_x * m].reshape(n_x, m)
            o += n_x * m
            for i in range(n_x):
                for c in range(m):
                    s = 0.0
                    for r in range(m):
                        s += PHt[i, r] * S_inv[r, c]
                    K[i, c] = s * mask[i]
            for i in range(n_x):
                s = 0.0
                for r in range(m):
                    s += K[i, r] * nus[r]
                x[i] += s
            x[2] = wrap(x[2])
            # Joseph form: A = I - K H; P = A P A' + K R K'
            A = ws[o : o + n_x * n_x].reshape(n_x, n_x)
            o += n_x * n_x
            for i in range(n_x):
                for j in range(n_x):
                    s = 0.0
                    for r in range(m):
                        s += K[i, r] * Hs[r, j]
                    A[i, j] = (1.0 if i == j else 0.0) - s
            AP = ws[o : o + n_x * n_x].reshape(n_x, n_x)
            o += n_x * n_x
            for i in range(n_x):
                for j in range(n_x):
                    s = 0.0
                    for k in range(n_x):
                        s += A[i, k] * P[k, j]
                    AP[i, j] = s
            KR = ws[o : o + n_x * m].reshape(n_x, m)
            o += n_x * m
            for b in range(nb):
                b0 = blk_start[b]
                d = blk_start[b + 1] - b0
                for i in range(n_x):
                    for c in range(d):
                        s = 0.0
                        for r in range(d):
                            s += K[i, b0 + r] * blk_R[b, r, c]
                        KR[i, b0 + c] = s
            Pn = ws[o : o + n_x * n_x].reshape(n_x, n_x)
            o += n_x * n_x
            for i in range(n_x):
                for j in range(n_x):
                    s = 0.0
                    for k in range(n_x):
                        s += AP[i, k] * A[j, k]
                    t = 0.0
                    for r in range(m):
                        t += KR[i, r] * K[j, r]
                    Pn[i, j] = s + t
            for i in range(n_x):
                for j in range(i, n_x):
                    v = 0.5 * (Pn[i, j] + Pn[j, i])
                    P[i, j] = v
                    P[j, i] = v
            # per-source innovations of the fused rows, sources in order of first appearance
            Ss = ws[o : o + m * m].reshape(m, m)
            o += m * m
            Ls = ws[o : o + m * m].reshape(m, m)
            o += m * m
            nu_s = ws[o : o + m]
            o += m
            for r0 in range(m):
                done = False
                for r in range(r0):
                    if row_src[r] == row_src[r0]:
                        done = True
                        break
                if done:
                    continue
                si = row_src[r0]
                k = 0
                for r in range(r0, m):
                    if row_src[r] == si:
                        idx[k] = r
                        k += 1
                for a in range(k):
                    nu_s[a] = nus[idx[a]]
                    for b in range(k):
                        Ss[a, b] = S_all[idx[a], idx[b]]
                if _cholesky(Ss, k, Ls):
                    nis = _quad_inv(Ls, k, nu_s, w)
                else:
                    nis = np.dot(nu_s[:k], np.linalg.solve(Ss[:k, :k].copy(), nu_s[:k]))
                _write_innovation(innov_i, innov_off_S, innov_nis, innov_nu, innov_S,
                                  rec, si, k, 0, nu_off, S_off, nis, nu_s, Ss)
                nu_off += k
                S_off += k * k
                rec += 1
        else:
            wrap_heading(x)
        counts[0] = rec - rec0
        counts[1] = nu_off - nu_off0
        counts[2] = S_off - S_off0
        return n_gated


    @njit(cache=True)
    def run_ticks_n(x0, P0, t_prev, tick_t, tick_lo, model_params, sources, masks, meas_src, meas_f,
                  out_x, out_P, innov_i, innov_off_S, innov_nis, innov_nu, innov_S, innov_tick, ws, wsi):
        """The whole-log loop: for each tick k, predict from the previous tick and correct with its measurements.

        x0 (n,), P0 (n, n): the state after the tick before tick 0, whose time is
        t_prev; tick_t (K,) [s]; tick_lo (K+1,) measurement offsets (tick k has
        measurements tick_lo[k]..tick_lo[k+1]-1). Writes out_x (K, n), out_P
        (K, n, n) and innovation records (innov_tick (M,): each record's tick).
        ws, wsi: scratch of ``workspace_size`` of the largest tick.
        Returns (records, gated measurements); raises nothing (times are checked
        by the caller).
        """
        x = x0.copy()
        P = P0.copy()
        xn = np.empty(n_x)
        F = np.empty((n_x, n_x))
        tmp = np.empty((n_x, n_x))
        counts = np.zeros(3, dtype=np.int64)
        rec, nu_off, S_off = 0, 0, 0
        n_gated = 0
        t_last = t_prev
        for k in range(tick_t.size):
            Ts = tick_t[k] - t_last
            if Ts > 0.0:
                if n_x == _BASE_DIM:
                    predict_dim8(x, P, Ts, model_params, xn, F, tmp)
                else:
                    predict_dim9(x, P, Ts, model_params, xn, F, tmp)
            t_last = tick_t[k]
            lo, hi = tick_lo[k], tick_lo[k + 1]
            if hi > lo:
                if n_x == _BASE_DIM:
                    n_gated += correct_dim8(x, P, sources, masks, meas_src, meas_f, lo, hi, innov_i, innov_off_S,
                                          innov_nis, innov_nu, innov_S, rec, nu_off, S_off, counts, ws, wsi)
                else:
                    n_gated += correct_dim9(x, P, sources, masks, meas_src, meas_f, lo, hi, innov_i, innov_off_S,
                                          innov_nis, innov_nu, innov_S, rec, nu_off, S_off, counts, ws, wsi)
                for r in range(rec, rec + counts[0]):
                    innov_tick[r] = k
                rec += counts[0]
                nu_off += counts[1]
                S_off += counts[2]
            else:
                wrap_heading(x)
            for i in range(n_x):
                out_x[k, i] = x[i]
                for j in range(n_x):
                    out_P[k, i, j] = P[i, j]
        return rec, n_gated

    return predict_n, correct_n, run_ticks_n


# (predict, correct, run_ticks) per state dimension; fusion.ekf calls those of its layout directly
LAYOUT_KERNELS = {layout.dim: _layout_kernels(layout.dim) for layout in (BASE_LAYOUT, TRACK_LAYOUT)}
predict_dim8, correct_dim8, run_ticks_dim8 = LAYOUT_KERNELS[BASE_LAYOUT.dim]
predict_dim9, correct_dim9, run_ticks_dim9 = LAYOUT_KERNELS[TRACK_LAYOUT.dim]


# -- the entry points: either layout, by the length of x ---------------------------------------------------


@njit(cache=True)
def predict(x, P, Ts, model_params, xn, F, tmp):
    """x, P <- f(x, Ts), F P F' + Q(Ts) in place; x (n,), P (n, n) (xn, F, tmp scratch of those sizes)."""
    if x.shape[0] == _BASE_DIM:
        predict_dim8(x, P, Ts, model_params, xn, F, tmp)
    else:
        predict_dim9(x, P, Ts, model_params, xn, F, tmp)


@njit(cache=True)
def correct(x, P, sources, masks, meas_src, meas_f, lo, hi,
            innov_i, innov_off_S, innov_nis, innov_nu, innov_S, rec0, nu_off0, S_off0, counts, ws, wsi):
    """Correct x (n,), P (n, n) in place with measurements lo..hi-1 (see ``_layout_kernels``' correct)."""
    if x.shape[0] == _BASE_DIM:
        return correct_dim8(x, P, sources, masks, meas_src, meas_f, lo, hi, innov_i, innov_off_S, innov_nis,
                            innov_nu, innov_S, rec0, nu_off0, S_off0, counts, ws, wsi)
    return correct_dim9(x, P, sources, masks, meas_src, meas_f, lo, hi, innov_i, innov_off_S, innov_nis,
                        innov_nu, innov_S, rec0, nu_off0, S_off0, counts, ws, wsi)


@njit(cache=True)
def run_ticks(x0, P0, t_prev, tick_t, tick_lo, model_params, sources, masks, meas_src, meas_f,
              out_x, out_P, innov_i, innov_off_S, innov_nis, innov_nu, innov_S, innov_tick, ws, wsi):
    """The whole-log loop on x0 (n,), P0 (n, n) (see ``_layout_kernels``' run_ticks)."""
    if x0.shape[0] == _BASE_DIM:
        return run_ticks_dim8(x0, P0, t_prev, tick_t, tick_lo, model_params, sources, masks, meas_src, meas_f,
                              out_x, out_P, innov_i, innov_off_S, innov_nis, innov_nu, innov_S, innov_tick, ws, wsi)
    return run_ticks_dim9(x0, P0, t_prev, tick_t, tick_lo, model_params, sources, masks, meas_src, meas_f,
                          out_x, out_P, innov_i, innov_off_S, innov_nis, innov_nu, innov_S, innov_tick, ws, wsi)
