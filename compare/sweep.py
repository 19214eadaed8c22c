"""Sweeps: a grid of runs (logs x scenarios x estimators x calibration x seeds x parameters).

A sweep file (YAML, strictly validated; errors name the file and key)::

    name: outage-drift                 # required
    description: drift against outage length
    robot: configs/robots/yape.yaml    # optional (default: the built-in yape)
    topic_map: configs/sources/yape.yaml   # optional (for bag logs)
    rate_hz: 60                        # optional tick rate (default: the robot's)
    warmup_s: 5                        # optional (metrics warm-up)
    duration_s: 60                     # optional: crop every log to its first 60 s
    seeds: [0, 1, 2]                   # expand sim logs (default [0])
    logs: [sim, "sim:{seed}:mapping", data/husky.bag]
    scenarios: [e3_total_outage, configs/scenarios/noisy_gnss.yaml]
    estimators:
      - ekf
      - {name: smoother, options: {lag_s: 2.0}}
    calibration: [true, false]         # or a single bool
    parameters:                        # grid axes (a scalar is a one-value axis)
      outage_duration_s: [30, 60, 130] # every outage operation of the scenario gets this duration
      outage_start_s: [100]            # ... and this start
      duration_s: [60, 120]            # crop the log (as above, but an axis)
      robot.process_noise.b: [1e-6, 1e-5]    # any robot-config value by its dotted path
      smoother.lag_s: [1.0, 2.0, 5.0]  # an estimator option: ESTIMATOR.OPTION (only that estimator's cells)

Logs: ``sim`` and any spec containing ``{seed}`` are expanded over ``seeds``
(``sim`` -> ``sim:SEED``); other specs (``sim:3``, bag paths) are used as
they are, once. Estimator-option axes multiply only the cells of their
estimator.

Cells. Every cell has a fully resolved description (log spec, seed, the
scenario AFTER parameters were applied, the robot config after overrides,
estimator, options, calibration, rate, warm-up, crop), a plain JSON mapping;
its ID is the first 16 hex digits of the SHA-256 of its canonical JSON.
``run_cell(description)`` is a pure function of it (every random number comes
from seeds inside the description), so it can run in any process.

Output directory::

    DIR/cells/<id>.json            one record per finished cell (atomic: temp file + rename)
    DIR/results.json               {"metadata": ..., "runs": [...]}, the harness schema, in cell order
    DIR/results.deterministic.json the same runs without TIMING_KEYS and without metadata
    DIR/summary.md                 median and spread over seeds, failures
    DIR/figures/*.png              drift (or RMSE) against each numeric parameter, spread over seeds
    DIR/sweep.yaml                 the sweep file as given

Determinism. ``results.deterministic.json`` is identical, bit for bit,
whatever the executor and worker count: cells are pure, workers run one
thread each (OMP/OPENBLAS/MKL_NUM_THREADS=1), and runs are ordered by cell
order, not by completion. Runtime figures (``TIMING_KEYS`` in each run's
metrics: step_time_us, realtime_factor, cpu_time_s) necessarily differ from
run to run and are kept only in ``results.json``.

Resume: a rerun loads every valid ``cells/<id>.json`` of a finished cell and
runs only the others (failed cells are retried unless ``retry_failed=False``).
A failing cell yields an error record ``{"type", "message"}`` and the sweep
goes on; ``SweepResult.failures`` lists them.

Executors: ``LocalExecutor(workers)`` (spawned processes, the default) and
``DaskExecutor(address)`` (``distributed.Client(address)``, or a
``LocalCluster`` with one single-threaded process per worker when no address
is given), so a Slurm or Kubernetes Dask deployment is used unchanged: point
``--scheduler`` at it (its workers need locbench installed; cells carry
their whole description, and only the driver writes files).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion.errors import ConfigError, LocbenchError

logger = logging.getLogger(__name__)

#: Version of the cell description layout (part of every cell ID).
CELL_FORMAT = 1
#: Keys of a run's metrics that are wall-clock measurements (excluded from results.deterministic.json).
TIMING_KEYS = ("step_time_us", "realtime_factor", "cpu_time_s")
#: Environment every worker process runs with (one thread each: speed and bit-for-bit results).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1"}

SWEEP_KEYS = {"name", "description", "robot", "topic_map", "rate_hz", "warmup_s", "duration_s", "seeds", "logs",
              "scenarios", "estimators", "calibration", "parameters"}
SCENARIO_PARAMETERS = ("outage_duration_s", "outage_start_s")
Progress = Callable[[int, int, str], None]


# --------------------------------------------------------------------------- sweep spec


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator of the sweep: its name and constructor options."""

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (see the module docstring)."""

    name: str
    logs: tuple[str, ...]
    scenarios: tuple[str, ...]
    estimators: tuple[EstimatorSpec, ...]
    calibration: tuple[bool, ...] = (True,)
    seeds: tuple[int, ...] = (0,)
    parameters: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    description: str = ""
    robot: str | None = None
    topic_map: str | None = None
    rate_hz: float | None = None
    warmup_s: float | None = None
    duration_s: float | None = None
    source: str = "sweep"
    base_dir: str = "."

    @classmethod
    def from_mapping(cls, data: Any, where: str = "sweep", base_dir: str | Path = ".") -> SweepSpec:
        from .estimators import ESTIMATOR_NAMES

        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: a sweep must be a mapping, got {type(data).__name__}")
        unknown = sorted(str(k) for k in set(data) - SWEEP_KEYS)
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(SWEEP_KEYS))}")
        missing = sorted({"name", "logs", "scenarios", "estimators"} - set(data))
        if missing:
            raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")
        name = data["name"]
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ConfigError(f"{where}: name must be a non-empty string of letters, digits, '_', '.', '-'; "
                              f"got {name!r}")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise ConfigError(f"{where}: description must be a string")
        logs = _strings(data["logs"], f"{where}: logs")
        scenarios = _strings(data["scenarios"], f"{where}: scenarios")
        estimators = _estimators(data["estimators"], f"{where}: estimators", ESTIMATOR_NAMES)
        calibration = _calibration(data.get("calibration", [True]), f"{where}: calibration")
        seeds = _seeds(data.get("seeds", [0]), f"{where}: seeds")
        parameters = _parameters(data.get("parameters", {}) or {}, f"{where}: parameters", estimators)
        opt = {}
        for key in ("robot", "topic_map"):
            if data.get(key) is not None:
                if not isinstance(data[key], str) or not data[key]:
                    raise ConfigError(f"{where}: {key} must be a path, got {data[key]!r}")
                opt[key] = data[key]
        for key, strict in (("rate_hz", True), ("warmup_s", False), ("duration_s", True)):
            if data.get(key) is not None:
                opt[key] = _positive(data[key], f"{where}: {key}", strict=strict)
        return cls(name=name, logs=logs, scenarios=scenarios, estimators=estimators, calibration=calibration,
                   seeds=seeds, parameters=parameters, description=description, source=where,
                   base_dir=str(base_dir), **opt)


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep YAML file (relative paths inside are relative to the file)."""
    from .config import load_yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such sweep file")
    return SweepSpec.from_mapping(load_yaml(path), where=str(path), base_dir=path.parent)


def _strings(value: Any, where: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items or not all(isinstance(v, str) and v for v in items):
        raise ConfigError(f"{where} must be a non-empty list of strings, got {value!r}")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} lists an entry twice: {items!r}")
    return tuple(items)


def _positive(value: Any, where: str, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0 or (strict and value == 0):
        raise ConfigError(f"{where} must be a {'positive' if strict else 'non-negative'} number, got {value!r}")
    return float(value)


def _calibration(value: Any, where: str) -> tuple[bool, ...]:
    items = [value] if isinstance(value, bool) else value
    if not isinstance(items, list) or not items or not all(isinstance(v, bool) for v in items):
        raise ConfigError(f"{where} must be true, false or a list of them, got {value!r}")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} lists a value twice: {items!r}")
    return tuple(items)


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, Mapping):  # {from: 0, count: 8}
        keys = set(value)
        if keys - {"from", "count"} or "count" not in keys:
            raise ConfigError(f"{where} must be a list of seeds or {{from: N, count: M}}, got {dict(value)!r}")
        start, count = value.get("from", 0), value["count"]
        for k, v in (("from", start), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"{where}.{k} must be a non-negative integer, got {v!r}")
        value = list(range(start, start + count))
    items = [value] if isinstance(value, int) and not isinstance(value, bool) else value
    if not isinstance(items, list) or not items or \
            not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in items):
        raise ConfigError(f"{where} must be a non-empty list of non-negative integers, got {value!r}")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} lists a seed twice: {items!r}")
    return tuple(items)


def _estimators(value: Any, where: str, known: Sequence[str]) -> tuple[EstimatorSpec, ...]:
    items = [value] if isinstance(value, (str, Mapping)) else value
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{where} must be a non-empty list of estimator names or {{name, options}}")
    out = []
    for i, item in enumerate(items):
        w = f"{where}[{i}]"
        if isinstance(item, str):
            item = {"name": item}
        if not isinstance(item, Mapping):
            raise ConfigError(f"{w} must be an estimator name or a mapping {{name, options}}, got {item!r}")
        bad = sorted(set(item) - {"name", "options"})
        if bad:
            raise ConfigError(f"{w}: unknown key(s) {', '.join(bad)}; allowed: name, options")
        name = item.get("name")
        if name not in known:
            raise ConfigError(f"{w}.name: unknown estimator {name!r}; known: {', '.join(known)}")
        options = item.get("options", {}) or {}
        if not isinstance(options, Mapping) or not all(isinstance(k, str) for k in options):
            raise ConfigError(f"{w}.options must be a mapping of option names to values")
        _json_value(dict(options), f"{w}.options")
        out.append(EstimatorSpec(name, dict(options)))
    names = [e.name for e in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"{where} lists an estimator twice: {names!r} (vary its options with parameters)")
    return tuple(out)


def _json_value(value: Any, where: str) -> None:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} must hold plain values (numbers, strings, booleans, lists)") from None


def _parameters(value: Any, where: str, estimators: Sequence[EstimatorSpec]) -> dict[str, tuple[Any, ...]]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a mapping of parameter names to value lists")
    names = {e.name for e in estimators}
    out: dict[str, tuple[Any, ...]] = {}
    for key, values in value.items():
        w = f"{where}.{key}"
        if not isinstance(key, str):
            raise ConfigError(f"{where}: parameter names must be strings, got {key!r}")
        values = list(values) if isinstance(values, list) else [values]
        if not values:
            raise ConfigError(f"{w} must hold at least one value")
        _json_value(values, w)
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise ConfigError(f"{w} lists a value twice: {values!r}")
        if key in SCENARIO_PARAMETERS or key == "duration_s":
            for i, v in enumerate(values):
                _positive(v, f"{w}[{i}]", strict=(key != "outage_start_s"))
        elif key.startswith("robot."):
            if len(key.split(".")) < 3:
                raise ConfigError(f"{w}: a robot parameter is robot.SECTION.KEY (e.g. robot.process_noise.b)")
        else:
            head, _, option = key.partition(".")
            if not option or head not in names:
                raise ConfigError(
                    f"{where}: unknown parameter {key!r}; use one of {', '.join(SCENARIO_PARAMETERS)}, duration_s, "
                    f"robot.SECTION.KEY, or ESTIMATOR.OPTION for an estimator of the sweep ({', '.join(sorted(names))})")
        out[key] = tuple(values)
    return out


# --------------------------------------------------------------------------- grid expansion


@dataclass(frozen=True)
class Cell:
    """One run of the sweep: its index in grid order, ID and fully resolved description (plain JSON)."""

    index: int
    id: str
    description: Mapping[str, Any]

    @property
    def label(self) -> str:
        d = self.description
        params = " ".join(f"{k}={v}" for k, v in d["parameters"].items())
        cal = "on" if d["calibration"] else "off"
        return f"{d['log']} / {d['scenario']['name']} / {d['estimator']} cal={cal}" + (f" / {params}" if params else "")


def canonical_json(value: Any) -> str:
    """Canonical JSON (sorted keys, no spaces, floats by repr): equal descriptions, equal strings."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def cell_id(description: Mapping[str, Any]) -> str:
    """First 16 hex digits of the SHA-256 of the canonical JSON of a cell description."""
    return hashlib.sha256(canonical_json(description).encode()).hexdigest()[:16]


def expand_logs(spec: SweepSpec) -> list[tuple[str, str, int | None]]:
    """(log spec, template, seed or None) for every log of the sweep, seeds expanded."""
    out = []
    for template in spec.logs:
        if template == "sim" or "{seed}" in template:
            t = "sim:{seed}" if template == "sim" else template
            out.extend((t.replace("{seed}", str(s)), t, s) for s in spec.seeds)
        else:
            out.append((_resolve_path(template, spec.base_dir), template, None))
    return out


def _resolve_path(log: str, base_dir: str) -> str:
    from .logio import parse_sim_spec

    try:
        if parse_sim_spec(log) is not None:
            return log
    except LocbenchError:
        return log  # reported when the cell runs
    path = Path(log)
    if not path.is_absolute() and not path.exists() and (Path(base_dir) / path).exists():
        return str(Path(base_dir) / path)
    return log


def _set_dotted(mapping: dict, dotted: str, value: Any, where: str) -> None:
    keys = dotted.split(".")
    node = mapping
    for k in keys[:-1]:
        if not isinstance(node, dict) or k not in node:
            raise ConfigError(f"{where}: the robot config has no {dotted!r} (no key {k!r})")
        node = node[k]
    if not isinstance(node, dict) or keys[-1] not in node:
        raise ConfigError(f"{where}: the robot config has no {dotted!r}")
    node[keys[-1]] = value


def _apply_scenario_parameters(scenario_map: dict, params: Mapping[str, Any], where: str) -> dict:
    scenario_map = copy.deepcopy(scenario_map)
    for key, field_name in (("outage_duration_s", "duration_s"), ("outage_start_s", "start_s")):
        if key not in params:
            continue
        outages = [op["outage"] for op in scenario_map.get("operations", []) if "outage" in op]
        if not outages:
            raise ConfigError(f"{where}: parameter {key} needs a scenario with an outage operation; "
                              f"{scenario_map['name']!r} has none")
        for op in outages:
            op[field_name] = float(params[key])
    return scenario_map


def expand(spec: SweepSpec) -> list[Cell]:
    """Every cell of the sweep in grid order: logs, scenarios, estimators, calibration, then parameters.

    Raises ConfigError (naming the sweep file and key) when a scenario, the
    robot config or a parameter cannot be resolved.
    """
    from fusion.config import RobotConfig

    from .config import load_robot_config
    from .pipeline import resolve_scenario, robot_config_mapping, scenario_mapping, topic_map_mapping
    from .topicmap import resolve_topic_map

    where = spec.source
    base = Path(spec.base_dir)

    def path(p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() or q.exists() else base / q

    try:
        robot = load_robot_config(path(spec.robot) if spec.robot else None)
    except LocbenchError as exc:
        raise ConfigError(f"{where}: robot: {exc}") from None
    if spec.rate_hz is not None:
        robot = robot.with_rate(spec.rate_hz)
    robot_map = robot_config_mapping(robot)
    topic_map = None
    if spec.topic_map:
        try:
            topic_map = topic_map_mapping(resolve_topic_map(path(spec.topic_map)))
        except LocbenchError as exc:
            raise ConfigError(f"{where}: topic_map: {exc}") from None
    scenarios = []
    for i, s in enumerate(spec.scenarios):
        target = path(s) if s.endswith((".yaml", ".yml")) else s
        try:
            scenarios.append(scenario_mapping(resolve_scenario(target)))
        except LocbenchError as exc:
            raise ConfigError(f"{where}: scenarios[{i}]: {exc}") from None
    from .metrics import DEFAULT_WARMUP_S

    global_axes = [k for k in spec.parameters if "." not in k or k.startswith("robot.")]
    robot_cache: dict[str, dict] = {}
    cells: list[Cell] = []
    seen: set[str] = set()
    for log, template, seed in expand_logs(spec):
        for scen in scenarios:
            for est in spec.estimators:
                own = [k for k in spec.parameters if k.startswith(est.name + ".") and not k.startswith("robot.")]
                axes = global_axes + own
                for calibration in spec.calibration:
                    for values in itertools.product(*(spec.parameters[k] for k in axes)):
                        params = dict(zip(axes, values))
                        options = dict(est.options)
                        options.update({k.split(".", 1)[1]: v for k, v in params.items() if k in own})
                        robot_params = {k[len("robot."):]: v for k, v in params.items() if k.startswith("robot.")}
                        rkey = canonical_json(robot_params)
                        if rkey not in robot_cache:
                            rmap = copy.deepcopy(robot_map)
                            for dotted, v in robot_params.items():
                                _set_dotted(rmap, dotted, v, f"{where}: parameters.robot.{dotted}")
                            try:
                                RobotConfig.from_mapping(copy.deepcopy(rmap), where="robot")
                            except LocbenchError as exc:
                                raise ConfigError(f"{where}: parameters {robot_params}: {exc}") from None
                            robot_cache[rkey] = rmap
                        scen_map = _apply_scenario_parameters(scen, params, f"{where}: parameters")
                        description = {
                            "format": CELL_FORMAT,
                            "sweep": spec.name,
                            "log": log,
                            "log_template": template,
                            "seed": seed,
                            "scenario": scen_map,
                            "estimator": est.name,
                            "options": options,
                            "calibration": bool(calibration),
                            "parameters": params,
                            "duration_s": params.get("duration_s", spec.duration_s),
                            "rate_hz": robot.estimator.rate_hz,
                            "warmup_s": DEFAULT_WARMUP_S if spec.warmup_s is None else spec.warmup_s,
                            "robot": robot_cache[rkey],
                            "topic_map": topic_map,
                        }
                        description = json.loads(canonical_json(description))  # plain JSON, tuples -> lists
                        cid = cell_id(description)
                        if cid in seen:
                            continue
                        seen.add(cid)
                        cells.append(Cell(len(cells), cid, description))
    return cells


# --------------------------------------------------------------------------- one cell


def run_cell(description: Mapping[str, Any]) -> dict[str, Any]:
    """Run one cell (a pure function of its description) and return its run record.

    The record has the harness keys (log, scenario, estimator, calibration,
    experiment, metrics) plus cell_id, seed, parameters, options, fused,
    ticks_sha1, and ``error``: None, or ``{"type", "message"}`` when the cell
    failed (then metrics is None). Never raises for a failing run.
    """
    d = description
    cid = cell_id(d)
    record: dict[str, Any] = {
        "cell_id": cid, "log": d["log"], "log_template": d["log_template"], "seed": d["seed"],
        "scenario": d["scenario"]["name"], "estimator": d["estimator"], "calibration": d["calibration"],
        "experiment": d["scenario"].get("experiment"), "parameters": d["parameters"], "options": d["options"],
        "log_name": None, "fused": None, "ticks_sha1": None, "metrics": None, "error": None,
    }
    t0 = time.perf_counter()
    try:
        record.update(_run_cell(d))
    except Exception as exc:  # a failing cell is a record, not a crash
        if not isinstance(exc, LocbenchError):
            logger.exception("cell %s failed", cid)
        record["error"] = {"type": type(exc).__name__, "message": str(exc)}
    record["wall_s"] = time.perf_counter() - t0
    return record


def _run_cell(d: Mapping[str, Any]) -> dict[str, Any]:
    from fusion.config import RobotConfig

    from .estimators import make_estimator
    from .harness.time_offsets import apply_time_offsets
    from .logio import open_log
    from .pipeline import crop_log, score_case, tick_fingerprint
    from .runner import run_estimator, tick_schedule
    from .scenarios import Scenario
    from .topicmap import TopicMap

    robot = RobotConfig.from_mapping(copy.deepcopy(d["robot"]), where=f"cell {d['log']} robot")
    scenario = Scenario.from_mapping(copy.deepcopy(d["scenario"]), where=f"cell scenario {d['scenario']['name']}")
    topic_map = None
    if d.get("topic_map") is not None:
        topic_map = TopicMap.from_mapping(copy.deepcopy(d["topic_map"]), where="cell topic map")
    original = apply_time_offsets(open_log(d["log"], robot_config=robot, topic_map=topic_map), robot)
    if d.get("duration_s") is not None:
        original = crop_log(original, float(d["duration_s"]))
    inputs = scenario.apply(original)
    rate = float(d["rate_hz"])
    ticks = tick_schedule(inputs, rate)
    config = robot.with_calibration(bool(d["calibration"]))
    estimator = make_estimator(d["estimator"], config, **dict(d["options"]))
    run = run_estimator(estimator, inputs, ticks=ticks, rate_hz=rate)
    metrics, _ = score_case(run, original, inputs, scenario, config, float(d["warmup_s"]))
    return {"log_name": original.name, "fused": [n for n, s in inputs.sources.items() if len(s)],
            "ticks_sha1": tick_fingerprint(ticks), "metrics": metrics}


def _run_cell_task(description: Mapping[str, Any]) -> dict[str, Any]:
    """The task a worker runs: one thread for numerical libraries, then ``run_cell``."""
    _limit_threads()
    return run_cell(description)


def _limit_threads() -> None:
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    try:  # numpy may already be loaded with more threads (e.g. a remote Dask worker)
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass


# --------------------------------------------------------------------------- executors


class LocalExecutor:
    """Cells in local worker processes (spawned, one thread each); ``workers`` processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers

    def map_unordered(self, cells: Sequence[Cell]) -> Iterator[tuple[Cell, dict[str, Any]]]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if not cells:
            return
        ctx = multiprocessing.get_context("spawn")
        with _environment(WORKER_ENV), ProcessPoolExecutor(max_workers=min(self.workers, len(cells)),
                                                           mp_context=ctx) as pool:
            futures = {pool.submit(_run_cell_task, c.description): c for c in cells}
            for fut in as_completed(futures):
                yield futures[fut], _result_or_error(fut)

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "workers": self.workers}


class DaskExecutor:
    """Cells as tasks on a Dask cluster: ``distributed.Client(address)``, or a LocalCluster.

    address: a scheduler address ("tcp://host:8786"), or None for a
    ``LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)``
    closed again at the end.
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int = 2) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"workers must be a positive integer, got {workers!r}")
        self.address = address
        self.workers = workers

    def map_unordered(self, cells: Sequence[Cell]) -> Iterator[tuple[Cell, dict[str, Any]]]:
        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise ConfigError("the dask executor needs dask[distributed]: pip install 'locbench[dask]'") from None
        if not cells:
            return
        cluster = None
        if self.address is None:
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env=dict(WORKER_ENV))
            client = Client(cluster)
        else:
            client = Client(self.address)
        try:
            futures = {}
            for c in cells:
                fut = client.submit(_run_cell_task, dict(c.description), key=f"locbench-cell-{c.id}", pure=False)
                futures[fut] = c
            for fut in as_completed(list(futures)):
                yield futures[fut], _result_or_error(fut)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "scheduler": self.address or "LocalCluster", "workers": self.workers}


def _result_or_error(fut) -> dict[str, Any] | BaseException:
    try:
        return fut.result()
    except Exception as exc:  # the worker died or the task could not run
        return exc


@contextmanager
def _environment(values: Mapping[str, str]):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def make_executor(kind: str = "local", workers: int = 1, scheduler: str | None = None):
    """``LocalExecutor(workers)`` for "local", ``DaskExecutor(scheduler, workers)`` for "dask"."""
    if kind == "local":
        if scheduler is not None:
            raise ConfigError("--scheduler is for the dask executor")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ConfigError(f"unknown executor {kind!r}; use local or dask")


# --------------------------------------------------------------------------- cell store


def cells_dir(out_dir: str | Path) -> Path:
    return Path(out_dir) / "cells"


def write_cell(out_dir: str | Path, cell: Cell, record: Mapping[str, Any]) -> Path:
    """Write DIR/cells/<id>.json atomically (temp file in the same folder, then rename)."""
    folder = cells_dir(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{cell.id}.json"
    tmp = folder / f".{cell.id}.{os.getpid()}.tmp"
    doc = {"cell_id": cell.id, "description": cell.description, "record": record}
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
    os.replace(tmp, path)
    return path


def read_cell(out_dir: str | Path, cell: Cell) -> dict[str, Any] | None:
    """The stored record of a cell, or None when missing, unreadable or not this cell's."""
    path = cells_dir(out_dir) / f"{cell.id}.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("cell_id") != cell.id or doc.get("description") != cell.description:
        return None
    return doc.get("record")


# --------------------------------------------------------------------------- the sweep


@dataclass
class SweepResult:
    """What a sweep produced: cells in grid order and their records; which were computed now."""

    spec: SweepSpec
    cells: list[Cell]
    records: list[dict[str, Any]]
    computed: list[str]
    out_dir: Path
    metadata: dict[str, Any]

    @property
    def failures(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("error")]

    @property
    def ok(self) -> bool:
        return not self.failures


def _sanitize(value: Any) -> Any:
    """Non-finite floats to None (strict JSON), recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _sanitize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_sanitize(v) for v in value]
    return value


def run_sweep(spec: SweepSpec | str | Path, out_dir: str | Path, executor=None, *, retry_failed: bool = True,
              progress: Progress | None = None, figures: bool = True) -> SweepResult:
    """Expand the grid, run the cells not yet stored under out_dir/cells, write results and summary.

    executor: ``LocalExecutor`` (default, 1 worker) or ``DaskExecutor``.
    progress(done, total, label) is called as cells finish (stored cells count
    as done at the start). Returns a SweepResult; failing cells are in
    ``failures`` (the function does not raise for them).
    """
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    executor = executor or LocalExecutor(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells = expand(spec)
    records: list[dict[str, Any] | None] = [None] * len(cells)
    todo = []
    for c in cells:
        stored = read_cell(out, c)
        if stored is not None and (not stored.get("error") or not retry_failed):
            records[c.index] = stored
        else:
            todo.append(c)
    done = len(cells) - len(todo)
    if progress is not None:
        progress(done, len(cells), "resumed" if done else "start")
    t0 = time.perf_counter()
    computed = []
    for cell, result in executor.map_unordered(todo):
        if isinstance(result, BaseException):
            result = {"cell_id": cell.id, "log": cell.description["log"], "seed": cell.description["seed"],
                      "log_template": cell.description["log_template"],
                      "scenario": cell.description["scenario"]["name"], "estimator": cell.description["estimator"],
                      "calibration": cell.description["calibration"],
                      "experiment": cell.description["scenario"].get("experiment"),
                      "parameters": cell.description["parameters"], "options": cell.description["options"],
                      "log_name": None, "fused": None, "ticks_sha1": None, "metrics": None,
                      "error": {"type": type(result).__name__, "message": str(result)}}
        result = _sanitize(result)
        write_cell(out, cell, result)
        records[cell.index] = result
        computed.append(cell.id)
        done += 1
        if progress is not None:
            progress(done, len(cells), cell.label)
    from .pipeline import run_metadata

    meta = run_metadata()
    meta.update(sweep=spec.name, source=spec.source, cells=len(cells), computed=len(computed),
                elapsed_s=time.perf_counter() - t0, **executor.describe())
    result = SweepResult(spec, cells, [r for r in records if r is not None], computed, out, meta)
    write_results(result, figures=figures)
    return result


# --------------------------------------------------------------------------- results, summary, figures


def deterministic_run(record: Mapping[str, Any]) -> dict[str, Any]:
    """A run record without wall-clock fields (TIMING_KEYS in metrics, and wall_s)."""
    out = {k: v for k, v in record.items() if k != "wall_s"}
    if isinstance(out.get("metrics"), dict):
        out["metrics"] = {k: v for k, v in out["metrics"].items() if k not in TIMING_KEYS}
    return out


def results_documents(result: SweepResult) -> tuple[dict[str, Any], dict[str, Any]]:
    """(results.json, results.deterministic.json) documents, runs in cell order."""
    full = {"metadata": result.metadata, "runs": result.records}
    det = {"sweep": result.spec.name, "timing_keys_removed": list(TIMING_KEYS),
           "runs": [deterministic_run(r) for r in result.records]}
    return full, det


def _write_json(path: Path, doc: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
    os.replace(tmp, path)


def write_results(result: SweepResult, figures: bool = True) -> list[Path]:
    """Write results.json, results.deterministic.json, summary.md and figures/ under the sweep folder."""
    out = result.out_dir
    full, det = results_documents(result)
    paths = [out / "results.json", out / "results.deterministic.json", out / "summary.md"]
    _write_json(paths[0], full)
    _write_json(paths[1], det)
    figure_paths = plot_sweep(result, out / "figures") if figures else []
    paths[2].write_text(summary_markdown(result, figure_paths))
    return paths + figure_paths


def _drift(m: Mapping[str, Any] | None) -> float | None:
    if not m or not m.get("outage"):
        return None
    return m["outage"][-1].get("drift_m")


def _stats(values: Sequence[float | None]) -> tuple[float | None, float | None, float | None, int]:
    import numpy as np

    v = np.array([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return None, None, None, 0
    return float(np.median(v)), float(np.min(v)), float(np.max(v)), int(v.size)


def summary_groups(records: Sequence[Mapping[str, Any]]) -> dict[tuple, list[Mapping[str, Any]]]:
    """Records grouped over seeds: key (log template, scenario, estimator, options, calibration, parameters)."""
    groups: dict[tuple, list] = {}
    for r in records:
        key = (r["log_template"], r["scenario"], r["estimator"], canonical_json(r.get("options") or {}),
               bool(r["calibration"]), canonical_json(r.get("parameters") or {}))
        groups.setdefault(key, []).append(r)
    return groups


def summary_markdown(result: SweepResult, figure_paths: Sequence[Path] = ()) -> str:
    from .report import fmt, markdown_table

    lines = [f"# Sweep {result.spec.name}", ""]
    if result.spec.description:
        lines += [result.spec.description, ""]
    n_fail = len(result.failures)
    lines += [f"{len(result.cells)} cells ({len(result.computed)} computed now, "
              f"{len(result.cells) - len(result.computed)} resumed), {n_fail} failed. "
              "Median [min, max] over seeds (n = runs that produced the value).", ""]
    rows = []

    def cell(values, digits=3):
        med, lo, hi, n = _stats(values)
        return "-" if med is None else f"{fmt(med, digits)} [{fmt(lo, digits)}, {fmt(hi, digits)}]", n

    for key, recs in summary_groups(result.records).items():
        template, scenario, estimator, options, calibration, params = key
        ok = [r for r in recs if r.get("metrics")]
        rmse, n = cell([r["metrics"].get("position_rmse_m") for r in ok])
        final, _ = cell([r["metrics"].get("position_final_m") for r in ok])
        yaw, _ = cell([r["metrics"].get("yaw_rmse_deg") for r in ok], 2)
        drift, _ = cell([_drift(r["metrics"]) for r in ok])
        rt, _ = cell([r["metrics"].get("realtime_factor") for r in ok], 1)
        p = json.loads(params)
        o = json.loads(options)
        rows.append([template, scenario, estimator + (f" {o}" if o else ""), fmt(calibration),
                     " ".join(f"{k}={v}" for k, v in p.items()) or "-", f"{n}/{len(recs)}", rmse, final, yaw,
                     drift, rt])
    lines.append(markdown_table(["log", "scenario", "estimator", "calibration", "parameters", "ok",
                                 "pos RMSE [m]", "pos final [m]", "yaw RMSE [deg]", "outage drift [m]",
                                 "realtime factor"], rows))
    lines += ["", "## Failures", ""]
    if n_fail:
        lines.append(markdown_table(["cell", "log", "scenario", "estimator", "calibration", "error"],
                                    [[r["cell_id"], r["log"], r["scenario"], r["estimator"], fmt(r["calibration"]),
                                      f"{r['error']['type']}: {r['error']['message']}"] for r in result.failures]))
    else:
        lines.append("none")
    if figure_paths:
        lines += ["", "## Figures", ""] + [f"![{p.stem}](figures/{p.name})" for p in figure_paths]
    lines += ["", "Runtime figures (step times, realtime factor, CPU time) are in results.json only; "
              f"results.deterministic.json omits {', '.join(TIMING_KEYS)} and is identical whatever the executor.", ""]
    return "\n".join(lines)


def _numeric_axes(records: Sequence[Mapping[str, Any]]) -> list[str]:
    axes: dict[str, set] = {}
    for r in records:
        for k, v in (r.get("parameters") or {}).items():
            axes.setdefault(k, set()).add(v if isinstance(v, (int, float)) and not isinstance(v, bool) else None)
    return [k for k, vals in axes.items() if None not in vals and len(vals) > 1]


def plot_sweep(result: SweepResult, fig_dir: Path) -> list[Path]:
    """One figure per numeric parameter axis: outage drift (or position RMSE) against it, median and
    min-max band over seeds, one line per estimator x calibration (x other parameters)."""
    records = [r for r in result.records if r.get("metrics")]
    axes = _numeric_axes(records)
    if not axes:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for axis in axes:
        use_drift = all(_drift(r["metrics"]) is not None for r in records if axis in r["parameters"])
        metric = "outage drift [m]" if use_drift else "position RMSE [m]"
        lines: dict[str, dict[float, list[float]]] = {}
        for r in records:
            if axis not in r["parameters"]:
                continue
            others = {k: v for k, v in r["parameters"].items() if k != axis}
            label = f"{r['estimator']} cal {'on' if r['calibration'] else 'off'} {r['scenario']}" + \
                    ("".join(f" {k}={v}" for k, v in others.items()))
            value = _drift(r["metrics"]) if use_drift else r["metrics"].get("position_rmse_m")
            if value is not None:
                lines.setdefault(label, {}).setdefault(float(r["parameters"][axis]), []).append(value)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for label, pts in sorted(lines.items()):
            xs = np.array(sorted(pts))
            med = np.array([np.median(pts[x]) for x in xs])
            lo = np.array([np.min(pts[x]) for x in xs])
            hi = np.array([np.max(pts[x]) for x in xs])
            (line,) = ax.plot(xs, med, marker="o", label=label)
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        ax.set_xlabel(axis)
        ax.set_ylabel(metric)
        ax.set_title(f"{result.spec.name}: {metric} vs {axis} (median, min-max over seeds)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = fig_dir / f"{'drift' if use_drift else 'rmse'}_vs_{re.sub(r'[^A-Za-z0-9_.-]', '_', axis)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
