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
estimator; an estimator that cannot calibrate (``compare.estimators``) gets
only calibration-off cells.

Cells. Every cell has a fully resolved description (log spec, seed, the
scenario AFTER parameters were applied, the robot config after overrides,
estimator, options, calibration, rate, warm-up, crop), a plain JSON mapping;
its ID is the first 16 hex digits of the SHA-256 of its canonical JSON.
``run_cell(description)`` is a pure function of it (every random number comes
from seeds inside the description), so it can run in any process.

Output directory (cells by ``run_sweep``, the rest by ``compare.report.sweep.write_sweep_results``)::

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
metrics: step_time_us, realtime_factor, cpu_time_s, warmup_s) necessarily differ from
run to run and are kept only in ``results.json``.

Resume: a rerun loads every valid ``cells/<id>.json`` of a finished cell and
runs only the others (failed cells are retried unless ``retry_failed=False``).
A stored file that cannot be read as this cell's record (cut short, garbage,
a string or a list, a metric that is not a number: ``record_problem``) is
recomputed, with a warning naming it.
A failing cell yields an error record ``{"type", "message"}`` and the sweep
goes on; ``SweepResult.failures`` lists them.

Executors (``compare.harness.executors``): ``LocalExecutor(workers)`` (spawned processes, the default) and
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
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compare.estimators import ESTIMATOR_NAMES, estimator_entry
from compare.harness.case import prepare_case, run_case
from compare.harness.comparison import run_metadata
from compare.harness.executors import LocalExecutor, limit_threads
from compare.harness.runner import Progress
from compare.io.files import make_dir, read_json, write_json
from compare.io.output_files import real_folder
from compare.io.topicmap import topic_map_from_mapping
from compare.log import crop_log
from compare.metrics.result import RunMetrics
from compare.open_log import open_log
from compare.scenarios.scenario import Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LocbenchError

logger = logging.getLogger(__name__)

#: Version of the cell description layout (part of every cell ID).
CELL_FORMAT = 3  # 2: metrics gained warmup_s (runtime) and score_warmup_s; 3: scored from the initialization
#: Keys of a run's metrics that are wall-clock measurements (excluded from results.deterministic.json).
TIMING_KEYS = ("step_time_us", "realtime_factor", "cpu_time_s", "warmup_s")

SWEEP_KEYS = {"name", "description", "robot", "topic_map", "rate_hz", "warmup_s", "duration_s", "seeds", "logs",
              "scenarios", "estimators", "calibration", "parameters"}
SCENARIO_PARAMETERS = ("outage_duration_s", "outage_start_s")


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
    from compare.io.config import load_yaml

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
        out.append(EstimatorSpec(str(name), dict(options)))  # one of the known names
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
        groups = d["calibration"]
        cal = ("+".join(groups) or "off") if isinstance(groups, list) else "on" if groups else "off"
        return f"{d['log']} / {d['scenario']['name']} / {d['estimator']} cal={cal}" + (f" / {params}" if params else "")


def canonical_json(value: Any) -> str:
    """Canonical JSON (sorted keys, no spaces, floats by repr): equal descriptions, equal strings."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def cell_id(description: Mapping[str, Any]) -> str:
    """First 16 hex digits of the SHA-256 of the canonical JSON of a cell description."""
    return hashlib.sha256(canonical_json(description).encode()).hexdigest()[:16]


def expand_logs(spec: SweepSpec) -> list[tuple[str, str, int | None]]:
    """(log spec, template, seed or None) for every log of the sweep, seeds expanded."""
    out: list[tuple[str, str, int | None]] = []
    for template in spec.logs:
        if template == "sim" or "{seed}" in template:
            t = "sim:{seed}" if template == "sim" else template
            out.extend((t.replace("{seed}", str(s)), t, s) for s in spec.seeds)
        else:
            out.append((_resolve_path(template, spec.base_dir), template, None))
    return out


def _resolve_path(log: str, base_dir: str) -> str:
    from compare.open_log import parse_sim_spec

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
    from compare.metrics.accuracy import DEFAULT_WARMUP_S

    where = spec.source
    robot, robot_map, topic_map, scenarios = _resolve_inputs(spec)
    global_axes = [k for k in spec.parameters if "." not in k or k.startswith("robot.")]
    robot_cache: dict[str, dict] = {}
    cells: list[Cell] = []
    seen: set[str] = set()
    for log, template, seed in expand_logs(spec):
        for scen in scenarios:
            for est in spec.estimators:
                own = [k for k in spec.parameters if k.startswith(est.name + ".") and not k.startswith("robot.")]
                axes = global_axes + own
                for calibration in estimator_entry(est.name).calibration_modes(spec.calibration):
                    for values in itertools.product(*(spec.parameters[k] for k in axes)):
                        params = dict(zip(axes, values))
                        options = dict(est.options)
                        options.update({k.split(".", 1)[1]: v for k, v in params.items() if k in own})
                        robot_params = {k[len("robot."):]: v for k, v in params.items() if k.startswith("robot.")}
                        robot_mapping = _robot_mapping(robot_map, robot_params, robot_cache, where)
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
                            "robot": robot_mapping,
                            "topic_map": topic_map,
                        }
                        description = json.loads(canonical_json(description))  # plain JSON, tuples -> lists
                        cid = cell_id(description)
                        if cid in seen:
                            continue
                        seen.add(cid)
                        cells.append(Cell(len(cells), cid, description))
    return cells


def _resolve_inputs(spec: SweepSpec) -> tuple[Any, dict, dict | None, list[dict]]:
    """The sweep's robot config (and its mapping), topic map mapping and scenario mappings, paths taken
    relative to the sweep file; ConfigError naming the sweep file and key when one cannot be resolved."""
    from compare.io.config import load_robot_config, robot_config_mapping
    from compare.io.topicmap import resolve_topic_map
    from compare.scenarios.scenario import resolve_scenario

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
    topic_map = None
    if spec.topic_map:
        try:
            topic_map = resolve_topic_map(path(spec.topic_map)).to_mapping()
        except LocbenchError as exc:
            raise ConfigError(f"{where}: topic_map: {exc}") from None
    scenarios = []
    for i, s in enumerate(spec.scenarios):
        target = path(s) if s.endswith((".yaml", ".yml")) else s
        try:
            scenarios.append(resolve_scenario(target).to_mapping())
        except LocbenchError as exc:
            raise ConfigError(f"{where}: scenarios[{i}]: {exc}") from None
    return robot, robot_config_mapping(robot), topic_map, scenarios


def _robot_mapping(robot_map: dict, robot_params: dict[str, Any], cache: dict[str, dict], where: str) -> dict:
    """The robot mapping with the cell's robot.* parameters set, checked once per distinct setting (cached)."""
    from fusion.config import RobotConfig

    rkey = canonical_json(robot_params)
    if rkey not in cache:
        rmap = copy.deepcopy(robot_map)
        for dotted, v in robot_params.items():
            _set_dotted(rmap, dotted, v, f"{where}: parameters.robot.{dotted}")
        try:
            RobotConfig.from_mapping(copy.deepcopy(rmap), where="robot")
        except LocbenchError as exc:
            raise ConfigError(f"{where}: parameters {robot_params}: {exc}") from None
        cache[rkey] = rmap
    return cache[rkey]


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
    record = _empty_record(d)
    t0 = time.perf_counter()
    try:
        record.update(_run_cell(d))
    except Exception as exc:  # a failing cell is a record, not a crash
        if not isinstance(exc, LocbenchError):
            logger.exception("cell %s failed", cid)
        record["error"] = {"type": type(exc).__name__, "message": str(exc)}
    record["wall_s"] = time.perf_counter() - t0
    return record


#: The keys of a cell's record that its description fixes (a stored record must agree on every one).
IDENTITY_KEYS = ("cell_id", "log", "log_template", "seed", "scenario", "estimator", "calibration", "experiment",
                 "parameters", "options")


def _empty_record(d: Mapping[str, Any]) -> dict[str, Any]:
    """The record of a cell before it ran: its identity from the description, no results, no error."""
    return {"cell_id": cell_id(d), "log": d["log"], "log_template": d["log_template"], "seed": d["seed"],
            "scenario": d["scenario"]["name"], "estimator": d["estimator"], "calibration": d["calibration"],
            "experiment": d["scenario"].get("experiment"), "parameters": d["parameters"], "options": d["options"],
            "log_name": None, "fused": None, "ticks_sha1": None, "metrics": None, "error": None}


def _run_cell(d: Mapping[str, Any]) -> dict[str, Any]:
    robot = RobotConfig.from_mapping(copy.deepcopy(d["robot"]), where=f"cell {d['log']} robot")
    scenario = Scenario.from_mapping(copy.deepcopy(d["scenario"]), where=f"cell scenario {d['scenario']['name']}")
    topic_map = None
    if d.get("topic_map") is not None:
        topic_map = topic_map_from_mapping(copy.deepcopy(d["topic_map"]), where="cell topic map")
    original = open_log(d["log"], robot_config=robot, topic_map=topic_map)
    if d.get("duration_s") is not None:
        original = crop_log(original, float(d["duration_s"]))
    case = prepare_case(original, robot, scenario, float(d["rate_hz"]))
    # a list names the calibration groups (a benchmark's committed selection); a bool is on (the config's) or off
    calibration = tuple(d["calibration"]) if isinstance(d["calibration"], list) else bool(d["calibration"])
    done = run_case(d["estimator"], case, robot, calibration=calibration, options=dict(d["options"]),
                    warmup_s=float(d["warmup_s"]))
    if done.metrics is None:
        raise LocbenchError(f"cell {d['log']} / {d['estimator']}: the run was not scored")
    return {"log_name": original.name, "fused": list(case.fused), "ticks_sha1": case.ticks_sha1,
            "metrics": done.scored.to_dict()}


def _run_cell_task(description: Mapping[str, Any]) -> dict[str, Any]:
    """The task a worker runs: one thread for numerical libraries, then ``run_cell``."""
    limit_threads()
    return run_cell(description)


# --------------------------------------------------------------------------- cell store


def cells_dir(out_dir: str | Path) -> Path:
    return Path(out_dir) / "cells"


def write_cell(out_dir: str | Path, cell: Cell, record: Mapping[str, Any]) -> Path:
    """Write DIR/cells/<id>.json atomically (temp file in the same folder, then rename)."""
    doc = {"cell_id": cell.id, "description": cell.description, "record": record}
    return write_json(cells_dir(out_dir) / f"{cell.id}.json", doc, atomic=True)


def record_problem(cell: Cell, record: Any) -> str | None:
    """Why a stored record is not a record of this cell that the summaries can use (None when it is one)."""
    if not isinstance(record, dict):
        return f"the record is {type(record).__name__}, not a mapping"
    expected = _empty_record(cell.description)
    for key in IDENTITY_KEYS:
        if key not in record or record[key] != expected[key]:
            return f"record.{key} is {record.get(key)!r}, not this cell's {expected[key]!r}"
    error = record.get("error")
    if error is not None:
        if not isinstance(error, dict) or not all(isinstance(error.get(k), str) for k in ("type", "message")):
            return f"record.error is {error!r}, not null or {{type, message}}"
        return None if record.get("metrics") is None else "record.metrics is set beside an error"
    for key in ("log_name", "ticks_sha1"):
        if not isinstance(record.get(key), str):
            return f"record.{key} is {record.get(key)!r}, not a string"
    fused = record.get("fused")
    if not isinstance(fused, list) or not all(isinstance(f, str) for f in fused):
        return f"record.fused is {fused!r}, not a list of source names"
    wall = record.get("wall_s")
    if isinstance(wall, bool) or not isinstance(wall, (int, float)):
        return f"record.wall_s is {wall!r}, not a number"
    metrics = record.get("metrics")
    if not isinstance(metrics, dict):
        return f"record.metrics is {type(metrics).__name__}, not a mapping"
    try:
        again = RunMetrics.from_dict(metrics).to_dict()
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        return f"record.metrics do not read back ({type(exc).__name__}: {exc})"
    differing = sorted(str(k) for k in set(again) | set(metrics) if again.get(k) != metrics.get(k))
    if differing:
        return f"record.metrics.{differing[0]} is {metrics.get(differing[0])!r}, not what the metrics hold"
    return None


def read_cell(out_dir: str | Path, cell: Cell) -> dict[str, Any] | None:
    """The stored record of a cell, or None when it is missing or cannot be read as this cell's record.

    A file that is there but unusable (cut short, garbage, another cell's, a record of the wrong
    shape or with a metric that is not a number) is logged as a warning naming it: the cell is recomputed.
    """
    path = cells_dir(out_dir) / f"{cell.id}.json"
    if not path.exists():
        return None
    try:
        doc = read_json(path)
    except LocbenchError as exc:
        logger.warning("%s; recomputing the cell", exc)
        return None
    if not isinstance(doc, dict) or doc.get("cell_id") != cell.id or doc.get("description") != cell.description:
        logger.warning("%s: not the stored record of cell %s (its id or description differs); recomputing the cell",
                       path, cell.id)
        return None
    problem = record_problem(cell, doc.get("record"))
    if problem:
        logger.warning("%s: not a usable cell record (%s); recomputing the cell", path, problem)
        return None
    return doc["record"]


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
              progress: Progress | None = None) -> SweepResult:
    """Expand the grid and run the cells not yet stored under out_dir/cells (each stored as it finishes).

    ``compare.report.sweep.write_sweep_results`` then writes results.json,
    results.deterministic.json, summary.md and figures/.

    executor: ``LocalExecutor`` (default, 1 worker) or ``DaskExecutor``.
    progress(done, total, label) is called as cells finish (stored cells count
    as done at the start). Returns a SweepResult; failing cells are in
    ``failures`` (the function does not raise for them).
    """
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    executor = executor or LocalExecutor(1)
    out = make_dir(out_dir)
    real_folder(out, "cells")  # the cells are written one by one: never through a link out of the folder
    cells = expand(spec)
    t0 = time.perf_counter()
    records, computed = run_cells(cells, out, executor, retry_failed=retry_failed, progress=progress)
    meta = run_metadata()
    meta.update(sweep=spec.name, source=spec.source, cells=len(cells), computed=len(computed),
                elapsed_s=time.perf_counter() - t0, **executor.describe())
    return SweepResult(spec, cells, records, computed, out, meta)


def run_cells(cells: Sequence[Cell], out_dir: str | Path, executor=None, *, retry_failed: bool = True,
              progress: Progress | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """Run the cells not yet stored under out_dir/cells (each stored as it finishes): (every cell's record in
    cell order, the IDs computed now). The machinery of ``run_sweep``, for any list of cells (a benchmark
    suite's); cells' ``index`` must be their position in ``cells``."""
    executor = executor or LocalExecutor(1)
    out = make_dir(out_dir)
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
    computed = []
    for i, result in executor.map_unordered(_run_cell_task, [dict(c.description) for c in todo]):
        cell = todo[i]
        if isinstance(result, BaseException):
            result = {**_empty_record(cell.description),
                      "error": {"type": type(result).__name__, "message": str(result)}}
        result = _sanitize(result)
        write_cell(out, cell, result)
        records[cell.index] = result
        computed.append(cell.id)
        done += 1
        if progress is not None:
            progress(done, len(cells), cell.label)
    return [r for r in records if r is not None], computed
