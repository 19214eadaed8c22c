"""Runtime of a run: per-tick step times and the real-time factor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compare.metrics.stats import json_float


@dataclass(frozen=True)
class RuntimeStats:
    """Per-tick step time [us] (mean, p50, p99, max), total step time [s],
    real-time factor (log duration / total step time; > 1 is faster than real time),
    total process CPU time [s], number of ticks."""

    mean_us: float
    p50_us: float
    p99_us: float
    max_us: float
    total_step_s: float
    realtime_factor: float
    cpu_time_s: float
    ticks: int

    def step_time_dict(self) -> dict[str, float | None]:
        return {"mean": json_float(self.mean_us), "p50": json_float(self.p50_us), "p99": json_float(self.p99_us),
                "max": json_float(self.max_us)}


def runtime_stats(step_ns: np.ndarray, duration_s: float, cpu_time_s: float = float("nan")) -> RuntimeStats:
    """Runtime statistics from per-tick wall times step_ns (K,) [ns] over a log of duration_s [s]."""
    us = np.asarray(step_ns, dtype=float).reshape(-1) / 1e3
    if us.size == 0:
        nan = float("nan")
        return RuntimeStats(nan, nan, nan, nan, 0.0, nan, float(cpu_time_s), 0)
    total = float(np.sum(us)) / 1e6
    rtf = float(duration_s) / total if total > 0 else float("inf")
    return RuntimeStats(float(np.mean(us)), float(np.percentile(us, 50)), float(np.percentile(us, 99)),
                        float(np.max(us)), total, rtf, float(cpu_time_s), int(us.size))
