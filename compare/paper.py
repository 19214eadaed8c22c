"""The paper's experiments (Section V, E1-E3) and its sensitivity analysis (Section IV-B, Fig. 3: E4).

``run_paper(out_dir)`` runs them on the built-in simulated Yape (``sim:SEED``
main run) for every estimator (default the EKF and the smoother), each with
and without model-uncertainty estimation, and writes

- ``results.json``: ``{"metadata", "runs": [...], "sensitivity": [E4 rows], "summary": {"E2": [...], "E3": {...}}}``;
  every run names its log, scenario, estimator, calibration and experiment;
- ``report.md``: our numbers next to the paper's, with the differences explained;
- ``figures/*.png`` (E1 box plots vs map pose and vs GNSS, E2 coherency, E3
  calibration states / trajectories after the loss / errors / drift bars, E4
  sensitivity trajectories, runtime);
- ``config/``: the resolved robot config, topic map and scenarios.

Experiments:

- E1 (Figs. 4, 5): fused absolute inputs GNSS only / map pose only / both
  (built-in scenarios e1_gnss_only, e1_map_only, e1_both); errors against the
  map pose and against GNSS (``metrics["vs_map_pose"]``, ``metrics["vs_gnss"]``).
- E2 (Fig. 6): all sources fused; ``compare.metrics.coherency_check`` (distance
  from poses minus integrated speed, yaw minus integrated yaw rate).
- E3 (Figs. 7, 8): all absolute sources out for 130 s from t = 220 s
  (e3_total_outage); drift at the end of the loss, with and without estimation.
- E4 (Fig. 3): odometry (the shared model, eq. 2, integrating the measured
  wheel speeds) with a perturbed left radius (wheel odometry) and a perturbed
  gyro bias (wheels for distance, gyro for heading), from the true pose.

``quick=True`` crops the logs of E1 and E2 to ``QUICK_CROP_S`` (E3 and E4 stay
complete) for tests; the command runs the full thing.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.files import make_dir
from compare.log import Log
from compare.metrics import coherency_check
from compare.pipeline import (
    CaseResult,
    GroupResult,
    GroupSpec,
    Progress,
    RunSpec,
    crop_log,
    default_workers,
    results_document,
    run_groups,
    run_metadata,
    write_resolved_config,
)
from compare.report import fmt, markdown_table, runtime_summary_table, write_json
from compare.scenarios.scenario import builtin_scenario
from fusion.angles import wrap_angle
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LogError
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import STATE_DIM, S

logger = logging.getLogger(__name__)

#: The paper's numbers (Section V).
PAPER = {
    "E1_gnss_only_yaw_median_deg": 1.0,
    "E3_drift_with_m": 0.35, "E3_drift_without_m": 5.3,
    "E3_yaw_with_deg": 2.0, "E3_yaw_without_deg": 7.0, "E3_distance_m": 70.0,
    "E3_outage_start_s": 220.0, "E3_outage_duration_s": 130.0,
}
E1_SCENARIOS = (("e1_gnss_only", "GNSS"), ("e1_map_only", "map pose"), ("e1_both", "both"))
#: E4 perturbations: left radius relative error [-], gyro bias offsets [rad/s].
RADIUS_ERRORS = (-0.01, -0.005, 0.0, 0.005, 0.01)
BIAS_OFFSETS = (-1e-3, -5e-4, 0.0, 5e-4, 1e-3)
QUICK_CROP_S = 120.0


# --------------------------------------------------------------------------- E4: odometry sensitivity


@dataclass(frozen=True)
class OdometryRun:
    """One odometric trajectory: label, parameter, perturbation, t (N,), xy (N, 2), yaw (N,), final errors."""

    label: str
    parameter: str
    perturbation: float
    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    final_position_m: float
    final_yaw_deg: float
    max_position_m: float

    def row(self) -> dict[str, Any]:
        return {"experiment": "E4", "parameter": self.parameter, "perturbation": self.perturbation,
                "label": self.label, "final_position_m": self.final_position_m,
                "final_yaw_deg": self.final_yaw_deg, "max_position_m": self.max_position_m}


def integrate_odometry(t: np.ndarray, wR: np.ndarray, wL: np.ndarray, RR, RL, track_width_m: float,
                       start: tuple[float, float, float], yaw_rate: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Dead reckoning with the shared model's rule (paper eq. 2, forward Euler between samples).

    t (N,) [s]; wR, wL (N,) measured wheel speeds [rad/s]; RR, RL radii [m]
    (scalars or (N,)); yaw_rate (N,) [rad/s]: use it for the heading (gyro
    minus bias) instead of the wheels' (wR RR - wL RL) / T. Sample k moves the
    pose from t_k to t_{k+1}. Returns xy (N, 2), yaw (N,).
    """
    t = np.asarray(t, dtype=float)
    states = np.zeros((STATE_DIM, t.size))  # states as columns: the shared model's body_velocity is elementwise
    states[S.WR], states[S.WL], states[S.RR], states[S.RL] = wR, wL, RR, RL
    # body_velocity uses the radii of the states and only the track width of the geometry
    model = DiffDriveModel(RobotGeometry(track_width_m, float(np.mean(RR)), float(np.mean(RL))))
    v, r_wheels = model.body_velocity(states)
    r = r_wheels if yaw_rate is None else np.asarray(yaw_rate, dtype=float)
    dt = np.diff(t)
    yaw = start[2] + np.concatenate([[0.0], np.cumsum(r[:-1] * dt)])
    x = start[0] + np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(yaw[:-1]) * dt)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(yaw[:-1]) * dt)])
    return np.column_stack([x, y]), yaw


def odometry_sensitivity(log: Log, robot_config: RobotConfig, radius_errors: Sequence[float] = RADIUS_ERRORS,
                         bias_offsets: Sequence[float] = BIAS_OFFSETS,
                         encoders: str = "encoders", gyro: str = "gyro") -> list[OdometryRun]:
    """E4: odometry of a simulated log with the TRUE parameters perturbed (needs reference and calibration truth).

    Radius sweep: wheel odometry (heading from the wheels) with R_L (1 + e).
    Bias sweep: distance from the wheels, heading from the gyro minus (b + offset).
    """
    if log.reference is None or log.calibration_truth is None:
        raise LogError(f"log {log.name!r}: the sensitivity analysis needs ground truth and calibration truth "
                       "(a simulated log)")
    enc = log.source(encoders)
    t = enc.t
    wR, wL = enc.z[:, 0], enc.z[:, 1]
    truth = log.calibration_truth.at(t)
    RR, RL, b = truth[:, 0], truth[:, 1], truth[:, 2]
    ref_xy, ref_yaw = log.reference.interpolate(t)
    keep = np.isfinite(ref_xy[:, 0])
    t, wR, wL, RR, RL, b, ref_xy, ref_yaw = (a[keep] for a in (t, wR, wL, RR, RL, b, ref_xy, ref_yaw))
    start = (float(ref_xy[0, 0]), float(ref_xy[0, 1]), float(ref_yaw[0]))
    T = robot_config.geometry.track_width_m
    g = log.source(gyro)
    rate = np.interp(t, g.t, g.z[:, 0])
    out = []

    def finish(label, parameter, pert, xy, yaw):
        pos = np.linalg.norm(xy - ref_xy, axis=1)
        yaw_err = np.degrees(np.abs(wrap_angle(yaw - ref_yaw)))
        out.append(OdometryRun(label, parameter, float(pert), t, xy, yaw, float(pos[-1]), float(yaw_err[-1]),
                               float(np.max(pos))))

    for e in radius_errors:
        xy, yaw = integrate_odometry(t, wR, wL, RR, RL * (1.0 + e), T, start)
        finish(f"{100 * e:+.1f} % R_L" if e else "true R_L", "left_radius_rel", e, xy, yaw)
    for db in bias_offsets:
        xy, yaw = integrate_odometry(t, wR, wL, RR, RL, T, start, yaw_rate=rate - (b + db))
        finish(f"{1e3 * db:+.1f} mrad/s bias" if db else "true bias", "gyro_bias_rad_s", db, xy, yaw)
    return out


# --------------------------------------------------------------------------- the whole paper


@dataclass
class PaperResult:
    """What ``run_paper`` produced: the groups of runs, E4, summary numbers, written paths."""

    out_dir: Path
    groups: list[GroupResult]
    sensitivity: list[OdometryRun]
    summary: dict[str, Any]
    elapsed_s: float
    results: Path | None = None
    report: Path | None = None
    figures: list[Path] = field(default_factory=list)

    @property
    def cases(self) -> list[CaseResult]:
        return [c for g in self.groups for c in g.cases]

    def e3_reduction(self, estimator: str, seed: int = 0) -> float | None:
        """Drift reduction [%] of E3 for one estimator (and seed)."""
        row = self.summary["E3"].get(f"{estimator}@sim:{seed}")
        return None if row is None else row["reduction_pct"]


def paper_groups(seeds: Sequence[int] = (0,), estimators: Sequence[str] = ("ekf", "smoother"),
                 quick: bool = False, robot_config: RobotConfig | None = None) -> list[GroupSpec]:
    """The run groups of E1, E2 and E3 (E4 needs no estimator)."""
    runs = tuple(RunSpec(e, c) for e in estimators for c in (True, False))
    groups: list[GroupSpec] = []
    for seed in seeds:
        spec = f"sim:{seed}"
        short: str | Log = spec
        if quick:
            from compare.io.open_log import open_log

            short = crop_log(open_log(spec, robot_config=robot_config), QUICK_CROP_S)
        # E3 first (the longest), then E1 and E2
        groups.append(GroupSpec(spec, builtin_scenario("e3_total_outage"), runs, "E3"))
        for name, _ in E1_SCENARIOS:
            groups.append(GroupSpec(short, builtin_scenario(name), runs, "E1"))
        nominal = dataclasses.replace(builtin_scenario("nominal"), name="e2_all_sources", experiment="E2",
                                      description="All sources fused (E2: coherency with and without estimation).")
        groups.append(GroupSpec(short, nominal, runs, "E2"))
    return groups


def _by(groups: Sequence[GroupResult], experiment: str) -> list[GroupResult]:
    return [g for g in groups if g.experiment == experiment]


def _seed_of(group: GroupResult) -> str:
    return group.spec.log_label if not isinstance(group.spec.log, Log) else group.log_name


def e3_summary(groups: Sequence[GroupResult]) -> dict[str, Any]:
    """Per estimator and log: final drift with / without estimation and the reduction [%]."""
    out: dict[str, Any] = {}
    for g in _by(groups, "E3"):
        for est in dict.fromkeys(c.estimator for c in g.cases):
            on = next((c for c in g.cases if c.estimator == est and c.calibration and c.metrics), None)
            off = next((c for c in g.cases if c.estimator == est and not c.calibration and c.metrics), None)
            if on is None or off is None or not on.metrics["outage"] or not off.metrics["outage"]:
                continue
            w_on, w_off = on.metrics["outage"][-1], off.metrics["outage"][-1]
            d_on, d_off = w_on["drift_m"], w_off["drift_m"]
            red = None if not d_off else 100.0 * (1.0 - d_on / d_off)
            out[f"{est}@{g.spec.log_label}"] = {
                "estimator": est, "log": g.spec.log_label, "distance_m": w_on["distance_m"],
                "t0": w_on["t0"], "t1": w_on["t1"], "drift_with_m": d_on, "drift_without_m": d_off,
                "yaw_drift_with_deg": w_on["yaw_drift_deg"], "yaw_drift_without_deg": w_off["yaw_drift_deg"],
                "reduction_pct": red}
    return out


def e2_checks(groups: Sequence[GroupResult], robot_config: RobotConfig, warmup_s: float = 5.0):
    """(group, case, CoherencyCheck) for every E2 run."""
    out = []
    for g in _by(groups, "E2"):
        for c in g.cases:
            if c.metrics is None:
                continue
            coh = coherency_check((c.t, c.x), robot_config.with_calibration(c.calibration),
                                  t_from=g.t_origin + warmup_s)
            out.append((g, c, coh))
    return out


def e2_summary(groups: Sequence[GroupResult], robot_config: RobotConfig) -> list[dict[str, Any]]:
    """Per E2 run: the coherency figures of the report's E2 table (None where the run has no ticks)."""
    rows = []
    for g, c, coh in e2_checks(groups, robot_config):
        empty = coh.t.size == 0
        rows.append({
            "log": _seed_of(g), "estimator": c.estimator, "calibration": c.calibration,
            "final_distance_error_m": None if empty else coh.final_distance_error_m,
            "max_abs_distance_error_m": None if empty else float(np.max(np.abs(coh.distance_error_m))),
            "final_yaw_error_deg": None if empty else coh.final_yaw_error_deg,
            "max_abs_yaw_error_deg": None if empty else float(np.degrees(np.max(np.abs(coh.yaw_error_rad)))),
            "distance_m": None if empty else float(coh.s_pose_m[-1])})
    return rows


def run_paper(out_dir: str | Path, seeds: Sequence[int] = (0,), estimators: Sequence[str] = ("ekf", "smoother"),
              progress: Progress | None = None, *, quick: bool = False, workers: int | None = None,
              figures: bool = True, robot_config: RobotConfig | None = None) -> PaperResult:
    """Reproduce E1-E4 on the simulated robot and write results.json, report.md, figures/, config/."""
    from compare.estimators import ESTIMATOR_NAMES
    from compare.io.config import load_robot_config
    from compare.io.topicmap import load_topic_map

    if not seeds:
        raise ConfigError("give at least one seed")
    bad = [e for e in estimators if e not in ESTIMATOR_NAMES]
    if bad or not estimators:
        raise ConfigError(f"unknown estimator(s) {', '.join(bad) or '(none)'}; known: {', '.join(ESTIMATOR_NAMES)}")
    t_start = time.perf_counter()
    robot = robot_config or load_robot_config()
    out = Path(out_dir)
    make_dir(out)
    specs = paper_groups(seeds, estimators, quick, robot)
    workers = default_workers() if workers is None else workers
    groups = run_groups(specs, robot, None, workers=workers, progress=progress)

    from compare.io.open_log import open_log

    sensitivity: list[OdometryRun] = []
    for seed in seeds:
        sensitivity += odometry_sensitivity(open_log(f"sim:{seed}", robot_config=robot), robot)
    summary = {"E2": e2_summary(groups, robot), "E3": e3_summary(groups),
               "E4": [r.row() for r in sensitivity]}
    elapsed = time.perf_counter() - t_start
    result = PaperResult(out, groups, sensitivity, summary, elapsed)

    meta = run_metadata()
    meta.update(command="paper", seeds=list(seeds), estimators=list(estimators), quick=quick, workers=workers,
                paper=PAPER)
    figs: list[Path] = []
    if figures:
        figs = paper_figures(result, robot, out / "figures")
    result.elapsed_s = time.perf_counter() - t_start
    meta["elapsed_s"] = result.elapsed_s
    doc = results_document(groups, meta)
    doc["sensitivity"] = summary["E4"]
    doc["summary"] = {"E2": summary["E2"], "E3": summary["E3"]}
    result.results = write_json(out / "results.json", doc)
    write_resolved_config(out / "config", robot, load_topic_map(), [g.scenario for g in groups],
                          {"seeds": list(seeds), "estimators": list(estimators), "quick": quick,
                           "radius_errors": list(RADIUS_ERRORS), "bias_offsets_rad_s": list(BIAS_OFFSETS)})
    result.figures = figs
    result.report = out / "report.md"
    result.report.write_text(paper_markdown(result, robot))
    return result


# --------------------------------------------------------------------------- figures


def paper_figures(result: PaperResult, robot: RobotConfig, out: Path) -> list[Path]:
    from compare import figures as F

    written: list[Path] = []
    groups = result.groups
    label_of = dict(E1_SCENARIOS)
    e1 = _by(groups, "E1")
    for seed_label in dict.fromkeys(_seed_of(g) for g in e1):
        gs = [g for g in e1 if _seed_of(g) == seed_label]
        columns = {label_of[g.scenario.name]: g.cases for g in gs}
        suffix = "" if len(result.summary["E3"]) <= len(set(c.estimator for c in result.cases)) else \
            "_" + seed_label.replace(":", "")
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
    for g in _by(groups, "E3")[:1]:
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
        from compare.io.open_log import open_log

        log0 = open_log(f"sim:{0 if not groups else _first_seed(groups)}", robot_config=robot)
        rad = [(r.label, r.xy) for r in sens if r.parameter == "left_radius_rel"][:len(RADIUS_ERRORS)]
        bias = [(r.label, r.xy) for r in sens if r.parameter == "gyro_bias_rad_s"][:len(BIAS_OFFSETS)]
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


def _case(cases, est, cal):
    return next((c for c in cases if c.estimator == est and c.calibration == cal and c.metrics), None)


def paper_markdown(result: PaperResult, robot: RobotConfig) -> str:
    groups = result.groups
    estimators = list(dict.fromkeys(c.estimator for c in result.cases))
    label_of = dict(E1_SCENARIOS)
    meta_seeds = sorted({g.spec.log_label for g in groups if not isinstance(g.spec.log, Log)})
    e3_len = None
    for g in _by(groups, "E3")[:1]:
        if g.reference is not None:
            e3_len = (g.duration_s, float(g.reference.path_length()[-1]))
    lines = ["# locbench paper: Section V (E1-E3) and the sensitivity analysis (E4) on the simulated Yape", "",
             f"Estimators: {', '.join(estimators)}, each with model-uncertainty estimation (radii and gyro bias "
             "estimated online, 'cal on') and without (held at the nominal 0.125 m / 0 rad/s, 'cal off'). "
             f"Logs: {', '.join(meta_seeds) or 'sim'} (the built-in simulated Yape main run"
             + (f", {e3_len[0]:.0f} s, {e3_len[1]:.0f} m" if e3_len else "") + "). "
             f"Total time {result.elapsed_s:.0f} s.", ""]
    e3g = _by(groups, "E3")
    if e3g and e3g[0].calibration_truth is not None:
        ct = e3g[0].calibration_truth
        lines += [f"Simulator truth: R_R = {1e3 * ct.RR[0]:.2f} mm, R_L = {1e3 * ct.RL[0]:.2f} mm "
                  f"(nominal {1e3 * robot.geometry.wheel_radius_right_m:.1f} mm: "
                  f"{100 * (ct.RR[0] / robot.geometry.wheel_radius_right_m - 1):+.2f} % and "
                  f"{100 * (ct.RL[0] / robot.geometry.wheel_radius_left_m - 1):+.2f} %), gyro bias "
                  f"{1e3 * ct.b[0]:+.2f} mrad/s (slowly walking). Errors are causal (what the robot would use), "
                  "with the first 5 s (convergence from a vague prior) excluded.", ""]
    if result.figures:
        lines += ["Figures: " + ", ".join(f"[{p.name}](figures/{p.name})" for p in result.figures), ""]

    # ---- E3 first: the headline
    lines += ["## E3: loss of all absolute sources for 130 s from t = 220 s (Figs. 7, 8)", ""]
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

    # ---- E1
    lines += ["## E1: loss of one absolute source (Figs. 4, 5)", ""]
    rows = []
    for g in _by(groups, "E1"):
        for c in g.cases:
            if c.metrics is None:
                rows.append([label_of.get(g.scenario.name, g.scenario.name), c.estimator, fmt(c.calibration),
                             "FAILED"] + ["-"] * 6)
                continue
            vm, vg = c.metrics.get("vs_map_pose") or {}, c.metrics.get("vs_gnss") or {}
            pm, ym, pg = vm.get("position") or {}, vm.get("yaw_deg") or {}, vg.get("position") or {}
            rows.append([f"{label_of.get(g.scenario.name, g.scenario.name)} ({_seed_of(g)})", c.estimator,
                         fmt(c.calibration), fmt(pm.get("median")), fmt(pm.get("p95")), fmt(ym.get("median"), 2),
                         fmt(pg.get("median")), fmt(pg.get("p95")), fmt(c.metrics["position_rmse_m"]),
                         fmt(c.metrics["yaw_rmse_deg"], 2)])
    lines += [markdown_table(["fused inputs", "estimator", "calibration", "vs map pose: pos median [m]",
                              "pos p95 [m]", "yaw median [deg]", "vs GNSS: pos median [m]", "pos p95 [m]",
                              "vs truth: pos RMSE [m]", "yaw RMSE [deg]"], rows), ""]
    gnss_only = [g for g in _by(groups, "E1") if g.scenario.name == "e1_gnss_only"]
    ekf_gnss = _case(gnss_only[0].cases, estimators[0], True) if gnss_only else None
    if ekf_gnss is not None:
        ym = ((ekf_gnss.metrics.get("vs_map_pose") or {}).get("yaw_deg") or {}).get("median")
        lines += [f"Paper: with GNSS only (no yaw measurement at all) the yaw error against Cartographer keeps a "
                  f"median of {PAPER['E1_gnss_only_yaw_median_deg']:.0f} deg. Ours ({estimators[0]}, cal on): "
                  f"{fmt(ym, 2)} deg against the simulated map pose. Against a source that is fused the error is "
                  "close to that source's own noise (the paper's 'close to the raw sensor data'); against the "
                  "withheld source it also contains the two sources' mutual disagreement (simulated noise and, "
                  "for GNSS, the covered area with multipath at the end of the run).", ""]

    # ---- E2
    lines += ["## E2: model-uncertainty estimation and the coherency of position and velocity states (Fig. 6)", ""]
    e2 = result.summary["E2"] if "E2" in result.summary else e2_summary(groups, robot)
    rows = [[v["estimator"], fmt(v["calibration"]), fmt(v["final_distance_error_m"], 3),
             fmt(v["max_abs_distance_error_m"], 3), fmt(v["final_yaw_error_deg"], 2),
             fmt(v["max_abs_yaw_error_deg"], 2), fmt(v["distance_m"], 1)] for v in e2]
    lines += [markdown_table(["estimator", "calibration", "distance error at the end [m]", "max |distance error| [m]",
                              "yaw error at the end [deg]", "max |yaw error| [deg]", "distance [m]"], rows), ""]
    lines += ["Distance error = path length of the estimated positions minus the integral of the estimated speed; "
              "yaw error = estimated yaw minus the integral of the estimated yaw rate "
              "(`compare.metrics.coherency_check`). Paper: without estimation both diverge; with it the distance "
              "drift is much smaller and the yaw drift disappears after convergence.", ""]

    # ---- E4
    lines += ["## E4: sensitivity of odometry to a left-radius error and a gyro bias (Fig. 3)", ""]
    rows = [[r.parameter, r.label, fmt(r.final_position_m, 2), fmt(r.max_position_m, 2), fmt(r.final_yaw_deg, 1)]
            for r in result.sensitivity]
    lines += [markdown_table(["parameter", "perturbation", "final position error [m]", "max position error [m]",
                              "final yaw error [deg]"], rows), ""]
    lines += ["Odometry from the true start pose over the whole main run, integrating the measured wheel speeds "
              "with the shared model (paper eq. 2) and the simulator's TRUE parameters, one perturbed. Left-radius "
              "sweep: heading from the wheels. Bias sweep: distance from the wheels, heading from the gyro. The "
              "paper shows the trajectories only (no numbers); its point, that fractions of a percent and fractions "
              "of a mrad/s already move the end point by metres, is what the table shows.", ""]

    # ---- runtime
    lines += ["## Runtime", "", runtime_summary_table(result.cases), "",
              "Step time = wall time of one `step` (one 60 Hz tick), `time.perf_counter_ns`; real-time factor = "
              "log duration / total step time. Runs were executed in parallel worker processes, so the times "
              "include contention for the two cores. The paper runs its EKF online on a Jetson Xavier at 60 Hz "
              "and gives no timing.", ""]

    # ---- differences
    lines += ["## Where we differ from the paper, and why", "",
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
    if any(c.error for c in result.cases):
        lines += ["## Failed runs", ""] + [f"- {c.scenario} / {c.estimator} cal={c.calibration}: {c.error}"
                                           for c in result.cases if c.error] + [""]
    return "\n".join(lines)
