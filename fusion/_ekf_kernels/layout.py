"""The packed layouts the EKF's kernels share with ``fusion.ekf`` and ``fusion.ekf_packed``: column and slot
indices, status and event codes, and the workspace a tick needs.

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

from .jit import jit

SRC_KIND, SRC_DIM, SRC_ABS, SRC_GATE, SRC_P0, SRC_P1, SRC_R = 0, 1, 2, 3, 4, 5, 6
SRC_LOSS, SRC_K, SRC_LIM = 15, 16, 17
SRC_COLS = SRC_LIM + 3
LOSS_NONE, LOSS_GATE, LOSS_HUBER, LOSS_CAUCHY = 0, 1, 2, 3
MEAS_VAL, MEAS_COV, MEAS_HAS_COV, MEAS_T, MEAS_FLAGS = 0, 3, 12, 13, 14
MEAS_COLS = 15
FLAG_COUNTED = 1.0
REC_ICOLS = 6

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


@jit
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


@jit
def record_need(n_meas):
    """(records, nu entries, S entries) a correction of n_meas measurements may write at most."""
    return n_meas, 3 * n_meas, 9 * n_meas * min(n_meas, CHUNK_MEASUREMENTS)


def record_capacity(n_meas):
    """``record_need`` from Python."""
    return record_need(int(n_meas))


__all__ = [name for name in dir() if name.isupper()] + [
    "workspace_lengths", "workspace_size", "record_capacity", "record_need"]
