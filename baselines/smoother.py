"""A GTSAM fixed-lag smoother on the shared differential-drive factors (baseline).

Plain Python: the factors are error functions built from THE SHARED MODEL
(``fusion.model.DiffDriveModel`` f/F/Q and ``fusion.measurements`` h/H/R/
residual), handed to ``baselines.gtsam_graph`` which alone speaks gtsam.

Graph
-----
One variable per state, the full paper state x = [X, Y, psi, wR, wL, RR, RL, b]
(paper eq. 1) as an 8-vector -- or the 9-vector with the effective track T
when the track is calibrated (``RobotConfig.layout``) -- so the calibration
variables (radii, bias, track) are graph variables in every state, tied
between consecutive states by the random walk the shared Q gives them. There
are no separate calibration keys, so no key can leave the window because its
timestamp was not refreshed.

- Motion factor between states i and j, Ts = t_j - t_i (paper eq. 2):
  e = x_j - f(x_i, Ts) with the psi component wrapped, Jacobians [-F(x_i, Ts), I],
  covariance Q(Ts).
- Measurement factor: e = -residual(z, h(x)) = h(x) - z (angles wrapped),
  Jacobian H(x), covariance the measurement's own when it carries one, else
  the source's configured R. All samples attached to one state in one update
  form ONE stacked factor (block-diagonal covariance; samples of one source
  share one evaluation of h and H), which keeps the number of Python
  callbacks -- the main cost -- low; ``group_measurements="source"`` makes
  one factor per source and state instead (same optimum, ~30 % slower).
- Prior factor on the first state: ``prior_state`` with the pose replaced by
  the ``PoseInitializer``'s pose and covariance (exactly as the EKF starts).
- Calibration groups not calibrated (``estimator.calibrate``; with
  calibration off, the paper's ablation, the radii and the bias): every state
  also gets a "pin" factor x[frozen] - nominal on exactly those groups'
  states, with small positive sigmas (``pin_sigma``, default 1e-6 m, 1e-6 m,
  1e-6 rad/s for RR, RL, b), so they stay at nominal while every covariance
  stays positive definite. (T is a state only when it is calibrated, so it
  is never pinned.)

States every N-th tick (``every_n_ticks``)
------------------------------------------
A state is created at the first graph tick and then every N-th tick; the
motion factor spans the N ticks (Ts = N / rate, noise Q(Ts)). Its
prediction f is the shared model composed once per tick (N steps of
Ts / N, Jacobian the product of the steps' F: ``IntervalPropagator``), which
is exactly what the EKF integrates over those ticks with the wheel speeds
held. A single Euler step of N ticks (``integrate_per_tick=False``) is a
coarser discretization of eq. 2: it lags the heading by r Ts / 2 and, on the
simulated log, costs ~2x the position error.

A measurement that arrives at a skipped tick t (t_k < t < t_k+1) is attached
to the preceding state k **through the shared model's prediction**:
e = h(x_k(t)) - z with x_k(t) = f composed over the ticks to t, Jacobian
H(x_k(t)) dx_k(t)/dx_k. This is the very model the motion factor assumes
(wheel speeds, radii and bias held over the interval, the pose integrated),
so it adds no time-alignment error; attaching to the nearest state instead
would misplace a GNSS fix by up to N/2 ticks of travel. Sources whose h
ignores the pose (encoders, gyro) are attached without prediction, since
f changes only the pose. With N = 1 every factor is the plain h(x_k). These
factors are added at the next state's tick (one gtsam update per state); at
skipped ticks the causal estimate is the shared model's prediction from the
last state, tick by tick (mean f, covariance F P F' + Q), which does not yet
use that interval's measurements.

Observability
-------------
The paper's EKF corrects only the wheel speeds on ticks without absolute
measurements. The smoother is a different estimator and uses every factor:
through the gyro factor it keeps estimating the combination of radii and bias
the gyro observes during outages. That is the honest smoothing answer, and the
comparison shows what the EKF's choice costs or saves.

Outputs and cost
----------------
``step`` returns the causal estimate of the newest state (what a robot would
use), with the marginal covariance of the newest state (symmetrized). That
covariance costs a Bayes-tree query per state for iSAM2 (tens of microseconds)
and a full ``gtsam.Marginals`` over the window for the batch smoother
(milliseconds); ``covariance_every_n`` computes it only on every n-th state and
otherwise propagates the last one with F and Q (the prediction covariance,
conservative). ``smoothed_trajectory()`` returns every state's estimate at the
moment it left the window (fixed-lag smoothed; states still in the window at
the end get their final estimate), kept here because gtsam cannot read
marginalized keys.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg import block_diag

from fusion.angles import wrap_angle
from fusion.config import RobotConfig
from fusion.errors import ConfigError, EstimatorError
from fusion.initialization import PoseInitializer, prior_state
from fusion.measurements import MeasurementModel
from fusion.model import DiffDriveModel
from fusion.state import CALIBRATION, POSE, STATE_DIM, S, StateLayout
from fusion.types import Estimate, Measurement, SmoothedTrajectory, tick_interval

from .gtsam_graph import FactorSpec, FixedLagGraph

logger = logging.getLogger(__name__)

# Per-component iSAM2 relinearization thresholds, state units (m, m, rad, rad/s, rad/s, m, m, rad/s).
# X, Y and b enter every factor linearly, so they never need relinearizing on their own account;
# psi (heading in the motion and lever-arm terms), the wheel speeds and the radii do.
DEFAULT_RELINEARIZE_THRESHOLD = np.array([1.0, 1.0, 0.02, 0.5, 0.5, 5e-4, 5e-4, 0.1])
# The effective track T [m] enters the yaw rate as 1/T, as nonlinearly as the radii enter it as R:
# the same relative threshold (5e-4 m on a ~0.125 m radius, 0.4 %) on a ~0.5 m track.
DEFAULT_RELINEARIZE_THRESHOLD_TRACK_M = 2e-3
# pin sigmas of RR, RL [m] and b [rad/s] (the states a frozen group may hold)
DEFAULT_PIN_SIGMA = np.array([1e-6, 1e-6, 1e-6])


# -- error functions on the shared model (plain numpy) ----------------------------------------------


class IntervalPropagator:
    """The shared transition composed in steps of ``step_s``: x_m = f(...f(x, step_s)..., step_s) (m times).

    ``propagator(x, m, want_jacobian) -> (x_m, dx_m/dx or None)``; m = 0 is x
    itself, m = 1 is f(x, step_s) and F(x, step_s), and the Jacobian of m > 1
    steps is the product of the steps' F (chain rule) -- exactly what a filter
    ticking every step_s computes. The chain from the last x is memoized, so
    the motion factor of a state interval and the measurement factors
    attached inside it (linearized at the same values by gtsam) share one
    integration.
    """

    def __init__(self, model: DiffDriveModel, step_s: float) -> None:
        self.model = model
        self.step_s = float(step_s)
        self._key: bytes | None = None
        self._xs: list[np.ndarray] = []
        self._Js: list[np.ndarray] = []

    def __call__(self, x: np.ndarray, steps: int, want_jacobian: bool):
        key = x.tobytes()
        if key != self._key:
            self._key = key
            self._xs = [np.array(x, dtype=float)]
            self._Js = [np.eye(x.size)]
        f, h = self.model.f, self.step_s
        xs = self._xs
        while len(xs) <= steps:
            xs.append(f(xs[-1], h))
        if not want_jacobian:
            return xs[steps], None
        Js, F = self._Js, self.model.F
        while len(Js) <= steps:
            m = len(Js) - 1
            Js.append(F(xs[0], h) if m == 0 else F(xs[m], h) @ Js[m])
        return xs[steps], Js[steps]


def motion_error(propagator: IntervalPropagator, steps: int = 1):
    """e(x_i, x_j) = x_j - f(x_i, Ts), psi wrapped; Jacobians [-F(x_i, Ts), I].

    f and F are the shared model's, composed ``steps`` times over the
    propagator's step (steps = 1: f(x_i, Ts) and F(x_i, Ts) with Ts the step).
    States of either layout (the identity block is the state's size).
    """
    eyes: dict[int, np.ndarray] = {}

    def error(xs, want_jacobians):
        x_i, x_j = xs
        x_pred, F = propagator(x_i, steps, want_jacobians)
        e = x_j - x_pred
        e[S.PSI] = wrap_angle(e[S.PSI])
        if not want_jacobians:
            return e, None
        eye = eyes.get(e.size)
        if eye is None:
            eye = eyes[e.size] = np.eye(e.size)
        return e, [-F, eye]

    return error


def measurement_error(items: Sequence[tuple[MeasurementModel, np.ndarray, IntervalPropagator | None, int]]):
    """Stacked e(x) = h(x_m) - z (angles wrapped) over items (measurement model, z, propagator, m).

    x_m is the state predicted m propagator steps after the state's time with
    the shared model (m = 0 or no propagator: x itself); the Jacobian is
    H(x_m) dx_m/dx, i.e. H(x) for m = 0. Samples of one model at the same
    x_m share one evaluation of h and H (they differ only in z), and their
    rows are filled in one vectorized operation: the callback cost grows with
    the number of distinct (model, m) pairs, not with the number of samples.
    """
    items = tuple(items)
    # group the items by (measurement model, propagator, m): one h/H evaluation per group
    groups: dict[tuple, list] = {}
    row = 0
    for meas, z, propagator, steps in items:
        steps = int(steps) if propagator is not None else 0
        key = (id(meas), id(propagator) if steps else 0, steps)
        group = groups.get(key)
        if group is None:
            group = groups[key] = [meas, propagator if steps else None, steps, [], []]
        group[3].append(row)
        group[4].append(np.asarray(z, dtype=float))
        row += meas.dim
    total = row
    plan = []
    for meas, propagator, steps, starts, zs in groups.values():
        m = meas.dim
        idx = (np.asarray(starts)[:, None] + np.arange(m)).reshape(-1)
        Z = np.array(zs, dtype=float).reshape(len(zs), m)
        # the base class's residual is z - z_hat with angle components wrapped: vectorized here;
        # a model with its own residual keeps it, sample by sample
        generic = type(meas).residual is MeasurementModel.residual
        plan.append((meas, propagator, steps, idx, Z, len(zs), tuple(meas.angle_components), generic))

    def error(xs, want_jacobians):
        (x,) = xs
        e = np.empty(total)
        J = np.empty((total, x.size)) if want_jacobians else None
        for meas, propagator, steps, idx, Z, n, angles, generic in plan:
            if steps:
                x_m, F = propagator(x, steps, want_jacobians)
            else:
                x_m, F = x, None
            z_hat = meas.h(x_m)
            if generic:
                r = Z - z_hat
                for a in angles:
                    r[:, a] = wrap_angle(r[:, a])
            else:
                r = np.array([meas.residual(z, z_hat) for z in Z])
            e[idx] = -r.reshape(-1)
            if want_jacobians:
                H = meas.H(x_m)
                if F is not None:
                    H = H @ F
                J[idx] = H if n == 1 else np.tile(H, (n, 1))
        return e, ([J] if want_jacobians else None)

    return error


def prior_error(x0: np.ndarray):
    """e(x) = x - x0 (psi wrapped), Jacobian I; x0 (n,) of either layout."""
    x0 = np.array(x0, dtype=float)
    eye = np.eye(x0.size)

    def error(xs, want_jacobians):
        e = xs[0] - x0
        e[S.PSI] = wrap_angle(e[S.PSI])
        return e, ([eye] if want_jacobians else None)

    return error


def pin_error(nominal: np.ndarray, indices: Sequence[int] = tuple(CALIBRATION), state_dim: int = STATE_DIM):
    """e(x) = x[indices] - nominal, Jacobian the selection rows (the frozen calibration states).

    Default: x[RR, RL, b] of the 8-state layout (calibration off).
    """
    nominal = np.array(nominal, dtype=float)
    indices = np.asarray(indices, dtype=int)
    if nominal.shape != indices.shape:
        raise ValueError(f"pin_error: {indices.size} indices but nominal of shape {nominal.shape}")
    J = np.zeros((indices.size, int(state_dim)))
    J[np.arange(indices.size), indices] = 1.0

    def error(xs, want_jacobians):
        return xs[0][indices] - nominal, ([J] if want_jacobians else None)

    return error


def _ignores_pose(model: MeasurementModel, layout: StateLayout) -> bool:
    """True when h does not depend on X, Y, psi (zero pose columns of H at probe states of the layout)."""
    rng = np.random.default_rng(12345)
    for _ in range(3):
        x = np.concatenate([rng.uniform(-50, 50, 2), rng.uniform(-3, 3, 1), rng.uniform(-8, 8, 2),
                            rng.uniform(0.05, 0.5, 2), rng.uniform(-0.1, 0.1, 1)])
        if layout.track:
            x = np.append(x, rng.uniform(0.2, 2.0))
        if np.any(model.H(x)[:, POSE] != 0.0):
            return False
    return True



class FixedLagSmoother:
    """GTSAM fixed-lag smoother on the shared model, behind the ``Estimator`` interface.

    config: the robot. batch: ``gtsam.BatchFixedLagSmoother`` instead of
    iSAM2. lag_s: window [s]. every_n_ticks: a state every N-th tick (see the
    module docstring). covariance_every_n: compute the newest state's marginal
    covariance every n-th state (1: always). relinearize_threshold: (n,)
    per-component iSAM2 thresholds in state units for the config's layout, or
    (8,) for the paper's states (T then gets
    DEFAULT_RELINEARIZE_THRESHOLD_TRACK_M). group_measurements:
    "state" (one stacked factor per state and update) or "source" (one per
    source). integrate_per_tick: with every_n_ticks > 1, compose the shared
    model once per tick inside the motion factor (default; as accurate as
    states at every tick) instead of one step of N ticks.
    pin_sigma: (3,) sigmas holding RR, RL, b at nominal when their group is
    not calibrated.
    """

    def __init__(
        self,
        config: RobotConfig,
        batch: bool = False,
        lag_s: float = 2.0,
        every_n_ticks: int = 1,
        covariance_every_n: int = 1,
        relinearize_threshold: Sequence[float] | None = None,
        relinearize_skip: int = 1,
        group_measurements: str = "state",
        pin_sigma: Sequence[float] | None = None,
        integrate_per_tick: bool = True,
    ) -> None:
        if int(every_n_ticks) < 1:
            raise ConfigError(f"smoother: every_n_ticks must be >= 1, got {every_n_ticks!r}")
        if int(covariance_every_n) < 1:
            raise ConfigError(f"smoother: covariance_every_n must be >= 1, got {covariance_every_n!r}")
        state_period = int(every_n_ticks) / config.estimator.rate_hz
        if not (math.isfinite(lag_s) and lag_s > state_period):
            raise ConfigError(f"smoother: lag_s must exceed the state period {state_period:.3f} s, got {lag_s!r}")
        if group_measurements not in ("source", "state"):
            raise ConfigError(f"smoother: group_measurements must be 'source' or 'state', got {group_measurements!r}")
        self.config = config
        self.batch = bool(batch)
        self.name = "smoother-batch" if self.batch else "smoother"
        self.lag_s = float(lag_s)
        self.every_n_ticks = int(every_n_ticks)
        self.covariance_every_n = int(covariance_every_n)
        self.layout = config.layout
        n = self.layout.dim
        threshold = np.array(
            DEFAULT_RELINEARIZE_THRESHOLD if relinearize_threshold is None else relinearize_threshold, dtype=float
        )
        if threshold.shape == (STATE_DIM,) and n > STATE_DIM:
            threshold = np.append(threshold, DEFAULT_RELINEARIZE_THRESHOLD_TRACK_M)
        if threshold.shape != (n,) or np.any(threshold <= 0):
            raise ConfigError(f"smoother: relinearize_threshold must give {n} positive thresholds in state units "
                              f"({', '.join(self.layout.names)})")
        self.relinearize_threshold = threshold
        self.relinearize_skip = int(relinearize_skip)
        self.group_measurements = group_measurements
        self.pin_sigma = np.array(DEFAULT_PIN_SIGMA if pin_sigma is None else pin_sigma, dtype=float)
        if self.pin_sigma.shape != (3,) or np.any(self.pin_sigma <= 0):
            raise ConfigError("smoother: pin_sigma must give 3 positive sigmas (RR, RL [m], b [rad/s])")
        self.integrate_per_tick = bool(integrate_per_tick)
        self.calibration = config.estimator.calibration
        self.calibrate = config.calibrate
        self.model = config.model
        self._tick_s = config.estimator.tick_s
        self._models = {name: src.model for name, src in config.sources.items()}
        self._Q_cache: dict[float, np.ndarray] = {}
        self._pose_free = {name: _ignores_pose(m, self.layout) for name, m in self._models.items()}
        self._R = {name: m.R for name, m in self._models.items()}
        # the frozen groups' states, their nominal values and pin sigmas (T is never frozen: see the docstring)
        self._frozen = config.frozen_states
        nominal = dict(zip(self.layout.calibration.tolist(), config.geometry.nominal_state_values(self.layout)))
        pin_sigma = dict(zip(CALIBRATION.tolist(), self.pin_sigma))
        self._nominal = np.array([nominal[i] for i in self._frozen.tolist()], dtype=float)
        self._pin_cov = np.diag(np.array([pin_sigma[i] for i in self._frozen.tolist()], dtype=float) ** 2)
        self._initializer = PoseInitializer(config)
        self.reset()

    # -- Estimator protocol ---------------------------------------------------------------------------

    def reset(self) -> None:
        self._x_prior, self._P_prior = prior_state(self.config)
        self._graph: FixedLagGraph | None = None
        self._initializer.reset()
        self._t_last: float | None = None
        self._index = -1  # newest state
        self._t_state = math.nan  # time of the newest state
        self._x_state = self._x_prior.copy()  # causal estimate of the newest state
        self._P_state = self._P_prior.copy()
        self._ticks_since_state = 0
        self._pending: list[tuple[Measurement, float]] = []  # (measurement, dt after the newest state)
        self._states_since_cov = 0
        self._smoothed: dict[int, tuple[float, np.ndarray]] = {}
        self.dropped: dict[str, int] = {}

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Advance to tick time t [s] with the measurements since the last tick; the causal estimate."""
        t = float(t)
        tick_interval(self.name, self._t_last, t)
        self._t_last = t
        usable = self._usable(measurements)
        if self._graph is None:
            found = self._initializer.offer(t, usable)
            if found is None:
                return Estimate(t, self._x_prior.copy(), self._P_prior.copy())
            self._start(t, found, usable)
            return self._estimate(t)
        self._ticks_since_state += 1
        self._advance_prediction(t)
        # a state is due every N ticks, but not while nothing at all has arrived since the last one:
        # a stretch of states tied only by motion factors leaves gtsam's system numerically
        # indeterminate after ~2 s, and carries no information the next state's motion factor lacks
        if self._ticks_since_state < self.every_n_ticks or not (usable or self._pending):
            self._pending.extend((m, t - self._t_state) for m in usable)
            x = self._run_x.copy()
            x[S.PSI] = wrap_angle(x[S.PSI])
            return Estimate(t, x, self._run_P.copy())
        self._add_state(t, usable)
        return self._estimate(t)

    @property
    def graph_stats(self):
        """``baselines.gtsam_graph.GraphStats`` of the current run (time in callbacks vs inside gtsam), or None."""
        return None if self._graph is None else self._graph.stats

    @property
    def window_states(self) -> int:
        """Number of states in the fixed-lag window (as gtsam holds them; 0 before the first state)."""
        return 0 if self._graph is None else self._graph.window_size

    def smoothed_trajectory(self) -> SmoothedTrajectory:
        """Every state's smoothed estimate (at the moment it left the window, or now), in time order."""
        store = dict(self._smoothed)
        if self._graph is not None:
            for index in self._graph.live_indices:
                store[index] = (self._graph_time(index), self._graph.estimate(index))
        order = sorted(store)
        t = np.array([store[i][0] for i in order], dtype=float)
        x = np.array([store[i][1] for i in order], dtype=float).reshape(-1, self.layout.dim)
        if x.size:
            x[:, S.PSI] = wrap_angle(x[:, S.PSI])
        return SmoothedTrajectory(t, x)

    # -- internals ------------------------------------------------------------------------------------

    def _usable(self, measurements: Sequence[Measurement]) -> list[Measurement]:
        usable = []
        for m in measurements:
            model = self._models.get(m.source)
            if model is None:
                raise EstimatorError(
                    f"{self.name}: measurement from unknown source {m.source!r}; configured: {', '.join(self._models)}"
                )
            value = m.value if isinstance(m.value, np.ndarray) else np.asarray(m.value, dtype=float)
            if value.shape != (model.dim,):
                raise EstimatorError(
                    f"{self.name}: source {m.source!r} gave a value of shape {value.shape}, expected ({model.dim},)"
                )
            if not all(map(math.isfinite, value.tolist())) or (
                    m.covariance is not None and not np.isfinite(m.covariance).all()):
                self.dropped["non-finite"] = self.dropped.get("non-finite", 0) + 1
                continue
            usable.append(m)
        return usable

    def _measurement_factors(self, index: int, pending, propagator: IntervalPropagator | None = None,
                             steps_of=None) -> list[FactorSpec]:
        """Factors on state ``index`` for (measurement, dt) pairs, dt [s] after the state's time.

        Samples are grouped per source (or per state); a sample of a source whose h ignores
        the pose is attached with dt = 0 (f changes only the pose, so h(f(x, dt)) = h(x)).
        """
        groups: dict[str, list] = {}
        for m, dt in pending:
            model = self._models[m.source]
            R = self._R[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)
            if dt == 0.0 or self._pose_free[m.source]:
                item = (model, np.asarray(m.value, dtype=float), None, 0)
            elif propagator is not None:
                item = (model, np.asarray(m.value, dtype=float), propagator, steps_of(dt))
            else:
                item = (model, np.asarray(m.value, dtype=float), IntervalPropagator(self.model, dt), 1)
            groups.setdefault(m.source if self.group_measurements == "source" else "", []).append((item, R))
        specs = []
        for label, group in groups.items():
            error = measurement_error([item for item, _ in group])
            cov = group[0][1] if len(group) == 1 else block_diag(*[R for _, R in group])
            specs.append(FactorSpec((index,), error, cov, label or "measurements"))
        return specs

    def _pin(self, index: int) -> list[FactorSpec]:
        if self._frozen.size == 0:
            return []
        return [FactorSpec((index,), pin_error(self._nominal, self._frozen, self.layout.dim), self._pin_cov, "pin")]

    def _start(self, t: float, found, usable: list[Measurement]) -> None:
        """First state: the prior with the initializer's pose; fuse this tick's relative measurements."""
        x0, P0 = self._x_prior.copy(), self._P_prior.copy()
        found.apply_to(x0, P0)
        x0[self._frozen] = self._nominal
        self._graph = FixedLagGraph(
            self.lag_s, self.layout.dim, batch=self.batch,
            relinearize_threshold=self.relinearize_threshold, relinearize_skip=self.relinearize_skip,
        )
        self._times: dict[int, float] = {}
        # absolute measurements of this tick gave the initial pose: not fused again (as the EKF does)
        relative = [m for m in usable if not self._models[m.source].absolute]
        x_init = x0.copy()
        for m in relative:  # a better linearization point for the wheel speeds
            if self._models[m.source].kind == "encoders":
                x_init[[S.WR, S.WL]] = m.value
        index = 0
        factors = [FactorSpec((index,), prior_error(x0), P0, "prior")]
        factors += self._measurement_factors(index, [(m, 0.0) for m in relative])
        factors += self._pin(index)
        self._commit(index, t, x_init, factors, P_pred=P0)

    def _add_state(self, t: float, usable: list[Measurement]) -> None:
        i, j = self._index, self._index + 1
        Ts = t - self._t_state
        if self.integrate_per_tick:
            # one shared-model step per tick, as the EKF integrates
            steps = self._ticks_since_state
            step_s = Ts / steps
            propagator = IntervalPropagator(self.model, step_s)
            motion = motion_error(propagator, steps)
            factors = [FactorSpec((i, j), motion, self._Q(Ts), "motion")]
            factors += self._measurement_factors(
                i, self._pending, propagator, lambda dt: min(steps, max(1, int(round(dt / step_s))))
            )
        else:
            motion = motion_error(IntervalPropagator(self.model, Ts), 1)
            factors = [FactorSpec((i, j), motion, self._Q(Ts), "motion")]
            factors += self._measurement_factors(i, self._pending)
        factors += self._measurement_factors(j, [(m, 0.0) for m in usable])
        factors += self._pin(j)
        self._commit(j, t, self._run_x.copy(), factors, P_pred=self._run_P)

    def _commit(self, index: int, t: float, x_init: np.ndarray, factors: list[FactorSpec], P_pred: np.ndarray):
        graph = self._graph
        for old in graph.keys_leaving(t):  # read them while gtsam still can
            self._smoothed[old] = (self._times.pop(old), graph.estimate(old))
        graph.update({index: (t, x_init)}, factors)
        self._times[index] = t
        self._index, self._t_state = index, t
        self._ticks_since_state = 0
        self._pending = []
        self._x_state = graph.estimate(index)
        self._run_x, self._run_t = self._x_state.copy(), t
        self._states_since_cov += 1
        if self._states_since_cov >= self.covariance_every_n or index == 0:
            P = graph.marginal_covariance(index)
            self._P_state = 0.5 * (P + P.T)
            self._states_since_cov = 0
        else:
            self._P_state = 0.5 * (P_pred + P_pred.T)
        self._run_P = self._P_state.copy()

    def _graph_time(self, index: int) -> float:
        return self._times[index]

    def _estimate(self, t: float) -> Estimate:
        x = self._x_state.copy()
        x[S.PSI] = wrap_angle(x[S.PSI])
        return Estimate(t, x, self._P_state.copy())

    def _Q(self, dt: float) -> np.ndarray:
        """The shared model's Q(dt), cached (the ticks are evenly spaced, so a handful of values)."""
        Q = self._Q_cache.get(dt)
        if Q is None:
            if len(self._Q_cache) > 64:
                self._Q_cache.clear()
            Q = self._Q_cache[dt] = self.model.Q(dt)
        return Q

    def _advance_prediction(self, t: float) -> None:
        """The causal prediction to tick t: per tick from the last one, or in one step from the newest state."""
        if self.integrate_per_tick:
            x, P, dt = self._run_x, self._run_P, t - self._run_t
        else:
            x, P, dt = self._x_state, self._P_state, t - self._t_state
        F = self.model.F(x, dt)
        P = F @ P @ F.T + self._Q(dt)
        self._run_x, self._run_P, self._run_t = self.model.f(x, dt), 0.5 * (P + P.T), t
