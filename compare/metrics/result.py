"""The typed result of scoring one run: ``RunMetrics`` (and its parts), JSON through ``to_dict``/``from_dict``.

``to_dict()`` gives the ``metrics`` entry of results.json (every number
JSON-safe: NaN and infinities become None; times relative to the log start);
``from_dict`` reads one back (a sweep's stored cells). Statistics of the
primary reference are top-level fields; the scores against each absolute
source of the original log are ``vs[<source>]`` (``vs_<source>`` in JSON).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from compare.metrics.accuracy import OutageDrift
from compare.metrics.consistency import NisStats
from compare.metrics.runtime import RuntimeStats
from compare.metrics.stats import ErrorStats, json_float


def _float(value: Any) -> float:
    """A stored number back as a float (None, the JSON form of NaN, becomes NaN)."""
    return float("nan") if value is None else float(value)


def _optional(value: Any) -> float | None:
    return None if value is None else float(value)


def error_stats_from_dict(d: Mapping[str, Any] | None) -> ErrorStats | None:
    if d is None:
        return None
    return ErrorStats(_float(d["rmse"]), _float(d["mean"]), _float(d["median"]), _float(d["p95"]), _float(d["max"]),
                      int(d["count"]))


def outage_from_dict(d: Mapping[str, Any]) -> OutageDrift:
    """An ``OutageDrift`` with the stored (relative) times."""
    yaw, yaw0 = d.get("yaw_drift_deg"), d.get("yaw_error_t0_deg")
    return OutageDrift(_float(d["t0"]), _float(d["t1"]), _float(d.get("t_eval")), _float(d["distance_m"]),
                       _float(d["drift_m"]), None if yaw is None else float(yaw), _float(d.get("error_t0_m")),
                       None if yaw0 is None else float(yaw0))


def relative_outage(drift: OutageDrift, t_origin: float) -> OutageDrift:
    """The window with its times relative to t_origin (the log start), as results store them."""
    return replace(drift, t0=drift.t0 - t_origin, t1=drift.t1 - t_origin, t_eval=drift.t_eval - t_origin)


@dataclass(frozen=True)
class StepTimes:
    """Per-tick wall time of ``step`` [µs]: mean, median (p50), 99th percentile and maximum (None: no ticks)."""

    mean: float | None
    p50: float | None
    p99: float | None
    max: float | None

    @classmethod
    def from_runtime(cls, stats: RuntimeStats) -> StepTimes:
        return cls(json_float(stats.mean_us), json_float(stats.p50_us), json_float(stats.p99_us),
                   json_float(stats.max_us))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StepTimes:
        return cls(*(_optional(d.get(k)) for k in ("mean", "p50", "p99", "max")))

    def to_dict(self) -> dict[str, float | None]:
        return {"mean": self.mean, "p50": self.p50, "p99": self.p99, "max": self.max}


@dataclass(frozen=True)
class SourceScores:
    """Accuracy of a run against one absolute source of the original log (``vs_<source>``).

    reference: "source:<name>"; position and yaw statistics as in
    ``RunMetrics``; outage: drift at the end of each all-absolute-out window
    against this source (times relative to the log start).
    """

    reference: str
    position_rmse_m: float | None
    position_final_m: float | None
    yaw_rmse_deg: float | None
    yaw_final_deg: float | None
    position: ErrorStats | None
    yaw_deg: ErrorStats | None
    outage: tuple[OutageDrift, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"reference": self.reference, "position_rmse_m": self.position_rmse_m,
                "position_final_m": self.position_final_m, "yaw_rmse_deg": self.yaw_rmse_deg,
                "yaw_final_deg": self.yaw_final_deg,
                "position": None if self.position is None else self.position.to_dict(),
                "yaw_deg": None if self.yaw_deg is None else self.yaw_deg.to_dict(),
                "outage": [o.to_dict() for o in self.outage]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SourceScores:
        return cls(d["reference"], _optional(d.get("position_rmse_m")), _optional(d.get("position_final_m")),
                   _optional(d.get("yaw_rmse_deg")), _optional(d.get("yaw_final_deg")),
                   error_stats_from_dict(d.get("position")), error_stats_from_dict(d.get("yaw_deg")),
                   tuple(outage_from_dict(o) for o in d.get("outage") or ()))


@dataclass(frozen=True)
class SmoothedScores:
    """Accuracy of a run's smoothed trajectory (``metrics.smoothed``), scored like the causal estimate.

    position_rmse_m, position_final_m [m], yaw_rmse_deg (None without a yaw
    reference); outage: drift at the end of each all-absolute-out window
    (times relative to the log start); lag_s: how much later data each state
    had at most [s] (inf for the whole-log optimum: JSON null, with offline
    true); states: how many smoothed states were scored from; offline: the
    whole-log optimum (not a fixed-lag estimate); position, yaw_deg: their
    ``ErrorStats``.
    """

    position_rmse_m: float | None
    yaw_rmse_deg: float | None
    position_final_m: float | None
    outage: tuple[OutageDrift, ...] = ()
    lag_s: float = math.nan
    states: int = 0
    offline: bool = False
    position: ErrorStats | None = None
    yaw_deg: ErrorStats | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"position_rmse_m": self.position_rmse_m, "yaw_rmse_deg": self.yaw_rmse_deg,
                "position_final_m": self.position_final_m, "outage": [o.to_dict() for o in self.outage],
                "lag_s": json_float(self.lag_s), "offline": self.offline, "states": self.states,
                "position": None if self.position is None else self.position.to_dict(),
                "yaw_deg": None if self.yaw_deg is None else self.yaw_deg.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SmoothedScores:
        offline = bool(d.get("offline", False))
        lag = d.get("lag_s")
        return cls(_optional(d.get("position_rmse_m")), _optional(d.get("yaw_rmse_deg")),
                   _optional(d.get("position_final_m")), tuple(outage_from_dict(o) for o in d.get("outage") or ()),
                   math.inf if (lag is None and offline) else _float(lag), int(d.get("states") or 0), offline,
                   error_stats_from_dict(d.get("position")), error_stats_from_dict(d.get("yaw_deg")))


@dataclass(frozen=True)
class RunMetrics:
    """Everything scored of one run (the ``metrics`` of a results.json entry).

    Against the primary reference (``reference``: "ground_truth",
    "source:<name>", or None when the log has nothing to score against, and
    then every accuracy figure is None): position_rmse_m, position_final_m
    [m]; yaw_rmse_deg, yaw_final_deg (None without a yaw reference); position
    and yaw_deg (``ErrorStats``); alignment (the SE(2) fit applied, or None);
    distance_m travelled on the reference; rpe (the ``RelativeErrors``
    summary, or None); outage: the drift at the end of each window in which
    every absolute source is out (``OutageDrift``, times relative to the log
    start); nees_mean, nees_fraction_in_band (None without ground truth);
    nis by source; coherency (E2: final distance and yaw error, or None);
    calibration (errors against the true values, or None). Runtime:
    step_time_us, realtime_factor, cpu_time_s, ticks (the timed run);
    warmup_s: wall time [s] of the warm-up pass before it (first-call
    compile or cache load; never inside step_time_us; None when not
    measured). Bookkeeping: reference_independent (False when the reference
    is a fused source), outage_windows (relative [t0, t1]), vs (per absolute
    source of the original log, ``SourceScores``), score_warmup_s (seconds of
    log at the start excluded from the accuracy statistics), initialized_after_s
    (when the estimator's pose became known, [s] from the log start; None:
    never, or not known) and scored_from_s (where the accuracy statistics
    start, [s] from the log start: the later of the two; None: nothing
    scored). smoothed: the scores of the run's
    smoothed trajectory (``SmoothedScores``) for an estimator that keeps one
    (``fusion.types.Smooths``), None for the others.
    """

    estimator: str
    log: str
    reference: str | None
    step_time_us: StepTimes
    realtime_factor: float | None
    cpu_time_s: float | None
    ticks: int
    warmup_s: float | None = None
    score_warmup_s: float | None = None
    initialized_after_s: float | None = None
    scored_from_s: float | None = None
    position_rmse_m: float | None = None
    position_final_m: float | None = None
    yaw_rmse_deg: float | None = None
    yaw_final_deg: float | None = None
    position: ErrorStats | None = None
    yaw_deg: ErrorStats | None = None
    alignment: Mapping[str, float] | None = None
    distance_m: float | None = None
    rpe: Mapping[str, Any] | None = None
    outage: tuple[OutageDrift, ...] = ()
    nees_mean: float | None = None
    nees_fraction_in_band: float | None = None
    nis: Mapping[str, NisStats] = field(default_factory=dict)
    coherency: Mapping[str, float | None] | None = None
    calibration: Mapping[str, Any] | None = None
    reference_independent: bool | None = None
    outage_windows: tuple[tuple[float | None, float | None], ...] = ()
    vs: Mapping[str, SourceScores] = field(default_factory=dict)
    smoothed: SmoothedScores | None = None

    @property
    def last_outage(self) -> OutageDrift | None:
        """The last all-absolute-sources-out window's drift (E3's headline), or None without an outage."""
        return self.outage[-1] if self.outage else None

    @property
    def last_outage_drift_m(self) -> float | None:
        """Position drift [m] at the end of the last outage window (None: no outage, or not measurable)."""
        last = self.last_outage
        return None if last is None else json_float(last.drift_m)

    def with_context(self, *, reference_independent: bool, outage_windows: Sequence[tuple[float, float]],
                     vs: Mapping[str, SourceScores], smoothed: SmoothedScores | None = None) -> RunMetrics:
        """A copy with the harness's bookkeeping (see the class docstring)."""
        windows = tuple((json_float(a), json_float(b)) for a, b in outage_windows)
        return replace(self, reference_independent=bool(reference_independent), outage_windows=windows, vs=dict(vs),
                       smoothed=smoothed)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (results.json ``metrics``): NaN and infinities are None."""
        out: dict[str, Any] = {
            "estimator": self.estimator, "log": self.log, "reference": self.reference,
            "score_warmup_s": self.score_warmup_s, "initialized_after_s": self.initialized_after_s,
            "scored_from_s": self.scored_from_s,
            "position_rmse_m": self.position_rmse_m, "position_final_m": self.position_final_m,
            "yaw_rmse_deg": self.yaw_rmse_deg, "yaw_final_deg": self.yaw_final_deg,
            "position": None if self.position is None else self.position.to_dict(),
            "yaw_deg": None if self.yaw_deg is None else self.yaw_deg.to_dict(),
            "alignment": None if self.alignment is None else dict(self.alignment),
            "distance_m": self.distance_m, "rpe": None if self.rpe is None else dict(self.rpe),
            "outage": [o.to_dict() for o in self.outage],
            "nees_mean": self.nees_mean, "nees_fraction_in_band": self.nees_fraction_in_band,
            "nis": {k: v.to_dict() for k, v in self.nis.items()},
            "coherency": None if self.coherency is None else dict(self.coherency),
            "calibration": None if self.calibration is None else dict(self.calibration),
            "step_time_us": self.step_time_us.to_dict(), "realtime_factor": self.realtime_factor,
            "cpu_time_s": self.cpu_time_s, "ticks": self.ticks, "warmup_s": self.warmup_s,
            "reference_independent": self.reference_independent,
            "outage_windows": [list(w) for w in self.outage_windows],
            "smoothed": None if self.smoothed is None else self.smoothed.to_dict(),
        }
        for name, scores in self.vs.items():
            out[f"vs_{name}"] = scores.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunMetrics:
        """Read back what ``to_dict`` wrote (e.g. a sweep's stored cell)."""
        nis = {k: NisStats(k, int(v["count"]), int(v["gated"]), _float(v["mean_nis"]), _float(v["mean_dof"]),
                           _float(v["fraction_in_band"])) for k, v in (d.get("nis") or {}).items()}
        return cls(
            estimator=d["estimator"], log=d["log"], reference=d.get("reference"),
            step_time_us=StepTimes.from_dict(d.get("step_time_us") or {}),
            realtime_factor=_optional(d.get("realtime_factor")), cpu_time_s=_optional(d.get("cpu_time_s")),
            ticks=int(d.get("ticks") or 0), warmup_s=_optional(d.get("warmup_s")),
            score_warmup_s=_optional(d.get("score_warmup_s")),
            initialized_after_s=_optional(d.get("initialized_after_s")), scored_from_s=_optional(d.get("scored_from_s")),
            position_rmse_m=_optional(d.get("position_rmse_m")), position_final_m=_optional(d.get("position_final_m")),
            yaw_rmse_deg=_optional(d.get("yaw_rmse_deg")), yaw_final_deg=_optional(d.get("yaw_final_deg")),
            position=error_stats_from_dict(d.get("position")), yaw_deg=error_stats_from_dict(d.get("yaw_deg")),
            alignment=d.get("alignment"), distance_m=_optional(d.get("distance_m")), rpe=d.get("rpe"),
            outage=tuple(outage_from_dict(o) for o in d.get("outage") or ()),
            nees_mean=_optional(d.get("nees_mean")), nees_fraction_in_band=_optional(d.get("nees_fraction_in_band")),
            nis=nis, coherency=d.get("coherency"), calibration=d.get("calibration"),
            reference_independent=d.get("reference_independent"),
            outage_windows=tuple(tuple(w) for w in d.get("outage_windows") or ()),
            vs={k[3:]: SourceScores.from_dict(v) for k, v in d.items() if k.startswith("vs_") and isinstance(v, Mapping)},
            smoothed=None if d.get("smoothed") is None else SmoothedScores.from_dict(d["smoothed"]),
        )


def is_finite_number(value: Any) -> bool:
    """True for a finite float or int (not a bool): what a figure needs to be plotted or ranked."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
