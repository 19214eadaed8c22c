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


# -- the fixed-lag smoother's problem, solved in full (no marginalization) ---------------------------------


def _compose(model, x, steps, step_s):
    """(f composed ``steps`` times over step_s, its Jacobian: the product of the steps' F)."""
    J = np.eye(STATE_DIM)
    for _ in range(steps):
        J = model.F(x, step_s) @ J
        x = model.f(x, step_s)
    return x, J


def smoother_factors(config, ticks, every_n, pin_sigma=(1e-6, 1e-6, 1e-6)):
    """The factor graph the smoother promises, for a run whose window never drops a state.

    Returns (state tick indices, initial values (n, 8), factors), each factor
    (state indices, function xs -> (e, [de/dx_i]), covariance): a prior on the
    first state (prior_state with the initializer's pose), motion factors
    x_j - f composed per tick over the interval (psi wrapped, Q of the interval),
    measurement factors h(x_m) - z (angles wrapped) with x_m the state predicted
    to the sample's tick (pose-free sources: the state itself), pins x[RR, RL, b]
    = nominal when calibration is off. Assumes every tick brings a measurement.
    """
    from fusion.initialization import PoseInitializer, prior_state

    model = config.model
    nominal = config.geometry.nominal_calibration()
    tick_s = 1.0 / config.estimator.rate_hz
    init = PoseInitializer(config)
    k0 = next(k for k, (t, ms) in enumerate(ticks) if init.offer(t, [m for m in ms if finite(m)]) is not None)
    x0, P0 = prior_state(config)
    init.result.apply_to(x0, P0)
    eye = np.eye(STATE_DIM)
    states, values = [k0], [x0.copy()]

    def prior(xs, x0=x0):
        e = xs[0] - x0
        e[S.PSI] = wrap(e[S.PSI])
        return e, [eye]

    factors = [((0,), prior, P0)]

    def measurement(i, m, steps, step_s):
        mm = config.sources[m.source].model
        if not np.any(mm.H(np.full(STATE_DIM, 0.3))[:, :3]):
            steps = 0  # h ignores the pose, which is all f changes
        z = np.asarray(m.value, dtype=float)

        def error(xs):
            x_m, J = _compose(model, xs[0], steps, step_s)
            r = z - mm.h(x_m)
            for a in mm.angle_components:
                r[a] = wrap(r[a])
            return -r, [mm.H(x_m) @ J]

        factors.append(((i,), error, mm.R if m.covariance is None else np.asarray(m.covariance, dtype=float)))

    def pin(i):
        if not config.estimator.calibration:
            J = eye[CALIBRATION]
            factors.append(((i,), lambda xs: (xs[0][CALIBRATION] - nominal, [J]), np.diag(np.square(pin_sigma))))

    for m in ticks[k0][1]:
        if finite(m) and not config.sources[m.source].model.absolute:
            measurement(0, m, 0, tick_s)
    pin(0)
    pending = []  # (measurement, ticks after the newest state)
    for k in range(k0 + 1, len(ticks)):
        since = k - states[-1]
        ms = [m for m in ticks[k][1] if finite(m)]
        if since < every_n:
            pending += [(m, since) for m in ms]
            continue
        i, j = len(states) - 1, len(states)
        Ts = ticks[k][0] - ticks[states[-1]][0]
        step_s = Ts / since

        def motion(xs, since=since, step_s=step_s):
            x_pred, F = _compose(model, xs[0], since, step_s)
            e = xs[1] - x_pred
            e[S.PSI] = wrap(e[S.PSI])
            return e, [-F, eye]

        factors.append(((i, j), motion, model.Q(Ts)))
        for m, n in pending:
            measurement(i, m, n, step_s)
        pending = []
        for m in ms:
            measurement(j, m, 0, step_s)
        pin(j)
        states.append(k)
        values.append(_compose(model, values[-1], since, step_s)[0])
    return states, np.array(values), factors


def solve_factors(values, factors, iterations=20):
    """Gauss-Newton on the whitened factors from ``values`` (zero variances: hard ties, sigma 1e-9).

    Returns (X (n, 8) at the optimum, the information matrix J'J there (8n, 8n)).
    """
    X = np.array(values, dtype=float)
    n = X.size
    whitening = {}
    for _idx, _error, cov in factors:
        key = cov.tobytes()
        if key not in whitening:
            c = np.array(cov, dtype=float)
            c[np.diag_indices_from(c)] = np.maximum(np.diag(c), 1e-18)
            whitening[key] = np.linalg.inv(np.linalg.cholesky(c))
    for _ in range(iterations):
        A = np.zeros((n, n))
        b = np.zeros(n)
        for idx, error, cov in factors:
            W = whitening[cov.tobytes()]
            e, Js = error([X[i] for i in idx])
            e = W @ e
            blocks = [(i, W @ J) for i, J in zip(idx, Js)]
            for i, Ji in blocks:
                si = slice(i * STATE_DIM, (i + 1) * STATE_DIM)
                b[si] -= Ji.T @ e
                for j, Jj in blocks:
                    A[si, j * STATE_DIM : (j + 1) * STATE_DIM] += Ji.T @ Jj
        dx = np.linalg.solve(A, b)
        X += dx.reshape(X.shape)
        if np.max(np.abs(dx)) < 1e-12:
            break
    return X, A
