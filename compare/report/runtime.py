"""Runtime reports: the soak table, and the benchmark's table and files (bench.json, bench.txt)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from compare.io.files import write_json, write_text
from compare.io.output_sets import check_output_set, output_set
from compare.report.markdown import markdown_table
from compare.studies.bench import BenchResult


def bench_table(result: BenchResult) -> str:
    """A short fixed-width table of the timings (what ``locbench bench`` prints and bench.txt holds)."""
    head = f"{'configuration':<17} {'mean us':>9} {'p50 us':>8} {'p99 us':>8} {'max us':>9} {'x real time':>11} " \
           f"{'ticks':>6} {'pos rmse m':>10}"
    lines = [head, "-" * len(head)]

    def f(v, w, p=1):
        return f"{'-':>{w}}" if v is None or not math.isfinite(v) else f"{v:>{w}.{p}f}"

    for e in result.entries.values():
        st = e.step_time_us
        lines.append(f"{e.name:<17} {f(st['mean'], 9, 2)} {f(st['p50'], 8)} {f(st['p99'], 8)} {f(st['max'], 9)} "
                     f"{f(e.realtime_factor, 11, 0)} {e.ticks:>6} {f(e.position_rmse_m, 10, 3)}")
    for k, v in result.ratios.items():
        lines.append(f"{k}: {'-' if v is None else f'{v:.1f}x'}")
    return "\n".join(lines)


#: The files of ``write_bench`` (one output set named ``bench``).
BENCH_FILES = ("bench.json", "bench.txt")


def check_bench_outputs(out_dir: str | Path, force: bool = False) -> None:
    """Before the runs: LogError when bench.json/bench.txt may not go into out_dir (``check_output_set``)."""
    check_output_set(out_dir, "bench", BENCH_FILES, force)


def write_bench(result: BenchResult, out_dir: str | Path, *, force: bool = False) -> tuple[Path, Path]:
    """Write out_dir/bench.json (``BenchResult.to_dict``) and out_dir/bench.txt (the table), together or neither
    (an output set named ``bench``; force: replace files of those names that no bench wrote)."""
    with output_set(out_dir, "bench", force=force) as out:
        write_json(out.path("bench.json"), result.to_dict())
        write_text(out.path("bench.txt"), bench_table(result) + "\n")
    return out.folder / "bench.json", out.folder / "bench.txt"


def soak_table(results: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of soak results."""
    mib = 2.0**20
    rows = []
    for r in results:
        first, last = r["step_us_first"], r["step_us_last"]
        rows.append([
            r["estimator"], f"{r['duration_s']:.0f}", f"{r['window_s']:.0f}", str(r["nonfinite_ticks"]),
            f"{r['spd_failures']}/{r['spd_checks']}", f"{r['peak_rss_bytes'] / mib:.0f}",
            f"{r['rss_first_window_bytes'] / mib:.1f} -> {r['rss_end_bytes'] / mib:.1f}",
            f"{r['retained_output_growth_bytes'] / mib:.1f}",
            "-" if r["live_states_end"] is None else f"{r['live_states_first_window']} -> {r['live_states_end']}",
            f"{first['p50']:.0f} / {first['mean']:.0f}", f"{last['p50']:.0f} / {last['mean']:.0f}",
            f"{r['time_ratio_median']:.3f} / {r['time_ratio_mean']:.3f}",
            "ok" if r["ok"] else "FAIL: " + ", ".join(k for k, v in r["checks"].items() if not v)])
    return markdown_table(["estimator", "log [s]", "window [s]", "non-finite ticks", "SPD fail/checks",
                           "peak RSS [MiB]", "RSS window end -> log end [MiB]", "kept output growth [MiB]",
                           "live graph states", "first window step p50/mean [us]", "last window p50/mean [us]",
                           "last/first p50 / mean", "result"], rows)
