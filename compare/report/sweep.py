"""The outputs of a sweep: results.json, results.deterministic.json, summary.md and figures/.

``write_sweep_results(result)`` writes them under the sweep's folder from a
``compare.studies.sweep.SweepResult`` (every run in cell order):

    DIR/results.json               {"metadata": ..., "runs": [...]}, the harness schema, in cell order
    DIR/results.deterministic.json the same runs without TIMING_KEYS and without metadata
    DIR/summary.md                 median and spread over seeds, failures
    DIR/figures/*.png              drift (or RMSE) against each numeric parameter, spread over seeds
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.files import make_dir, write_json, write_text
from compare.io.output_sets import check_output_set, output_set
from compare.metrics.result import RunMetrics
from compare.report.markdown import fmt, markdown_table
from compare.studies.sweep import TIMING_KEYS, SweepResult, canonical_json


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


#: The files every sweep writes at its end (checked before its cells run: ``check_sweep_outputs``).
SWEEP_FILES = ("results.json", "results.deterministic.json", "summary.md")


def check_sweep_outputs(out_dir: str | Path, force: bool = False) -> None:
    """Before the cells run: LogError when the sweep's results may not go into out_dir (``check_output_set``)."""
    check_output_set(out_dir, "sweep", SWEEP_FILES, force)


def write_sweep_results(result: SweepResult, figures: bool = True, *, force: bool = False) -> list[Path]:
    """Write results.json, results.deterministic.json, summary.md and figures/ under the sweep folder.

    They are one output set named ``sweep`` (all in place together or none; force: replace files of
    those names that no sweep wrote); ``cells/`` is the sweep's resume store, written cell by cell.
    """
    with output_set(result.out_dir, "sweep", force=force) as out:
        full, det = results_documents(result)
        paths = [write_json(out.path("results.json"), full), write_json(out.path("results.deterministic.json"), det)]
        figure_paths = plot_sweep(result, out.staging / "figures") if figures else []
        paths.append(write_text(out.path("summary.md"), summary_markdown(result, figure_paths)))
    return [out.final(p) for p in paths + figure_paths]


def _drift(m: Mapping[str, Any] | None) -> float | None:
    """The last outage window's drift of a stored run's metrics (None without one)."""
    return None if not m else RunMetrics.from_dict(m).last_outage_drift_m


def _stats(values: Sequence[float | None]) -> tuple[float | None, float | None, float | None, int]:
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

    make_dir(fig_dir)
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
