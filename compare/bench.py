"""Runtime benchmark of every estimator on one log, in one run on one machine (``locbench bench``).

Every configuration is driven through the identical tick sequence
(``compare.runner.tick_schedule``) at the robot's rate (60 Hz by default).
What each timing means:

- ``ekf``: the paper's EKF on its **offline whole-log path**
  (``fusion.ekf.Ekf.run_ticks``: pack the ticks into flat arrays, then one
  compiled loop). There is no per-tick clock inside the compiled loop, so
  only the mean is measured: total wall time (packing included) / ticks;
  p50/p99/max are ``null``. The median of ``repeats`` runs is reported.
- ``ekf-online``: the same filter through its online ``step`` path, timed per
  tick by the runner (``perf_counter_ns`` around ``step``), like every other
  configuration below. ``step`` calls the same compiled per-tick kernel.
- ``ekf-numpy``: the same filter on its reference numpy backend (the
  implementation before the compiled kernels), per tick.
- ``filterpy-ekf``: the same model (the shared f/F/Q/h/H/R, the same tick
  sequence, stacking and initialization) written with
  ``filterpy.kalman.ExtendedKalmanFilter``, per tick. filterpy cannot mask
  gain rows, so on ticks without an absolute source it corrects every state
  (the paper corrects only the wheel speeds): the cost is the same, the
  estimate differs slightly.
- ``smoother`` (iSAM2, a state every tick, 2 s lag), ``smoother-every6`` (a
  state every 6th tick), ``smoother-batch`` (batch LM; by default on a
  cropped log because it is slow, see ``cropped_s``), ``dead-reckoning``,
  ``generic-ekf``: per tick. For the smoothers the time spent inside the
  Python factor callbacks, inside gtsam's update and in estimate queries is
  reported under ``callbacks``.

JIT compilation (numba) is excluded: the EKF is run once on a few ticks
before timing (``warmup`` says so). ``realtime_factor`` is log duration /
total step time. Position RMSE against the reference (after a warm-up of
``accuracy_t_min_s``) is reported when the log has one.
"""

from __future__ import annotations

import json
import logging
import math
import platform
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import block_diag

from compare.log import Log
from compare.metrics import ape, runtime_stats
from compare.runner import RunResult, Tick, run_estimator, tick_schedule
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LocbenchError
from fusion.initialization import PoseInitializer, prior_state
from fusion.state import STATE_DIM, S
from fusion.types import Estimate, Measurement

logger = logging.getLogger(__name__)

BENCH_CONFIGURATIONS = ("ekf", "ekf-online", "ekf-numpy", "filterpy-ekf", "smoother", "smoother-every6",
                        "smoother-batch", "dead-reckoning", "generic-ekf")
DEFAULT_BATCH_DURATION_S = 10.0
ACCURACY_WARMUP_S = 10.0


class BenchError(LocbenchError):
    """The benchmark cannot run (e.g. filterpy missing)."""


# -- the filterpy peer -----------------------------------------------------------------------------------


def _filterpy():
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    except ImportError:
        raise BenchError("the filterpy-ekf configuration needs filterpy: pip install 'locbench[bench]' "
                         "(or pip install filterpy), or leave filterpy-ekf out with --estimators") from None
    return ExtendedKalmanFilter


class FilterpyEkf:
    """The paper's EKF model written with ``filterpy.kalman.ExtendedKalmanFilter`` (a peer for the benchmark).

    Same shared model (``DiffDriveModel.f/F/Q``, each source's ``h/H/R`` and
    residual), same tick sequence, measurements stacked per tick, same
    initializer, Joseph-form update (filterpy's). Difference: filterpy
    cannot mask gain rows, so ticks without an absolute source correct every
    state. Implements the ``Estimator`` interface.
    """

    name = "filterpy-ekf"

    def __init__(self, config: RobotConfig) -> None:
        ExtendedKalmanFilter = _filterpy()
        self.config = config
        self.model = config.model
        self._models = {name: src.model for name, src in config.sources.items()}
        self._R = {name: m.R for name, m in self._models.items()}
        self._initializer = PoseInitializer(config)
        self._cls = ExtendedKalmanFilter
        self.reset()

    def reset(self) -> None:
        model = self.model
        kf = self._cls(dim_x=STATE_DIM, dim_z=1)
        kf.predict_x = lambda u=0: setattr(kf, "x", model.f(kf.x, kf._Ts))  # nonlinear f instead of F x
        x0, P0 = prior_state(self.config)
        kf.x, kf.P = x0, P0
        self.kf = kf
        self.t: float | None = None
        self.initialized = False
        self._initializer.reset()

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        kf, model = self.kf, self.model
        if self.t is not None and t > self.t:
            Ts = t - self.t
            kf._Ts = Ts
            kf.F = model.F(kf.x, Ts)
            kf.Q = model.Q(Ts)
            kf.predict()
        self.t = t
        usable = [m for m in measurements if np.all(np.isfinite(m.value))]
        if not self.initialized:
            found = self._initializer.offer(t, usable)
            if found is not None:
                found.apply_to(kf.x, kf.P)
                self.initialized = True
            usable = [m for m in usable if not self._models[m.source].absolute]
        if usable:
            ms = [self._models[m.source] for m in usable]
            z = np.concatenate([np.asarray(m.value, dtype=float) for m in usable])
            R = block_diag(*[self._R[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)
                             for m in usable])
            spans, i = [], 0
            for mm in ms:
                spans.append((mm, i, i + mm.dim))
                i += mm.dim

            def hjac(x):
                return np.vstack([mm.H(x) for mm in ms])

            def hx(x):
                return np.concatenate([mm.h(x) for mm in ms])

            def residual(a, b):
                return np.concatenate([mm.residual(a[i0:i1], b[i0:i1]) for mm, i0, i1 in spans])

            kf.update(z, hjac, hx, R=R, residual=residual)
            kf.x[S.PSI] = (kf.x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
        return Estimate(t, np.array(kf.x, dtype=float).reshape(STATE_DIM), np.array(kf.P, dtype=float))



# -- the benchmark ---------------------------------------------------------------------------------------


@dataclass
class BenchEntry:
    """One configuration's timing: step_time_us {mean, p50, p99, max} (None where not measurable)."""

    name: str
    what: str
    ticks: int
    duration_s: float
    step_time_us: dict[str, float | None]
    realtime_factor: float
    position_rmse_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {"name": self.name, "what": self.what, "ticks": self.ticks, "duration_s": self.duration_s,
               "step_time_us": self.step_time_us, "realtime_factor": self.realtime_factor,
               "position_rmse_m": self.position_rmse_m}
        out.update(self.extra)
        return out


@dataclass
class BenchResult:
    """All configurations of one benchmark run, and the ratios between them."""

    log: str
    rate_hz: float
    duration_s: float
    ticks: int
    entries: dict[str, BenchEntry]
    ratios: dict[str, float | None]
    notes: list[str]
    machine: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"log": self.log, "rate_hz": self.rate_hz, "duration_s": self.duration_s, "ticks": self.ticks,
                "machine": self.machine, "notes": self.notes,
                "estimators": {name: e.to_dict() for name, e in self.entries.items()}, "ratios": self.ratios}

    def table(self) -> str:
        """A short fixed-width table of the timings."""
        head = f"{'configuration':<17} {'mean us':>9} {'p50 us':>8} {'p99 us':>8} {'max us':>9} {'x real time':>11} " \
               f"{'ticks':>6} {'pos rmse m':>10}"
        lines = [head, "-" * len(head)]

        def f(v, w, p=1):
            return f"{'-':>{w}}" if v is None or not math.isfinite(v) else f"{v:>{w}.{p}f}"

        for e in self.entries.values():
            st = e.step_time_us
            lines.append(f"{e.name:<17} {f(st['mean'], 9, 2)} {f(st['p50'], 8)} {f(st['p99'], 8)} {f(st['max'], 9)} "
                         f"{f(e.realtime_factor, 11, 0)} {e.ticks:>6} {f(e.position_rmse_m, 10, 3)}")
        for k, v in self.ratios.items():
            lines.append(f"{k}: {'-' if v is None else f'{v:.1f}x'}")
        return "\n".join(lines)


def _rmse(run_t, run_x, log: Log) -> float | None:
    if log.reference is None or run_t.size == 0:
        return None
    from compare.log import Trajectory
    from fusion.state import S as _S

    traj = Trajectory(run_t, run_x[:, [_S.X, _S.Y]], run_x[:, _S.PSI])
    try:
        rmse = ape(traj, log.reference, t_min=log.t_start + ACCURACY_WARMUP_S).position.rmse
    except LocbenchError:
        return None
    return float(rmse) if math.isfinite(rmse) else None


def _entry(name: str, what: str, run: RunResult, log: Log, duration_s: float, **extra) -> BenchEntry:
    st = runtime_stats(run.step_ns, duration_s)
    return BenchEntry(name, what, int(run.step_ns.size), duration_s,
                      {"mean": st.mean_us, "p50": st.p50_us, "p99": st.p99_us, "max": st.max_us},
                      st.realtime_factor, _rmse(run.t, run.x, log), dict(extra))


def _duration(ticks: Sequence[Tick], log: Log) -> float:
    return float(ticks[-1].t - log.t_start) if ticks else 0.0


def run_bench(log: Log, config: RobotConfig, estimators: Sequence[str] | None = None,
              batch_duration_s: float | None = DEFAULT_BATCH_DURATION_S, repeats: int = 3,
              log_name: str | None = None) -> BenchResult:
    """Time every configuration in ``estimators`` (default all of ``BENCH_CONFIGURATIONS``) on ``log``.

    batch_duration_s: run smoother-batch on the first this many seconds only
    (None: the whole log). repeats: runs of the offline EKF path (median reported).
    """
    names = list(BENCH_CONFIGURATIONS if estimators is None else estimators)
    unknown = [n for n in names if n not in BENCH_CONFIGURATIONS]
    if unknown:
        raise ConfigError(f"bench: unknown configuration(s) {', '.join(unknown)}; known: "
                          f"{', '.join(BENCH_CONFIGURATIONS)}")
    if "filterpy-ekf" in names:
        _filterpy()  # fail early with a clear message
    rate = config.estimator.rate_hz
    ticks = tick_schedule(log, rate)
    duration = _duration(ticks, log)
    entries: dict[str, BenchEntry] = {}
    notes: list[str] = []

    from fusion.ekf import Ekf

    if any(n.startswith("ekf") for n in names):
        t0 = time.perf_counter()
        warm = Ekf(config)
        warm.run_ticks(ticks[: min(len(ticks), 200)])
        run_estimator(warm, log, ticks[: min(len(ticks), 200)])
        notes.append(f"warm-up: the EKF ran 200 ticks on both paths before timing ({time.perf_counter() - t0:.1f} s, "
                     "numba JIT compile or cache load excluded from every timing)")
    for name in names:
        logger.info("bench: %s", name)
        if name == "ekf":
            ekf = Ekf(config)
            totals, pack = [], None
            for _ in range(max(1, int(repeats))):
                start = time.perf_counter_ns()
                off = ekf.run_ticks(ticks)
                totals.append(time.perf_counter_ns() - start)
            total_ns = statistics.median(totals)
            mean_us = total_ns / 1e3 / len(ticks)
            entries[name] = BenchEntry(
                name, f"offline whole-log path Ekf.run_ticks ({ekf.backend} backend): total wall time incl. packing "
                      f"/ ticks, median of {len(totals)} runs; no per-tick clock, so no percentiles",
                len(ticks), duration, {"mean": mean_us, "p50": None, "p99": None, "max": None},
                duration / (total_ns / 1e9), _rmse(off.t, off.x, log),
                {"runs_total_s": [t / 1e9 for t in totals], "backend": ekf.backend})
            del pack
        elif name in ("ekf-online", "ekf-numpy"):
            backend = "numpy" if name == "ekf-numpy" else "auto"
            ekf = Ekf(config, backend=backend)
            run = run_estimator(ekf, log, ticks)
            entries[name] = _entry(name, f"online step path ({ekf.backend} backend), per tick via the runner",
                                   run, log, duration, backend=ekf.backend)
        elif name == "filterpy-ekf":
            run = run_estimator(FilterpyEkf(config), log, ticks)
            entries[name] = _entry(name, "the same model with filterpy.kalman.ExtendedKalmanFilter (no gain masking), "
                                   "per tick via the runner", run, log, duration)
        elif name in ("smoother", "smoother-every6", "smoother-batch"):
            from baselines.smoother import FixedLagSmoother

            every = 6 if name == "smoother-every6" else 1
            sm = FixedLagSmoother(config, batch=(name == "smoother-batch"), every_n_ticks=every)
            use = ticks
            what = f"{'batch LM' if sm.batch else 'iSAM2'} fixed-lag smoother, lag {sm.lag_s:g} s, a state every " \
                   f"{'tick' if every == 1 else f'{every}th tick'}, per tick via the runner"
            extra: dict[str, Any] = {}
            if name == "smoother-batch" and batch_duration_s is not None and duration > batch_duration_s:
                use = [tk for tk in ticks if tk.t <= log.t_start + batch_duration_s]
                what += f" (CROPPED to the first {batch_duration_s:g} s: slow)"
                extra["cropped_s"] = batch_duration_s
                notes.append(f"smoother-batch ran on the first {batch_duration_s:g} s of the log only (slow)")
            run = run_estimator(sm, log, use)
            stats = sm.graph_stats
            if stats is not None:
                total_s = float(np.sum(run.step_ns)) / 1e9
                d = stats.to_dict()
                d["step_total_s"] = total_s
                d["callback_share"] = d["callback_s"] / total_s if total_s > 0 else None
                d["gtsam_in_update_share"] = d["gtsam_in_update_s"] / total_s if total_s > 0 else None
                d["python_other_share"] = (
                    1.0 - (d["callback_s"] + d["gtsam_in_update_s"] + d["query_s"]) / total_s if total_s > 0 else None)
                extra["callbacks"] = d
            entries[name] = _entry(name, what, run, log, _duration(use, log), **extra)
        else:  # dead-reckoning, generic-ekf
            from compare.estimators import make_estimator

            run = run_estimator(make_estimator(name, config), log, ticks)
            entries[name] = _entry(name, "reference estimator, per tick via the runner", run, log, duration)

    def ratio(a: str, b: str) -> float | None:
        if a in entries and b in entries:
            ma, mb = entries[a].step_time_us["mean"], entries[b].step_time_us["mean"]
            if ma and mb and math.isfinite(ma) and math.isfinite(mb):
                return float(ma / mb)
        return None

    ratios = {
        "ekf_vs_filterpy": ratio("filterpy-ekf", "ekf"),
        "ekf_online_vs_filterpy": ratio("filterpy-ekf", "ekf-online"),
        "ekf_vs_ekf_numpy": ratio("ekf-numpy", "ekf"),
    }
    if "filterpy-ekf" in entries and "ekf" in entries:
        # filterpy's mean is dominated by a long tail of slow ticks: also its median tick / our mean
        p50 = entries["filterpy-ekf"].step_time_us["p50"]
        ratios["ekf_vs_filterpy_median_tick"] = float(p50 / entries["ekf"].step_time_us["mean"])
    notes.append("ratios: mean per-tick time of the first named configuration / the second "
                 "(ekf_vs_filterpy = filterpy-ekf / ekf, > 1 means ours is faster)")
    machine = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor(),
               "single_thread": True}
    return BenchResult(log_name or log.name, rate, duration, len(ticks), entries, ratios, notes, machine)


def bench(log_spec: str = "sim", output_dir: str | Path | None = None, duration_s: float | None = None,
          estimators: Sequence[str] | None = None, robot_config: RobotConfig | None = None,
          batch_duration_s: float | None = DEFAULT_BATCH_DURATION_S, repeats: int = 3) -> BenchResult:
    """Open the log (default the simulated one), optionally crop it to duration_s, run the benchmark.

    With output_dir, writes output_dir/bench.json and output_dir/bench.txt (the table).
    """
    from compare.io.config import load_robot_config
    from compare.io.open_log import open_log

    config = robot_config if robot_config is not None else load_robot_config()
    log = open_log(log_spec, robot_config=config)
    if duration_s is not None:
        from compare.pipeline import crop_log

        if not duration_s > 0:
            raise ConfigError(f"bench: duration must be positive, got {duration_s!r}")
        log = crop_log(log, float(duration_s))
    result = run_bench(log, config, estimators, batch_duration_s=batch_duration_s, repeats=repeats,
                       log_name=str(log_spec) + (f" (first {duration_s:g} s)" if duration_s else ""))
    if output_dir is not None:
        out = Path(output_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(result.to_dict(), indent=2, default=_json_default) + "\n")
        (out / "bench.txt").write_text(result.table() + "\n")
    return result


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
