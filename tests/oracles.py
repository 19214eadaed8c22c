"""Independent reference computations the estimator tests compare against.

Each oracle is the textbook formula written out here, on the shared model's
public functions only (``DiffDriveModel.f/F``, ``MeasurementModel.h/H/R``,
the config's process-noise densities), never on the estimator's own code:

- ``ekf_tick``: one tick of the paper's EKF from the previous estimate:
  x_pred = f(x, Ts), P_pred = F P F' + diag(q) Ts (q of the calibration states
  zero when calibration is off); per measurement nu = z - h(x_pred) (angle
  components wrapped), H, R (the sample's own covariance or the model's);
  per-measurement chi-square gate on nu' (H P_pred H' + R)^-1 nu; stacked
  S = H P_pred H' + R, K = P_pred H' S^-1 with the rows of the uncorrected
  states zeroed (only the wheel speeds without an absolute source, all rows with
  one, the calibration rows never when calibration is off); x = x_pred + K nu
  (psi wrapped); Joseph form P = A P_pred A' + K R K', A = I - K H.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from fusion.state import CALIBRATION, STATE_DIM, WHEEL_SPEEDS, S


def wrap(a):
    """Angle(s) to [-pi, pi), by floor (not the code's modulo)."""
    a = np.asarray(a, dtype=float)
    return a - 2.0 * math.pi * np.floor((a + math.pi) / (2.0 * math.pi))


@dataclass
class Record:
    """One innovation record: source, nu (m,), S (m, m), nis, gated."""

    source: str
    nu: np.ndarray
    S: np.ndarray
    nis: float
    gated: bool


def process_noise(config, Ts: float) -> np.ndarray:
    """Q(Ts) = diag(q) Ts from the config's densities; calibration densities zero when calibration is off."""
    q = np.array([getattr(config.process_noise, name) for name in ("X", "Y", "psi", "wR", "wL", "RR", "RL", "b")])
    if not config.estimator.calibration:
        q[CALIBRATION] = 0.0
    return np.diag(q * Ts)


def predict(config, x, P, Ts):
    """(x_pred with psi wrapped, F P F' + Q(Ts)) on the shared model; Ts = 0 leaves both as they are."""
    if Ts <= 0:
        return np.array(x, dtype=float), np.array(P, dtype=float)
    model = config.model
    F = model.F(x, Ts)
    x_pred = model.f(x, Ts)
    x_pred[S.PSI] = wrap(x_pred[S.PSI])
    return x_pred, F @ P @ F.T + process_noise(config, Ts)


def corrected_rows(config, absolute: bool, relative_rows=WHEEL_SPEEDS) -> np.ndarray:
    """0/1 per state: the gain rows the EKF keeps on a tick (with or without an absolute source)."""
    keep = np.zeros(STATE_DIM)
    if absolute:
        keep[:] = 1.0
    else:
        keep[list(relative_rows)] = 1.0
    if not config.estimator.calibration:
        keep[CALIBRATION] = 0.0
    return keep


def finite(m) -> bool:
    if not np.all(np.isfinite(np.asarray(m.value, dtype=float))):
        return False
    return m.covariance is None or bool(np.all(np.isfinite(np.asarray(m.covariance, dtype=float))))


@dataclass
class Tick:
    """What ``ekf_tick`` computed: the posterior x (8,), P (8, 8), the innovation records, the prediction,
    and (None when nothing was fused) the stacked H (m, 8), R (m, m) and the masked gain K (8, m)."""

    x: np.ndarray
    P: np.ndarray
    records: list
    x_pred: np.ndarray
    P_pred: np.ndarray
    H: np.ndarray | None = None
    R: np.ndarray | None = None
    K: np.ndarray | None = None
    absolute: bool = False


def ekf_tick(config, x, P, Ts, measurements, relative_rows=WHEEL_SPEEDS) -> Tick:
    """The EKF tick from (x, P) after Ts seconds with ``measurements``.

    records: gated ones in measurement order, then one per fused source in order
    of first appearance (the order ``Ekf.last_innovations`` promises).
    """
    x_pred, P_pred = predict(config, x, P, Ts)
    records: list[Record] = []
    fused = []  # (source, H, nu, R)
    for m in measurements:
        if not finite(m):
            continue
        source = config.sources[m.source]
        model = source.model
        z = np.asarray(m.value, dtype=float)
        H = model.H(x_pred)
        nu = z - model.h(x_pred)
        for i in model.angle_components:
            nu[i] = wrap(nu[i])
        R = model.R if m.covariance is None else np.asarray(m.covariance, dtype=float)
        if source.gate_probability is not None:
            S_m = H @ P_pred @ H.T + R
            nis = float(nu @ np.linalg.inv(S_m) @ nu)
            if nis > chi2.ppf(source.gate_probability, model.dim):
                records.append(Record(m.source, nu, S_m, nis, True))
                continue
        fused.append((m.source, H, nu, R))
    if not fused:
        return Tick(x_pred, P_pred, records, x_pred, P_pred)
    H = np.vstack([f[1] for f in fused])
    nu = np.concatenate([f[2] for f in fused])
    R = np.zeros((nu.size, nu.size))
    row = 0
    for f in fused:
        d = f[2].size
        R[row : row + d, row : row + d] = f[3]
        row += d
    S_all = H @ P_pred @ H.T + R
    K = P_pred @ H.T @ np.linalg.inv(S_all)
    absolute = any(config.sources[f[0]].model.absolute for f in fused)
    K = K * corrected_rows(config, absolute, relative_rows)[:, None]
    x_new = x_pred + K @ nu
    x_new[S.PSI] = wrap(x_new[S.PSI])
    A = np.eye(STATE_DIM) - K @ H
    P_new = A @ P_pred @ A.T + K @ R @ K.T
    rows: dict[str, list[int]] = {}
    row = 0
    for f in fused:
        rows.setdefault(f[0], []).extend(range(row, row + f[2].size))
        row += f[2].size
    for source, idx in rows.items():
        nu_s, S_s = nu[idx], S_all[np.ix_(idx, idx)]
        records.append(Record(source, nu_s, S_s, float(nu_s @ np.linalg.inv(S_s) @ nu_s), False))
    return Tick(x_new, P_new, records, x_pred, P_pred, H, R, K, absolute)


def assert_records_equal(actual, expected, what=""):
    """Innovation records (objects with source, nu, S, nis, gated) against oracle ``Record``s."""
    assert [(a.source, bool(a.gated)) for a in actual] == [(e.source, e.gated) for e in expected], what
    for a, e in zip(actual, expected):
        np.testing.assert_allclose(a.nu, e.nu, rtol=0, atol=1e-9, err_msg=what)
        np.testing.assert_allclose(a.S, e.S, rtol=1e-9, atol=1e-15, err_msg=what)
        assert abs(a.nis - e.nis) <= 1e-7 * max(1.0, e.nis), (what, a.nis, e.nis)
