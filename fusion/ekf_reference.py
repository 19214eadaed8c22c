"""The EKF's reference implementation in numpy, on the shared model's classes.

``fusion.ekf.Ekf(backend="numpy")`` runs its ticks here: the same inference
as the compiled kernels (``fusion._ekf_kernels``; ``fusion.ekf`` documents
it), written with the model classes' own methods (``DiffDriveModel.f/F/Q``,
``MeasurementModel.h/H/residual``), so that a source of any measurement
model runs without a kernel, and the kernels have an oracle to be checked
against (to 1e-9). Each step of a tick mirrors a kernel function:
``correct`` is ``correct_n`` (gate, IRLS, ``update`` = ``update_n``),
``ReferenceCore.tick`` is ``tick_n`` (late measurements, history, replay).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import block_diag

from .errors import ConfigError
from .state import S
from .types import Innovation

if TYPE_CHECKING:
    from .measurements import MeasurementModel

# the kernels' constants, repeated here so that importing this module needs no numba
CHUNK_MEASUREMENTS = 32
IRLS_MAX_ITERATIONS = 10
IRLS_WEIGHT_TOL = 1e-4


@dataclass
class Row:
    """One usable measurement inside the filter: source, value z (m,), noise R (m, m), stamp t [s].

    counted: its drop/gate counts were taken (a history row re-run by a replay is not counted again).
    """

    source: str
    z: np.ndarray
    R: np.ndarray
    t: float
    counted: bool = False


@dataclass
class Entry:
    """One remembered tick: its time, posterior x, P and rows (for replays)."""

    t: float
    x: np.ndarray
    P: np.ndarray
    rows: list[Row] = field(default_factory=list)


@dataclass(frozen=True)
class SourceSpec:
    """What the reference tick needs of a source: model, gate threshold (None: no gate), loss and width."""

    model: MeasurementModel
    gate: float | None
    loss: str
    k: float | None


def robust_weight(loss: str, k: float, u: float) -> float:
    """IRLS weight of a residual of whitened norm u [sigmas] (huber: 1 or k/u; cauchy: 1 / (1 + (u/k)^2))."""
    if loss == "huber":
        return 1.0 if u <= k else k / u
    if loss == "cauchy":
        return 1.0 / (1.0 + (u / k) ** 2)
    return 1.0


def _records(t, sources_of_rows, fresh_of_rows, nu, S_rows, rows_offset=0) -> list[tuple[Innovation, bool]]:
    """Per-source records of stacked rows (sources in order of first appearance); S_rows their S."""
    spans: dict[str, list[int]] = {}
    fresh: dict[str, bool] = {}
    for i, (source, f) in enumerate(zip(sources_of_rows, fresh_of_rows, strict=True)):
        spans.setdefault(source, []).append(i)
        fresh[source] = fresh.get(source, False) or f
    out = []
    for source, idx in spans.items():
        nu_s = nu[[rows_offset + i for i in idx]]
        S_s = S_rows[np.ix_(idx, idx)]
        nis = float(nu_s @ np.linalg.solve(S_s, nu_s))
        rec = Innovation(t, source, nu_s, S_s, nis)
        out.append((rec, fresh[source]))
    return out


def update(x_pred, P_pred, H, nu, blocks, weights, mask, row_sources, row_fresh, t):
    """The stacked update from (x_pred, P_pred) with block noises R_b / w_b (see ``_ekf_kernels.update``).

    blocks: per fused measurement (first row, R_b). Returns (x, P, dx = K nu, records [(Innovation, fresh)]).
    """
    n = x_pred.size
    m = nu.size
    nb = len(blocks)
    if nb <= CHUNK_MEASUREMENTS:
        R = block_diag(*[Rb / wb for (_, Rb), wb in zip(blocks, weights, strict=True)])
        PHt = P_pred @ H.T
        S_all = H @ PHt + R
        S_inv = np.linalg.inv(S_all)
        K = PHt @ S_inv
        K *= mask[:, None]
        records = _records(t, row_sources, row_fresh, nu, S_all)
        KRK = K @ R @ K.T
    else:
        G = np.zeros((n, m))
        Pc = P_pred.copy()
        records = []
        starts = [b[0] for b in blocks] + [m]
        for b_lo in range(0, nb, CHUNK_MEASUREMENTS):
            b_hi = min(nb, b_lo + CHUNK_MEASUREMENTS)
            a, e = starts[b_lo], starts[b_hi]
            Hc = H[a:e]
            Rc = block_diag(*[blocks[b][1] / weights[b] for b in range(b_lo, b_hi)])
            PHc = Pc @ Hc.T
            Kc = PHc @ np.linalg.inv(Hc @ PHc + Rc)
            if a > 0:
                G[:, :a] -= Kc @ (Hc @ G[:, :a])
            G[:, a:e] = Kc
            if b_hi < nb:
                A = np.eye(n) - Kc @ Hc
                Pn = A @ Pc @ A.T + Kc @ Rc @ Kc.T
                Pc = 0.5 * (Pn + Pn.T)
            records += _records(t, row_sources[a:e], row_fresh[a:e], nu, Hc @ P_pred @ Hc.T + Rc, rows_offset=a)
        K = G * mask[:, None]
        KRK = np.zeros((n, n))
        for b, (b0, Rb) in enumerate(blocks):
            Kb = K[:, b0 : b0 + Rb.shape[0]]
            KRK += Kb @ (Rb / weights[b]) @ Kb.T
    dx = K @ nu
    x = x_pred + dx
    x[S.PSI] = (x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
    A = np.eye(n) - K @ H
    P_new = A @ P_pred @ A.T + KRK
    return x, 0.5 * (P_new + P_new.T), dx, records


def correct(x, P, rows: Sequence[Row], specs: dict[str, SourceSpec], masks, t, gated_counts: dict[str, int]):
    """One tick's correction (see ``_ekf_kernels.correct``). Returns (x, P, records [(Innovation, fresh)],
    updates made). gated_counts[source] counts the gated rows not yet counted."""
    records = []
    H_rows, nus, blocks, row_sources, row_fresh = [], [], [], [], []
    losses: list[str | None] = []
    m = 0
    any_absolute = False
    for row in rows:
        spec = specs[row.source]
        model = spec.model
        H = model.H(x)
        nu = model.residual(row.z, model.h(x))
        R = row.R
        fresh = not row.counted
        if spec.gate is not None:
            S_m = H @ P @ H.T + R
            nis = float(nu @ np.linalg.solve(S_m, nu))
            if nis > spec.gate:
                records.append((Innovation(t, row.source, nu, S_m, nis, gated=True), fresh))
                if fresh:
                    gated_counts[row.source] = gated_counts.get(row.source, 0) + 1
                continue
        H_rows.append(H)
        nus.append(nu)
        blocks.append((m, R))
        row_sources += [row.source] * nu.size
        row_fresh += [fresh] * nu.size
        losses.append(spec.loss if spec.loss in ("huber", "cauchy") else None)
        m += nu.size
        any_absolute |= model.absolute
    if not blocks:
        x = x.copy()
        if not -math.pi <= x[S.PSI] < math.pi:
            x[S.PSI] = (x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
        return x, P, records, 0
    H = np.vstack(H_rows)
    nu = np.concatenate(nus)
    mask = masks[1] if any_absolute else masks[0]
    weights = [1.0] * len(blocks)
    robust = any(loss is not None for loss in losses)
    updates = 0
    for it in range(IRLS_MAX_ITERATIONS):
        x_new, P_new, dx, fused_records = update(x, P, H, nu, blocks, weights, mask, row_sources, row_fresh, t)
        updates += 1
        if not robust:
            break
        new = []
        for b, (b0, Rb) in enumerate(blocks):
            loss = losses[b]
            if loss is None:
                new.append(1.0)
                continue
            d = Rb.shape[0]
            r = nu[b0 : b0 + d] - H[b0 : b0 + d] @ dx
            u = math.sqrt(max(float(r @ np.linalg.solve(Rb, r)), 0.0))
            width = specs[row_sources[b0]].k
            if width is None:
                raise ConfigError(f"robust.k of source {row_sources[b0]!r}: a {loss} loss needs its width")
            new.append(robust_weight(loss, width, u))
        delta = max(abs(a - b) for a, b in zip(new, weights, strict=True))
        if delta <= IRLS_WEIGHT_TOL or it == IRLS_MAX_ITERATIONS - 1:
            break
        weights = new
    return x_new, P_new, records + fused_records, updates


class ReferenceCore:
    """The numpy filter state: x, P, the previous tick time, the history of ticks, and the counters.

    ``tick`` runs one initialized tick (``_ekf_kernels.tick``): late rows by the policy, predict,
    correct, guard, remember. Counters: dropped reasons as in ``Ekf.dropped``, and ``late`` events.
    """

    def __init__(self, model, specs: dict[str, SourceSpec], masks: np.ndarray, policy: str, history_s: float,
                 history_max_ticks: int) -> None:
        self.model = model
        self.specs = specs
        self.masks = masks
        self.policy = policy
        self.history_s = float(history_s)
        self.history_max_ticks = int(history_max_ticks)

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        self.x, self.P = x0, P0
        self.t: float | None = None
        self.history_on = False
        self.history: deque[Entry] = deque()
        self.gated: dict[str, int] = {}
        self.late = {"applied": 0, "dropped": 0, "too-old": 0, "replayed": 0}
        self.truncated = 0
        self.records: list[Innovation] = []
        self.irls_updates = 0
        self.failed = False  # the estimate became non-finite: refuse ticks until reset

    def predict(self, Ts: float) -> None:
        F = self.model.F(self.x, Ts)
        self.x = self.model.f(self.x, Ts)
        self.P = F @ self.P @ F.T + self.model.Q(Ts)

    def correct_now(self, t: float, rows: Sequence[Row]) -> list[Innovation]:
        """Correct the current state with rows (used before initialization too); the records."""
        x, P, records, updates = correct(self.x, self.P, rows, self.specs, self.masks, t, self.gated)
        self.x, self.P = x, P
        self.irls_updates += updates
        return [r for r, _ in records]

    def remember(self, t: float, rows: Sequence[Row]) -> None:
        if len(self.history) == self.history_max_ticks:
            self.history.popleft()
            self.truncated += 1
        for row in rows:
            row.counted = True
        self.history.append(Entry(t, self.x.copy(), self.P.copy(), list(rows)))

    def _replayable(self, t: float, s: float) -> bool:
        return self.history_on and t - s <= self.history_s and bool(self.history) and s > self.history[0].t

    def tick(self, t: float, rows: list[Row]) -> None:
        """One initialized tick at t [s] with validated rows; ``records`` the tick's innovation records."""
        history = self.history_on and self.policy == "replay"
        t_prev = self.t
        out_records: list[Innovation] = []
        current = rows
        if t_prev is not None and self.policy != "apply":
            if history:
                while len(self.history) >= 2 and self.history[1].t < t - self.history_s:
                    self.history.popleft()
            current = []
            first_target = None
            for row in rows:
                s = row.t
                if s > t_prev:
                    current.append(row)
                    continue
                if self.policy == "drop":
                    self.late["dropped"] += 1
                    continue
                if not (history and self._replayable(t, s)):
                    self.late["too-old"] += 1
                    continue
                pos = len(self.history) - 1
                while pos > 0 and self.history[pos - 1].t >= s:
                    pos -= 1
                entry = self.history[pos]
                at = len(entry.rows)
                while at > 0 and entry.rows[at - 1].t > s:
                    at -= 1
                row.counted = False
                entry.rows.insert(at, row)
                self.late["replayed"] += 1
                first_target = pos if first_target is None else min(first_target, pos)
            if first_target is not None:
                start = self.history[first_target - 1]
                self.x, self.P = start.x.copy(), start.P.copy()
                t_last = start.t
                for pos in range(first_target, len(self.history)):
                    entry = self.history[pos]
                    Ts = entry.t - t_last
                    if Ts > 0:
                        self.predict(Ts)
                    t_last = entry.t
                    x, P, records, updates = correct(self.x, self.P, entry.rows, self.specs, self.masks, entry.t,
                                                     self.gated)
                    self.x, self.P = x, P
                    self.irls_updates += updates
                    out_records += [r for r, fresh in records if fresh]
                    for row in entry.rows:
                        row.counted = True
                    entry.x, entry.P = self.x.copy(), self.P.copy()
        elif t_prev is not None:
            self.late["applied"] += sum(1 for row in rows if row.t <= t_prev)
        Ts = t - t_prev if t_prev is not None else 0.0
        if Ts > 0:
            self.predict(Ts)
        out_records += self.correct_now(t, current)
        self.t = t
        self.records = out_records
        if history:
            self.remember(t, current)
