"""A GTSAM fixed-lag smoother on the shared differential-drive factors (baseline).

Plain Python: the factors are error functions built from THE SHARED MODEL
(``fusion.model.DiffDriveModel`` f/F/Q and ``fusion.measurements`` h/H/R/
residual, whose arithmetic is ``fusion.model_kernels``), handed to
``baselines.gtsam_graph`` which alone speaks gtsam.

Graph
-----
One variable per state, the full paper state x = [X, Y, psi, wR, wL, RR, RL, b]
(paper eq. 1) as an 8-vector -- or the 9-vector with the effective track T
when the track is calibrated (``RobotConfig.layout``) -- so the calibration
variables (radii, bias, track) are graph variables in every state, tied
between consecutive states by the random walk the shared Q gives them. There
are no separate calibration keys, so no key can leave the window because its
timestamp was not refreshed. The factors (their sum of squares is the
problem; how they are grouped into gtsam factors is only bookkeeping):

- Motion between states i and j, Ts = t_j - t_i (paper eq. 2):
  e = x_j - f(x_i, Ts) with the psi component wrapped, Jacobians [-F(x_i, Ts), I],
  covariance Q(Ts).
- Measurement: e = -residual(z, h(x)) = h(x) - z (angles wrapped), Jacobian
  H(x), covariance the measurement's own when it carries one, else the
  source's configured R.
- Prior on the first state: ``prior_state`` with the pose replaced by the
  ``PoseInitializer``'s pose and covariance (exactly as the EKF starts).
- Calibration groups not calibrated (``estimator.calibrate``; with
  calibration off, the paper's ablation, the radii and the bias): every state
  also gets a "pin" x[frozen] - nominal on exactly those groups' states, with
  small positive sigmas (``pin_sigma``, default 1e-6 m, 1e-6 m, 1e-6 rad/s
  for RR, RL, b), so they stay at nominal while every covariance stays
  positive definite. (T is a state only when it is calibrated, so it is
  never pinned.)

**One callback per state.** gtsam calls a Python function to linearize each
factor, and that call, not the arithmetic, is the cost. So the motion factor
of a new state j, every least-squares measurement attached to j or to the
interval before it, and j's pin form ONE gtsam factor on (x_i, x_j): its
error is the stack of those parts, its noise the block-diagonal of theirs
(``StackedError``). Measurement samples of one source at one state share one
evaluation of h and H. Only a measurement with a robust loss (its kernel
weighs its own residual) and a late measurement attached to an older state
get factors of their own.

States every N-th tick (``every_n_ticks``)
------------------------------------------
A state is created at the first graph tick and then every N-th tick; the
motion factor spans the N ticks (Ts = N / rate, noise Q(Ts)). Its
prediction f is the shared model composed once per tick (N steps of
Ts / N, Jacobian the product of the steps' F: ``IntervalPropagator``), which
is exactly what the EKF integrates over those ticks with the wheel speeds
held. A measurement whose stamp falls on a skipped tick (t_k < t < t_k+1)
is attached to the preceding state k **through the shared model's
prediction**: e = h(x_k(t)) - z with x_k(t) = f composed over the ticks to t,
Jacobian H(x_k(t)) dx_k(t)/dx_k. Sources whose h ignores the pose (encoders,
gyro) are attached without prediction, since f changes only the pose. These
factors are added at the next state's tick (one gtsam update per state); at
skipped ticks the causal estimate is the shared model's prediction from the
last state, tick by tick (mean f, covariance F P F' + Q), which does not yet
use that interval's measurements. A state is due every N ticks, but not
while nothing at all has arrived since the last one: a stretch of states
tied only by motion factors leaves gtsam's system numerically indeterminate
after ~2 s, and carries no information the next state's motion factor lacks.

Late measurements (``estimator.late_measurements``)
---------------------------------------------------
A measurement's stamp ``t`` places it; its arrival time only says when the
smoother first sees it (a tick delivers what arrived since the last one).
Its *stamp tick* is the first tick at or after the stamp (where an on-time
schedule would have delivered it). Late means its stamp tick is an earlier
tick than the one that delivered it. By default (and with ``replay``, the
same behaviour) a late measurement is attached at its stamp exactly as if it
had come on time: to the state at its stamp tick, or through the shared
model's prediction to the state before it, in the next gtsam update. One
whose stamp tick precedes the oldest state still in the window cannot be
placed: it is dropped and counted (``dropped["too-old:SOURCE"]``). ``drop``
discards every late measurement (``dropped["late:SOURCE"]``); ``apply``
fuses it at its arrival tick as if current (what many robot EKFs do). The
reach back is the window, ``lag_s``: ``estimator.history_s`` is the EKF's
replay buffer and does not concern the smoother. With every measurement on
time (t_arrival None or = t) none of this code runs, and the results are
those of an on-time run, bit for bit.

Robust losses and gates (``sources.NAME.robust``)
-------------------------------------------------
``huber`` / ``cauchy``: each sample of the source is its own factor with a
``gtsam.noiseModel.Robust`` of that M-estimator and width k (in sigmas), so
the kernel weighs that sample's Mahalanobis residual, re-evaluated at every
relinearization. ``gate`` (``gate_probability``): a chi-square NIS test of
each sample when it is inserted, against the predicted marginal: the causal
prediction at its tick (mean x_pred, covariance P_pred; for a late sample,
the current estimate and marginal of the state it attaches to, propagated to
its tick), NIS = nu' (H P_pred H' + R)^-1 nu with nu = residual(z, h(x_pred)).
A rejected sample never enters the graph; it is counted
(``dropped["gated:SOURCE"]``) and recorded in ``last_innovations`` with
gated=True, like the EKF's. Every sample tested by a gate is recorded (with
its NIS); ``record_innovations=True`` records every sample of every source.

Outputs and cost
----------------
``step`` returns the causal estimate of the newest state (what a robot would
use) with its marginal covariance, symmetrized: a Bayes-tree query per state
for iSAM2, a ``gtsam.Marginals`` over the window for the batch smoother, so
``covariance_every_n`` computes it only every n-th state and otherwise
propagates the last one with F and Q (conservative). ``smoothed_trajectory()``
returns every state's estimate as it left the window, with up to ``lag_s`` of
later data (states still in the window get their final estimate), kept here
because gtsam cannot read marginalized keys; its covariance is optional
(``smoothed_covariance``, off: the window's oldest state sits deepest in the
Bayes tree and costs about twice the rest of the work). ``OfflineSmoother``
adds the whole-log optimum.

Input guards are ``fusion.plausibility``'s, as for every estimator: a
non-finite sample is dropped and counted (``dropped["non-finite"]``), an
absurd one is an ``EstimatorError`` naming the source and the stamp.
"""

from __future__ import annotations

import bisect
import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from fusion import model_kernels
from fusion.capabilities import Capabilities
from fusion.config import LATE_POLICIES, RobotConfig
from fusion.errors import ConfigError, EstimatorError
from fusion.initialization import PoseInitializer, prior_state
from fusion.measurements import MeasurementModel
from fusion.model import DiffDriveModel
from fusion.model_kernels import symmetrized
from fusion.plausibility import InputGuard, check_estimate
from fusion.state import CALIBRATION, GROUP_NAMES, POSE, STATE_DIM, S, StateLayout
from fusion.types import Estimate, Innovation, Measurement, SmoothedTrajectory, tick_interval
from fusion.warm_up import WINDOW_S, warm_up

from . import _smoother_kernels as kernels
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

_PI, _TWO_PI = math.pi, 2.0 * math.pi
_PSI = int(S.PSI)


def _array_bytes(a: np.ndarray) -> int:
    """An array's size in memory with its data (a view's data lives in the base it keeps alive)."""
    return sys.getsizeof(a) + (0 if a.flags.owndata else a.nbytes)


def _wrap(a: float) -> float:
    """A scalar angle to [-pi, pi), bit for bit as fusion.angles.wrap_angle."""
    return (a + _PI) % _TWO_PI - _PI


@dataclass(frozen=True)
class FixedLagTrajectory(SmoothedTrajectory):
    """A smoother's ``fusion.types.SmoothedTrajectory`` (t (N,) [s], x (N, n) psi wrapped, sigma (N, n) or
    None, lag_s: the fixed-lag window, math.inf for the whole-log optimum of ``OfflineSmoother``; states
    still in the window when the run ended had less), with what only a smoother knows: P (N, n, n) the
    marginal covariances sigma comes from, or None when not computed."""

    P: np.ndarray | None = None


# -- error functions on the shared model (plain numpy) ----------------------------------------------


class IntervalPropagator:
    """The shared transition composed in steps of ``step_s``: x_m = f(...f(x, step_s)..., step_s) (m times).

    ``propagator(x, m, want_jacobian) -> (x_m, dx_m/dx or None)``; m = 0 is x
    itself, m = 1 is f(x, step_s) and F(x, step_s), and the Jacobian of m > 1
    steps is the product of the steps' F (chain rule) -- exactly what a filter
    ticking every step_s computes. The chain from the last x is memoized, so
    the motion part of a state interval and the measurements attached inside
    it (linearized at the same values by gtsam) share one integration.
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


def _h_and_H(model: MeasurementModel):
    """x (n,) -> (h(x) (m,), H(x) (m, n)) in one evaluation: one kernel call for the built-in models."""
    cls = type(model)
    if model.kernel_kind is not None and cls.h is MeasurementModel.h and cls.H is MeasurementModel.H:
        kind, (p0, p1), m, measure = model.kernel_kind, model.kernel_params, model.dim, model_kernels.measure

        def h_and_H(x):
            z_hat = np.empty(m)
            H = np.empty((m, x.size))
            measure(kind, p0, p1, x, z_hat, H)
            return z_hat, H

        return h_and_H
    return lambda x: (model.h(x), model.H(x))


@dataclass(frozen=True)
class MeasurementItem:
    """One sample in a factor: the state slot it attaches to, its model, z (m,), R (m, m) and the
    prediction (propagator, steps) from that state to its tick (None, 0: the state itself)."""

    slot: int
    model: MeasurementModel
    z: np.ndarray
    R: np.ndarray | None = None
    propagator: IntervalPropagator | None = None
    steps: int = 0


def _compilable(model: MeasurementModel) -> bool:
    """True for a built-in measurement model (its h, H, residual those of ``fusion.model_kernels``)."""
    cls = type(model)
    return (model.kernel_kind is not None and cls.h is MeasurementModel.h and cls.H is MeasurementModel.H
            and cls.residual is MeasurementModel.residual and model.dim <= kernels.MAX_ITEM_DIM)


def _angle_bits(model: MeasurementModel) -> int:
    """The model's angle components as bits (bit c set: component c is an angle)."""
    return sum(1 << c for c in model.angle_components)


_NO_MATRIX = np.empty((0, 0))
_NINE_ZEROS = [0.0] * 9


def _evaluate_packed(ints: np.ndarray, floats: np.ndarray, slots: int, motion: bool, rows_after_motion: int, xs,
                     want_jacobians: bool):
    """A packed stack's (e (m,), [J_slot (m, n)] or None) at states xs, by ``_smoother_kernels.stacked_error``."""
    x0 = xs[0]
    x1 = xs[1] if slots == 2 else x0
    n = x0.shape[0]
    m = (n if motion else 0) + rows_after_motion
    e = np.empty(m)
    if not want_jacobians:
        kernels.stacked_error(x0, x1, False, ints, floats, e, _NO_MATRIX, _NO_MATRIX)
        return e, None
    J0 = np.zeros((m, n))
    J1 = np.zeros((m, n)) if slots == 2 else J0
    kernels.stacked_error(x0, x1, True, ints, floats, e, J0, J1)
    return e, ([J0, J1] if slots == 2 else [J0])


class StackedError:
    """The error of one gtsam factor: a stack of parts on 1 or 2 states, evaluated in one callback.

    Parts, in row order: the motion part (``motion=(propagator, steps)``, on
    slots 0 = x_i and 1 = x_j: e = x_j - f^steps(x_i) psi wrapped, J = [-F, I]);
    measurement items (``MeasurementItem``: e = h(x_m) - z angles wrapped, J =
    H(x_m) dx_m/dx on its slot; items of one model and prediction share one
    evaluation of h and H and are stacked together, in the given order); and a
    pin (``pin=(slot, indices, nominal)``: e = x[indices] - nominal, J the
    selection rows). ``error(xs, want_jacobians) -> (e (m,), [J_slot (m, n)]
    or None)``. ``covariance(n)`` is the block-diagonal covariance of the stack
    in the same row order, as (m,) variances, from the parts' covariances
    (``motion_covariance`` and ``pin_variances`` as variances, each item's R)
    when all are given, else None: a sample whose R is not diagonal is
    whitened inside the error (rows L^-1 e, L^-1 J with L L' = R, unit
    variances), which is what gtsam's noise model would do to it.

    compiled: evaluate with ``baselines._smoother_kernels.stacked_error`` (one
    call into the shared model's kernels); None (default) when every part
    allows it (built-in measurement models, one prediction step for the whole
    factor, the shared transition), False for this numpy code (the reference).
    """

    def __init__(self, slots: int, items: Sequence[MeasurementItem] = (), motion=None, pin=None,
                 motion_covariance: np.ndarray | None = None, pin_variances: np.ndarray | None = None,
                 compiled: bool | None = None) -> None:
        if motion is not None and slots != 2:
            raise ValueError("a motion part needs two states (slots 0 and 1)")
        self.slots = int(slots)
        self._motion = None if motion is None else (motion[0], int(motion[1]))
        blocks: list[np.ndarray | None] = []  # per row block: its covariance ((k,) variances or (k, k)), or None
        if motion is not None:
            blocks.append(None if motion_covariance is None else np.asarray(motion_covariance, dtype=float))
        # group the items by (slot, model, prediction): one h/H evaluation per group
        groups: dict[tuple, list] = {}
        for item in items:
            steps = int(item.steps) if item.propagator is not None else 0
            key = (item.slot, id(item.model), id(item.propagator) if steps else 0, steps)
            group = groups.get(key)
            if group is None:
                group = groups[key] = []
            group.append(item)
        self._items = [it for g in groups.values() for it in g]
        # a sample with a full covariance is whitened here (e -> L^-1 e, J -> L^-1 J, L L' = R) so that the
        # stack's noise stays diagonal: a block-diagonal Gaussian would need an SPD covariance, which a
        # frozen state's zero motion variance (a hard constraint) is not
        whitening: list[np.ndarray | None] = []  # per item in row order
        for it in self._items:
            R = it.R
            if R is not None and R.ndim == 2 and np.any(R - np.diag(np.diag(R))):
                whitening.append(np.linalg.inv(np.linalg.cholesky(R)))
                blocks.append(np.ones(it.model.dim))
            else:
                whitening.append(None)
                blocks.append(R)
        rows = sum(it.model.dim for it in self._items)
        self._pin = None
        if pin is not None:
            slot, indices, nominal = pin
            indices = np.asarray(indices, dtype=int)
            nominal = np.array(nominal, dtype=float)
            if nominal.shape != indices.shape:
                raise ValueError(f"pin: {indices.size} indices but nominal of shape {nominal.shape}")
            self._pin = (int(slot), indices, nominal, rows, rows + indices.size)
            rows += indices.size
            blocks.append(None if pin_variances is None else np.asarray(pin_variances, dtype=float))
        self._rows_after_motion = rows
        self._blocks = blocks
        self._packed = self._pack(whitening) if compiled is not False else None
        if compiled and self._packed is None:
            raise ValueError("this factor cannot be compiled (a measurement model without a kernel, or predictions "
                             "of different steps or models)")
        self.compiled = self._packed is not None
        self._groups = None if self.compiled else self._numpy_groups(groups.values(), whitening)
        self._templates: dict[int, tuple] = {}

    def _numpy_groups(self, groups, whitening) -> list[tuple]:
        """Per group of items: what the numpy evaluation needs (rows, stacked z, h/H, whitening)."""
        out = []
        offset = 0
        r = 0
        for members in groups:
            first = members[0]
            model = first.model
            steps = int(first.steps) if first.propagator is not None else 0
            m = model.dim
            Z = np.array([np.asarray(it.z, dtype=float) for it in members]).reshape(len(members), m)
            generic = type(model).residual is MeasurementModel.residual
            whiten = []
            for q in range(len(members)):
                W = whitening[r + q]
                if W is not None:
                    whiten.append((offset + q * m, offset + (q + 1) * m, W))
            out.append((first.slot, _h_and_H(model), first.propagator if steps else None, steps, offset,
                        offset + m * len(members), Z, len(members), m, tuple(model.angle_components),
                        None if generic else model.residual, tuple(whiten)))
            offset += m * len(members)
            r += len(members)
        return out

    def _pack(self, whitening) -> tuple[np.ndarray, np.ndarray] | None:
        """The factor as (ints, floats) for ``_smoother_kernels.stacked_error``, or None when it cannot be."""
        propagators = [it.propagator for it in self._items if it.propagator is not None and it.steps]
        if self._motion is not None:
            propagators.append(self._motion[0])
        if propagators:
            first = propagators[0]
            if any(p.step_s != first.step_s or p.model is not first.model for p in propagators):
                return None
            model = first.model
            if type(model).f is not DiffDriveModel.f or type(model).F is not DiffDriveModel.F:
                return None
            step_s, track = first.step_s, model.geometry.track_width_m
        else:
            step_s, track = 0.0, 0.0
        if not all(_compilable(it.model) for it in self._items):
            return None
        items = self._items
        motion_steps = self._motion[1] if self._motion is not None else 0
        ints = [len(items), motion_steps, motion_steps, 0, 0]
        floats = [step_s, track]
        for it, W in zip(items, whitening):
            model = it.model
            steps = int(it.steps) if it.propagator is not None else 0
            if steps and it.slot != 0:  # predictions start from the factor's first state only
                return None
            if steps > ints[kernels.I_MAX_STEPS]:
                ints[kernels.I_MAX_STEPS] = steps
            dim = model.dim
            ints += (model.kernel_kind, it.slot, steps, dim, W is not None, _angle_bits(model))
            z = np.asarray(it.z, dtype=float).tolist()
            floats += model.kernel_params
            floats += z + [0.0] * (kernels.MAX_ITEM_DIM - dim)
            floats += _NINE_ZEROS if W is None else _padded_whitening(W)
        if self._pin is not None:
            slot, indices, nominal, _, _ = self._pin
            ints[kernels.I_PIN_SLOT], ints[kernels.I_PIN_N] = slot, indices.size
            ints += indices.tolist()
            floats += nominal.tolist()
        return np.array(ints, dtype=np.int64), np.array(floats)

    @property
    def items(self) -> list[MeasurementItem]:
        """The measurement items, in row order."""
        return list(self._items)

    def rows(self, n: int) -> int:
        """Rows of the error for states of dimension n."""
        return (n if self._motion is not None else 0) + self._rows_after_motion

    def covariance(self, n: int) -> np.ndarray | None:
        """The stack's noise for states of dimension n: (m,) variances (its blocks are diagonal, the samples
        with a full covariance whitened in the error), or None when a part's covariance was not given."""
        parts = []
        for b in self._blocks:
            if b is None:
                return None
            parts.append(b if b.ndim == 1 else np.diag(b))
        return np.concatenate(parts)

    def factor_covariance(self, n: int) -> np.ndarray:
        """``covariance(n)`` of a stack every part of which has its covariance (what a factor needs)."""
        cov = self.covariance(n)
        if cov is None:
            raise ValueError("a stacked factor needs the covariance of every part (a pin without pin_variances)")
        return cov

    def _template(self, n: int):
        """Constant Jacobian blocks (I of the motion part on x_j, the pin's selection rows) for dimension n."""
        t = self._templates.get(n)
        if t is None:
            base = n if self._motion is not None else 0
            Js = [np.zeros((base + self._rows_after_motion, n)) for _ in range(self.slots)]
            if self._motion is not None:
                Js[1][:n] = np.eye(n)
            if self._pin is not None:
                slot, indices, _, a, _ = self._pin
                Js[slot][base + a + np.arange(indices.size), indices] = 1.0
            t = self._templates[n] = (base, Js)
        return t

    def __call__(self, xs, want_jacobians):
        packed = self._packed
        if packed is not None:
            return _evaluate_packed(packed[0], packed[1], self.slots, self._motion is not None,
                                    self._rows_after_motion, xs, want_jacobians)
        return self._numpy(xs, want_jacobians)

    def _numpy(self, xs, want_jacobians):
        groups = self._groups
        if groups is None:  # a compiled stack evaluates its packed arrays (__call__)
            raise ValueError("a compiled stack has no numpy groups")
        n = xs[0].size
        base, templates = self._template(n)
        e = np.empty(base + self._rows_after_motion)
        Js = [J.copy() for J in templates] if want_jacobians else []
        if self._motion is not None:
            propagator, steps = self._motion
            x_pred, F = propagator(xs[0], steps, want_jacobians)
            d = xs[1] - x_pred
            d[_PSI] = _wrap(d[_PSI])
            e[:n] = d
            if want_jacobians:
                np.negative(F, out=Js[0][:n])
        for slot, h_and_H, propagator, steps, a, b, Z, k, m, angles, residual, whiten in groups:
            x = xs[slot]
            F = None
            if steps:
                x, F = propagator(x, steps, want_jacobians)
            z_hat, H = h_and_H(x)
            if residual is None:  # the base class's z - z_hat with angle components wrapped, vectorized
                r = Z - z_hat
                for c in angles:
                    r[:, c] = (r[:, c] + _PI) % _TWO_PI - _PI
            else:  # a model with its own residual keeps it, sample by sample
                r = np.array([residual(z, z_hat) for z in Z])
            e[base + a : base + b] = -r.reshape(-1)
            if want_jacobians:
                if F is not None:
                    H = H @ F
                Js[slot][base + a : base + b].reshape(k, m, n)[...] = H
            for r0, r1, W in whiten:
                e[base + r0 : base + r1] = W @ e[base + r0 : base + r1]
                if want_jacobians:
                    Js[slot][base + r0 : base + r1] = W @ Js[slot][base + r0 : base + r1]
        if self._pin is not None:
            slot, indices, nominal, a, b = self._pin
            e[base + a : base + b] = xs[slot][indices] - nominal
        return e, (Js if want_jacobians else None)


class PackedStateStack:
    """A state factor packed straight from its samples: what ``StackedError`` packs for the same parts.

    The parts (see ``FixedLagSmoother._packed_state_stack``): the motion part
    on x_i (slot 0) and x_j (slot 1), samples of the interval predicted from
    x_i, samples of the tick on x_j, the pin on x_j; the same arrays, rows
    and variances as ``StackedError(2, items, motion=..., pin=...)`` of those
    parts, without building its items (one such factor per state: its Python
    bookkeeping was the cost). ``StackedError`` is the reference it is tested
    against. ints, floats: ``_smoother_kernels.stacked_error``'s layout;
    variances (m,): the stack's diagonal noise.
    """

    __slots__ = ("ints", "floats", "rows_after_motion", "variances")
    slots = 2
    compiled = True

    def __init__(self, ints: np.ndarray, floats: np.ndarray, rows_after_motion: int, variances: np.ndarray) -> None:
        self.ints, self.floats = ints, floats
        self.rows_after_motion = rows_after_motion
        self.variances = variances

    def __call__(self, xs, want_jacobians):
        return _evaluate_packed(self.ints, self.floats, 2, True, self.rows_after_motion, xs, want_jacobians)

    def rows(self, n: int) -> int:
        return n + self.rows_after_motion

    def covariance(self, n: int) -> np.ndarray:
        del n  # the motion block's size is the state's, already in the variances
        return self.variances


@dataclass(frozen=True)
class _KernelSource:
    """What every packed item of a compilable source shares (``StackedError._pack``'s per-item constants):
    its model, the ints after the slot and steps (dim, whitened, angle bits) for its default noise, the kernel's
    parameters, the zeros padding z, and its default noise as (m,) variances, or, for a full R, the padded
    whitening W = L^-1 (9 floats, row-major) with unit variances."""

    model: MeasurementModel
    kind: int
    dim: int
    angles: int
    params: tuple[float, float]
    pad: list[float]
    variances: np.ndarray
    whitened: bool
    whitening: list[float]

    @staticmethod
    def of(model: MeasurementModel, R_noise: np.ndarray) -> _KernelSource:
        dim = model.dim
        whitened = R_noise.ndim == 2  # _diagonal_or_full kept it full: whitened in the error
        if whitened:
            variances, whitening = np.ones(dim), _padded_whitening(np.linalg.inv(np.linalg.cholesky(R_noise)))
        else:
            variances, whitening = R_noise, _NINE_ZEROS
        if model.kernel_kind is None:
            raise ValueError(f"{type(model).__name__} has no compiled kernel")
        p0, p1 = model.kernel_params
        return _KernelSource(model, int(model.kernel_kind), dim, _angle_bits(model), (float(p0), float(p1)),
                             [0.0] * (kernels.MAX_ITEM_DIM - dim), variances, whitened, whitening)


def _padded_whitening(W: np.ndarray) -> list[float]:
    """W (m, m) padded to 3 x 3, row-major, as ``StackedError._pack`` stores it."""
    padded = np.zeros((3, 3))
    padded[: W.shape[0], : W.shape[1]] = W
    return padded.reshape(-1).tolist()


def motion_error(propagator: IntervalPropagator, steps: int = 1):
    """e(x_i, x_j) = x_j - f(x_i, Ts), psi wrapped; Jacobians [-F(x_i, Ts), I].

    f and F are the shared model's, composed ``steps`` times over the
    propagator's step (steps = 1: f(x_i, Ts) and F(x_i, Ts) with Ts the step).
    States of either layout (the identity block is the state's size).
    """
    return StackedError(2, motion=(propagator, int(steps)))


def measurement_error(items: Sequence[tuple[MeasurementModel, np.ndarray, IntervalPropagator | None, int]]):
    """Stacked e(x) = h(x_m) - z (angles wrapped) over items (measurement model, z, propagator, m).

    x_m is the state predicted m propagator steps after the state's time with
    the shared model (m = 0 or no propagator: x itself); the Jacobian is
    H(x_m) dx_m/dx, i.e. H(x) for m = 0. Rows in item order when the items
    of one (model, m) are consecutive; samples of one model at the same x_m
    share one evaluation of h and H.
    """
    return StackedError(1, [MeasurementItem(0, meas, z, None, prop, steps) for meas, z, prop, steps in items])


#: a first-state heading sigma above this [rad] at a standstill leaves the heading almost without information next
#: to the calibration random walks, and nothing in the motion to find it: gtsam's Cholesky then finds the window
#: indeterminate (measured on the unknown_heading start: 0.3 rad solves, 0.6 rad and the configured pi do not), so
#: such a window is factored by QR. A moving start (the Husky's heading from two 1-m fixes) keeps Cholesky.
WEAK_HEADING_SIGMA_RAD = 0.3
#: wheel speeds below this at the first state [rad/s] (1.25 cm/s at a 0.125 m radius): a standstill
STANDSTILL_RAD_S = 0.1


def _start_prior_info(name: str, t: float, x0: np.ndarray, P0: np.ndarray, heading_from: str,
                      standstill: bool) -> dict[str, object]:
    """The first state's heading prior (mean, sigma, where it came from), whether the encoders of its tick say
    the robot stands still, and the factorization that calls for; logged, as the run's info."""
    sigma = float(math.sqrt(P0[_PSI, _PSI]))
    factorization = "qr" if standstill and sigma > WEAK_HEADING_SIGMA_RAD else "cholesky"
    info: dict[str, object] = {"heading_prior_rad": float(x0[_PSI]), "heading_prior_sigma_rad": sigma,
                               "heading_from": heading_from, "standstill": standstill,
                               "factorization": factorization}
    logger.info("%s: first state at t=%.3f s with heading prior %.3f rad, sigma %.3f rad (from %s)%s; %s "
                "factorization", name, t, info["heading_prior_rad"], sigma, heading_from,
                " at a standstill" if standstill else "", factorization)
    return info


def prior_error(x0: np.ndarray):
    """e(x) = x - x0 (psi wrapped), Jacobian I; x0 (n,) of either layout."""
    x0 = np.array(x0, dtype=float)
    eye = np.eye(x0.size)

    def error(xs, want_jacobians):
        e = xs[0] - x0
        e[_PSI] = _wrap(e[_PSI])
        return e, ([eye] if want_jacobians else None)

    return error


def pin_error(nominal: np.ndarray, indices: Sequence[int] = tuple(CALIBRATION), state_dim: int = STATE_DIM):
    """e(x) = x[indices] - nominal, Jacobian the selection rows (the frozen calibration states).

    Default: x[RR, RL, b] of the 8-state layout (calibration off).
    """
    del state_dim  # the Jacobian takes the state's own size
    return StackedError(1, pin=(0, indices, nominal))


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


def _diagonal_or_full(R: np.ndarray) -> np.ndarray:
    """R (m, m) as its variances (m,) when diagonal (the cheaper noise model), else as it is."""
    R = np.asarray(R, dtype=float)
    return np.diag(R).copy() if not np.any(R - np.diag(np.diag(R))) else R


SMOOTHER_OPTIONS = ("batch", "lag_s", "every_n_ticks", "covariance_every_n", "relinearize_threshold",
                    "relinearize_skip", "pin_sigma", "smoothed_covariance", "record_innovations", "initializer")
SMOOTHER_CAPABILITIES = Capabilities(robust_kernels=frozenset({"gate", "huber", "cauchy"}),
                                     late_policies=frozenset(LATE_POLICIES), calibration_groups=frozenset(GROUP_NAMES),
                                     options=frozenset(SMOOTHER_OPTIONS), produces_smoothed=True, has_lag=True)
# the whole-log optimum: its smoothed estimate has the whole log, whatever the window it runs online
OFFLINE_CAPABILITIES = replace(SMOOTHER_CAPABILITIES, has_lag=False)


@dataclass
class _Pending:
    """A sample waiting for the next state: attach to the newest state, ``steps`` ticks after it."""

    m: Measurement
    steps: int


class FixedLagSmoother:
    """GTSAM fixed-lag smoother on the shared model, behind the ``Estimator`` interface.

    config: the robot. Options (keyword only; an unknown one is a
    ConfigError naming it): batch: ``gtsam.BatchFixedLagSmoother``
    (Levenberg-Marquardt over the window at every update) instead of iSAM2.
    lag_s: window [s]. every_n_ticks: a state every N-th tick (see the module
    docstring). covariance_every_n: compute the newest state's marginal
    covariance every n-th state (1: always). relinearize_threshold: (n,)
    per-component iSAM2 thresholds in state units for the config's layout, or
    (8,) for the paper's states (T then gets
    DEFAULT_RELINEARIZE_THRESHOLD_TRACK_M). relinearize_skip: iSAM2 checks
    relinearization every this many updates. pin_sigma: (3,) sigmas holding
    RR, RL, b at nominal when their group is not calibrated.
    smoothed_covariance: keep each state's marginal covariance when it leaves
    the window (``FixedLagTrajectory.P``; costly, see the module docstring). record_innovations: record every
    sample's innovation at insertion in ``last_innovations`` (gated sources
    always are). initializer: the initial-pose source, an object with
    ``offer(t, measurements) -> InitialPose | None`` and ``reset()``
    (default ``fusion.initialization.PoseInitializer(config)``).

    Public state: ``dropped`` {reason: count} (non-finite, gated:SOURCE,
    late:SOURCE, too-old:SOURCE), ``last_innovations``, ``graph_stats``,
    ``window_states``, ``smoothed_trajectory()``.
    """

    name = "smoother"
    capabilities = SMOOTHER_CAPABILITIES
    _pack_states = True  # state factors by _packed_state_stack (False: always StackedError, the reference)
    _keep_all_factors = False  # OfflineSmoother keeps every factor for its whole-problem solve

    def __init__(
        self,
        config: RobotConfig,
        *,
        batch: bool = False,
        lag_s: float = 2.0,
        every_n_ticks: int = 1,
        covariance_every_n: int = 1,
        relinearize_threshold: Sequence[float] | None = None,
        relinearize_skip: int = 1,
        pin_sigma: Sequence[float] | None = None,
        smoothed_covariance: bool = False,
        record_innovations: bool = False,
        initializer=None,
        **unknown,
    ) -> None:
        self.batch = bool(batch)
        self.name = self._name(self.batch)
        if unknown:
            self.capabilities.check_options(self.name, unknown)
        self.capabilities.check(self.name, config)
        self._check_window(config, lag_s, every_n_ticks, covariance_every_n, relinearize_skip)
        self.config = config
        self.lag_s = float(lag_s)
        self.every_n_ticks = int(every_n_ticks)
        self.covariance_every_n = int(covariance_every_n)
        self.layout = config.layout
        self.relinearize_threshold = self._relinearize_thresholds(relinearize_threshold)
        self.relinearize_skip = int(relinearize_skip)
        self.pin_sigma = np.array(DEFAULT_PIN_SIGMA if pin_sigma is None else pin_sigma, dtype=float)
        if self.pin_sigma.shape != (3,) or np.any(self.pin_sigma <= 0):
            raise ConfigError(f"{self.name}: pin_sigma must give 3 positive sigmas (RR, RL [m], b [rad/s])")
        self.smoothed_covariance = bool(smoothed_covariance)
        self.record_innovations = bool(record_innovations)
        self.late_policy = config.estimator.late_measurements or "replay"
        self.calibration = config.estimator.calibration
        self.calibrate = config.calibrate
        self.model = config.model
        self._set_sources(config)
        self._set_frozen_groups(config)
        self._initializer = PoseInitializer(config) if initializer is None else initializer
        self.reset()

    def _check_window(self, config: RobotConfig, lag_s, every_n_ticks, covariance_every_n, relinearize_skip) -> None:
        """ConfigError for a state period, covariance period, relinearization skip or lag that cannot be."""
        if int(every_n_ticks) < 1:
            raise ConfigError(f"{self.name}: every_n_ticks must be >= 1, got {every_n_ticks!r}")
        if int(covariance_every_n) < 1:
            raise ConfigError(f"{self.name}: covariance_every_n must be >= 1, got {covariance_every_n!r}")
        if int(relinearize_skip) < 1:
            raise ConfigError(f"{self.name}: relinearize_skip must be >= 1, got {relinearize_skip!r}")
        state_period = int(every_n_ticks) / config.estimator.rate_hz
        if isinstance(lag_s, bool) or not isinstance(lag_s, (int, float)) or not (
                math.isfinite(lag_s) and lag_s > state_period):
            hint = " (for the whole-log optimum use OfflineSmoother)" if lag_s == math.inf else ""
            raise ConfigError(f"{self.name}: lag_s must be a finite window longer than the state period "
                              f"{state_period:.3f} s, got {lag_s!r}{hint}")

    def _relinearize_thresholds(self, relinearize_threshold: Sequence[float] | None) -> np.ndarray:
        """One positive threshold per state (n,), in state units; the track's default appended to 8 given."""
        n = self.layout.dim
        threshold = np.array(
            DEFAULT_RELINEARIZE_THRESHOLD if relinearize_threshold is None else relinearize_threshold, dtype=float
        )
        if threshold.shape == (STATE_DIM,) and n > STATE_DIM:
            threshold = np.append(threshold, DEFAULT_RELINEARIZE_THRESHOLD_TRACK_M)
        if threshold.shape != (n,) or np.any(threshold <= 0):
            raise ConfigError(f"{self.name}: relinearize_threshold must give {n} positive thresholds in state units "
                              f"({', '.join(self.layout.names)})")
        return threshold

    def _set_sources(self, config: RobotConfig) -> None:
        """Each source's model, guard, noise, compiled form, robust loss and gate."""
        self._models = {name: src.model for name, src in config.sources.items()}
        self._guard = InputGuard(self.name, self._models)
        self._h_and_H = {name: _h_and_H(m) for name, m in self._models.items()}
        self._pose_free = {name: _ignores_pose(m, self.layout) for name, m in self._models.items()}
        self._R = {name: m.R for name, m in self._models.items()}
        self._R_noise = {name: _diagonal_or_full(R) for name, R in self._R.items()}
        self._q = self.model.process_noise.densities(self.layout)
        # the state factor packed straight from the samples when the transition and every source are the shared
        # model's kernels (PackedStateStack); otherwise StackedError evaluates what it cannot compile in numpy
        self._motion_compiled = (type(self.model).f is DiffDriveModel.f and type(self.model).F is DiffDriveModel.F)
        self._kernel_sources = {name: _KernelSource.of(m, self._R_noise[name])
                                for name, m in self._models.items() if _compilable(m)}
        self._sample_noises: dict[bytes, tuple[np.ndarray, bool, list[float]]] = {}
        # robust losses and gates per source (fusion.config.RobustLoss)
        self._robust: dict[str, tuple[str, float]] = {}
        self._gate: dict[str, float] = {}
        for name, src in config.sources.items():
            loss = src.loss
            if loss.kernel in ("huber", "cauchy"):
                self._robust[name] = (loss.kernel, loss.width)
            elif loss.kernel == "gate":
                self._gate[name] = float(chi2.ppf(loss.probability, src.model.dim))

    def _set_frozen_groups(self, config: RobotConfig) -> None:
        """The frozen groups' states, their nominal values and pin variances (T is never frozen: see the
        docstring)."""
        self._frozen = config.frozen_states
        nominal = dict(zip(self.layout.calibration.tolist(), config.geometry.nominal_state_values(self.layout)))
        pin_sigma_of = dict(zip(CALIBRATION.tolist(), self.pin_sigma.tolist()))
        self._nominal = np.array([nominal[i] for i in self._frozen.tolist()], dtype=float)
        self._pin_variances = np.array([pin_sigma_of[i] for i in self._frozen.tolist()], dtype=float) ** 2

    @staticmethod
    def _name(batch: bool) -> str:
        return "smoother-batch" if batch else "smoother"

    # -- Estimator protocol ---------------------------------------------------------------------------

    def warm_up(self) -> float:
        """Compile this smoother's kernels (the shared model's and ``_smoother_kernels``) on
        ``fusion.warm_up``'s drive, with a window it fills, before any step is timed."""
        return warm_up(lambda config: FixedLagSmoother(config, batch=self.batch, lag_s=WINDOW_S))

    def reset(self) -> None:
        self._x_prior, self._P_prior = prior_state(self.config)
        self._graph: FixedLagGraph | None = None
        self._initializer.reset()
        self.initialized_at_s: float | None = None  # the tick of the first state (the graph's start)
        self._t_last: float | None = None
        self._k = -1  # the current tick's number (0 at the first step)
        self._tick_times: list[float] = []  # times of ticks _tick_base, _tick_base + 1, ...
        self._tick_base = 0
        # live states (in the window), oldest first: index, time [s], tick number
        self._live_index: list[int] = []
        self._live_t: list[float] = []
        self._live_k: list[int] = []
        self._index = -1  # newest state
        self._x_state = self._x_prior.copy()  # causal estimate of the newest state
        self._P_state = self._P_prior.copy()
        self._pending: list[_Pending] = []  # samples for the interval after the newest state
        self._late_factors: list[FactorSpec] = []  # factors on older states, for the next update
        self._states_since_cov = 0
        self._smoothed_t: list[float] = []
        self._smoothed_x: list[np.ndarray] = []
        self._smoothed_P: list[np.ndarray] = []
        self._innovations: list[Innovation] = []
        self._start_info: dict[str, object] = {}
        self.dropped: dict[str, int] = {}

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Advance to tick time t [s] with the measurements that arrived since the last tick; the causal estimate."""
        t = float(t)
        if not math.isfinite(t):
            raise EstimatorError(f"{self.name}: tick time must be finite, got {t!r}")
        tick_interval(self.name, self._t_last, t)
        self._t_last = t
        self._k += 1
        self._tick_times.append(t)
        if self._innovations:
            self._innovations = []
        check = self._guard.check
        usable = []
        for m in measurements:
            if check(m):
                usable.append(m)
            else:
                self._drop("non-finite")
        if self._graph is None:
            found = self._initializer.offer(t, usable)
            if found is None:
                return Estimate(t, self._x_prior.copy(), self._P_prior.copy())
            self._start(t, found, usable)
            self.initialized_at_s = t
            return self._estimate(t)
        self._advance_prediction(t)
        current = self._place(t, usable)
        k_i = self._live_k[-1]
        # a state is due every N ticks, but not while nothing at all has arrived since the last one (see the
        # module docstring)
        if self._k - k_i < self.every_n_ticks or not (current or self._pending or self._late_factors):
            steps = self._k - k_i
            self._pending.extend(_Pending(m, steps) for m in current)
            x = self._run_x.copy()
            x[_PSI] = _wrap(x[_PSI])
            P = self._run_covariance()
            check_estimate(self.name, t, x, P)
            return Estimate(t, x, P.copy())
        self._add_state(t, current)
        return self._estimate(t)

    @property
    def last_innovations(self) -> list[Innovation]:
        """Innovations of the samples tested at the last tick (gated sources; every source with
        record_innovations), one record per sample, gated ones flagged: nu = residual(z, h(x_pred)),
        S = H P_pred H' + R, at the tick time."""
        return self._innovations

    @property
    def run_info(self) -> dict[str, object]:
        """What the run started from (``_start_prior_info``: the heading prior and the factorization it chose);
        empty before the first state."""
        return dict(self._start_info)

    @property
    def graph_stats(self):
        """``baselines.gtsam_graph.GraphStats`` of the current run (time in callbacks vs inside gtsam), or None."""
        return None if self._graph is None else self._graph.stats

    @property
    def window_states(self) -> int:
        """Number of states in the fixed-lag window (as gtsam holds them; 0 before the first state)."""
        return 0 if self._graph is None else self._graph.window_size

    @property
    def retained_output_bytes(self) -> int:
        """Bytes kept on purpose for past states (the smoothed trajectory: times, states, covariances), estimated
        from the first one's Python objects (for a soak test to tell them from a leak)."""
        if not self._smoothed_t:
            return 0
        per_state = sys.getsizeof(self._smoothed_t[0]) + _array_bytes(self._smoothed_x[0]) + 16
        if self._smoothed_P:
            per_state += _array_bytes(self._smoothed_P[0]) + 8
        return len(self._smoothed_t) * per_state

    def smoothed_trajectory(self) -> FixedLagTrajectory:
        """Every state's fixed-lag smoothed estimate, in time order: as it left the window (with ``lag_s`` of
        later data), or, for the states still in the window, now."""
        t, x, P = list(self._smoothed_t), list(self._smoothed_x), list(self._smoothed_P)
        graph = self._graph
        if graph is not None and self._live_index:
            t += self._live_t
            x += [graph.estimate(i) for i in self._live_index]
            if self.smoothed_covariance:
                P += graph.marginal_covariances(self._live_index)
        n = self.layout.dim
        x_arr = np.array(x, dtype=float).reshape(-1, n)
        if x_arr.size:
            x_arr[:, _PSI] = (x_arr[:, _PSI] + _PI) % _TWO_PI - _PI
        P_arr = None
        if self.smoothed_covariance:
            P_arr = np.array(P, dtype=float).reshape(-1, n, n)
            P_arr = 0.5 * (P_arr + np.swapaxes(P_arr, 1, 2))
        sigma = None if P_arr is None else np.sqrt(np.diagonal(P_arr, axis1=1, axis2=2))
        return FixedLagTrajectory(np.array(t, dtype=float), x_arr, sigma, P=P_arr, lag_s=self.lag_s)

    # -- placing measurements ---------------------------------------------------------------------------

    def _drop(self, reason: str, count: int = 1) -> None:
        if reason not in self.dropped:
            logger.warning("%s: dropping measurements (%s); counting them in %s.dropped", self.name, reason,
                           type(self).__name__)
        self.dropped[reason] = self.dropped.get(reason, 0) + count

    def _stamp_tick(self, stamp: float) -> int:
        """The number of the first tick at or after ``stamp`` among those kept (the current tick at most)."""
        times = self._tick_times
        if stamp > times[-2]:  # on time: after the previous tick
            return self._k
        return self._tick_base + bisect.bisect_left(times, stamp)

    def _place(self, t: float, usable: list[Measurement]) -> list[Measurement]:
        """Gate this tick's on-time samples; place late ones (see the module docstring). Returns the samples for
        the current tick (on time, or late under ``apply``)."""
        t_previous = self._tick_times[-2]
        current = [m for m in usable if m.t > t_previous]
        if len(current) < len(usable):
            current += self._place_late([m for m in usable if not m.t > t_previous])
        if self._gate or self.record_innovations:
            current = [m for m in current if self._test(m, t, self._run_x, self._run_covariance())]
        return current

    def _place_late(self, late: list[Measurement]) -> list[Measurement]:
        """Late samples: dropped, applied now (returned) or attached at their stamp tick."""
        policy = self.late_policy
        if policy == "drop":
            for m in late:
                self._drop(f"late:{m.source}")
            return []
        if policy == "apply":
            return late
        k_newest = self._live_k[-1]
        to_states: dict[int, list[MeasurementItem]] = {}  # position in the live lists -> items
        robust: list[FactorSpec] = []
        for m in late:
            k_m = self._stamp_tick(m.t)
            pos = bisect.bisect_right(self._live_k, k_m) - 1
            if pos < 0:
                self._drop(f"too-old:{m.source}")
                continue
            k_s = self._live_k[pos]
            if not self._passes_gate_at(m, pos, k_m - k_s):
                continue
            if pos == len(self._live_k) - 1:  # in the interval after the newest state: waits with the pending ones
                self._pending.append(_Pending(m, k_m - k_newest))
            elif m.source in self._robust:
                robust.append(self._robust_factor(m, self._item(m, 0, pos, k_m - k_s), self._live_index[pos]))
            else:
                to_states.setdefault(pos, []).append(self._item(m, 0, pos, k_m - k_s))
        for pos, items in to_states.items():
            stacked = StackedError(1, items)
            self._late_factors.append(FactorSpec((self._live_index[pos],), stacked, stacked.factor_covariance(self.layout.dim),
                                                 "late"))
        self._late_factors += robust
        return []

    def _interval_propagator(self, pos: int) -> IntervalPropagator:
        """The propagator of the interval after live state ``pos`` (its tick step; not the newest state)."""
        steps = self._live_k[pos + 1] - self._live_k[pos]
        return IntervalPropagator(self.model, (self._live_t[pos + 1] - self._live_t[pos]) / steps)

    def _sample_R(self, m: Measurement) -> np.ndarray:
        """Sample m's noise in a factor: its own covariance when it carries one, else its source's."""
        return self._R_noise[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)

    def _item(self, m: Measurement, slot: int, pos: int, steps: int, propagator: IntervalPropagator | None = None
              ) -> MeasurementItem:
        """The factor item of sample m on ``slot``, ``steps`` ticks after live state ``pos``."""
        R = self._sample_R(m)
        if steps == 0 or self._pose_free[m.source]:
            return MeasurementItem(slot, self._models[m.source], m.value, R)
        if propagator is None:
            propagator = self._interval_propagator(pos)
        return MeasurementItem(slot, self._models[m.source], m.value, R, propagator, steps)

    def _passes_gate_at(self, m: Measurement, pos: int, steps: int) -> bool:
        """Gate a late sample against the current estimate and marginal of live state ``pos``, propagated
        ``steps`` ticks; True when it may be fused."""
        if not (m.source in self._gate or self.record_innovations):
            return True
        if pos == len(self._live_index) - 1:  # the newest state: its estimate is at hand
            x, P = self._x_state, self._P_state
        else:
            index = self._live_index[pos]
            graph = self._window()
            x, P = graph.estimate(index), graph.marginal_covariance(index)
        k0 = self._live_k[pos]
        times = self._tick_times
        model = self.model
        for k in range(k0, k0 + steps):
            dt = times[k + 1 - self._tick_base] - times[k - self._tick_base]
            P = model.propagate_covariance(x, P, dt)
            x = model.f(x, dt)
        t_last = self._t_last
        if t_last is None:  # a late sample is placed during a step, after its tick time is kept
            raise EstimatorError(f"{self.name}: a late sample placed before the first tick")
        return self._test(m, t_last, x, symmetrized(P))

    def _test(self, m: Measurement, t: float, x_pred: np.ndarray, P_pred: np.ndarray) -> bool:
        """The insertion test of sample m against the prediction (x_pred, P_pred); records its innovation.
        True when it may be fused (no gate on its source, or inside it)."""
        gate = self._gate.get(m.source)
        if gate is None and not self.record_innovations:
            return True
        model = self._models[m.source]
        z_hat, H = self._h_and_H[m.source](x_pred)
        nu = model.residual(m.value, z_hat)
        R = self._R[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)
        S_m = H @ P_pred @ H.T + R
        nis = float(nu @ np.linalg.solve(S_m, nu))
        gated = gate is not None and nis > gate
        self._innovations.append(Innovation(t, m.source, nu, S_m, nis, gated))
        if gated:
            self._drop(f"gated:{m.source}")
        return not gated

    # -- building the graph -----------------------------------------------------------------------------

    def _split_robust(self, samples, slot: int, pos: int, propagator) -> tuple[list, list]:
        """(least-squares items, [(measurement, item)] with a robust loss) of (measurement, steps) pairs on
        ``slot``, ``steps`` ticks after live state ``pos``."""
        plain, robust = [], []
        for m, steps in samples:
            item = self._item(m, slot, pos, steps, propagator)
            if m.source in self._robust:
                robust.append((m, item))
            else:
                plain.append(item)
        return plain, robust

    def _robust_factor(self, m: Measurement, item: MeasurementItem, index: int) -> FactorSpec:
        """A sample with a robust loss: its own factor on state ``index`` (the kernel weighs its residual alone)."""
        item = MeasurementItem(0, item.model, item.z, item.R, item.propagator, item.steps)
        stacked = StackedError(1, [item])
        return FactorSpec((index,), stacked, stacked.factor_covariance(self.layout.dim), f"robust:{m.source}",
                          self._robust[m.source])

    def _start(self, t: float, found, usable: list[Measurement]) -> None:
        """First state: the prior with the initializer's pose; fuse this tick's relative measurements."""
        x0, P0 = self._x_prior.copy(), self._P_prior.copy()
        found.apply_to(x0, P0)
        x0[self._frozen] = self._nominal
        standstill = any(self._models[m.source].kind == "encoders" and np.all(np.abs(m.value) < STANDSTILL_RAD_S)
                         for m in usable)
        self._start_info = _start_prior_info(self.name, t, x0, P0, self.config.estimator.initial_heading,
                                             standstill)
        self._graph = FixedLagGraph(
            self.lag_s, self.layout.dim, batch=self.batch,
            relinearize_threshold=self.relinearize_threshold, relinearize_skip=self.relinearize_skip,
            keep_all=self._keep_all_factors, factorization=str(self._start_info["factorization"]),
        )
        # absolute measurements of this tick gave the initial pose: not fused again (as the EKF does)
        relative = [m for m in usable if not self._models[m.source].absolute]
        if self._gate or self.record_innovations:
            relative = [m for m in relative if self._test(m, t, x0, P0)]
        x_init = x0.copy()
        for m in relative:  # a better linearization point for the wheel speeds
            if self._models[m.source].kind == "encoders":
                x_init[[S.WR, S.WL]] = m.value
        plain, robust = self._split_robust([(m, 0) for m in relative], 0, 0, None)
        factors = [FactorSpec((0,), prior_error(x0), P0, "prior")]
        pin = (0, self._frozen, self._nominal) if self._frozen.size else None
        if plain or pin is not None:
            stacked = StackedError(1, plain, pin=pin, pin_variances=self._pin_variances)
            factors.append(FactorSpec((0,), stacked, stacked.factor_covariance(self.layout.dim), "measurements"))
        factors += [self._robust_factor(m, item, 0) for m, item in robust]
        self._commit(0, t, x_init, factors, P0)

    def _add_state(self, t: float, current: list[Measurement]) -> None:
        """A new state j at tick t: one factor for motion, the interval's and this tick's samples and the pin."""
        i, j = self._index, self._index + 1
        t_i = self._live_t[-1]
        steps = self._k - self._live_k[-1]
        Ts = t - t_i
        pending = [(p.m, min(steps, max(0, p.steps))) for p in self._pending]
        packed = self._packed_state_stack(pending, current, steps, Ts) if self._pack_states else None
        if packed is not None:
            factors = [FactorSpec((i, j), packed, packed.variances, "state")]
        else:  # StackedError (the reference): a source without a kernel, or a robust loss
            propagator = IntervalPropagator(self.model, Ts / steps)
            pos = len(self._live_k) - 1
            pending_plain, pending_robust = self._split_robust(pending, 0, pos, propagator)
            current_plain, current_robust = self._split_robust([(m, 0) for m in current], 1, pos, propagator)
            pin = (1, self._frozen, self._nominal) if self._frozen.size else None
            stacked = StackedError(2, pending_plain + current_plain, motion=(propagator, steps), pin=pin,
                                   motion_covariance=self._q * Ts, pin_variances=self._pin_variances)
            factors = [FactorSpec((i, j), stacked, stacked.factor_covariance(self.layout.dim), "state")]
            factors += [self._robust_factor(m, item, i) for m, item in pending_robust]
            factors += [self._robust_factor(m, item, j) for m, item in current_robust]
        if self._late_factors:
            factors += self._late_factors
            self._late_factors = []
        self._commit(j, t, self._run_x, factors, None)

    def _packed_state_stack(self, pending: list[tuple[Measurement, int]], current: list[Measurement], steps: int,
                            Ts: float) -> PackedStateStack | None:
        """The state factor of x_i -> x_j (``steps`` ticks, Ts [s]) with the pending samples [(m, ticks after
        x_i)] and this tick's, packed as ``StackedError`` packs its items (``_item``'s attachment, its grouping
        by slot, model and prediction, its rows and noise), or None when a sample's source has no kernel or a
        robust loss (then StackedError builds it)."""
        if not self._motion_compiled:
            return None
        sources, robust, pose_free = self._kernel_sources, self._robust, self._pose_free
        groups: dict[tuple, list] = {}  # (slot, model, prediction steps) -> [(m, source)], first-seen order
        for m, s in pending:
            src = sources.get(m.source)
            if src is None or (robust and m.source in robust):
                return None
            key = (0, id(src.model), 0 if pose_free[m.source] else s)
            group = groups.get(key)
            if group is None:
                group = groups[key] = []
            group.append((m, src))
        for m in current:
            src = sources.get(m.source)
            if src is None or (robust and m.source in robust):
                return None
            key = (1, id(src.model), 0)
            group = groups.get(key)
            if group is None:
                group = groups[key] = []
            group.append((m, src))
        n_items = len(pending) + len(current)
        ints = [n_items, steps, steps, 0, 0]
        floats = [Ts / steps, self.model.geometry.track_width_m]
        blocks = [self._q * Ts]
        rows = 0
        for (slot, _, s), members in groups.items():
            if s > ints[kernels.I_MAX_STEPS]:
                ints[kernels.I_MAX_STEPS] = s
            for m, src in members:
                if m.covariance is None:
                    variances, whitened, whitening = src.variances, src.whitened, src.whitening
                else:
                    variances, whitened, whitening = self._sample_noise(src, self._sample_R(m))
                ints += (src.kind, slot, s, src.dim, whitened, src.angles)
                z = m.value
                floats += src.params
                floats += (z.tolist() if type(z) is np.ndarray else np.asarray(z, dtype=float).tolist())
                floats += src.pad
                floats += whitening
                blocks.append(variances)
                rows += src.dim
        if self._frozen.size:
            ints[kernels.I_PIN_SLOT], ints[kernels.I_PIN_N] = 1, self._frozen.size
            ints += self._frozen.tolist()
            floats += self._nominal.tolist()
            blocks.append(self._pin_variances)
            rows += self._frozen.size
        return PackedStateStack(np.array(ints, dtype=np.int64), np.array(floats), rows, np.concatenate(blocks))

    def _sample_noise(self, src: _KernelSource, R: np.ndarray) -> tuple[np.ndarray, bool, list[float]]:
        """A sample's own R in a packed item: (variances (m,), whitened, padded W), whitened in the error when not
        diagonal (as StackedError does). Cached by value: a source's samples mostly repeat a few covariances."""
        key = R.tobytes()
        noise = self._sample_noises.get(key)
        if noise is None or noise[0].shape[0] != src.dim:
            if np.any(R - np.diag(np.diag(R))):
                noise = (np.ones(src.dim), True, _padded_whitening(np.linalg.inv(np.linalg.cholesky(R))))
            else:
                noise = (np.diag(R).copy(), False, _NINE_ZEROS)
            if len(self._sample_noises) > 4096:  # per-sample covariances: do not grow without bound
                self._sample_noises.clear()
            self._sample_noises[key] = noise
        return noise

    def _window(self) -> FixedLagGraph:
        """The graph of a smoother that holds states (built with the first one)."""
        if self._graph is None:
            raise EstimatorError(f"{self.name}: no state in the window yet")
        return self._graph

    def _commit(self, index: int, t: float, x_init: np.ndarray, factors: list[FactorSpec], P_pred):
        graph = self._window()
        leaving = graph.keys_leaving(t)
        if leaving:  # read them while gtsam still can
            self._smoothed_t += self._live_t[: len(leaving)]
            self._smoothed_x += [graph.estimate(i) for i in leaving]
            if self.smoothed_covariance:
                self._smoothed_P += graph.marginal_covariances(leaving)
        graph.update({index: (t, x_init)}, factors)
        if leaving:
            del self._live_index[: len(leaving)], self._live_t[: len(leaving)], self._live_k[: len(leaving)]
        self._live_index.append(index)
        self._live_t.append(t)
        self._live_k.append(self._k)
        # keep the tick times from the one before the oldest live state (see _stamp_tick)
        keep_from = self._live_k[0] - 1
        if keep_from - self._tick_base > 256:
            del self._tick_times[: keep_from - self._tick_base]
            self._tick_base = keep_from
        self._index = index
        self._pending = []
        x = graph.estimate(index)
        self._states_since_cov += 1
        if self._states_since_cov >= self.covariance_every_n or index == 0:
            P = graph.marginal_covariance(index)
            self._states_since_cov = 0
        else:
            P = self._run_covariance() if P_pred is None else P_pred
        P = symmetrized(P)
        check_estimate(self.name, t, x, P)
        self._x_state, self._P_state = x, P
        self._run_x, self._run_t = x, t
        self._run_P: np.ndarray | None = P
        self._run_from: tuple[np.ndarray, np.ndarray, float] | None = None

    def _estimate(self, t: float) -> Estimate:
        x = self._x_state.copy()
        x[_PSI] = _wrap(x[_PSI])
        return Estimate(t, x, self._P_state.copy())

    def _advance_prediction(self, t: float) -> None:
        """The causal prediction to tick t from the last tick's: the mean now, its covariance when asked."""
        dt = t - self._run_t
        self._run_from = (self._run_x, self._run_covariance(), dt)
        self._run_x = self.model.f(self._run_x, dt)
        self._run_P = None
        self._run_t = t

    def _run_covariance(self) -> np.ndarray:
        """The causal prediction's covariance at the current tick: F P F' + Q(dt) from the last tick's."""
        if self._run_P is None:
            if self._run_from is None:  # _commit sets a covariance, _advance_prediction where it came from
                raise EstimatorError(f"{self.name}: no causal prediction to propagate")
            x, P, dt = self._run_from
            P = self.model.propagate_covariance(x, P, dt)
            self._run_P = symmetrized(P)
        return self._run_P


class OfflineSmoother(FixedLagSmoother):
    """The whole-log optimum (the offline reference row), on the fixed-lag smoother's graph.

    Online it is the fixed-lag smoother it is built as (same options, same
    causal estimates per tick; ``batch`` chooses the window's solver), and it
    also keeps every factor it creates. ``smoothed_trajectory()`` solves the
    whole problem -- every state of the run, every factor, nothing
    marginalized -- with Levenberg-Marquardt to convergence, started from the
    fixed-lag smoothed states: the offline optimum (batch over the whole
    log), ``lag_s`` = inf, no covariances (marginals over a whole log would
    cost more than the solve). Measurements the online window dropped (too
    old, gated) are not in it either.
    """

    capabilities = OFFLINE_CAPABILITIES
    _keep_all_factors = True

    def __init__(self, config: RobotConfig, *, smoothed_covariance: bool = False, **options) -> None:
        super().__init__(config, smoothed_covariance=smoothed_covariance, **options)

    @staticmethod
    def _name(batch: bool) -> str:
        return "smoother-offline-batch" if batch else "smoother-offline"

    def reset(self) -> None:
        super().reset()
        self._solved: tuple[int, FixedLagTrajectory] | None = None

    def smoothed_trajectory(self) -> FixedLagTrajectory:
        """The optimum of the whole problem over every state so far, in time order (solved once per run end)."""
        if self._solved is not None and self._solved[0] == self._k:
            return self._solved[1]
        graph = self._graph
        if graph is None:
            out = FixedLagTrajectory(np.empty(0), np.empty((0, self.layout.dim)), lag_s=math.inf)
        else:
            # start from the fixed-lag smoothed states (as they left the window, or now), unwrapped as in the graph
            estimates = self._smoothed_x + [graph.estimate(i) for i in self._live_index]
            solution = graph.solve_all(dict(enumerate(estimates)))
            x = np.array([solution[i] for i in range(len(estimates))], dtype=float)
            x[:, _PSI] = (x[:, _PSI] + _PI) % _TWO_PI - _PI
            out = FixedLagTrajectory(np.array(self._smoothed_t + self._live_t, dtype=float), x, lag_s=math.inf)
        self._solved = (self._k, out)
        return out
