"""Scenarios: declarative changes to a log (outages, disabled sources, faults).

A ``Scenario`` is declared in YAML under ``configs/scenarios/`` and applied to
a ``compare.log.Log`` as a pure function: ``scenario.apply(log)`` returns a
NEW log and never changes its input. Operations are applied in the order they
are listed. Example::

    name: e3_total_outage
    experiment: E3              # optional tag, E1..E4 (paper Section VI)
    description: free text      # optional
    seed: 0                     # optional, default 0: every random op is seeded
    withheld: []                # optional: sources removed from the input, kept as reference
    robot:                      # optional: robot-config settings the scenario needs
      estimator: {initial_heading: prior}
      sources: {gnss: {gate_probability: 0.999}}
    operations:
      - outage: {sources: [gnss, map_pose], start_s: 220.0, duration_s: 130.0}

``robot`` holds the settings a scenario cannot express as a change to the log
(a start with no heading prior, gates on): keys of the robot config's
``estimator`` section and of its sources (by their configured names), in the
configs/robots/*.yaml layout, laid over the robot config of each run by
``configure(robot_config)``, which ``compare.harness.case.run_case`` (the
one path of run, compare, paper, sweep) calls, so every estimator sees them. Without ``robot`` the config is used as
it is.

Times (``start_s``) are seconds from the ORIGINAL log's ``t_start`` (the log
given to ``apply``). Outage windows are closed: an outage ``[t0, t1]`` with
``t1 = t0 + duration`` removes the samples with ``t0 <= t <= t1``, so the
runner's tick at (or just before) t1 has received no absolute fix yet and the
drift measured there is the open-loop drift. Multipath windows are half-open.

The operations (outage, disable, add_noise, scale_covariance, multipath,
latency, delay, drop) are described in ``compare.scenarios.operations``.

``withheld`` sources are removed from the estimator's input before the
operations run (an operation may not name them); ``reference_sources(log)``
returns them unchanged from the original log, to score against (as the
paper does in E1). ``outage_windows(log)`` gives the absolute windows in
which every absolute source (kinds gnss and pose) still in the input is out;
``source_outage_windows(log)`` the windows of each source.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.config import builtin_config, configs_dir, load_yaml, plain, robot_config_mapping
from compare.log import Log, SourceSeries
from compare.scenarios.operations import ABSOLUTE_KINDS, Operation, OperationContext, Outage, Window, check_sources, parse_operation
from compare.scenarios.validation import expect_keys, expect_mapping, expect_names
from fusion.config import RobotConfig
from fusion.errors import ConfigError

logger = logging.getLogger(__name__)

#: Experiment tags of the paper's validation (Section VI) and the ablation.
EXPERIMENTS: tuple[str, ...] = ("E1", "E2", "E3", "E4")


def _is_instance(v: Any) -> bool:
    """v is a dataclass instance (an operation's parameter of several fields), not a dataclass."""
    return dataclasses.is_dataclass(v) and not isinstance(v, type)


def _as_dict(v: Any) -> dict[str, Any]:
    return dataclasses.asdict(v)


def _merge(windows: Iterable[Window]) -> list[Window]:
    """Sorted union of windows (empty ones dropped)."""
    out: list[list[float]] = []
    for t0, t1 in sorted(w for w in windows if w[1] > w[0]):
        if out and t0 <= out[-1][1]:
            out[-1][1] = max(out[-1][1], t1)
        else:
            out.append([t0, t1])
    return [(a, b) for a, b in out]


def _intersect(a: list[Window], b: list[Window]) -> list[Window]:
    out: list[Window] = []
    i = j = 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if hi > lo:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


@dataclass(frozen=True)
class Scenario:
    """A named list of operations applied in order, plus withheld reference sources."""

    name: str
    operations: tuple[Operation, ...] = ()
    withheld: tuple[str, ...] = ()
    experiment: str | None = None
    description: str = ""
    seed: int = 0
    source_file: str | None = field(default=None, compare=False)
    robot: dict[str, Any] = field(default_factory=dict, hash=False)

    def configure(self, robot_config: RobotConfig) -> RobotConfig:
        """The robot config with this scenario's ``robot`` settings laid over it (the same object without any).

        ConfigError naming the scenario and the key when a setting does not fit
        the robot (an unknown source, a wrong value).
        """
        if not self.robot:
            return robot_config
        where = f"scenario {self.source_file or self.name}: robot"
        data = robot_config_mapping(robot_config)
        for section, values in self.robot.items():
            if section == "sources":
                for source, settings in values.items():
                    if source not in data["sources"]:
                        raise ConfigError(f"{where}.sources.{source}: robot config {robot_config.name} has no source "
                                          f"{source!r} (it has {', '.join(data['sources'])})")
                    data["sources"][source].update(settings)
            else:
                data[section].update(values)
        return RobotConfig.from_mapping(data, where=f"{where} (over robot config {robot_config.name})")

    def apply(self, log: Log) -> Log:
        """The estimator's input: withheld sources removed, then every operation in order.

        Returns a new Log (the input is not changed); its metadata gains
        ``scenario`` (the name), ``withheld`` (names) and ``t_origin`` (the
        original log's t_start, the origin of the scenario's times).
        """
        check_sources(log, self.withheld, "withheld")
        t_origin, t_end = log.t_start, log.t_end
        out = log.with_sources({n: s for n, s in log.sources.items() if n not in self.withheld})
        for i, op in enumerate(self.operations):
            out = op.apply(out, OperationContext(t_origin, t_end, np.random.default_rng([self.seed, i])))
        metadata = dict(log.metadata)
        metadata.update(scenario=self.name, withheld=list(self.withheld), t_origin=t_origin)
        return replace(out, metadata=metadata)

    def reference_sources(self, log: Log) -> dict[str, SourceSeries]:
        """The withheld sources of the ORIGINAL log, unchanged, to score against."""
        check_sources(log, self.withheld, "withheld")
        return {n: log.sources[n] for n in self.withheld}

    def source_outage_windows(self, log: Log) -> dict[str, list[Window]]:
        """Absolute outage windows (t0, t1) per input source, merged and clipped to the log.

        ``log`` is the ORIGINAL log (as given to ``apply``); withheld sources are
        not listed (they are not input at all); a disabled source is out over
        the whole log. Dropped messages, latency and delay are not outages.
        """
        check_sources(log, self.withheld, "withheld")
        t_origin, t_end = log.t_start, log.t_end
        per: dict[str, list[Window]] = {n: [] for n in log.sources if n not in self.withheld}
        for op in self.operations:
            check_sources(log, op.sources, op.op)
            for name, windows in op.outages(t_origin, t_end).items():
                per[name].extend(windows)
        return {n: _merge((max(a, t_origin), min(b, t_end)) for a, b in w) for n, w in per.items()}

    def outage_windows(self, log: Log) -> list[Window]:
        """Absolute windows (t0, t1) in which ALL absolute sources (gnss, pose) of the input are out.

        ``log`` is the ORIGINAL log. A source of an absolute kind that is empty
        in the original log is ignored; with no absolute source in the input
        at all, the whole log is one window.
        """
        per = self.source_outage_windows(log)
        absolute = [n for n in per if log.sources[n].kind in ABSOLUTE_KINDS and len(log.sources[n])]
        if not absolute:
            return [(log.t_start, log.t_end)]
        windows = per[absolute[0]]
        for name in absolute[1:]:
            windows = _intersect(windows, per[name])
        return windows

    def to_mapping(self) -> dict[str, Any]:
        """The scenario in the configs/scenarios/*.yaml layout (all operation parameters explicit; loadable again)."""
        ops = []
        for op in self.operations:
            params = {f.name: getattr(op, f.name) for f in dataclasses.fields(op)}
            params = {k: (_as_dict(v) if _is_instance(v) else [_as_dict(j) if _is_instance(j) else j for j in v]
                          if isinstance(v, tuple) and v and _is_instance(v[0]) else v)
                      for k, v in params.items()}
            if params.get("jumps") == ():
                params.pop("jumps")
            ops.append({op.op: plain(params)})
        out = {"name": self.name, "description": self.description, "seed": self.seed,
               "withheld": list(self.withheld), "operations": ops}
        if self.experiment is not None:
            out["experiment"] = self.experiment
        if self.robot:
            out["robot"] = copy.deepcopy(self.robot)
        return plain(out)

    @classmethod
    def from_mapping(cls, data: Any, where: str = "scenario") -> Scenario:
        """Validate and build from a mapping as read from YAML (see the module docstring)."""
        data = expect_mapping(data, where)
        expect_keys(data, {"name", "experiment", "description", "seed", "withheld", "operations", "robot"}, {"name"},
                    where)
        name = data["name"]
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{where}: name must be a non-empty string, got {name!r}")
        experiment = data.get("experiment")
        if experiment is not None and experiment not in EXPERIMENTS:
            raise ConfigError(f"{where}: experiment must be one of {', '.join(EXPERIMENTS)}, got {experiment!r}")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise ConfigError(f"{where}: description must be a string")
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{where}: seed must be a non-negative integer, got {seed!r}")
        withheld = expect_names(data.get("withheld", []), f"{where}: withheld", allow_empty=True)
        ops_data = data.get("operations", [])
        if ops_data is None:
            ops_data = []
        if not isinstance(ops_data, list):
            raise ConfigError(f"{where}: operations must be a list, got {type(ops_data).__name__}")
        operations = tuple(parse_operation(item, f"{where}: operations[{i}]") for i, item in enumerate(ops_data))
        for i, op in enumerate(operations):
            clash = sorted(set(op.sources) & set(withheld))
            if clash:
                raise ConfigError(f"{where}: operations[{i}].{op.op}.sources names withheld source(s) "
                                  f"{', '.join(clash)}; withheld sources are not input")
        robot = _robot_settings(data.get("robot", {}), where)
        return cls(name=name, operations=operations, withheld=withheld, experiment=experiment,
                   description=description, seed=seed, robot=robot)


def _robot_settings(value: Any, scenario_where: str) -> dict[str, Any]:
    """A scenario's ``robot`` settings: {estimator: {...}, sources: {name: {...}}}, shape-checked here and
    value-checked against each robot config by ``Scenario.configure``."""
    where = f"{scenario_where}: robot"
    value = expect_mapping({} if value is None else value, where)
    expect_keys(value, {"estimator", "sources"}, set(), where)
    out: dict[str, Any] = {}
    if "estimator" in value:
        out["estimator"] = dict(expect_mapping(value["estimator"], f"{where}.estimator"))
    if "sources" in value:
        sources = expect_mapping(value["sources"], f"{where}.sources")
        out["sources"] = {str(n): dict(expect_mapping(v, f"{where}.sources.{n}")) for n, v in sources.items()}
        for name, settings in out["sources"].items():
            if "kind" in settings:
                raise ConfigError(f"{where}.sources.{name}.kind: a scenario may tune a source, not change its kind")
    if "estimator" in out:  # estimator settings do not depend on the robot: check them now, not mid-comparison
        from compare.io.config import load_robot_config

        Scenario("check", robot={"estimator": out["estimator"]}, source_file=scenario_where).configure(
            load_robot_config())
    return out


def load_scenario(path: str | Path) -> Scenario:
    """Load and strictly validate a scenario YAML file; errors name the file and key."""
    path = Path(path)
    scenario = Scenario.from_mapping(load_yaml(path), where=str(path))
    return replace(scenario, source_file=str(path))


def builtin_scenario(name: str) -> Scenario:
    """A scenario from configs/scenarios/<name>.yaml, e.g. builtin_scenario('e3_total_outage')."""
    return load_scenario(builtin_config("scenarios", f"{name}.yaml"))


def builtin_scenario_names() -> list[str]:
    """Names (file stems) of the built-in scenarios."""
    return sorted(p.stem for p in (configs_dir() / "scenarios").glob("*.yaml"))


NOMINAL = Scenario(name="nominal")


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
class OutageSpec:
    """One ``SOURCE:T0:T1`` outage (e.g. ``locbench run --outage``): SOURCE out from T0 to T1 s after the log start."""

    source: str
    t0_s: float
    t1_s: float

    @classmethod
    def parse(cls, text: str) -> OutageSpec:
        """ConfigError naming ``--outage`` unless text is SOURCE:T0:T1 with 0 <= T0 < T1."""
        parts = text.split(":")
        if len(parts) != 3:
            raise ConfigError(f"--outage {text!r}: expected SOURCE:T0:T1 (seconds from the log start)")
        try:
            t0, t1 = float(parts[1]), float(parts[2])
        except ValueError:
            raise ConfigError(f"--outage {text!r}: T0 and T1 must be numbers of seconds") from None
        if not 0 <= t0 < t1:
            raise ConfigError(f"--outage {text!r}: need 0 <= T0 < T1")
        return cls(parts[0], t0, t1)


def check_outages(outages: Sequence[OutageSpec], log: Log) -> None:
    """Each outage against the log it is applied to: ConfigError when it starts after the log ends (it would
    withhold nothing), a warning with both spans when the log ends inside it."""
    for o in outages:
        text = f"--outage {o.source}:{o.t0_s:g}:{o.t1_s:g}"
        if o.t0_s >= log.duration_s:
            raise ConfigError(f"{text}: starts after the log ends (log {log.name!r} spans 0:{log.duration_s:.1f} s "
                              f"from its start); it would withhold nothing")
        if o.t1_s > log.duration_s:
            logger.warning("%s: log %r ends at %.1f s; the outage covers %g:%.1f s", text, log.name,
                           log.duration_s, o.t0_s, log.duration_s)


def outage_scenario(outages: Sequence[OutageSpec], base: Scenario | None = None) -> Scenario:
    """A scenario: base's operations (if any), then one Outage per spec."""
    operations = list(base.operations) if base else []
    operations += [Outage(sources=(o.source,), start_s=o.t0_s, duration_s=o.t1_s - o.t0_s) for o in outages]
    name = base.name if base else ("outage" if outages else "nominal")
    return Scenario(name=name, operations=tuple(operations), withheld=base.withheld if base else (),
                    experiment=base.experiment if base else None, description=base.description if base else "",
                    seed=base.seed if base else 0, robot=base.robot if base else {},
                    source_file=base.source_file if base else None)
