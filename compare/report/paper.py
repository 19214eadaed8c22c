"""The outputs of ``locbench paper``: ``write_paper(result, out_dir)`` writes

- ``results.json``: ``{"metadata", "runs": [...], "sensitivity": [E4 rows], "summary": {"E2": [...], "E3": {...}}}``;
- ``report.md``: our numbers next to the paper's, with the differences explained;
- ``figures/*.png`` (E1 box plots vs map pose and vs GNSS, E2 coherency, E3
  calibration states / trajectories after the loss / errors / drift bars, E4
  sensitivity trajectories, runtime);
- ``config/``: the resolved robot config, topic map and scenarios.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compare.harness.comparison import GroupResult, parallel_note
from compare.io.files import write_json, write_text
from compare.io.output_sets import check_output_set, output_set
from compare.io.topicmap import load_topic_map
from compare.log import Log
from compare.metrics.result import SourceScores
from compare.metrics.stats import ErrorStats
from compare.report import figures as F
from compare.report.markdown import fmt, markdown_table, runtime_summary_table
from compare.report.resolved_config import write_resolved_config
from compare.report.results import results_document
from compare.studies.paper import (
    BIAS_OFFSETS,
    E1_SCENARIOS,
    PAPER,
    RADIUS_ERRORS,
    PaperResult,
    e2_checks,
    e2_summary,
    group_log_label,
    groups_of,
)


@dataclass
class WrittenPaper:
    """Paths ``write_paper`` wrote."""

    results: Path
    report: Path
    figures: list[Path] = field(default_factory=list)
    config: list[Path] = field(default_factory=list)


#: The files every ``locbench paper`` writes (checked before the runs: ``check_paper_outputs``).
PAPER_FILES = ("results.json", "report.md")


def check_paper_outputs(out_dir: str | Path, force: bool = False) -> None:
    """Before the runs: LogError when the paper's outputs may not go into out_dir (``check_output_set``)."""
    check_output_set(out_dir, "paper", PAPER_FILES, force)


def write_paper(result: PaperResult, out_dir: str | Path, figures: bool = True, *,
                force: bool = False) -> WrittenPaper:
    """Write results.json, report.md, figures/ and config/ of a ``run_paper`` result into out_dir.

    They are one output set named ``paper`` (``compare.io.output_sets``): all in place together or
    none; force: replace files of those names that no paper run wrote.
    """
    with output_set(out_dir, "paper", force=force) as out:
        staged = _write_paper_files(result, out.staging, figures)
    return WrittenPaper(out.final(staged.results), out.final(staged.report),
                        [out.final(f) for f in staged.figures], [out.final(c) for c in staged.config])


def _write_paper_files(result: PaperResult, out: Path, figures: bool) -> WrittenPaper:
    t0 = time.perf_counter()
    figs = paper_figures(result, out / "figures") if figures else []
    meta = dict(result.metadata)
    meta["elapsed_s"] = result.elapsed_s + (time.perf_counter() - t0)
    doc = results_document(result.groups, meta)
    doc["sensitivity"] = result.summary["E4"]
    doc["summary"] = {"E2": result.summary["E2"], "E3": result.summary["E3"]}
    if "E3_realistic" in result.summary:
        doc["summary"]["E3_realistic"] = result.summary["E3_realistic"]
    if result.differences is not None:
        from compare.report.differences import rows_document

        d = result.differences
        doc["ekf_vs_smoother"] = {"log": d.log, "log_s": d.log_s, "multipath_log_s": d.multipath_log_s,
                                  "elapsed_s": d.elapsed_s, "lags": [c.entry() for c in d.lag_cases],
                                  "late": rows_document(d.late), "multipath": rows_document(d.multipath),
                                  "unknown_heading": rows_document(d.heading)}
    results = write_json(out / "results.json", doc)
    config = write_resolved_config(out / "config", result.robot_config, load_topic_map(),
                                   [g.scenario for g in result.groups],
                                   {"seeds": list(result.seeds), "estimators": list(result.estimators),
                                    "quick": result.quick, "radius_errors": list(RADIUS_ERRORS),
                                    "bias_offsets_rad_s": list(BIAS_OFFSETS)})
    report = write_text(out / "report.md", paper_markdown(result, figs))
    return WrittenPaper(results, report, figs, config)


def paper_figures(result: PaperResult, out: Path) -> list[Path]:
    """The paper's figures (E1 box plots, E2 coherency, E3 calibration, trajectories, errors, drift; E4; runtime;
    the lag trade-off with ``--ekf-vs-smoother``)."""
    written = _paper_figures(result, out)
    if result.differences is not None:
        from compare.report.figures import plot_lag_tradeoff

        lag_fig = plot_lag_tradeoff(result.differences.lag_cases, out / "lag_tradeoff.png",
                                    title=f"Fixed-lag window trade-off: first {result.differences.log_s:g} s of "
                                          f"{result.differences.log}")
        if lag_fig is not None:
            written.append(lag_fig)
    return written


def _paper_figures(result: PaperResult, out: Path) -> list[Path]:
    robot = result.robot_config
    written: list[Path] = []
    groups = result.groups
    label_of = dict(E1_SCENARIOS)
    e1 = groups_of(groups, "E1")
    for seed in dict.fromkeys(group_log_label(g) for g in e1):
        gs = [g for g in e1 if group_log_label(g) == seed]
        columns = {label_of[g.scenario.name]: g.cases for g in gs}
        suffix = "" if len(result.summary["E3"]) <= len(set(c.estimator for c in result.cases)) else \
            "_" + seed.replace(":", "")
        written.append(F.plot_error_boxes(columns, out / f"e1_errors_vs_map_pose{suffix}.png", key="vs_map_pose",
                                          title="E1 (Fig. 4): error against the map pose, by fused inputs"))
        written.append(F.plot_error_boxes(columns, out / f"e1_errors_vs_gnss{suffix}.png", key="vs_gnss", yaw=False,
                                          title="E1 (Fig. 5): position error against GNSS, by fused inputs"))
        written.append(F.plot_error_boxes(columns, out / f"e1_errors_vs_truth{suffix}.png", key="primary",
                                          title="E1: error against the simulator's ground truth, by fused inputs"))
    checks = e2_checks(groups, robot)
    if checks:
        t0 = checks[0][0].t_origin
        written.append(F.plot_coherency([(c.label, F.case_color(c), coh) for _, c, coh in checks],
                                        out / "e2_coherency.png", t0,
                                        "E2 (Fig. 6): position/velocity coherency with and without estimation"))
    for g in groups_of(groups, "E3")[:1]:
        written.append(F.plot_calibration(g, out / "e3_calibration.png",
                                          title="E3 (Fig. 7): radii and gyro bias; absolute sources lost at 220 s"))
        t_loss = g.outage_windows[0][0] - g.t_origin if g.outage_windows else None
        t_back = g.outage_windows[0][1] - g.t_origin if g.outage_windows else None
        written.append(F.plot_trajectories(g, out / "e3_trajectories_after_loss.png", t_from=t_loss, t_to=t_back,
                                           title="E3 (Fig. 8a): trajectories after the loss of all absolute sources"))
        written.append(F.plot_errors_vs_time(g, out / "e3_errors.png",
                                             title="E3 (Fig. 8b): position and yaw error against ground truth"))
        rows = [(v["estimator"], v["drift_with_m"], v["drift_without_m"]) for v in result.summary["E3"].values()
                if v["log"] == g.spec.log_label]
        if rows:
            written.append(F.plot_drift_bars(rows, out / "e3_drift.png"))
    sens = [r for r in result.sensitivity]
    if sens:
        from compare.open_log import open_log

        log0 = open_log(f"sim:{0 if not groups else _first_seed(groups)}", robot_config=robot)
        rad = [(r.label, r.t, r.xy) for r in sens if r.parameter == "left_radius_rel"][:len(RADIUS_ERRORS)]
        bias = [(r.label, r.t, r.xy) for r in sens if r.parameter == "gyro_bias_rad_s"][:len(BIAS_OFFSETS)]
        written.append(F.plot_sensitivity(log0.reference, rad, out / "e4_left_radius.png",
                                          "E4 (Fig. 3a): wheel odometry with a left-radius error"))
        written.append(F.plot_sensitivity(log0.reference, bias, out / "e4_gyro_bias.png",
                                          "E4 (Fig. 3b): wheel + gyro odometry with a gyro-bias error"))
    written.append(F.plot_runtime(result.cases, out / "runtime.png", "Step time per tick, all paper runs"))
    return written


def _first_seed(groups: Sequence[GroupResult]) -> int:
    label = groups[0].spec.log_label
    try:
        return int(label.split(":")[1])
    except (IndexError, ValueError):
        return 0


# --------------------------------------------------------------------------- report


def _errors(vs: Mapping[str, SourceScores], source: str, yaw: bool = False) -> ErrorStats | None:
    """The position (or yaw, deg) error statistics against an absolute source, or None."""
    scores = vs.get(source)
    if scores is None:
        return None
    return scores.yaw_deg if yaw else scores.position


def _median(stats: ErrorStats | None) -> float | None:
    return None if stats is None else stats.median


def _p95(stats: ErrorStats | None) -> float | None:
    return None if stats is None else stats.p95


def _case(cases, est, cal):
    return next((c for c in cases if c.estimator == est and c.calibration == cal and c.metrics), None)


def e3_realistic_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The report's section on E3 in the realistic world: one row per estimator and calibration subset."""
    from compare.sim.config import preset_config

    realism = preset_config("realistic").realism
    effects = ", ".join(f"`{f.name}` {getattr(realism, f.name):g}" for f in dataclasses.fields(realism)
                        if getattr(realism, f.name))
    table = [[r["log"], r["estimator"], r["calibration"], fmt(r["distance_m"], 1),
              "FAILED" if r["error"] else fmt(r["drift_m"], 3), fmt(r["ratio_to_off"], 2), fmt(r["yaw_drift_deg"], 2)]
             for r in rows]
    return ["## E3 in the realistic world (`--preset realistic`)", "",
            "The same loss of all absolute sources (130 s from 220 s), in the simulator's realistic world "
            "(configs/sim/realistic.yaml), which the estimators' model does not describe: " + effects + "; GNSS "
            "transport delay as configured there. Every subset of the calibration groups is run; 'off' holds the "
            "nominal model. Ratio = drift with that subset / drift with calibration off (below 1: calibration helps).",
            "", "The two estimators learn the calibration from different information: the paper's EKF corrects the "
            "calibration states only on ticks with an absolute source (its masked gain: between them, and in the loss, "
            "only the wheel speeds), the smoother from every factor, so also from the gyro against the wheels. With "
            "the radii held at nominal and the bias free, the smoother's bias absorbs the wheels' yaw-rate error (the "
            "radius asymmetry) and keeps moving in the loss, where the EKF's stays where the absolute sources left it: "
            "hence the smoother's rows with the bias and without the radii.",
            "", markdown_table(["log", "estimator", "calibration", "distance in the loss [m]", "drift [m]",
                                "ratio to off", "yaw drift [deg]"], table), ""]


def paper_markdown(result: PaperResult, figures: Sequence[Path] = ()) -> str:
    """report.md of the paper: our numbers next to the paper's, with the differences explained."""
    estimators = list(dict.fromkeys(c.estimator for c in result.cases))
    lines = _header_lines(result, estimators, figures)
    lines += _e3_lines(result)  # E3 first: the headline
    lines += _e1_lines(result, estimators) + _e2_lines(result) + _e4_lines(result)
    lines += _runtime_lines(result, estimators, figures) + DIFFERENCES_LINES + _failed_lines(result)
    return "\n".join(lines)


def _header_lines(result: PaperResult, estimators: list[str], figures: Sequence[Path]) -> list[str]:
    """The title, what was run, the simulator's true calibration and the figures."""
    robot = result.robot_config
    groups = result.groups
    meta_seeds = sorted({g.spec.log_label for g in groups if not isinstance(g.spec.log, Log)})
    e3_len = None
    for g in groups_of(groups, "E3")[:1]:
        if g.reference is not None:
            e3_len = (g.duration_s, float(g.reference.path_length()[-1]))
    lines = ["# locbench paper: Section V (E1-E3) and the sensitivity analysis (E4) on the simulated Yape", "",
             f"Estimators: {', '.join(estimators)}, each with model-uncertainty estimation (radii and gyro bias "
             "estimated online, 'cal on') and without (held at the nominal 0.125 m / 0 rad/s, 'cal off'). "
             f"Logs: {', '.join(meta_seeds) or 'sim'} (the built-in simulated Yape main run"
             + (f", {e3_len[0]:.0f} s, {e3_len[1]:.0f} m" if e3_len else "") + "). "
             f"Total time {result.elapsed_s:.0f} s.", ""]
    e3g = groups_of(groups, "E3")
    if e3g and e3g[0].calibration_truth is not None:
        ct = e3g[0].calibration_truth
        lines += [f"Simulator truth: R_R = {1e3 * ct.RR[0]:.2f} mm, R_L = {1e3 * ct.RL[0]:.2f} mm "
                  f"(nominal {1e3 * robot.geometry.wheel_radius_right_m:.1f} mm: "
                  f"{100 * (ct.RR[0] / robot.geometry.wheel_radius_right_m - 1):+.2f} % and "
                  f"{100 * (ct.RL[0] / robot.geometry.wheel_radius_left_m - 1):+.2f} %), gyro bias "
                  f"{1e3 * ct.b[0]:+.2f} mrad/s (slowly walking). Errors are causal (what the robot would use), "
                  "with the first 5 s (convergence from a vague prior) excluded.", ""]
    if figures:
        lines += ["Figures: " + ", ".join(f"[{p.name}](figures/{p.name})" for p in figures), ""]
    return lines


def _e3_lines(result: PaperResult) -> list[str]:
    """E3: ours against the paper's drift over the 130 s loss, and the realistic world's rows."""
    lines = ["## E3: loss of all absolute sources for 130 s from t = 220 s (Figs. 7, 8)", ""]
    rows = [["paper (Yape, Niguarda)", "EKF", fmt(PAPER["E3_distance_m"], 0) + " (approx.)",
             fmt(PAPER["E3_drift_with_m"], 2), fmt(PAPER["E3_drift_without_m"], 1),
             fmt(100 * (1 - PAPER["E3_drift_with_m"] / PAPER["E3_drift_without_m"]), 1), "< 2", "7"]]
    for v in result.summary["E3"].values():
        rows.append([f"ours ({v['log']})", v["estimator"], fmt(v["distance_m"], 1), fmt(v["drift_with_m"], 3),
                     fmt(v["drift_without_m"], 2), fmt(v["reduction_pct"], 1), fmt(v["yaw_drift_with_deg"], 2),
                     fmt(v["yaw_drift_without_deg"], 2)])
    lines += [markdown_table(["source", "estimator", "distance in the loss [m]", "drift with estimation [m]",
                              "drift without [m]", "reduction [%]", "yaw drift with [deg]", "yaw drift without [deg]"],
                             rows), ""]
    lines += ["Drift is the position (yaw) error against ground truth at the end of the 130 s loss. The paper scores "
              "against the trajectory of the filter fed with both absolute inputs; we have the simulator's truth, "
              "which is stricter (it also contains the filter's own error before the loss, a few mm here).", ""]

    if "E3_realistic" in result.summary:
        lines += e3_realistic_lines(result.summary["E3_realistic"])
    return lines


def _e1_lines(result: PaperResult, estimators: list[str]) -> list[str]:
    """E1: the loss of one absolute source, scored against map pose, GNSS and truth."""
    groups = result.groups
    label_of = dict(E1_SCENARIOS)
    lines = ["## E1: loss of one absolute source (Figs. 4, 5)", ""]
    rows = []
    for g in groups_of(groups, "E1"):
        for c in g.cases:
            if c.metrics is None:
                rows.append([label_of.get(g.scenario.name, g.scenario.name), c.estimator, fmt(c.calibration),
                             "FAILED"] + ["-"] * 6)
                continue
            vs = c.metrics.vs
            rows.append([f"{label_of.get(g.scenario.name, g.scenario.name)} ({group_log_label(g)})", c.estimator,
                         fmt(c.calibration), fmt(_median(_errors(vs, "map_pose"))),
                         fmt(_p95(_errors(vs, "map_pose"))),
                         fmt(_median(_errors(vs, "map_pose", yaw=True)), 2),
                         fmt(_median(_errors(vs, "gnss"))), fmt(_p95(_errors(vs, "gnss"))),
                         fmt(c.metrics.position_rmse_m), fmt(c.metrics.yaw_rmse_deg, 2)])
    lines += [markdown_table(["fused inputs", "estimator", "calibration", "vs map pose: pos median [m]",
                              "pos p95 [m]", "yaw median [deg]", "vs GNSS: pos median [m]", "pos p95 [m]",
                              "vs truth: pos RMSE [m]", "yaw RMSE [deg]"], rows), ""]
    gnss_only = [g for g in groups_of(groups, "E1") if g.scenario.name == "e1_gnss_only"]
    ekf_gnss = _case(gnss_only[0].cases, estimators[0], True) if gnss_only else None
    if ekf_gnss is not None:
        ym = _median(_errors(ekf_gnss.metrics.vs, "map_pose", yaw=True))
        lines += [f"Paper: with GNSS only (no yaw measurement at all) the yaw error against Cartographer keeps a "
                  f"median of {PAPER['E1_gnss_only_yaw_median_deg']:.0f} deg. Ours ({estimators[0]}, cal on): "
                  f"{fmt(ym, 2)} deg against the simulated map pose. Against a source that is fused the error is "
                  "close to that source's own noise (the paper's 'close to the raw sensor data'); against the "
                  "withheld source it also contains the two sources' mutual disagreement (simulated noise and, "
                  "for GNSS, the covered area with multipath at the end of the run).", ""]
    return lines


def _e2_lines(result: PaperResult) -> list[str]:
    """E2: the coherency of position and velocity states with and without calibration."""
    lines = ["## E2: model-uncertainty estimation and the coherency of position and velocity states (Fig. 6)", ""]
    e2 = result.summary["E2"] if "E2" in result.summary else e2_summary(result.groups, result.robot_config)
    rows = [[v["estimator"], fmt(v["calibration"]), fmt(v["final_distance_error_m"], 3),
             fmt(v["max_abs_distance_error_m"], 3), fmt(v["final_yaw_error_deg"], 2),
             fmt(v["max_abs_yaw_error_deg"], 2), fmt(v["distance_m"], 1)] for v in e2]
    lines += [markdown_table(["estimator", "calibration", "distance error at the end [m]", "max |distance error| [m]",
                              "yaw error at the end [deg]", "max |yaw error| [deg]", "distance [m]"], rows), ""]
    lines += ["Distance error = path length of the estimated positions minus the integral of the estimated speed; "
              "yaw error = estimated yaw minus the integral of the estimated yaw rate "
              "(`compare.metrics.consistency.coherency_check`). Paper: without estimation both diverge; with it the distance "
              "drift is much smaller and the yaw drift disappears after convergence.", ""]
    return lines


def _e4_lines(result: PaperResult) -> list[str]:
    """E4: odometry's sensitivity to a left-radius error and a gyro bias."""
    lines = ["## E4: sensitivity of odometry to a left-radius error and a gyro bias (Fig. 3)", ""]
    rows = [[r.parameter, r.label, fmt(r.final_position_m, 2), fmt(r.max_position_m, 2), fmt(r.final_yaw_unwrapped_deg, 1)]
            for r in result.sensitivity]
    lines += [markdown_table(["parameter", "perturbation", "final position error [m]", "max position error [m]",
                              "final yaw error, unwrapped [deg]"], rows), ""]
    lines += ["Odometry from the true start pose over the whole main run, integrating the measured wheel speeds "
              "with the shared model (paper eq. 2) and the simulator's TRUE parameters, one perturbed. Left-radius "
              "sweep: heading from the wheels. Bias sweep: distance from the wheels, heading from the gyro. The yaw "
              "error is unwrapped: the heading error accumulated over the run, not wrapped to +-180 deg. The "
              "paper shows the trajectories only (no numbers); its point, that fractions of a percent and fractions "
              "of a mrad/s already move the end point by metres, is what the table shows.", ""]
    return lines


def _runtime_lines(result: PaperResult, estimators: list[str], figures: Sequence[Path]) -> list[str]:
    """The EKF-against-smoother section (when the smoother ran) and the step times."""
    lines: list[str] = []
    if "smoother" in estimators:
        from compare.report.differences import ekf_vs_smoother_lines

        e3_cases = [c for g in groups_of(result.groups, "E3")[:1] for c in g.cases]
        lines += ekf_vs_smoother_lines(e3_cases, result.differences, figures)
    lines += ["## Runtime", "", runtime_summary_table(result.cases), "",
              "Step time = wall time of one `step` (one 60 Hz tick), `time.perf_counter_ns`; real-time factor = "
              "log duration / total step time. Warm-up = wall time of the pass over the first ticks made before "
              "the timed run (numba compile or cache load, first allocations), never inside the step times. "
              + parallel_note(result.metadata) + " E2 and E1 'both' fuse every "
              "source of the same log: one run each, reported under both names and counted once here. The paper "
              "runs its EKF online on a Jetson Xavier at 60 Hz and gives no timing.", ""]
    return lines


#: why our numbers differ from the paper's (the same whatever was run)
DIFFERENCES_LINES = [
    "## Where we differ from the paper, and why", "",
    "- **The robot and the data are simulated.** The paper's numbers come from one field run of Yape in "
    "the Niguarda courtyard; ours from the built-in simulator (`sim:SEED`), whose route, noise levels "
    "and true parameters are ours (the simulator truth above); the real robot's were not reported, "
    "so the size of the "
    "drift without estimation (ours vs the paper's 5.3 m) depends on that choice, and the reduction "
    "percentage is the comparable number.",
    "- **Yaw drift without estimation** is larger here than the paper's 7 deg because our simulated "
    "radii differ by more from each other; the wheel-radius asymmetry is what turns into heading error.",
    "- **Reference.** E3 is scored against the simulator's truth, not against the both-inputs filter; "
    "E1 against the simulated map pose and GNSS as the paper does, and additionally against truth.",
    "- **Map pose = Cartographer.** Our map pose is a simulated pose source with white noise "
    "(5 cm, 0.01 rad), not a LiDAR localizer with its correlated errors; E1 differences between "
    "GNSS-only and map-pose-only are therefore smaller and cleaner than on the real robot.",
    "- **The smoother** is a GTSAM fixed-lag smoother on the same factors; its causal output (what is "
    "scored) is nearly the EKF's, as expected with the same model and noise.",
    ""]


def _failed_lines(result: PaperResult) -> list[str]:
    """Each failed run with its error, nothing when all ran."""
    if not any(c.error for c in result.cases):
        return []
    return ["## Failed runs", ""] + [f"- {c.scenario} / {c.estimator} cal={c.calibration}: {c.error}"
                                     for c in result.cases if c.error] + [""]
