"""The outputs of a benchmark suite: DIR/benchmark.md and DIR/benchmark.json (``write_benchmark``).

One section per log: its calibration verdict, the windows run, which runs failed or were dropped, and a
table with a row per estimator and calibration setting (RMSE from the initialization on the nominal run,
sliding-window drift and drift ratio to no calibration). Skipped logs are listed with where to get them.
"""

from __future__ import annotations

from pathlib import Path

from compare.io.files import write_json, write_text
from compare.io.output_sets import check_output_set, output_set
from compare.report.markdown import fmt, markdown_table
from compare.report.windows import window_counts_line
from compare.studies.benchmark import BenchmarkResult, BenchmarkRow, LogResult, calibration_text
from compare.studies.windows import Spread


def _iqr(s: Spread | None, digits: int = 2) -> str:
    return "-" if s is None or not s.n else f"{fmt(s.p25, digits)}–{fmt(s.p75, digits)}"


def _row_cells(r: BenchmarkRow) -> list[str]:
    n = r.nominal
    nominal = ["-", "-"] if n is None else (["FAILED: " + n.error, "-"] if n.error else
                                            [fmt(n.initialized_after_s, 1), fmt(n.rmse_m)])
    ratio = r.ratio_to_none
    better = "-" if r.better_fraction is None else f"{100 * r.better_fraction:.0f} %"
    return [r.estimator, calibration_text(r.calibration, r.groups), *nominal, str(r.drift_m.n),
            fmt(r.drift_m.median, 2), _iqr(r.drift_m), "-" if ratio is None else fmt(ratio.median, 2), _iqr(ratio),
            better]


def log_markdown(log: LogResult) -> list[str]:
    """The section of one log."""
    spec = log.spec
    reference = next((r.nominal.reference for r in log.rows if r.nominal is not None and r.nominal.reference), None)
    independent = next((r.nominal.independent for r in log.rows if r.nominal is not None and r.nominal.reference),
                       None)
    lines = [f"## {log.name}", "", f"**Verdict: {log.verdict}.**", "",
             f"Log `{log.path}`; committed calibration selection: "
             f"{'+'.join(log.selected) or 'none'}. Windows: {spec.duration_s:g} s with every absolute source "
             f"withheld, one every {spec.step_s:g} s: {len(log.starts_s)} of {log.possible_windows} possible windows run"
             + (f" (starts {', '.join(f'{s:g}' for s in log.starts_s)} s)." if log.starts_s else "."),
             f"RMSE on the nominal run against {reference or '-'}"
             + (" (a fused source, not an independent reference)" if independent is False else "")
             + ", from each run's initialization on.", ""]
    lines += [f"- {window_counts_line(s)}" for s in log.summaries]
    lines += ["", markdown_table(
        ["estimator", "calibration", "initialized at [s]", "RMSE from init [m]", "windows", "median drift [m]",
         "drift IQR [m]", "median cal/none", "cal/none IQR", "better than none"],
        [_row_cells(r) for r in log.rows]), ""]
    return lines


def benchmark_markdown(result: BenchmarkResult) -> str:
    """benchmark.md of a suite."""
    meta = result.metadata
    v = meta.get("versions", {})
    lines = [f"# locbench benchmark: {result.suite.name}", ""]
    if result.suite.description:
        lines += [result.suite.description, ""]
    lines += [f"{result.cells} runs ({result.computed} computed now, {result.cells - result.computed} resumed, "
              f"{result.failed_cells} failed); logs from `{meta.get('data_dir')}`; locbench {v.get('locbench')}, "
              f"gtsam {v.get('gtsam')}; elapsed {fmt(meta.get('elapsed_s'), 1)} s.", "",
              "Calibration: none (radii and bias nominal), selected (the robot config's committed "
              "`estimator.calibrate`), paper (radii and bias). Drift: position error at the end of a window; "
              "cal/none: drift with calibration over drift without on the same window. A window that starts "
              "before the estimator was initialized is dropped; a failed run is listed with its error.", ""]
    if result.skipped:
        lines += ["## Skipped logs", ""] + [f"- {s.message}" for s in result.skipped] + [""]
    lines += ["## Verdicts", ""] + [f"- {log.name}: {log.verdict}" for log in result.logs] + [""]
    for log in result.logs:
        lines += log_markdown(log)
    return "\n".join(lines)


BENCHMARK_FILES = ("benchmark.md", "benchmark.json")


def check_benchmark_outputs(out_dir: str | Path, force: bool = False) -> None:
    """Before the runs: LogError when the benchmark's report may not go into out_dir (``check_output_set``)."""
    check_output_set(out_dir, "benchmark", BENCHMARK_FILES, force)


def write_benchmark(result: BenchmarkResult, out_dir: str | Path, *, force: bool = False) -> list[Path]:
    """Write DIR/benchmark.md and DIR/benchmark.json, one output set named ``benchmark`` (both in place
    together or neither; force: replace files of those names that no benchmark wrote); returns their paths."""
    with output_set(out_dir, "benchmark", force=force) as out:
        paths = [write_text(out.path("benchmark.md"), benchmark_markdown(result)),
                 write_json(out.path("benchmark.json"), result.to_dict())]
    return [out.final(p) for p in paths]
