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
    operations:
      - outage: {sources: [gnss, map_pose], start_s: 220.0, duration_s: 130.0}

Times (``start_s``) are seconds from the ORIGINAL log's ``t_start`` (the log
given to ``apply``). Outage windows are closed: an outage ``[t0, t1]`` with
``t1 = t0 + duration`` removes the samples with ``t0 <= t <= t1``, so the
runner's tick at (or just before) t1 has received no absolute fix yet and the
drift measured there is the open-loop drift. Multipath windows are half-open.

Operations (each takes ``source: name`` or ``sources: [names]``):

``outage``            {start_s, duration_s}: remove the samples in the closed window.
``disable``           {}: remove every sample of the source (the series stays, empty).
``add_noise``         {sigma: s or [s1, ..., sm]}: add zero-mean Gaussian noise of
                      standard deviation sigma per component, in the source's units.
                      The per-sample covariance is NOT changed (the estimator is not
                      told); to make the total sigma k times a configured sigma0, give
                      ``sigma = sigma0 * sqrt(k**2 - 1)`` (see ``added_sigma_for_scale``).
``scale_covariance``  {factor, sigma (optional)}: multiply the per-sample covariance
                      by factor; a source without per-sample covariance needs
                      ``sigma`` (its base standard deviations) to build one.
``multipath``         {jumps: [{start_s, duration_s, offset_m: [dx, dy]}],
                      random: {count, duration_s, magnitude_m: m or [min, max]}}:
                      add position offsets (components 0, 1) of gnss/pose sources
                      in the windows; random jumps get uniform start times within
                      the source's span and a uniform direction.
``latency``           {delay_s, jitter_s (default 0)}: stamps += delay + U[0, jitter);
                      samples are re-sorted by their new stamps (jitter can reorder).
``drop``              {fraction}: drop each sample with that probability.

Randomness: operation number i draws from ``numpy.random.default_rng([seed, i])``,
so the result is deterministic and adding an operation does not change the
draws of the others.

``withheld`` sources are removed from the estimator's input before the
operations run (an operation may not name them); ``reference_sources(log)``
returns them unchanged from the original log, to score against (as the
paper does in E1). ``outage_windows(log)`` gives the absolute windows in
which every absolute source (kinds gnss and pose) still in the input is out;
``source_outage_windows(log)`` the windows of each source.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from compare.io.config import builtin_config, configs_dir, load_yaml
from compare.log import Log, SourceSeries
from fusion.errors import ConfigError, LogError

#: Source kinds that observe the absolute position (their loss is an outage).
ABSOLUTE_KINDS: tuple[str, ...] = ("gnss", "pose")
#: Experiment tags of the paper's validation (Section VI) and the ablation.
EXPERIMENTS: tuple[str, ...] = ("E1", "E2", "E3", "E4")

Window = tuple[float, float]


def added_sigma_for_scale(base_sigma, k: float) -> np.ndarray:
    """Sigma of the extra noise that makes the total sigma k times base_sigma (k >= 1)."""
    if not k >= 1.0:
        raise ConfigError(f"noise scale k must be >= 1, got {k!r}")
    return np.asarray(base_sigma, dtype=float) * math.sqrt(k * k - 1.0)


@dataclass(frozen=True)
class _Context:
    """What an operation may use besides the log: the time origin, the log end, its RNG."""

    t_origin: float
    t_end: float
    rng: np.random.Generator


def _check_sources(log: Log, names: Iterable[str], op: str) -> None:
    for name in names:
        if name not in log.sources:
            raise LogError(f"scenario operation {op!r}: log {log.name!r} has no source {name!r}; "
                           f"it has {', '.join(log.sources)}")


def _replace_series(log: Log, changed: Mapping[str, SourceSeries]) -> Log:
    sources = dict(log.sources)
    sources.update(changed)
    return log.with_sources(sources)


def _half_open(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (t >= t0) & (t < t1)


@dataclass(frozen=True)
class Operation:
    """Base class: one change to a log. Subclasses set ``op`` and implement ``_apply``."""

    op: ClassVar[str] = ""
    sources: tuple[str, ...] = ()

    def apply(self, log: Log, ctx: _Context) -> Log:
        _check_sources(log, self.sources, self.op)
        return self._apply(log, ctx)

    def _apply(self, log: Log, ctx: _Context) -> Log:  # pragma: no cover - abstract
        raise NotImplementedError

    def outages(self, t_origin: float, t_end: float) -> dict[str, list[Window]]:
        """Absolute windows in which this operation takes each source out (none by default)."""
        return {}


@dataclass(frozen=True)
class Outage(Operation):
    """Remove the samples with t_origin + start_s <= t <= t_origin + start_s + duration_s."""

    start_s: float = 0.0
    duration_s: float = 0.0
    op: ClassVar[str] = "outage"

    def window(self, t_origin: float) -> Window:
        t0 = t_origin + self.start_s
        return t0, t0 + self.duration_s

    def _apply(self, log: Log, ctx: _Context) -> Log:
        t0, t1 = self.window(ctx.t_origin)
        return _replace_series(log, {n: log.sources[n].select(~((log.sources[n].t >= t0) & (log.sources[n].t <= t1)))
                                     for n in self.sources})

    def outages(self, t_origin: float, t_end: float) -> dict[str, list[Window]]:
        return {n: [self.window(t_origin)] for n in self.sources}


@dataclass(frozen=True)
class Disable(Operation):
    """Remove every sample of the sources (the series stay in the log, empty)."""

    op: ClassVar[str] = "disable"

    def _apply(self, log: Log, ctx: _Context) -> Log:
        return _replace_series(log, {n: log.sources[n].select(np.zeros(len(log.sources[n]), dtype=bool))
                                     for n in self.sources})

    def outages(self, t_origin: float, t_end: float) -> dict[str, list[Window]]:
        return {n: [(t_origin, t_end)] for n in self.sources}


@dataclass(frozen=True)
class AddNoise(Operation):
    """Add zero-mean Gaussian noise, sigma (m,) or scalar per component; covariance unchanged."""

    sigma: tuple[float, ...] = ()
    op: ClassVar[str] = "add_noise"

    def _apply(self, log: Log, ctx: _Context) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            sigma = _broadcast_sigma(self.sigma, series, self.op)
            noise = ctx.rng.standard_normal(series.z.shape) * sigma
            changed[name] = replace(series, z=series.z + noise)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class ScaleCovariance(Operation):
    """Multiply the per-sample covariance by factor (built from sigma when the source has none)."""

    factor: float = 1.0
    sigma: tuple[float, ...] | None = None
    op: ClassVar[str] = "scale_covariance"

    def _apply(self, log: Log, ctx: _Context) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            if series.cov is not None:
                cov = series.cov * self.factor
            elif self.sigma is not None:
                sigma = _broadcast_sigma(self.sigma, series, self.op)
                cov = np.broadcast_to(np.diag(sigma**2) * self.factor, (len(series), series.dim, series.dim)).copy()
            else:
                raise LogError(f"scenario operation 'scale_covariance': source {name!r} has no per-sample "
                               "covariance; give sigma (its configured standard deviations)")
            changed[name] = replace(series, cov=cov)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class Jump:
    """One multipath jump: offset_m (dx, dy) [m] during [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float
    offset_m: tuple[float, float]


@dataclass(frozen=True)
class RandomJumps:
    """count jumps of duration_s, magnitudes uniform in magnitude_m = (min, max) [m]."""

    count: int
    duration_s: float
    magnitude_m: tuple[float, float]


@dataclass(frozen=True)
class Multipath(Operation):
    """GNSS multipath: position offsets of several metres for a few seconds."""

    jumps: tuple[Jump, ...] = ()
    random: RandomJumps | None = None
    op: ClassVar[str] = "multipath"

    def drawn_jumps(self, series: SourceSeries, ctx: _Context) -> list[tuple[float, float, np.ndarray]]:
        """Absolute (t0, t1, offset) of every jump, the random ones drawn from ctx.rng."""
        out = [(ctx.t_origin + j.start_s, ctx.t_origin + j.start_s + j.duration_s, np.asarray(j.offset_m))
               for j in self.jumps]
        if self.random is not None and self.random.count and len(series):
            r = self.random
            lo, hi = float(series.t[0]), max(float(series.t[0]), float(series.t[-1]) - r.duration_s)
            starts = ctx.rng.uniform(lo, hi, r.count)
            angles = ctx.rng.uniform(-math.pi, math.pi, r.count)
            mags = ctx.rng.uniform(r.magnitude_m[0], r.magnitude_m[1], r.count)
            for t0, a, m in zip(starts, angles, mags):
                out.append((float(t0), float(t0) + r.duration_s, m * np.array([math.cos(a), math.sin(a)])))
        return out

    def _apply(self, log: Log, ctx: _Context) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            if series.kind not in ABSOLUTE_KINDS:
                raise LogError(f"scenario operation 'multipath': source {name!r} is of kind {series.kind!r}; "
                               f"multipath applies to {', '.join(ABSOLUTE_KINDS)} sources")
            z = series.z.copy()
            for t0, t1, offset in self.drawn_jumps(series, ctx):
                z[_half_open(series.t, t0, t1), :2] += offset
            changed[name] = replace(series, z=z)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class Latency(Operation):
    """Shift stamps by delay_s plus uniform jitter in [0, jitter_s); re-sort."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    op: ClassVar[str] = "latency"

    def _apply(self, log: Log, ctx: _Context) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            t = series.t + self.delay_s
            if self.jitter_s > 0:
                t = t + ctx.rng.uniform(0.0, self.jitter_s, t.shape)
            order = np.argsort(t, kind="stable")
            t = t[order]
            keep = np.concatenate([[True], np.diff(t) > 0]) if t.size else np.zeros(0, dtype=bool)
            order = order[keep]
            changed[name] = replace(series, t=t[keep], z=series.z[order],
                                    cov=None if series.cov is None else series.cov[order])
        return _replace_series(log, changed)


@dataclass(frozen=True)
class DropMessages(Operation):
    """Drop each sample independently with probability fraction."""

    fraction: float = 0.0
    op: ClassVar[str] = "drop"

    def _apply(self, log: Log, ctx: _Context) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            changed[name] = series.select(ctx.rng.random(len(series)) >= self.fraction)
        return _replace_series(log, changed)


def _broadcast_sigma(sigma: Sequence[float], series: SourceSeries, op: str) -> np.ndarray:
    s = np.asarray(sigma, dtype=float)
    if s.size == 1:
        return np.full(series.dim, float(s.reshape(-1)[0]))
    if s.shape != (series.dim,):
        raise LogError(f"scenario operation {op!r}: source {series.name!r} has {series.dim} components "
                       f"but sigma has {s.size}")
    return s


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

    def apply(self, log: Log) -> Log:
        """The estimator's input: withheld sources removed, then every operation in order.

        Returns a new Log (the input is not changed); its metadata gains
        ``scenario`` (the name), ``withheld`` (names) and ``t_origin`` (the
        original log's t_start, the origin of the scenario's times).
        """
        _check_sources(log, self.withheld, "withheld")
        t_origin, t_end = log.t_start, log.t_end
        out = log.with_sources({n: s for n, s in log.sources.items() if n not in self.withheld})
        for i, op in enumerate(self.operations):
            out = op.apply(out, _Context(t_origin, t_end, np.random.default_rng([self.seed, i])))
        metadata = dict(log.metadata)
        metadata.update(scenario=self.name, withheld=list(self.withheld), t_origin=t_origin)
        return replace(out, metadata=metadata)

    def reference_sources(self, log: Log) -> dict[str, SourceSeries]:
        """The withheld sources of the ORIGINAL log, unchanged, to score against."""
        _check_sources(log, self.withheld, "withheld")
        return {n: log.sources[n] for n in self.withheld}

    def source_outage_windows(self, log: Log) -> dict[str, list[Window]]:
        """Absolute outage windows (t0, t1) per input source, merged and clipped to the log.

        ``log`` is the ORIGINAL log (as given to ``apply``); withheld sources are
        not listed (they are not input at all); a disabled source is out over
        the whole log. Dropped messages and latency are not outages.
        """
        _check_sources(log, self.withheld, "withheld")
        t_origin, t_end = log.t_start, log.t_end
        per: dict[str, list[Window]] = {n: [] for n in log.sources if n not in self.withheld}
        for op in self.operations:
            _check_sources(log, op.sources, op.op)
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

    @classmethod
    def from_mapping(cls, data: Any, where: str = "scenario") -> Scenario:
        """Validate and build from a mapping as read from YAML (see the module docstring)."""
        data = _mapping(data, where)
        _keys(data, {"name", "experiment", "description", "seed", "withheld", "operations"}, {"name"}, where)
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
        withheld = _names(data.get("withheld", []), f"{where}: withheld", allow_empty=True)
        ops_data = data.get("operations", [])
        if ops_data is None:
            ops_data = []
        if not isinstance(ops_data, list):
            raise ConfigError(f"{where}: operations must be a list, got {type(ops_data).__name__}")
        operations = tuple(_operation(item, f"{where}: operations[{i}]") for i, item in enumerate(ops_data))
        for i, op in enumerate(operations):
            clash = sorted(set(op.sources) & set(withheld))
            if clash:
                raise ConfigError(f"{where}: operations[{i}].{op.op}.sources names withheld source(s) "
                                  f"{', '.join(clash)}; withheld sources are not input")
        return cls(name=name, operations=operations, withheld=withheld, experiment=experiment,
                   description=description, seed=seed)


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


# ---------------------------------------------------------------------------
# validation helpers


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {type(value).__name__}")
    return value


def _keys(data: Mapping[str, Any], allowed: set[str], required: set[str], where: str) -> None:
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(data))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {', '.join(missing)}")


def _number(value: Any, where: str, *, minimum: float | None = None, strict: bool = False,
            maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    value = float(value)
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ConfigError(f"{where} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where} must be <= {maximum:g}, got {value!r}")
    return value


def _numbers(value: Any, where: str, *, minimum: float | None = None, length: int | None = None) -> tuple[float, ...]:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(f"{where} must not be empty")
    if length is not None and len(items) != length:
        raise ConfigError(f"{where} must hold {length} numbers, got {len(items)}")
    return tuple(_number(v, f"{where}[{i}]" if isinstance(value, list) else where, minimum=minimum)
                 for i, v in enumerate(items))


def _names(value: Any, where: str, allow_empty: bool = False) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(v, str) and v for v in items):
        raise ConfigError(f"{where} must be a source name or a list of source names, got {value!r}")
    if not items and not allow_empty:
        raise ConfigError(f"{where} must name at least one source")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where} names a source twice: {items!r}")
    return tuple(items)


def _op_sources(params: Mapping[str, Any], where: str) -> tuple[str, ...]:
    if ("source" in params) == ("sources" in params):
        raise ConfigError(f"{where}: give exactly one of source or sources")
    key = "source" if "source" in params else "sources"
    return _names(params[key], f"{where}.{key}")


def _operation(item: Any, where: str) -> Operation:
    item = _mapping(item, where)
    if len(item) != 1:
        raise ConfigError(f"{where} must be a mapping with exactly one operation name, got keys {list(item)!r}")
    (op_name, params), = item.items()
    if op_name not in _PARSERS:
        raise ConfigError(f"{where}: unknown operation {op_name!r}; known: {', '.join(_PARSERS)}")
    where = f"{where}.{op_name}"
    params = _mapping({} if params is None else params, where)
    allowed, required, build = _PARSERS[op_name]
    _keys(params, allowed | {"source", "sources"}, required, where)
    return build(_op_sources(params, where), params, where)


def _parse_outage(sources, p, where) -> Operation:
    return Outage(sources, start_s=_number(p["start_s"], f"{where}.start_s", minimum=0.0),
                  duration_s=_number(p["duration_s"], f"{where}.duration_s", minimum=0.0))


def _parse_disable(sources, p, where) -> Operation:
    return Disable(sources)


def _parse_add_noise(sources, p, where) -> Operation:
    return AddNoise(sources, sigma=_numbers(p["sigma"], f"{where}.sigma", minimum=0.0))


def _parse_scale_covariance(sources, p, where) -> Operation:
    factor = _number(p["factor"], f"{where}.factor", minimum=0.0, strict=True)
    sigma = _numbers(p["sigma"], f"{where}.sigma", minimum=0.0) if "sigma" in p else None
    return ScaleCovariance(sources, factor=factor, sigma=sigma)


def _parse_multipath(sources, p, where) -> Operation:
    jumps_data = p.get("jumps", [])
    if not isinstance(jumps_data, list):
        raise ConfigError(f"{where}.jumps must be a list")
    jumps = []
    for i, j in enumerate(jumps_data):
        w = f"{where}.jumps[{i}]"
        j = _mapping(j, w)
        _keys(j, {"start_s", "duration_s", "offset_m"}, {"start_s", "duration_s", "offset_m"}, w)
        offset = _numbers(j["offset_m"], f"{w}.offset_m", length=2)
        jumps.append(Jump(_number(j["start_s"], f"{w}.start_s", minimum=0.0),
                          _number(j["duration_s"], f"{w}.duration_s", minimum=0.0), (offset[0], offset[1])))
    random = None
    if "random" in p:
        w = f"{where}.random"
        r = _mapping(p["random"], w)
        _keys(r, {"count", "duration_s", "magnitude_m"}, {"count", "duration_s", "magnitude_m"}, w)
        count = r["count"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ConfigError(f"{w}.count must be a non-negative integer, got {count!r}")
        mags = _numbers(r["magnitude_m"], f"{w}.magnitude_m", minimum=0.0)
        if len(mags) > 2:
            raise ConfigError(f"{w}.magnitude_m must be a number or [min, max]")
        lo, hi = (mags[0], mags[0]) if len(mags) == 1 else mags
        if hi < lo:
            raise ConfigError(f"{w}.magnitude_m: max {hi} is below min {lo}")
        random = RandomJumps(count, _number(r["duration_s"], f"{w}.duration_s", minimum=0.0), (lo, hi))
    if not jumps and random is None:
        raise ConfigError(f"{where}: give jumps and/or random")
    return Multipath(sources, jumps=tuple(jumps), random=random)


def _parse_latency(sources, p, where) -> Operation:
    return Latency(sources, delay_s=_number(p["delay_s"], f"{where}.delay_s", minimum=0.0),
                   jitter_s=_number(p.get("jitter_s", 0.0), f"{where}.jitter_s", minimum=0.0))


def _parse_drop(sources, p, where) -> Operation:
    return DropMessages(sources, fraction=_number(p["fraction"], f"{where}.fraction", minimum=0.0, maximum=1.0))


_PARSERS = {
    "outage": ({"start_s", "duration_s"}, {"start_s", "duration_s"}, _parse_outage),
    "disable": (set(), set(), _parse_disable),
    "add_noise": ({"sigma"}, {"sigma"}, _parse_add_noise),
    "scale_covariance": ({"factor", "sigma"}, {"factor"}, _parse_scale_covariance),
    "multipath": ({"jumps", "random"}, set(), _parse_multipath),
    "latency": ({"delay_s", "jitter_s"}, {"delay_s"}, _parse_latency),
    "drop": ({"fraction"}, {"fraction"}, _parse_drop),
}
