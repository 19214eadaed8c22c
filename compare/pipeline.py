"""Run comparison cases: log x scenario x estimator x calibration -> RunResult + metrics.

A *case* is one estimator, with model-uncertainty estimation on or off, on
one log transformed by one scenario. Cases that share a (log, scenario) form
a *group*: the scenario is applied once and the tick list is built once
(``compare.runner.tick_schedule``) and handed to every estimator of the
group, so all of them see the identical tick sequence (its fingerprint,
``ticks_sha1``, is recorded with every case to prove it).

Scoring (``score_case``):

- the primary reference is the log's ground truth (``Log.reference``) when
  present; otherwise a source the scenario withholds (GNSS first, then a
  pose source; the paper's protocol on real logs); otherwise, with a warning,
  a fused absolute source (then ``reference_independent`` is false);
- every absolute source of the ORIGINAL log (kinds gnss and pose) is an extra
  reference, reported as ``metrics["vs_<source>"]`` (the paper's E1 scores
  against the map pose and against GNSS, Figs. 4 and 5).

``run_comparison`` runs a list of groups, optionally over worker processes
(results do not depend on the worker count: every group is deterministic and
runs whole in one process). ``resolved_config`` gives the robot config, topic
map and scenarios as plain mappings for ``DIR/config/*.yaml``.

Library code: nothing here prints; progress goes through an optional
callback ``progress(done_runs, total_runs, label)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fusion.config import RobotConfig
from fusion.errors import ConfigError, LocbenchError, LogError

from .harness.time_offsets import apply_time_offsets
from .log import CalibrationTruth, Log, SourceSeries, Trajectory, crop_log  # noqa: F401 (re-exported)
from .metrics import (
    DEFAULT_WARMUP_S,
    _gnss_lever_arm,
    _num,
    estimate_trajectory,
    outage_drift,
    pose_errors,
    score_run,
)
from .runner import Tick, run_estimator, tick_schedule
from .scenarios import Scenario, builtin_scenario, builtin_scenario_names, load_scenario
from .topicmap import TopicMap

logger = logging.getLogger(__name__)

ABSOLUTE_KINDS = ("gnss", "pose")
Progress = Callable[[int, int, str], None]


# --------------------------------------------------------------------------- specs


def resolve_scenario(spec: str | Path | Scenario) -> Scenario:
    """A Scenario from a Scenario, a YAML path or a built-in name (e.g. ``e3_total_outage``)."""
    if isinstance(spec, Scenario):
        return spec
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return load_scenario(path)
    if str(spec) in builtin_scenario_names():
        return builtin_scenario(str(spec))
    raise ConfigError(f"scenario {spec!r}: neither a YAML file nor a built-in scenario "
                      f"({', '.join(builtin_scenario_names())})")


@dataclass(frozen=True)
class RunSpec:
    """One estimator run inside a group: estimator name and calibration on/off."""

    estimator: str
    calibration: bool


@dataclass(frozen=True)
class GroupSpec:
    """One (log, scenario) and the runs to do on it.

    log: a log spec for ``compare.logio.open_log`` ("sim", "sim:3", a bag path)
    or an in-memory Log; experiment: the paper's experiment (E1..E4) or None.
    """

    log: str | Log
    scenario: Scenario
    runs: tuple[RunSpec, ...]
    experiment: str | None = None

    @property
    def log_label(self) -> str:
        return self.log.name if isinstance(self.log, Log) else str(self.log)


@dataclass
class ErrorSeries:
    """Errors against one reference: t (N,) [s, absolute], position_m (N,), yaw_deg (N,) or None."""

    t: np.ndarray
    position_m: np.ndarray
    yaw_deg: np.ndarray | None


@dataclass
class CaseResult:
    """One run: what it was, its metrics dict, and slim per-tick data for figures.

    t (K,) tick times [s, absolute]; x (K, 8) the causal estimate; sigma (K, 8)
    its standard deviations; step_ns (K,) the wall time of every step [ns].
    errors: per reference label ("primary", "vs_gnss", ...) the error series.
    error: the message when the run failed (metrics is then None).
    """

    log: str
    log_name: str
    scenario: str
    estimator: str
    calibration: bool
    experiment: str | None
    fused: tuple[str, ...]
    ticks_sha1: str
    metrics: dict[str, Any] | None
    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    step_ns: np.ndarray
    errors: dict[str, ErrorSeries] = field(default_factory=dict)
    error: str | None = None

    @property
    def label(self) -> str:
        return f"{self.estimator} ({'cal on' if self.calibration else 'cal off'})"

    def entry(self) -> dict[str, Any]:
        """The results.json entry of this run."""
        return {"log": self.log, "log_name": self.log_name, "scenario": self.scenario,
                "estimator": self.estimator, "calibration": bool(self.calibration),
                "experiment": self.experiment, "fused": list(self.fused), "ticks_sha1": self.ticks_sha1,
                "error": self.error, "metrics": self.metrics}


@dataclass
class GroupResult:
    """The cases of one (log, scenario) and the shared data figures need.

    reference: ground truth (or None); sources: the ORIGINAL log's absolute
    sources; outage_windows: absolute (t0, t1) where all absolute inputs are
    out; t_origin: the original log's start (origin of relative times).
    """

    spec: GroupSpec
    log_name: str
    scenario: Scenario
    reference: Trajectory | None
    calibration_truth: CalibrationTruth | None
    sources: dict[str, SourceSeries]
    outage_windows: list[tuple[float, float]]
    t_origin: float
    duration_s: float
    ticks: int
    ticks_sha1: str
    cases: list[CaseResult]

    @property
    def experiment(self) -> str | None:
        return self.spec.experiment


# --------------------------------------------------------------------------- helpers


def tick_fingerprint(ticks: Sequence[Tick]) -> str:
    """SHA-1 of the tick times and the (stamp, source) of every measurement: equal lists, equal hashes."""
    h = hashlib.sha1()
    h.update(np.array([tk.t for tk in ticks]).tobytes())
    for tk in ticks:
        h.update(repr([(round(m.t, 9), m.source) for m in tk.measurements]).encode())
    return h.hexdigest()


def open_group_log(log: str | Log, robot_config: RobotConfig | None, topic_map: TopicMap | str | Path | None) -> Log:
    if isinstance(log, Log):
        return log
    from .logio import open_log

    return open_log(log, robot_config=robot_config, topic_map=topic_map)


def primary_reference(original: Log, scenario: Scenario) -> tuple[Trajectory | SourceSeries | None, bool]:
    """(reference, independent): ground truth, else a withheld source, else a fused absolute source."""
    if original.reference is not None:
        return original.reference, True
    withheld = scenario.reference_sources(original)
    for kind in ABSOLUTE_KINDS:
        for s in withheld.values():
            if s.kind == kind and len(s):
                return s, True
    fused = [s for s in original.sources.values() if s.kind in ABSOLUTE_KINDS and len(s)
             and s.name not in scenario.withheld]
    fused.sort(key=lambda s: ABSOLUTE_KINDS.index(s.kind))
    if fused:
        logger.warning("log %s, scenario %s: no ground truth and no withheld source; scoring against the FUSED "
                       "source %s (not an independent reference)", original.name, scenario.name, fused[0].name)
        return fused[0], False
    return None, False


def source_scores(run, reference: SourceSeries, robot_config: RobotConfig, t_min: float,
                  windows: Iterable[tuple[float, float]], t_origin: float) -> tuple[dict[str, Any], ErrorSeries]:
    """Accuracy against one source (the ``vs_<source>`` sub-dict) and its error series."""
    lever = _gnss_lever_arm(reference, robot_config)
    est = estimate_trajectory(run)
    errors = pose_errors(est, reference, lever_arm=lever, t_min=t_min)
    yaw = errors.yaw_deg
    d = {"reference": f"source:{reference.name}",
         "position_rmse_m": _num(errors.position.rmse), "position_final_m": _num(errors.final_position_m),
         "yaw_rmse_deg": None if yaw is None else _num(yaw.rmse), "yaw_final_deg": _num(errors.final_yaw_deg),
         "position": errors.position.to_dict(), "yaw_deg": None if yaw is None else yaw.to_dict(),
         "outage": [o.to_dict(t_origin) for o in outage_drift(est, reference, windows, lever_arm=lever)]}
    series = ErrorSeries(errors.t, errors.position_m.astype(np.float32),
                         None if errors.yaw_rad is None else np.degrees(np.abs(errors.yaw_rad)).astype(np.float32))
    return d, series


def _empty_metrics(run, log: Log) -> dict[str, Any]:
    from .metrics import runtime_stats

    rt = runtime_stats(run.step_ns, log.duration_s, run.cpu_s)
    return {"estimator": run.estimator, "log": run.log, "reference": None, "position_rmse_m": None,
            "position_final_m": None, "yaw_rmse_deg": None, "yaw_final_deg": None, "outage": [],
            "nees_mean": None, "step_time_us": rt.step_time_dict(), "realtime_factor": _num(rt.realtime_factor),
            "cpu_time_s": _num(rt.cpu_time_s), "ticks": rt.ticks}


def score_case(run, original: Log, inputs: Log, scenario: Scenario, robot_config: RobotConfig,
               warmup_s: float = DEFAULT_WARMUP_S) -> tuple[dict[str, Any], dict[str, ErrorSeries]]:
    """Metrics of one run (``score_run`` against the primary reference plus ``vs_<source>``) and error series."""
    windows = scenario.outage_windows(original)
    t_origin = original.t_start
    reference, independent = primary_reference(original, scenario)
    series: dict[str, ErrorSeries] = {}
    if reference is None:
        metrics = _empty_metrics(run, inputs)
    else:
        metrics = score_run(run, inputs, reference, windows, robot_config, warmup_s=warmup_s, t_origin=t_origin)
        lever = _gnss_lever_arm(reference, robot_config)
        e = pose_errors(estimate_trajectory(run), reference, lever_arm=lever, t_min=t_origin + warmup_s)
        series["primary"] = ErrorSeries(e.t, e.position_m.astype(np.float32),
                                        None if e.yaw_rad is None else
                                        np.degrees(np.abs(e.yaw_rad)).astype(np.float32))
    metrics["reference_independent"] = bool(independent)
    metrics["outage_windows"] = [[_num(a - t_origin), _num(b - t_origin)] for a, b in windows]
    for name, src in original.sources.items():
        if src.kind in ABSOLUTE_KINDS and len(src):
            metrics[f"vs_{name}"], series[f"vs_{name}"] = source_scores(
                run, src, robot_config, t_origin + warmup_s, windows, t_origin)
    return metrics, series


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class _Job:
    index: int
    spec: GroupSpec
    robot_config: RobotConfig
    topic_map: Any
    rate_hz: float | None
    warmup_s: float
    estimator_options: dict[str, dict[str, Any]]


def _run_one(name: str, calibration: bool, robot: RobotConfig, options: dict[str, Any], inputs: Log, ticks,
             rate_hz: float):
    from .estimators import make_estimator

    config = robot.with_calibration(calibration)
    # the estimator is configured with the sources it is actually given: a withheld source must not be
    # waited for (e.g. by the initializer, which prefers a configured pose source over GNSS)
    present = [n for n in config.sources if n in inputs.sources and len(inputs.sources[n])]
    estimator = make_estimator(name, config.with_sources(present), **options)
    return config, run_estimator(estimator, inputs, ticks=ticks, rate_hz=rate_hz)


def run_group(job: _Job, on_run: Callable[[str], None] | None = None) -> GroupResult:
    """Apply the scenario once, build the tick list once, run every estimator of the group on it."""
    spec = job.spec
    original = apply_time_offsets(open_group_log(spec.log, job.robot_config, job.topic_map), job.robot_config)
    inputs = spec.scenario.apply(original)
    rate = float(job.rate_hz or job.robot_config.estimator.rate_hz)
    ticks = tick_schedule(inputs, rate)
    sha = tick_fingerprint(ticks)
    fused = tuple(n for n, s in inputs.sources.items() if len(s))
    cases: list[CaseResult] = []
    for r in spec.runs:
        label = f"{spec.log_label} / {spec.scenario.name} / {r.estimator} cal={'on' if r.calibration else 'off'}"
        try:
            config, run = _run_one(r.estimator, r.calibration, job.robot_config,
                                   job.estimator_options.get(r.estimator, {}), inputs, ticks, rate)
            metrics, series = score_case(run, original, inputs, spec.scenario, config, job.warmup_s)
            sigma = np.sqrt(np.clip(np.einsum("kii->ki", run.P), 0.0, None))
            cases.append(CaseResult(spec.log_label, original.name, spec.scenario.name, r.estimator, r.calibration,
                                    spec.experiment, fused, sha, metrics, run.t, run.x, sigma, run.step_ns, series))
        except Exception as exc:  # one failing estimator must not stop the comparison
            if not isinstance(exc, LocbenchError):
                logger.exception("%s failed", label)
            else:
                logger.error("%s failed: %s", label, exc)
            empty = np.zeros(0)
            cases.append(CaseResult(spec.log_label, original.name, spec.scenario.name, r.estimator, r.calibration,
                                    spec.experiment, fused, sha, None, empty, np.zeros((0, 8)), np.zeros((0, 8)),
                                    np.zeros(0, dtype=np.int64), {}, f"{type(exc).__name__}: {exc}"))
        if on_run is not None:
            on_run(label)
    absolute = {n: s for n, s in original.sources.items() if s.kind in ABSOLUTE_KINDS and len(s)}
    return GroupResult(spec, original.name, spec.scenario, original.reference, original.calibration_truth,
                       absolute, spec.scenario.outage_windows(original), original.t_start, original.duration_s,
                       len(ticks), sha, cases)


def _run_job(job: _Job) -> tuple[int, GroupResult]:
    return job.index, run_group(job)


def default_workers() -> int:
    """Worker processes to use: the CPUs this process may run on, at most 2 by default."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        n = os.cpu_count() or 1
    return max(1, min(2, n))


def run_groups(groups: Sequence[GroupSpec], robot_config: RobotConfig | None = None,
               topic_map: TopicMap | str | Path | None = None, *, rate_hz: float | None = None,
               warmup_s: float = DEFAULT_WARMUP_S, workers: int = 1,
               estimator_options: dict[str, dict[str, Any]] | None = None,
               progress: Progress | None = None) -> list[GroupResult]:
    """Run every group (in the given order in the output, whatever the worker count)."""
    if robot_config is None:
        from .config import load_robot_config

        robot_config = load_robot_config()
    jobs = [_Job(i, g, robot_config, topic_map, rate_hz, warmup_s, dict(estimator_options or {}))
            for i, g in enumerate(groups)]
    total = sum(len(g.runs) for g in groups)
    done = 0
    results: list[GroupResult | None] = [None] * len(jobs)
    parallel = workers > 1 and len(jobs) > 1 and not any(isinstance(g.log, Log) for g in groups)
    if not parallel:
        for job in jobs:
            def on_run(label: str) -> None:
                nonlocal done
                done += 1
                if progress is not None:
                    progress(done, total, label)
            results[job.index] = run_group(job, on_run)
    else:
        import multiprocessing

        # heavy groups first so the two workers finish together
        order = sorted(jobs, key=lambda j: -sum(2 if r.estimator.startswith("smoother") else 1 for r in j.spec.runs))
        ctx = multiprocessing.get_context("spawn" if os.name == "nt" else "fork")
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx) as pool:
            futures = [pool.submit(_run_job, j) for j in order]
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                index, res = fut.result()
                results[index] = res
                done += len(res.cases)
                if progress is not None:
                    progress(done, total, f"{res.spec.log_label} / {res.scenario.name}")
    return [r for r in results if r is not None]


@dataclass
class Comparison:
    """Everything a comparison produced: groups of cases, the resolved inputs, and metadata."""

    groups: list[GroupResult]
    robot_config: RobotConfig
    topic_map: TopicMap | None
    metadata: dict[str, Any]

    @property
    def cases(self) -> list[CaseResult]:
        return [c for g in self.groups for c in g.cases]

    @property
    def failures(self) -> list[CaseResult]:
        return [c for c in self.cases if c.error is not None]


def calibration_modes(mode: str | bool | Sequence[bool]) -> tuple[bool, ...]:
    """'on' -> (True,), 'off' -> (False,), 'both' -> (True, False)."""
    if isinstance(mode, bool):
        return (mode,)
    if isinstance(mode, str):
        try:
            return {"on": (True,), "off": (False,), "both": (True, False)}[mode]
        except KeyError:
            raise ConfigError(f"calibration must be on, off or both, got {mode!r}") from None
    return tuple(bool(m) for m in mode)


def run_comparison(logs: Sequence[str | Log], estimators: Sequence[str] = ("ekf", "smoother"),
                   scenarios: Sequence[str | Path | Scenario] = ("nominal",), calibration: str = "both", *,
                   robot_config: RobotConfig | str | Path | None = None,
                   topic_map: TopicMap | str | Path | None = None, rate_hz: float | None = None,
                   warmup_s: float = DEFAULT_WARMUP_S, workers: int = 1, experiment: str | None = None,
                   progress: Progress | None = None) -> Comparison:
    """Run every (log, scenario, estimator, calibration) case; the library side of ``locbench compare``."""
    from .config import load_robot_config
    from .estimators import ESTIMATOR_NAMES
    from .topicmap import resolve_topic_map

    if not logs:
        raise ConfigError("give at least one log")
    unknown = [e for e in estimators if e not in ESTIMATOR_NAMES]
    if unknown or not estimators:
        raise ConfigError(f"unknown estimator(s) {', '.join(unknown) or '(none)'}; known: {', '.join(ESTIMATOR_NAMES)}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate must be a positive number of Hz, got {rate_hz!r}")
    robot = robot_config if isinstance(robot_config, RobotConfig) else load_robot_config(robot_config)
    if rate_hz is not None:
        robot = robot.with_rate(rate_hz)
    tmap = resolve_topic_map(topic_map)
    scen = [resolve_scenario(s) for s in scenarios]
    runs = tuple(RunSpec(e, c) for e in estimators for c in calibration_modes(calibration))
    groups = [GroupSpec(log, s, runs, experiment or s.experiment) for log in logs for s in scen]
    t0 = time.perf_counter()
    results = run_groups(groups, robot, tmap, rate_hz=robot.estimator.rate_hz,
                         warmup_s=warmup_s, workers=workers, progress=progress)
    meta = run_metadata()
    meta.update(elapsed_s=time.perf_counter() - t0, workers=workers, warmup_s=warmup_s,
                rate_hz=robot.estimator.rate_hz, logs=[GroupSpec(lg, scen[0], ()).log_label for lg in logs],
                scenarios=[s.name for s in scen], estimators=list(estimators),
                calibration=[bool(c) for c in calibration_modes(calibration)])
    return Comparison(results, robot, tmap, meta)


# --------------------------------------------------------------------------- metadata and resolved config


def package_versions() -> dict[str, str | None]:
    """Versions of locbench, numpy, scipy, gtsam, matplotlib (None when missing)."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in ("locbench", "numpy", "scipy", "gtsam", "matplotlib", "rosbags"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def run_metadata() -> dict[str, Any]:
    return {"versions": package_versions(), "python": platform.python_version(),
            "platform": platform.platform(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    return value


def robot_config_mapping(config: RobotConfig) -> dict[str, Any]:
    """The resolved robot config as a mapping in the configs/robots/*.yaml layout (loadable again)."""
    sources = {}
    for name, src in config.sources.items():
        d: dict[str, Any] = {"kind": src.kind}
        if src.rate_hz is not None:
            d["rate_hz"] = src.rate_hz
        if src.gate_probability is not None:
            d["gate_probability"] = src.gate_probability
        if src.robust.kernel != "none":
            d["robust"] = src.robust.to_mapping()
        if src.time_offset_s != 0.0:
            d["time_offset_s"] = src.time_offset_s
        for f in dataclasses.fields(src.model):
            if f.init and f.name != "track_width_m":
                d[f.name] = getattr(src.model, f.name)
        sources[name] = d
    return _plain({
        "name": config.name,
        "geometry": dataclasses.asdict(config.geometry),
        "process_noise": dataclasses.asdict(config.process_noise),
        "estimator": config.estimator.to_mapping(),
        "sources": sources,
        "frames": {"T_work_enu": dataclasses.asdict(config.T_work_enu)},
    })


def topic_map_mapping(topic_map: TopicMap) -> dict[str, Any]:
    """The resolved topic map in the configs/sources/*.yaml layout."""
    from .topicmap import ImuOptions, NavSatFixOptions

    sources = {}
    for name, spec in topic_map.sources.items():
        d: dict[str, Any] = {"topic": spec.topic, "type": spec.msgtype, "stamp": spec.stamp}
        o = spec.options
        if isinstance(o, ImuOptions):
            d["mounting"] = dict(zip(("roll_rad", "pitch_rad", "yaw_rad"), o.mounting_rpy_rad))
            d["use_covariance"] = o.use_covariance
        elif isinstance(o, NavSatFixOptions):
            if o.datum is not None:
                d["datum"] = dataclasses.asdict(o.datum)
            d.update(use_covariance=o.use_covariance, min_status=o.min_status)
        else:  # flat options (JointState, PoseWithCovarianceStamped, Odometry): the YAML keys are the field names
            d.update({f.name: getattr(o, f.name) for f in dataclasses.fields(o) if getattr(o, f.name) is not None})
        sources[name] = d
    return _plain({"sources": sources, "stamp": topic_map.stamp})


def scenario_mapping(scenario: Scenario) -> dict[str, Any]:
    """A scenario in the configs/scenarios/*.yaml layout (all operation parameters explicit)."""
    ops = []
    for op in scenario.operations:
        params = {f.name: getattr(op, f.name) for f in dataclasses.fields(op)}
        params = {k: (dataclasses.asdict(v) if dataclasses.is_dataclass(v) else
                      [dataclasses.asdict(j) if dataclasses.is_dataclass(j) else j for j in v]
                      if isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]) else v)
                  for k, v in params.items()}
        if params.get("jumps") == ():
            params.pop("jumps")
        ops.append({op.op: _plain(params)})
    out = {"name": scenario.name, "description": scenario.description, "seed": scenario.seed,
           "withheld": list(scenario.withheld), "operations": ops}
    if scenario.experiment is not None:
        out["experiment"] = scenario.experiment
    return _plain(out)


def write_resolved_config(out_dir: str | Path, robot_config: RobotConfig, topic_map: TopicMap | None,
                          scenarios: Iterable[Scenario], extra: dict[str, Any] | None = None) -> list[Path]:
    """Write out_dir/robot.yaml, topic_map.yaml (when known), scenarios/<name>.yaml, run.yaml."""
    import yaml

    out = Path(out_dir)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    written = []

    def dump(path: Path, data: Any, header: str) -> None:
        path.write_text(f"# {header}\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
        written.append(path)

    dump(out / "robot.yaml", robot_config_mapping(robot_config), "resolved robot config (all values explicit)")
    if topic_map is not None:
        dump(out / "topic_map.yaml", topic_map_mapping(topic_map), "resolved topic map")
    seen = set()
    for s in scenarios:
        if s.name in seen:
            continue
        seen.add(s.name)
        dump(out / "scenarios" / f"{s.name}.yaml", scenario_mapping(s), "resolved scenario")
    if extra:
        dump(out / "run.yaml", _plain(extra), "run settings")
    return written


def results_document(groups: Sequence[GroupResult], metadata: dict[str, Any]) -> dict[str, Any]:
    """The results.json document: {"metadata": {...}, "runs": [one entry per run]}."""
    return {"metadata": metadata, "runs": [c.entry() for g in groups for c in g.cases]}


def check_results_entry(entry: dict[str, Any]) -> None:
    """Raise LogError if a results.json entry lacks a required key (the schema of issue 5)."""
    for key in ("log", "scenario", "estimator", "calibration", "experiment", "metrics"):
        if key not in entry:
            raise LogError(f"results entry lacks {key!r}")
    m = entry["metrics"]
    if m is None:
        raise LogError(f"run {entry['estimator']} on {entry['log']} failed: {entry.get('error')}")
    for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "outage", "nees_mean",
                "step_time_us", "realtime_factor"):
        if key not in m:
            raise LogError(f"results entry metrics lack {key!r}")
    for key in ("mean", "p50", "p99", "max"):
        if key not in m["step_time_us"]:
            raise LogError(f"step_time_us lacks {key!r}")
    for w in m["outage"]:
        for key in ("t0", "t1", "distance_m", "drift_m", "yaw_drift_deg"):
            if key not in w:
                raise LogError(f"outage window lacks {key!r}")
