"""Scenario operations: each one change to a log, and its YAML form.

Operations (each takes ``source: name`` or ``sources: [names]``):

``outage``            {start_s, duration_s}: remove the samples in the closed window.
``disable``           {}: remove every sample of the source (the series stays, empty).
``add_noise``         {sigma: s or [s1, ..., sm], start_s, duration_s (optional)}: add
                      zero-mean Gaussian noise of standard deviation sigma per
                      component, in the source's units (only in the half-open window
                      [start_s, start_s + duration_s) when either is given).
                      The per-sample covariance is NOT changed (the estimator is not
                      told); to make the total sigma k times a configured sigma0, give
                      ``sigma = sigma0 * sqrt(k**2 - 1)`` (see ``added_sigma_for_scale``).
``scale_covariance``  {factor, sigma, start_s, duration_s (optional)}: multiply the
                      per-sample covariance by factor (in the window only, when given);
                      a source without per-sample covariance needs ``sigma`` (its base
                      standard deviations) to build one.
``multipath``         {jumps: [{start_s, duration_s, offset_m: [dx, dy]}],
                      random: {count, duration_s, magnitude_m: m or [min, max]}}:
                      add position offsets (components 0, 1) of gnss/pose sources
                      in the windows; random jumps get uniform start times within
                      the source's span and a uniform direction.
``latency``           {delay_s, jitter_s (default 0)}: stamps += delay + U[0, jitter);
                      samples are re-sorted by their new stamps (jitter can reorder);
                      arrival times already set move with their stamps.
``delay``             {delay_s, jitter_s (default 0)}: ARRIVAL times += delay + U[0, jitter);
                      stamps stay true (a transport delay: the sample reaches the
                      estimator late). Unlike ``latency``, which moves the stamps.
                      Jitter can reorder arrivals; ticks deliver by arrival and
                      estimators place samples by stamp.
``drop``              {fraction}: drop each sample with that probability.

Randomness: operation number i draws from ``numpy.random.default_rng([seed, i])``,
so the result is deterministic and adding an operation does not change the
draws of the others.

Adding an operation is adding one ``Operation`` subclass here (its ``_apply``,
and ``outages`` if it takes sources out) and its parser in ``_PARSERS``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from compare.log import Log, SourceSeries
from compare.scenarios.validation import expect_keys, expect_mapping, expect_names, expect_number, expect_numbers
from fusion.errors import ConfigError, LogError

logger = logging.getLogger(__name__)

#: Source kinds that observe the absolute position (their loss is an outage).
ABSOLUTE_KINDS: tuple[str, ...] = ("gnss", "pose")

Window = tuple[float, float]


def added_sigma_for_scale(base_sigma, k: float) -> np.ndarray:
    """Sigma of the extra noise that makes the total sigma k times base_sigma (k >= 1)."""
    if not k >= 1.0:
        raise ConfigError(f"noise scale k must be >= 1, got {k!r}")
    return np.asarray(base_sigma, dtype=float) * math.sqrt(k * k - 1.0)


@dataclass(frozen=True)
class OperationContext:
    """What an operation may use besides the log: the time origin, the log end, its RNG."""

    t_origin: float
    t_end: float
    rng: np.random.Generator


def check_sources(log: Log, names: Iterable[str], op: str) -> None:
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


def _in_window(t: np.ndarray, start_s: float | None, duration_s: float | None, t_origin: float) -> np.ndarray | None:
    """Samples in the optional half-open window [t_origin + start_s, + duration_s), or None (no window: all)."""
    if start_s is None and duration_s is None:
        return None
    t0 = t_origin + (start_s or 0.0)
    return _half_open(t, t0, math.inf if duration_s is None else t0 + duration_s)


@dataclass(frozen=True)
class Operation:
    """Base class: one change to a log. Subclasses set ``op`` and implement ``_apply``."""

    op: ClassVar[str] = ""
    sources: tuple[str, ...] = ()

    def apply(self, log: Log, ctx: OperationContext) -> Log:
        check_sources(log, self.sources, self.op)
        return self._apply(log, ctx)

    def _apply(self, log: Log, ctx: OperationContext) -> Log:  # pragma: no cover - abstract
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

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        t0, t1 = self.window(ctx.t_origin)
        if t0 > ctx.t_end:  # a scenario written for a longer log: say so rather than run it as nominal
            logger.warning("scenario operation 'outage' of %s from %g s: log %r ends at %.1f s; it withholds "
                           "nothing", ", ".join(self.sources), self.start_s, log.name, ctx.t_end - ctx.t_origin)
        return _replace_series(log, {n: log.sources[n].select(~((log.sources[n].t >= t0) & (log.sources[n].t <= t1)))
                                     for n in self.sources})

    def outages(self, t_origin: float, t_end: float) -> dict[str, list[Window]]:
        return {n: [self.window(t_origin)] for n in self.sources}


@dataclass(frozen=True)
class Disable(Operation):
    """Remove every sample of the sources (the series stay in the log, empty)."""

    op: ClassVar[str] = "disable"

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        return _replace_series(log, {n: log.sources[n].select(np.zeros(len(log.sources[n]), dtype=bool))
                                     for n in self.sources})

    def outages(self, t_origin: float, t_end: float) -> dict[str, list[Window]]:
        return {n: [(t_origin, t_end)] for n in self.sources}


@dataclass(frozen=True)
class AddNoise(Operation):
    """Add zero-mean Gaussian noise, sigma (m,) or scalar per component; covariance unchanged."""

    sigma: tuple[float, ...] = ()
    start_s: float | None = None
    duration_s: float | None = None
    op: ClassVar[str] = "add_noise"

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            sigma = _broadcast_sigma(self.sigma, series, self.op)
            noise = ctx.rng.standard_normal(series.z.shape) * sigma
            inside = _in_window(series.t, self.start_s, self.duration_s, ctx.t_origin)
            if inside is not None:
                noise[~inside] = 0.0
            changed[name] = replace(series, z=series.z + noise)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class ScaleCovariance(Operation):
    """Multiply the per-sample covariance by factor (built from sigma when the source has none)."""

    factor: float = 1.0
    sigma: tuple[float, ...] | None = None
    start_s: float | None = None
    duration_s: float | None = None
    op: ClassVar[str] = "scale_covariance"

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            shape = (len(series), series.dim, series.dim)
            if series.cov is not None:
                base = series.cov
                cov = series.cov * self.factor
            elif self.sigma is not None:
                sigma = _broadcast_sigma(self.sigma, series, self.op)
                base = np.broadcast_to(np.diag(sigma**2), shape)
                cov = np.broadcast_to(np.diag(sigma**2) * self.factor, shape).copy()
            else:
                raise LogError(f"scenario operation 'scale_covariance': source {name!r} has no per-sample "
                               "covariance; give sigma (its configured standard deviations)")
            inside = _in_window(series.t, self.start_s, self.duration_s, ctx.t_origin)
            if inside is not None:
                cov[~inside] = base[~inside]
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

    def drawn_jumps(self, series: SourceSeries, ctx: OperationContext) -> list[tuple[float, float, np.ndarray]]:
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

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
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

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            t = series.t + self.delay_s
            jitter = ctx.rng.uniform(0.0, self.jitter_s, t.shape) if self.jitter_s > 0 else 0.0
            t = t + jitter
            order = np.argsort(t, kind="stable")
            t = t[order]
            keep = np.concatenate([[True], np.diff(t) > 0]) if t.size else np.zeros(0, dtype=bool)
            order = order[keep]
            # a sample stamped late was produced late: a set arrival moves with its stamp
            arrival = None if series.t_arrival_s is None else (series.t_arrival_s + self.delay_s + jitter)[order]
            changed[name] = replace(series, t=t[keep], z=series.z[order],
                                    cov=None if series.cov is None else series.cov[order], t_arrival_s=arrival)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class Delay(Operation):
    """Shift arrival times (not stamps) by delay_s plus uniform jitter in [0, jitter_s)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    op: ClassVar[str] = "delay"

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
        changed = {}
        for name in self.sources:
            series = log.sources[name]
            arrival = series.arrival + self.delay_s
            if self.jitter_s > 0:
                arrival = arrival + ctx.rng.uniform(0.0, self.jitter_s, arrival.shape)
            changed[name] = series.with_arrival(arrival)
        return _replace_series(log, changed)


@dataclass(frozen=True)
class DropMessages(Operation):
    """Drop each sample independently with probability fraction."""

    fraction: float = 0.0
    op: ClassVar[str] = "drop"

    def _apply(self, log: Log, ctx: OperationContext) -> Log:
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


# --------------------------------------------------------------------------- YAML


def _op_sources(params: Mapping[str, Any], where: str) -> tuple[str, ...]:
    if ("source" in params) == ("sources" in params):
        raise ConfigError(f"{where}: give exactly one of source or sources")
    key = "source" if "source" in params else "sources"
    return expect_names(params[key], f"{where}.{key}")


def parse_operation(item: Any, where: str) -> Operation:
    item = expect_mapping(item, where)
    if len(item) != 1:
        raise ConfigError(f"{where} must be a mapping with exactly one operation name, got keys {list(item)!r}")
    (op_name, params), = item.items()
    if op_name not in _PARSERS:
        raise ConfigError(f"{where}: unknown operation {op_name!r}; known: {', '.join(_PARSERS)}")
    where = f"{where}.{op_name}"
    params = expect_mapping({} if params is None else params, where)
    allowed, required, build = _PARSERS[op_name]
    expect_keys(params, allowed | {"source", "sources"}, required, where)
    return build(_op_sources(params, where), params, where)


def _parse_outage(sources, p, where) -> Operation:
    return Outage(sources, start_s=expect_number(p["start_s"], f"{where}.start_s", minimum=0.0),
                  duration_s=expect_number(p["duration_s"], f"{where}.duration_s", minimum=0.0))


def _parse_disable(sources, p, where) -> Operation:
    return Disable(sources)


def _parse_window(p, where) -> dict[str, float]:
    """The optional start_s / duration_s of an operation that may apply to a window only."""
    return {k: expect_number(p[k], f"{where}.{k}", minimum=0.0) for k in ("start_s", "duration_s") if k in p}


def _parse_add_noise(sources, p, where) -> Operation:
    return AddNoise(sources, sigma=expect_numbers(p["sigma"], f"{where}.sigma", minimum=0.0), **_parse_window(p, where))


def _parse_scale_covariance(sources, p, where) -> Operation:
    factor = expect_number(p["factor"], f"{where}.factor", minimum=0.0, strict=True)
    sigma = expect_numbers(p["sigma"], f"{where}.sigma", minimum=0.0) if "sigma" in p else None
    return ScaleCovariance(sources, factor=factor, sigma=sigma, **_parse_window(p, where))


def _parse_multipath(sources, p, where) -> Operation:
    jumps_data = p.get("jumps", [])
    if not isinstance(jumps_data, list):
        raise ConfigError(f"{where}.jumps must be a list")
    jumps = []
    for i, j in enumerate(jumps_data):
        w = f"{where}.jumps[{i}]"
        j = expect_mapping(j, w)
        expect_keys(j, {"start_s", "duration_s", "offset_m"}, {"start_s", "duration_s", "offset_m"}, w)
        offset = expect_numbers(j["offset_m"], f"{w}.offset_m", length=2)
        jumps.append(Jump(expect_number(j["start_s"], f"{w}.start_s", minimum=0.0),
                          expect_number(j["duration_s"], f"{w}.duration_s", minimum=0.0), (offset[0], offset[1])))
    random = None
    if "random" in p:
        w = f"{where}.random"
        r = expect_mapping(p["random"], w)
        expect_keys(r, {"count", "duration_s", "magnitude_m"}, {"count", "duration_s", "magnitude_m"}, w)
        count = r["count"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ConfigError(f"{w}.count must be a non-negative integer, got {count!r}")
        mags = expect_numbers(r["magnitude_m"], f"{w}.magnitude_m", minimum=0.0)
        if len(mags) > 2:
            raise ConfigError(f"{w}.magnitude_m must be a number or [min, max]")
        lo, hi = (mags[0], mags[0]) if len(mags) == 1 else mags
        if hi < lo:
            raise ConfigError(f"{w}.magnitude_m: max {hi} is below min {lo}")
        random = RandomJumps(count, expect_number(r["duration_s"], f"{w}.duration_s", minimum=0.0), (lo, hi))
    if not jumps and random is None:
        raise ConfigError(f"{where}: give jumps and/or random")
    return Multipath(sources, jumps=tuple(jumps), random=random)


def _parse_latency(sources, p, where) -> Operation:
    return Latency(sources, delay_s=expect_number(p["delay_s"], f"{where}.delay_s", minimum=0.0),
                   jitter_s=expect_number(p.get("jitter_s", 0.0), f"{where}.jitter_s", minimum=0.0))


def _parse_delay(sources, p, where) -> Operation:
    return Delay(sources, delay_s=expect_number(p["delay_s"], f"{where}.delay_s", minimum=0.0),
                 jitter_s=expect_number(p.get("jitter_s", 0.0), f"{where}.jitter_s", minimum=0.0))


def _parse_drop(sources, p, where) -> Operation:
    return DropMessages(sources, fraction=expect_number(p["fraction"], f"{where}.fraction", minimum=0.0, maximum=1.0))


_PARSERS = {
    "outage": ({"start_s", "duration_s"}, {"start_s", "duration_s"}, _parse_outage),
    "disable": (set(), set(), _parse_disable),
    "add_noise": ({"sigma", "start_s", "duration_s"}, {"sigma"}, _parse_add_noise),
    "scale_covariance": ({"factor", "sigma", "start_s", "duration_s"}, {"factor"}, _parse_scale_covariance),
    "multipath": ({"jumps", "random"}, set(), _parse_multipath),
    "latency": ({"delay_s", "jitter_s"}, {"delay_s"}, _parse_latency),
    "delay": ({"delay_s", "jitter_s"}, {"delay_s"}, _parse_delay),
    "drop": ({"fraction"}, {"fraction"}, _parse_drop),
}
