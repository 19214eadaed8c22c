"""The paper's multi-rate, observability-aware EKF (Sections II and IV).

At every tick (fixed rate, default 60 Hz) the filter predicts the full state
with the shared model and corrects with exactly the measurements that
arrived since the previous tick, stacked into one vector whose size changes
from tick to tick (0 to all sources; several samples of one source are
stacked too).

Observability (paper Section IV-D). When no absolute position or pose
measurement is among a tick's measurements, the pose and the calibration
states are unobservable from the tick; the paper then corrects only the
wheel speeds. We do this by **masking gain rows**: the Kalman gain
K = P H' S^-1 is computed as usual and every row outside the wheel speeds is
set to zero before the update. This is exactly the update restricted to the
wheel-speed sub-block (a Schmidt-Kalman "consider" update):

- the rows of K for the corrected states are the optimal gain for those
  states given that the others are not corrected (the trace of their
  posterior covariance depends only on their own gain rows, and is minimised
  by the same rows of the full gain);
- the Joseph form P+ = (I - K H) P (I - K H)' + K R K' is the exact error
  covariance for *any* gain, so with a masked K it stays the true covariance
  of this sub-optimal estimator: the uncorrected block P_uu is left exactly
  as predicted (so the calibration covariance keeps growing under Q), and the
  cross-covariances with the corrected states are updated consistently.

Calibration per group (``estimator.calibrate``: radii, bias, track). A
group that is not calibrated holds fixed parameters at their nominal values
(with calibration off, the paper's ablation, both radii and the bias): its
rows of K are masked at every tick, its process noise is zero
(``RobotConfig.model``) and its prior sigma tiny
(``initialization.FROZEN_CALIBRATION_SIGMA``), so it neither moves nor
discounts the gyro. The effective track T is a state (the 9-state layout)
only when "track" is calibrated; otherwise the model uses the configured
track width. Both backends run on either layout.

Robust losses per source (``sources.<name>.robust``):

- ``gate`` (``gate_probability`` is its short form): a measurement whose own
  NIS nu' (H P H' + R)^-1 nu exceeds the chi-square quantile is rejected
  (counted in ``dropped["gated:<source>"]``, its record flagged ``gated``).
- ``huber`` / ``cauchy``: an iteratively reweighted update. The weight is
  per measurement (one sample's block of rows): w = huber k/u (1 when
  u <= k) or cauchy 1 / (1 + (u/k)^2), u the norm of the sample's linearized
  posterior residual nu - H dx whitened by its own R (in sigmas, the
  smoother's convention for ``gtsam.noiseModel.Robust``). The tick's update
  is computed with w = 1 (plain least squares), then repeated from the
  prediction with each robust sample's R divided by its weight, until no
  weight moves by more than ``IRLS_WEIGHT_TOL`` (1e-4) or after
  ``IRLS_MAX_ITERATIONS`` (10) updates; the last update (x, Joseph P with
  the inflated R, innovation records with the S it used) is the tick's. A
  huber source whose residuals stay within k sigmas gets the plain update.

Late measurements (``estimator.late_measurements`` or the
``late_measurements`` option). A tick delivers what *arrived* in
(t_{k-1}, t_k]; a measurement is late when its stamp is not after the
previous tick (t <= t_{k-1}): it belongs to an earlier tick's interval.

- ``apply``: fuse it now as if current (what many robot EKFs do).
- ``drop``: discard it, counted in ``dropped["late"]``.
- ``replay`` (the default): the filter keeps the posterior and the
  measurements of every tick of the last ``history_s`` seconds
  (``estimator.history_s``, 2 s); a late measurement is inserted into the
  tick its stamp belongs to, the filter rolls back to the tick before the
  earliest such one and re-runs the ticks from there (robot_localization's
  ``smooth_lagged_data`` / ``history_length``). The result equals the filter
  that got it on time (from the tick it arrives on). Older than the history
  (its age at arrival beyond ``history_s``, or stamped before the first
  remembered tick): dropped, counted in ``dropped["too-old"]``. The
  innovation records of a replayed measurement are reported with the tick
  it arrived on (after the replayed tick's time, ``Innovation.t``).

  Why replay is the default: its estimate alone does not depend on transport
  delays (within the history), and when nothing is late it gives the other
  policies' estimates bit for bit at the cost of copying each posterior into
  the bounded history (``history_s``, ``HISTORY_MAX_TICKS``).

  Before the pose is initialized there is no history: late measurements are
  used as if current then (``drop`` still drops them), so that an
  initializing fix that arrives late still initializes.

Guards (``fusion.plausibility``, the rules every estimator shares; the
compiled kernel checks the same ones). A non-finite sample is dropped and
counted (``dropped["non-finite"]``); an absurd one (beyond the
``input_limits`` option, a ``MagnitudeLimits``), a covariance that is not
symmetric positive definite or a non-finite time raises ``EstimatorError``
before the tick changes anything. If x or P became non-finite the step raises
with the time and the filter refuses further ticks until ``reset()``: it never
returns a NaN estimate.

Memory. A tick of more than ``CHUNK_MEASUREMENTS`` (32) measurements is
stacked in chunks: each chunk's optimal sequential gain makes up the same
stacked gain (G <- G + K_c (E_c - H_c G)), masked and applied once, so the
result is the stacked update (to rounding) with memory linear in the tick's
size instead of quadratic. Innovation records of a chunked tick are per
source and chunk.

Speed. Two implementations of the same tick, chosen per instance
(``backend``): ``"compiled"`` (default when every source uses a built-in
measurement model) runs numba kernels (``fusion._ekf_kernels``) on
preallocated buffers, one compiled call per ``step`` (``fusion.ekf_packed``)
and one loop over the same per-tick kernel for the whole log in
``run_ticks``, so both give the same estimates (``load_kernels()`` is the
warm-up, to report apart); ``"numpy"`` (``fusion.ekf_reference``) calls the
shared model's classes, serves sources of any other model class, and is the
oracle the kernels are tested against.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from .capabilities import Capabilities
from .config import DEFAULT_HISTORY_S, LATE_POLICIES, RobotConfig
from .ekf_reference import ReferenceCore, Row, SourceSpec
from .errors import ConfigError, EstimatorError
from .initialization import PoseInitializer, prior_state
from .measurements import EncoderModel, GnssModel, GyroModel, PoseModel
from .plausibility import (
    DEFAULT_MAGNITUDE_LIMITS,
    InputGuard,
    MagnitudeLimits,
    absurd_value_message,
    bad_covariance_message,
    bad_time_message,
    check_estimate,
)
from .state import GROUP_NAMES, WHEEL_SPEEDS
from .types import Estimate, Innovation, Measurement, TickLike

logger = logging.getLogger(__name__)

BACKENDS = ("auto", "compiled", "numpy")
DEFAULT_LATE_POLICY = "replay"
# the most ticks a replay history holds, whatever history_s and the rate (at 60 Hz: 18 minutes)
HISTORY_MAX_TICKS = 1 << 16
# the built-in model classes, whose h/H are the compiled kernels (a subclass may override them)
_KERNEL_MODELS = (EncoderModel, GyroModel, GnssModel, PoseModel)
_LOSS_CODES = {"none": 0, "gate": 1, "huber": 2, "cauchy": 3}
_POLICY_CODES = {"apply": 0, "drop": 1, "replay": 2}
_F8 = np.dtype(np.float64)
_PACK_HEAD = struct.Struct("3d").pack  # [source row, has covariance, stamp]
_object_new = object.__new__
_EVENTS = 32  # the compiled tick's status "fine, and a counter left zero" (_ekf_kernels.EVENTS)

CAPABILITIES = Capabilities(
    robust_kernels=frozenset({"gate", "huber", "cauchy"}),
    late_policies=frozenset(LATE_POLICIES),
    calibration_groups=frozenset(GROUP_NAMES),
    options=frozenset({"corrected_without_absolute", "backend", "late_measurements", "history_s", "input_limits"}),
)


def _load_kernels():
    """fusion._ekf_kernels, imported on first use (compiling or loading its cached machine code takes time)."""
    from . import _ekf_kernels

    return _ekf_kernels


def load_kernels(clock: Callable[[], float] = time.perf_counter) -> float:
    """Load (or, the first time on a machine, compile) every compiled EKF kernel; the seconds it took.

    The first call in a process pays numba's import and cache load (or JIT
    compile); later calls return about 0. Report it as the warm-up, apart
    from step times. clock: seconds, ``time.perf_counter`` (a test injects a fake one).
    """
    start = clock()
    from .warm_up import LAYOUT_GROUPS, warm_up_config

    for groups in LAYOUT_GROUPS:
        config = warm_up_config(groups)
        ticks = [(0.0, [Measurement(0.0, "map_pose", np.zeros(3)), Measurement(0.0, "encoders", np.ones(2))]),
                 (0.1, [Measurement(0.1, "encoders", np.ones(2)), Measurement(0.1, "gyro", np.zeros(1)),
                        Measurement(0.1, "gnss", np.zeros(2), np.eye(2) * 1e-4)]),
                 (0.2, [Measurement(0.05, "gnss", np.zeros(2))])]
        ekf = Ekf(config, backend="compiled")
        for t, ms in ticks:
            ekf.step(t, ms)
        ekf.last_innovations  # noqa: B018 (builds the records)
        ekf.run_ticks(ticks)
    return clock() - start


@dataclass(frozen=True)
class InnovationArrays:
    """Innovation records of a whole run, as flat arrays (what ``run_ticks`` returns).

    Record r: reported at tick index tick[r] (a replayed late measurement's
    record: at the tick it arrived on), time t[r] [s] (of the tick it was
    fused at), source sources[source[r]], gated[r], nis[r], innovation
    nu_flat[nu_offset[r] : nu_offset[r] + rows[r]] and its covariance
    S_flat[S_offset[r] : ...] as (rows, rows) row-major. Per tick, records
    come in the order of ``Ekf.last_innovations``.
    """

    sources: tuple[str, ...]
    tick: np.ndarray
    t: np.ndarray
    source: np.ndarray
    rows: np.ndarray
    gated: np.ndarray
    nis: np.ndarray
    nu_offset: np.ndarray
    S_offset: np.ndarray
    nu_flat: np.ndarray
    S_flat: np.ndarray

    def __len__(self) -> int:
        return int(self.tick.size)

    def record(self, r: int) -> Innovation:
        k, o, so = int(self.rows[r]), int(self.nu_offset[r]), int(self.S_offset[r])
        return Innovation(float(self.t[r]), self.sources[int(self.source[r])], self.nu_flat[o : o + k].copy(),
                          self.S_flat[so : so + k * k].reshape(k, k).copy(), float(self.nis[r]), bool(self.gated[r]))

    def to_list(self) -> list[Innovation]:
        """Every record as an ``Innovation`` (what the runner collects from ``last_innovations``)."""
        return [self.record(r) for r in range(len(self))]


@dataclass(frozen=True)
class OfflineRun:
    """What ``Ekf.run_ticks`` computed: t (K,) [s], x (K, n), P (K, n, n) after each tick (n the config's
    layout dimension), and the innovations."""

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    innovations: InnovationArrays


def _new_estimate(t: float, x: np.ndarray, P: np.ndarray) -> Estimate:
    """An Estimate of arrays the filter made itself (shapes known): skips the dataclass's checks, a third
    of a compiled step."""
    est = object.__new__(Estimate)
    est.__dict__.update(t=t, x=x, P=P)
    return est


class _Slow(Exception):
    """A measurement the fast packing does not take as it is (converted or refused by the general one)."""


class Ekf:
    """The paper's EKF on the shared differential-drive model.

    Batch use: ``reset()`` then ``step(t, measurements)`` once per tick, or
    ``run_ticks(ticks)`` for a whole tick sequence at once (the offline fast
    path; same estimates). Streaming use (a robot program):
    ``push(measurement)`` as samples arrive, and ``tick(t)`` at the filter's
    rate to fuse what was pushed since the last tick. ``last_innovations``
    holds the per-source innovations of the last tick; ``dropped`` counts
    measurements that were not fused, by reason; ``late`` counts what
    happened to late measurements.

    Options: backend "auto" (compiled kernels when possible, see the module
    docstring), "compiled" (require them: ConfigError otherwise) or "numpy"
    (the reference implementation on the shared model's classes);
    late_measurements (apply | drop | replay; default the config's
    ``estimator.late_measurements``, else "replay") and history_s [s]
    (default the config's); input_limits (``MagnitudeLimits``: the plausible
    ranges of measurement values); corrected_without_absolute (the states
    corrected on ticks without an absolute source; the paper's: the wheel
    speeds). Any other option, or a config setting the EKF cannot honour, is
    a ConfigError.
    """

    name = "ekf"
    capabilities = CAPABILITIES

    def __init__(self, config: RobotConfig, corrected_without_absolute: Sequence[int] = tuple(WHEEL_SPEEDS),
                 backend: str = "auto", late_measurements: str | None = None, history_s: float | None = None,
                 input_limits: MagnitudeLimits | None = None, **unknown) -> None:
        CAPABILITIES.check_options("ekf", unknown)
        CAPABILITIES.check("ekf", config)
        if backend not in BACKENDS:
            raise ConfigError(f"ekf: backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        policy = late_measurements if late_measurements is not None else config.estimator.late_measurements
        policy = DEFAULT_LATE_POLICY if policy is None else policy
        if policy not in LATE_POLICIES:
            raise ConfigError(f"ekf: late_measurements must be one of {', '.join(LATE_POLICIES)}, got {policy!r}")
        history_s = config.estimator.history_s if history_s is None else history_s
        if isinstance(history_s, bool) or not isinstance(history_s, (int, float)) or not (
                math.isfinite(history_s) and history_s > 0):
            raise ConfigError(f"ekf: history_s must be a positive number of seconds, got {history_s!r}")
        if input_limits is not None and not isinstance(input_limits, MagnitudeLimits):
            raise ConfigError(f"ekf: input_limits must be a fusion.plausibility.MagnitudeLimits, "
                              f"got {input_limits!r}")
        self.config = config
        self.model = config.model
        self.layout = config.layout
        self.calibrate = config.calibrate
        self.calibration = config.estimator.calibration
        self.late_measurements = policy
        self.history_s = float(history_s)
        self.input_limits = input_limits or DEFAULT_MAGNITUDE_LIMITS
        self._n = self.layout.dim
        self._models = {name: src.model for name, src in config.sources.items()}
        self._names = tuple(self._models)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._gates = {name: _gate_threshold(src.loss.probability if src.loss.kernel == "gate" else None,
                                             src.model.dim)
                       for name, src in config.sources.items()}
        self._R_default = {name: m.R for name, m in self._models.items()}
        self._input_guard = InputGuard("ekf", self._models, self.input_limits)
        self._limits = {}
        for name, m in self._models.items():
            bounds, fields = self.input_limits.bounds(m.kind, m.dim)
            self._limits[name] = (np.array(bounds), fields)
        frozen = config.frozen_states
        self._mask_relative = _row_mask(self._n, corrected_without_absolute, frozen)
        self._mask_absolute = _row_mask(self._n, range(self._n), frozen)
        self._masks = np.vstack([self._mask_relative, self._mask_absolute])
        self._initializer = PoseInitializer(config)
        self._pending: list[Measurement] = []
        self._warned: set[str] = set()
        self._kernels: ModuleType | None = None  # fusion._ekf_kernels on the compiled backend
        if backend != "numpy":
            unsupported = [n for n, m in self._models.items() if type(m) not in _KERNEL_MODELS]
            kernels = _load_kernels() if not unsupported else None
            if kernels is None and backend == "compiled":
                raise ConfigError(f"ekf: backend 'compiled' unavailable: source(s) {', '.join(unsupported)} "
                                  "use a measurement model without a compiled kernel")
            if kernels is not None:
                self._setup_kernels(kernels)
        self.backend = "compiled" if self._kernels is not None else "numpy"
        if self._kernels is None:
            specs = {name: SourceSpec(src.model, self._gates[name], src.loss.kernel, src.loss.k)
                     for name, src in config.sources.items()}
            self._core = ReferenceCore(self.model, specs, self._masks, policy, self.history_s, HISTORY_MAX_TICKS)
        self.reset()

    # -- Estimator protocol -------------------------------------------------

    def warm_up(self) -> float:
        """Load or compile the compiled backend's kernels (``load_kernels``) before any step is timed."""
        return load_kernels() if self.backend == "compiled" else 0.0

    def reset(self) -> None:
        x0, P0 = prior_state(self.config)
        self.t: float | None = None
        self.initialized = False
        self.initialized_at_s: float | None = None
        self._fast = False
        self._initializer.reset()
        self._pending.clear()
        self._innovations: list[Innovation] | None = []
        self._offline_last: tuple[InnovationArrays, np.ndarray] | None = None
        self._dropped_py: dict[str, int] = {}
        self._late_pre = {"applied": 0, "dropped": 0}
        if self._kernels is not None:
            self._pk.reset(x0, P0)
        else:
            self._core.reset(x0, P0)

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        """Predict to tick time t [s], then correct with ``measurements`` (those that arrived since the last tick)."""
        if not self._fast:
            return self._step_general(t, measurements)
        # the online fast path (compiled, initialized): pack, one compiled call, the estimate
        t = float(t)
        spec, raw, raw_nbytes, online, fbuf, ibuf, x, P = self._fast_path
        parts: list[bytes] = []
        add = parts.append
        ndarray, f8, head = np.ndarray, _F8, _PACK_HEAD
        try:
            for m in measurements:
                row, nbytes, cov_shape = spec[m.source]
                v = m.value
                # tobytes, not the array itself: b"".join would export the caller's array's buffer, and
                # numpy keeps an exported array's buffer info (~57 bytes) until the array dies
                if type(v) is not ndarray or v.dtype is not f8 or v.ndim != 1:
                    raise _Slow
                b = v.tobytes()
                ta = m.t_arrival
                # a value of another size, or an arrival that is not a finite time: the general packing says so
                if len(b) != nbytes or (ta is not None and ta - ta != 0.0):
                    raise _Slow
                c = m.covariance
                if c is None:
                    add(head(row, 0.0, m.t))
                    add(b)
                else:
                    if type(c) is not ndarray or c.dtype is not f8 or c.shape != cov_shape:
                        raise _Slow
                    add(head(row, 1.0, m.t))
                    add(b)
                    add(c.tobytes())
            blob = b"".join(parts)
        except (KeyError, _Slow, ValueError, TypeError, struct.error):
            blob = self._pack_general(measurements)
        # the packed bytes into the filter's raw region (preallocated: the kernel takes no Python buffer)
        n = len(blob)
        if n > raw_nbytes:
            status = self._online(t, blob)
        else:
            raw[:n] = blob
            status = online(fbuf, ibuf, t, n >> 3)
        if status:
            self._after_status(status, t, blob, measurements)
            x, P = self._x_buf, self._P_buf  # the buffers may have grown
        self.t = t
        self._innovations = None
        est = _object_new(Estimate)  # arrays the filter made itself, shapes known: no dataclass checks
        d = est.__dict__
        d["t"] = t
        d["x"] = x.copy()
        d["P"] = P.copy()
        return est

    @property
    def x(self) -> np.ndarray:
        """The current state (n,), a copy."""
        return self._pk.x.copy() if self._kernels is not None else self._core.x.copy()

    @property
    def P(self) -> np.ndarray:
        """The current covariance (n, n), a copy."""
        return self._pk.P.copy() if self._kernels is not None else self._core.P.copy()

    @property
    def last_innovations(self) -> list[Innovation]:
        """Per-source innovations of the last tick: those of late measurements a replay fused first, then the
        tick's own (gated ones first, in measurement order)."""
        if self._innovations is None:  # compiled path: built on first access
            self._innovations = self._compiled_records()
        return self._innovations

    @property
    def dropped(self) -> dict[str, int]:
        """Measurements not fused, by reason: non-finite, late (policy drop), too-old (replay), gated:<source>."""
        out = dict(self._dropped_py)
        if self._kernels is not None:
            k, i = self._kernels, self._pk.ibuf
            counts = {"non-finite": i[k.I_C_NONFINITE], "late": i[k.I_C_LATE_DROPPED], "too-old": i[k.I_C_TOO_OLD]}
            counts.update({f"gated:{name}": self._pk.gated[s] for s, name in enumerate(self._names)})
        else:
            core = self._core
            counts = {"late": core.late["dropped"], "too-old": core.late["too-old"]}
            counts.update({f"gated:{name}": n for name, n in core.gated.items()})
        for reason, n in counts.items():
            if n:
                out[reason] = out.get(reason, 0) + int(n)
        return out

    @property
    def late(self) -> dict[str, int]:
        """What happened to late measurements: applied (fused as current), replayed, dropped, too-old."""
        if self._kernels is not None:
            k, i = self._kernels, self._pk.ibuf
            out = {"applied": int(i[k.I_C_LATE_APPLIED]), "replayed": int(i[k.I_C_REPLAYED]),
                   "dropped": int(i[k.I_C_LATE_DROPPED]), "too-old": int(i[k.I_C_TOO_OLD])}
        else:
            out = {key: int(v) for key, v in self._core.late.items()}
        out["applied"] += self._late_pre["applied"]
        out["dropped"] += self._late_pre["dropped"]
        return out

    # -- offline whole-log path ---------------------------------------------

    def run_ticks(self, ticks: Sequence[TickLike] | Sequence[tuple[float, Sequence[Measurement]]]) -> OfflineRun:
        """Reset, then run every tick (objects with ``.t`` and ``.measurements``, or (t, measurements) pairs).

        The same estimates as ``step`` tick by tick (late measurements and
        replays included), in one compiled loop (ticks before the pose is
        initialized go through ``step``). Leaves the filter in the state
        after the last tick, as ``step`` would.
        """
        self.reset()
        pairs = [(float(tk.t), tk.measurements) if isinstance(tk, TickLike) else (float(tk[0]), tk[1])
                 for tk in ticks]
        K = len(pairs)
        t = np.array([p[0] for p in pairs], dtype=float)
        out_x = np.empty((K, self._n))
        out_P = np.empty((K, self._n, self._n))
        head: list[InnovationArrays] = []
        sources = self._names
        k = 0
        while k < K and (self._kernels is None or not self.initialized):
            est = self.step(*pairs[k])
            out_x[k], out_P[k] = est.x, est.P
            head.append(_innovations_to_arrays(self.last_innovations, k, sources))
            k += 1
        if k == K:
            return OfflineRun(t, out_x, out_P, _concat_innovations(head, sources))
        tail = self._run_compiled(t, pairs, k, out_x, out_P)
        return OfflineRun(t, out_x, out_P, _concat_innovations(head + [tail], sources))

    # -- streaming API ------------------------------------------------------

    def push(self, measurement: Measurement) -> None:
        """Queue a measurement for the next tick (streaming use)."""
        self._pending.append(measurement)

    def tick(self, t: float) -> Estimate:
        """Fuse everything pushed since the last tick and return the estimate at t."""
        batch = [m for m in self._pending if m.t <= t]
        self._pending = [m for m in self._pending if m.t > t]
        batch.sort(key=lambda m: m.t)
        return self.step(t, batch)

    @property
    def estimate(self) -> Estimate:
        """The latest estimate (after the last tick)."""
        return Estimate(self.t if self.t is not None else math.nan, self.x, self.P)

    # -- set-up of the compiled backend ------------------------------------------------------

    def _compiled(self) -> ModuleType:
        """The kernels module, for the methods of the compiled backend."""
        if self._kernels is None:
            raise EstimatorError("ekf: internal error: a compiled-backend method called on the numpy backend")
        return self._kernels

    def _setup_kernels(self, kernels: ModuleType) -> None:
        from .ekf_packed import PackedState

        self._kernels = kernels
        sources = np.zeros((len(self._names), kernels.SRC_COLS))
        for i, (name, m) in enumerate(self._models.items()):
            loss = self.config.sources[name].loss
            sources[i, kernels.SRC_KIND] = m.kernel_kind
            sources[i, kernels.SRC_DIM] = m.dim
            sources[i, kernels.SRC_ABS] = float(m.absolute)
            gate = self._gates[name]
            sources[i, kernels.SRC_GATE] = np.inf if gate is None else gate
            sources[i, kernels.SRC_P0], sources[i, kernels.SRC_P1] = m.kernel_params
            R = np.zeros((3, 3))
            R[: m.dim, : m.dim] = m.R
            sources[i, kernels.SRC_R : kernels.SRC_R + 9] = R.reshape(-1)
            sources[i, kernels.SRC_LOSS] = _LOSS_CODES[loss.kernel]
            sources[i, kernels.SRC_K] = loss.k if loss.k is not None else 0.0
            limits = np.full(3, np.inf)
            limits[: m.dim] = self._limits[name][0]
            sources[i, kernels.SRC_LIM : kernels.SRC_LIM + 3] = limits
        model_params = np.concatenate([[self.model.geometry.track_width_m],
                                       self.model.process_noise.densities(self.layout)])
        replay = self.late_measurements == "replay"
        hist = min(int(math.ceil(self.history_s * self.config.estimator.rate_hz)) + 4, HISTORY_MAX_TICKS) if replay \
            else 1
        self._pk = PackedState(kernels, self._n, sources, model_params, self._masks,
                               _POLICY_CODES[self.late_measurements], self.history_s, hist,
                               HISTORY_MAX_TICKS if replay else 1)
        self._sources = self._pk.sources
        # the layout's kernels, called directly (kernels.X would dispatch on x's length every call)
        (self._k_predict, self._k_correct, _update, self._k_tick, online, self._k_run,
         self._k_remember) = kernels.LAYOUT_KERNELS[self._n]
        self._k_online = _entry_point(online, self._pk.fbuf, self._pk.ibuf, 0.0, 0)
        # per source: its row, the byte size of a value (d,), the shape of a covariance
        self._pack_spec = {name: (float(i), 8 * m.dim, (m.dim, m.dim)) for i, (name, m) in enumerate(self._models.items())}
        self._bind_buffers()

    def _bind_buffers(self) -> None:
        """Cache the buffers the fast path uses (after the packed state was (re)allocated)."""
        self._fbuf, self._ibuf = self._pk.fbuf, self._pk.ibuf
        self._x_buf, self._P_buf = self._pk.x, self._pk.P
        self._sources = self._pk.sources
        self._raw_bytes = self._pk.raw_bytes
        self._raw_nbytes = len(self._raw_bytes)
        self._fast_path = (self._pack_spec, self._raw_bytes, self._raw_nbytes, self._k_online, self._fbuf,
                           self._ibuf, self._x_buf, self._P_buf)

    # -- the general step (numpy backend, and the compiled one before initialization) ----------------------

    def _step_general(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        t = float(t)
        if not math.isfinite(t):
            raise EstimatorError(f"ekf: tick time must be finite, got {t!r}")
        if self.t is not None and t < self.t:
            raise EstimatorError(f"ekf: tick time went backwards ({t:.6f} after {self.t:.6f})")
        if self._kernels is not None and self._pk.ibuf[self._kernels.I_FAILED]:
            raise EstimatorError("ekf: the filter failed (its estimate became non-finite); reset() it first")
        if self._kernels is not None and self.initialized:
            # initialized but not on the fast path (never happens after _fast is set); pack and go
            blob = self._pack_general(measurements)
            status = self._online(t, blob)
            if status:
                self._after_status(status, t, blob, measurements)
            self.t = t
            self._innovations = None
            return _new_estimate(t, self._x_buf.copy(), self._P_buf.copy())
        rows = self._validated_rows(t, measurements)
        if self._kernels is None and self.initialized:
            core = self._core
            if core.failed:
                raise EstimatorError("ekf: the filter failed (its estimate became non-finite); reset() it first")
            core.tick(t, [r.row for r in rows])
            self.t = t
            self._innovations = core.records
            self._guard(t, core.x, core.P)
            self._log_counters()
            return Estimate(t, core.x.copy(), core.P.copy())
        return self._step_before_initialization(t, rows)

    def _step_before_initialization(self, t: float, rows: list[_InRow]) -> Estimate:
        """A tick before the pose is known: predict, offer the tick to the initializer, fuse the relative rows."""
        Ts = 0.0 if self.t is None else t - self.t
        if self.t is not None:
            late = [r for r in rows if r.t <= self.t]
            if late and self.late_measurements == "drop":
                self._late_pre["dropped"] += len(late)
                self._count("late", len(late))
                rows = [r for r in rows if r.t > self.t]
            else:
                self._late_pre["applied"] += len(late)
        compiled = self._kernels is not None
        if Ts > 0:
            if compiled:
                self._k_predict(self._pk.x, self._pk.P, Ts, self._pk.model_params, self._pk.xn, self._pk.F, self._pk.tmp)
            else:
                self._core.predict(Ts)
        self.t = t
        found = self._initializer.offer(t, [Measurement(r.t, r.source, r.z, r.R_given) for r in rows])
        if found is not None:
            if compiled:
                found.apply_to(self._pk.x, self._pk.P)
            else:
                found.apply_to(self._core.x, self._core.P)
            self.initialized = True
            self.initialized_at_s = t
            logger.debug("ekf: initialized at t=%.3f pose=%s", t, found.pose)
        relative = [r for r in rows if not self._models[r.source].absolute]
        if compiled:
            self._correct_rows_compiled(t, relative)
            ibuf, k = self._pk.ibuf, self._compiled()
            self._guard(t, self._pk.x, self._pk.P)
            self._pk.fbuf[k.F_T_PREV] = t
            ibuf[k.I_HAS_PREV] = 1
            if self.initialized:
                if self.late_measurements == "replay":
                    ibuf[k.I_HISTORY_ON] = 1
                    self._k_remember(self._pk.fbuf, ibuf, t, self._pk.in_src, self._pk.in_f, 0, 0)
                self._fast = True
            self._log_counters()
            return Estimate(t, self._pk.x.copy(), self._pk.P.copy())
        core = self._core
        self._innovations = core.correct_now(t, [r.row for r in relative])
        core.t = t
        self._guard(t, core.x, core.P)
        if self.initialized and self.late_measurements == "replay":
            core.history_on = True
            core.remember(t, [])
        self._log_counters()
        return Estimate(t, core.x.copy(), core.P.copy())

    def _correct_rows_compiled(self, t: float, rows: list[_InRow]) -> None:
        """Correct the packed state with validated rows (the kernel of the initialized ticks)."""
        pk, k = self._pk, self._compiled()
        n = len(rows)
        if n == 0:
            k.wrap_heading(pk.x)
            pk.ibuf[k.I_REC_N] = 0
            self._innovations = []
            return
        pk.grow(ws=n, inp=n, rec=k.record_capacity(n))
        self._bind_buffers()
        for q, r in enumerate(rows):
            self._fill_row(pk.in_src, pk.in_f, q, r)
        self._k_correct(pk.x, pk.P, pk.sources, pk.masks, pk.in_src, pk.in_f, 0, n, t, pk.rec_i, pk.rec_f,
                        pk.rec_nu, pk.rec_S, 0, 0, 0, pk.counts, pk.gated, pk.ws, pk.wsi)
        pk.ibuf[k.I_REC_N] = pk.counts[0]
        pk.ibuf[k.I_C_IRLS] += pk.counts[4]
        self._innovations = None

    def _fill_row(self, src, f, q, r) -> None:
        k = self._compiled()
        d = r.z.size
        src[q] = self._index[r.source]
        f[q, :] = 0.0
        f[q, k.MEAS_VAL : k.MEAS_VAL + d] = r.z
        if r.R_given is not None:
            cov = np.zeros((3, 3))
            cov[:d, :d] = r.R_given
            f[q, k.MEAS_COV : k.MEAS_COV + 9] = cov.reshape(-1)
            f[q, k.MEAS_HAS_COV] = 1.0
        f[q, k.MEAS_T] = r.t

    def _validated_rows(self, t: float, measurements: Iterable[Measurement]) -> list[_InRow]:
        """The usable measurements as rows, by ``plausibility.InputGuard``'s rules: unknown source, wrong
        shape, non-finite stamp, absurd value or bad covariance raise (before anything is counted); non-finite
        values are dropped and counted."""
        rows = []
        n_bad = 0
        check = self._input_guard.check
        for m in measurements:
            if not check(m):
                n_bad += 1
                continue
            value = np.asarray(m.value, dtype=float)
            cov = None if m.covariance is None else np.asarray(m.covariance, dtype=float)
            rows.append(_InRow(m.source, value, cov, float(m.t), self._R_default[m.source]))
        if n_bad:
            self._count("non-finite", n_bad)
        return rows

    def _count(self, reason: str, n: int = 1) -> None:
        if self._kernels is not None and reason == "non-finite":
            self._pk.ibuf[self._kernels.I_C_NONFINITE] += n
        else:
            self._dropped_py[reason] = self._dropped_py.get(reason, 0) + n
        self._log_counters()

    def _log_counters(self) -> None:
        """Warn once per reason when measurements start being dropped."""
        for reason, n in self.dropped.items():
            if n and reason not in self._warned:
                self._warned.add(reason)
                logger.warning("ekf: dropping measurements (%s); counting them in Ekf.dropped", reason)
        if self._kernels is not None:
            truncated = self._pk.ibuf[self._kernels.I_C_TRUNCATED]
        else:
            truncated = self._core.truncated
        if truncated and "history" not in self._warned:
            self._warned.add("history")
            logger.warning("ekf: the replay history reached its %d-tick limit; it covers less than history_s "
                           "= %g s at this rate", HISTORY_MAX_TICKS, self.history_s)

    def _guard(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        """EstimatorError when x or P is not finite (``plausibility.check_estimate``); the filter then refuses
        further ticks until ``reset()``."""
        try:
            check_estimate("ekf", t, x, P)
        except EstimatorError:
            if self._kernels is not None:
                self._pk.ibuf[self._kernels.I_FAILED] = 1
            else:
                self._core.failed = True
            raise

    # -- the compiled path's packing and status handling ---------------------------------------------------

    def _pack_general(self, measurements: Sequence[Measurement]) -> bytes:
        """The online blob of any measurements (converting values; refusing unknown sources and bad shapes)."""
        parts = []
        for m in measurements:
            model = self._models.get(m.source)
            if model is None:
                raise EstimatorError(
                    f"ekf: measurement from unknown source {m.source!r}; configured: {', '.join(self._models)}")
            value = _as_vector(m.value)
            if value is None or value.shape != (model.dim,):
                shape = np.shape(m.value) if value is None else value.shape
                raise EstimatorError(f"ekf: source {m.source!r} gave a value of shape {shape}, "
                                     f"expected ({model.dim},)")
            if m.t_arrival is not None and not _finite_time(m.t_arrival):
                raise EstimatorError(bad_time_message("ekf", m.source, m.t, m.t_arrival))
            try:
                stamp = float(m.t)
            except (TypeError, ValueError):
                raise EstimatorError(bad_time_message("ekf", m.source, m.t, m.t_arrival)) from None
            head = [float(self._index[m.source]), 0.0, stamp]
            cov = None
            if m.covariance is not None:
                cov = _as_matrix(m.covariance)
                if cov is None or cov.shape != (model.dim, model.dim):
                    raise EstimatorError(f"ekf: source {m.source!r} gave a covariance of shape "
                                         f"{np.shape(m.covariance)}, expected ({model.dim}, {model.dim})")
                head[1] = 1.0
            parts.append(np.array(head).tobytes())
            parts.append(np.ascontiguousarray(value, dtype=float).tobytes())
            if cov is not None:
                parts.append(np.ascontiguousarray(cov, dtype=float).tobytes())
        return b"".join(parts)

    def _online(self, t: float, blob: bytes) -> int:
        """The compiled online tick on the packed bytes ``blob`` (copied into the raw region); its status."""
        n = len(blob)
        if n > self._raw_nbytes:
            self._grow_raw(n)
        self._raw_bytes[:n] = blob
        return self._k_online(self._fbuf, self._ibuf, t, n >> 3)

    def _grow_raw(self, n_bytes: int) -> None:
        self._pk.grow(raw=(n_bytes + 7) >> 3)
        self._bind_buffers()

    def _after_status(self, status: int, t: float, blob: bytes, measurements: Sequence[Measurement]) -> None:
        """Grow and retry on NEED_CAPACITY, log events, raise for errors (the online path)."""
        k, pk = self._compiled(), self._pk
        while status == k.NEED_CAPACITY:
            pk.grow_from_needs()
            self._bind_buffers()
            status = self._online(t, blob)  # the grown buffers' raw region is empty: copied again
        if status == _EVENTS:
            self._ibuf[k.I_EVENTS] = 0
            self._log_counters()
            return
        if status != k.OK:
            raise self._error(status, t, pk.in_src, pk.in_f, measurements)

    def _error(self, status: int, t: float, src: np.ndarray, f: np.ndarray, measurements: Sequence[Measurement],
               t_prev: float | None = None):
        """The EstimatorError of a compiled tick's error status (rows src, f packed from ``measurements``)."""
        k, i = self._compiled(), self._pk.ibuf
        if status == k.ERR_BACKWARDS:
            prev = self._pk.fbuf[k.F_T_PREV] if t_prev is None else t_prev
            return EstimatorError(f"ekf: tick time went backwards ({t:.6f} after {prev:.6f})")
        if status == k.ERR_NONFINITE_TIME:
            return EstimatorError(f"ekf: tick time must be finite, got {t!r}")
        if status == k.ERR_NONFINITE_STATE:
            return EstimatorError(f"ekf: the estimate became non-finite at t={t:.6f} s; reset() the filter")
        if status == k.ERR_FAILED:
            return EstimatorError("ekf: the filter failed (its estimate became non-finite); reset() it first")
        if status in (k.ERR_ABSURD_VALUE, k.ERR_BAD_COVARIANCE, k.ERR_BAD_TIME):
            q, comp = int(i[k.I_ERR_INDEX]), int(i[k.I_ERR_COMP])
            name = self._names[int(src[q])]
            stamp = float(f[q, k.MEAS_T])
            if status == k.ERR_BAD_TIME:
                return EstimatorError(bad_time_message("ekf", name, stamp, measurements[q].t_arrival))
            if status == k.ERR_ABSURD_VALUE:
                limits, fields = self._limits[name]
                return EstimatorError(absurd_value_message("ekf", name, self._models[name].kind, stamp, comp,
                                                           float(f[q, k.MEAS_VAL + comp]), float(limits[comp]),
                                                           fields[comp]))
            problem = "symmetric with a positive diagonal" if comp == -1 else "positive definite"
            d = self._models[name].dim
            cov = f[q, k.MEAS_COV : k.MEAS_COV + 9].reshape(3, 3)[:d, :d]
            return EstimatorError(bad_covariance_message("ekf", name, stamp, problem, cov))
        return EstimatorError(f"ekf: internal error {status} at t={t:.6f} s (packing)")

    def _compiled_records(self) -> list[Innovation]:
        pk, k = self._pk, self._compiled()
        if self._offline_last is not None:
            arrays, rows = self._offline_last
            return [arrays.record(int(r)) for r in rows]
        n = int(pk.ibuf[k.I_REC_N])
        out = []
        for r in range(n):
            si, m, gated, o, so, _fresh = (int(v) for v in pk.rec_i[r])  # m: the record's rows
            out.append(Innovation(float(pk.rec_f[r, 1]), self._names[si], pk.rec_nu[o : o + m].copy(),
                                  pk.rec_S[so : so + m * m].reshape(m, m).copy(), float(pk.rec_f[r, 0]),
                                  bool(gated)))
        return out

    def _run_compiled(self, t: np.ndarray, pairs, k0: int, out_x: np.ndarray, out_P: np.ndarray) -> InnovationArrays:
        """Ticks k0.. of run_ticks in the compiled loop; their innovation records."""
        k = self._compiled()
        tick_lo, meas_src, meas_f, flat = self._pack_ticks([p[1] for p in pairs[k0:]])
        counts = np.diff(tick_lo)
        n_meas = int(meas_src.size)
        biggest = int(counts.max()) if counts.size else 1
        self._pk.grow(ws=biggest)
        self._bind_buffers()
        S_bound = int(np.sum(9 * counts * np.minimum(counts, k.CHUNK_MEASUREMENTS))) + 16
        rec_i = np.empty((n_meas + 16, k.REC_ICOLS), dtype=np.int64)
        rec_f = np.empty((n_meas + 16, 2))
        rec_nu = np.empty(3 * n_meas + 48)
        rec_S = np.empty(S_bound)
        rec_tick = np.empty(n_meas + 16, dtype=np.int64)
        progress = np.zeros(4, dtype=np.int64)
        progress[0] = 0
        tt = t[k0:]
        while True:
            status = self._k_run(self._fbuf, self._ibuf, tt, tick_lo, meas_src, meas_f, int(progress[0]),
                                 out_x[k0:], out_P[k0:], rec_i, rec_f, rec_nu, rec_S, rec_tick, progress)
            if status in (k.OK, _EVENTS):
                break
            if status != k.NEED_CAPACITY:
                kk = int(progress[0])
                prev = tt[kk - 1] if kk > 0 else (t[k0 - 1] if k0 > 0 else None)
                raise self._error(status, float(tt[kk]), meas_src, meas_f, flat, t_prev=prev)
            i = self._ibuf
            if i[k.I_NEED_REC] > 0:
                need = (int(i[k.I_NEED_REC]), int(i[k.I_NEED_NU]), int(i[k.I_NEED_S]))
                rec_i, rec_f, rec_tick = (_grown(a, 2 * max(need[0], a.shape[0])) for a in (rec_i, rec_f, rec_tick))
                rec_nu = _grown(rec_nu, 2 * max(need[1], rec_nu.size))
                rec_S = _grown(rec_S, 2 * max(need[2], rec_S.size))
                i[k.I_NEED_REC] = 0
            self._pk.grow_from_needs()
            self._bind_buffers()
        n_rec = int(progress[1])
        self._ibuf[k.I_EVENTS] = 0
        self._log_counters()
        self.t = float(t[-1])
        arrays = InnovationArrays(
            self._names, rec_tick[:n_rec] + k0, rec_f[:n_rec, 1].copy(), rec_i[:n_rec, 0].copy(),
            rec_i[:n_rec, 1].copy(), rec_i[:n_rec, 2].astype(bool), rec_f[:n_rec, 0].copy(),
            rec_i[:n_rec, 3].copy(), rec_i[:n_rec, 4].copy(), rec_nu, rec_S,
        )
        self._offline_last = (arrays, np.flatnonzero(arrays.tick == len(t) - 1))
        self._innovations = None
        return arrays

    def _pack_ticks(self, tick_measurements: Sequence[Sequence[Measurement]]):
        """Flat measurement rows of many ticks for the compiled loop, and the flat list of measurements they came
        from (shapes, sources and arrival times checked here; stamps and values by the kernel)."""
        ker = self._compiled()
        counts = np.fromiter((len(ms) for ms in tick_measurements), dtype=np.int64, count=len(tick_measurements))
        tick_lo = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=tick_lo[1:])
        flat = [m for ms in tick_measurements for m in ms]
        N = len(flat)
        index = self._index
        try:
            meas_src = np.fromiter((index[m.source] for m in flat), dtype=np.int64, count=N)
        except KeyError as exc:
            raise EstimatorError(f"ekf: measurement from unknown source {exc.args[0]!r}; "
                                 f"configured: {', '.join(self._models)}") from None
        meas_f = np.zeros((N, ker.MEAS_COLS))
        meas_f[:, ker.MEAS_T] = np.fromiter((m.t for m in flat), dtype=float, count=N)
        for si, name in enumerate(self._names):
            sel = np.flatnonzero(meas_src == si)
            if sel.size == 0:
                continue
            d = self._models[name].dim
            values = [flat[i].value for i in sel]
            try:
                V = np.array(values, dtype=float)
            except (ValueError, TypeError):
                V = None
            if V is None or V.shape != (sel.size, d):
                for v in values:
                    shape = np.shape(v)
                    if shape != (d,):
                        raise EstimatorError(f"ekf: source {name!r} gave a value of shape {shape}, expected ({d},)")
            meas_f[sel, ker.MEAS_VAL : ker.MEAS_VAL + d] = V
            with_cov = [i for i in sel if flat[i].covariance is not None]
            if with_cov:
                covs = [np.asarray(flat[i].covariance, dtype=float) for i in with_cov]
                for c in covs:
                    if c.shape != (d, d):
                        raise EstimatorError(f"ekf: source {name!r} gave a covariance of shape {c.shape}, "
                                             f"expected ({d}, {d})")
                full = np.zeros((len(with_cov), 3, 3))
                full[:, :d, :d] = np.array(covs)
                meas_f[with_cov, ker.MEAS_COV : ker.MEAS_COV + 9] = full.reshape(-1, 9)
                meas_f[with_cov, ker.MEAS_HAS_COV] = 1.0
        for m in flat:
            if m.t_arrival is not None and not _finite_time(m.t_arrival):
                raise EstimatorError(bad_time_message("ekf", m.source, m.t, m.t_arrival))
        return tick_lo, meas_src, meas_f, flat


@dataclass
class _InRow:
    """A validated measurement on its way in: value z (m,), its own covariance (or None), stamp, default R."""

    source: str
    z: np.ndarray
    R_given: np.ndarray | None
    t: float
    R_default: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return self.R_default if self.R_given is None else self.R_given

    @property
    def row(self) -> Row:
        return Row(self.source, self.z, self.R, self.t)


def _finite_time(t) -> bool:
    try:
        return math.isfinite(t)
    except TypeError:
        return False


def _as_vector(value) -> np.ndarray | None:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return v if v.ndim == 1 else None


def _as_matrix(value) -> np.ndarray | None:
    try:
        c = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return c if c.ndim == 2 else None


def _grown(a: np.ndarray, n: int) -> np.ndarray:
    out = np.empty((n,) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


def _entry_point(dispatcher, *args):
    """The compiled function of ``dispatcher`` for these argument types, callable without numba's dispatch
    (which costs about 0.1 us per argument and call): compiled or loaded from the cache now."""
    import numba

    sig = tuple(numba.typeof(a) for a in args)
    try:
        return dispatcher.compile(sig)
    except Exception:  # pragma: no cover - a numba without Dispatcher.compile's entry point: dispatch
        return dispatcher


def _row_mask(n: int, corrected: Iterable[int], frozen: np.ndarray) -> np.ndarray:
    """(n,) gain-row mask: 1 on the corrected states, 0 elsewhere and on the frozen calibration states."""
    mask = np.zeros(n)
    mask[list(corrected)] = 1.0
    mask[frozen] = 0.0
    return mask


def _gate_threshold(probability: float | None, dof: int) -> float | None:
    if probability is None:
        return None
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))


def _innovations_to_arrays(innovations: Sequence[Innovation], tick: int, sources: tuple[str, ...]) -> InnovationArrays:
    index = {name: i for i, name in enumerate(sources)}
    rows = np.array([i.nu.size for i in innovations], dtype=np.int64)
    nu_off = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64) if rows.size else rows
    S_off = np.concatenate([[0], np.cumsum(rows * rows)[:-1]]).astype(np.int64) if rows.size else rows
    return InnovationArrays(
        sources, np.full(rows.size, tick, dtype=np.int64), np.array([i.t for i in innovations], dtype=float),
        np.array([index[i.source] for i in innovations], dtype=np.int64), rows,
        np.array([i.gated for i in innovations], dtype=bool), np.array([i.nis for i in innovations], dtype=float),
        nu_off, S_off,
        np.concatenate([i.nu for i in innovations]) if innovations else np.empty(0),
        np.concatenate([i.S.reshape(-1) for i in innovations]) if innovations else np.empty(0),
    )


def _concat_innovations(parts: Sequence[InnovationArrays], sources: tuple[str, ...]) -> InnovationArrays:
    parts = [p for p in parts if len(p)]
    if not parts:
        return _innovations_to_arrays([], 0, sources)
    if len(parts) == 1:
        return parts[0]
    nu_shift = np.cumsum([0] + [p.nu_flat.size for p in parts[:-1]])
    S_shift = np.cumsum([0] + [p.S_flat.size for p in parts[:-1]])
    return InnovationArrays(
        sources, np.concatenate([p.tick for p in parts]), np.concatenate([p.t for p in parts]),
        np.concatenate([p.source for p in parts]), np.concatenate([p.rows for p in parts]),
        np.concatenate([p.gated for p in parts]), np.concatenate([p.nis for p in parts]),
        np.concatenate([p.nu_offset + s for p, s in zip(parts, nu_shift, strict=True)]),
        np.concatenate([p.S_offset + s for p, s in zip(parts, S_shift, strict=True)]),
        np.concatenate([p.nu_flat for p in parts]), np.concatenate([p.S_flat for p in parts]),
    )


def run_offline(config: RobotConfig, ticks: Sequence, **options) -> OfflineRun:
    """The offline fast path: a fresh ``Ekf(config, **options)`` run over a whole tick sequence (``Ekf.run_ticks``)."""
    return Ekf(config, **options).run_ticks(ticks)


__all__ = ["BACKENDS", "CAPABILITIES", "DEFAULT_HISTORY_S", "DEFAULT_LATE_POLICY", "HISTORY_MAX_TICKS", "Ekf",
           "InnovationArrays", "MagnitudeLimits", "OfflineRun", "load_kernels", "run_offline"]
