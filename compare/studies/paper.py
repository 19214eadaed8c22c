"""The paper's experiments (Section V, E1-E3) and its sensitivity analysis (Section IV-B, Fig. 3: E4).

``run_paper()`` runs them on the built-in simulated Yape (``sim:SEED``
main run) for every estimator (default the EKF and the smoother), each with
and without model-uncertainty estimation; ``compare.report.paper.write_paper``
writes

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
  map pose and against GNSS (``metrics.vs["map_pose"]``, ``metrics.vs["gnss"]``).
- E2 (Fig. 6): all sources fused; ``compare.metrics.coherency_check`` (distance
  from poses minus integrated speed, yaw minus integrated yaw rate).
- E3 (Figs. 7, 8): all absolute sources out for 130 s from t = 220 s
  (e3_total_outage); drift at the end of the loss, with and without estimation.
- E4 (Fig. 3): odometry (the shared model, eq. 2, integrating the measured
  wheel speeds) with a perturbed left radius (wheel odometry) and a perturbed
  gyro bias (wheels for distance, gyro for heading), from the true pose.

E1 "both" and E2 fuse every source of the same log: one computation, run
once and reported under both names (``identical_groups``).

``quick=True`` crops the logs of E1 and E2 to ``QUICK_CROP_S`` (E3 and E4 stay
complete) for tests; the command runs the full thing.

``presets=("ideal", "realistic")`` (``locbench paper --preset realistic``) adds
E3 on the simulator's realistic world (``sim:SEED:main:realistic``,
configs/sim/realistic.yaml: slip, skid-steer track, varying radii, a gyro scale
factor, correlated and late GNSS), a world the estimators' model does not
describe, with every calibration group subset (experiment tag
``E3_REALISTIC``, summary ``E3_realistic``). E1-E4 on the ideal world do not
change.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.estimators import check_estimator_names
from compare.harness.comparison import CaseResult, GroupResult, GroupSpec, comparison_runs, run_groups, run_metadata, runs_in_parallel
from compare.harness.executors import default_workers
from compare.harness.runner import Progress
from compare.log import Log, crop_log
from compare.metrics.consistency import coherency_check
from compare.metrics.stats import json_float
from compare.scenarios.scenario import Scenario, builtin_scenario
from fusion.angles import unwrap_angle
from fusion.config import RobotConfig
from fusion.errors import ConfigError, LogError
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import STATE_DIM, S, calibration_label

logger = logging.getLogger(__name__)

#: the experiment tag of E3 on the realistic world (``presets`` with "realistic")
E3_REALISTIC = "E3_REALISTIC"
#: the simulator worlds ``run_paper`` knows: the ideal one (E1-E4 always run there) and the realistic one
PAPER_PRESETS = ("ideal", "realistic")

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
    """One odometric trajectory: label, parameter, perturbation, t (N,), xy (N, 2), yaw (N,), final errors.

    ``final_yaw_unwrapped_deg`` is the heading error accumulated over the run (|yaw - reference yaw| with
    both unwrapped, e.g. 238 deg after a bias has turned the robot more than half a turn), not wrapped
    to +-180 deg, so a larger perturbation never shows a smaller error.
    """

    label: str
    parameter: str
    perturbation: float
    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    final_position_m: float
    final_yaw_unwrapped_deg: float
    max_position_m: float

    def row(self) -> dict[str, Any]:
        return {"experiment": "E4", "parameter": self.parameter, "perturbation": self.perturbation,
                "label": self.label, "final_position_m": self.final_position_m,
                "final_yaw_unwrapped_deg": self.final_yaw_unwrapped_deg, "max_position_m": self.max_position_m}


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
    v, r_wheels = (np.asarray(a, dtype=float) for a in model.body_velocity(states))  # per column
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
    # the integrated headings are continuous: compare them with a continuous reference heading
    ref_yaw = unwrap_angle(ref_yaw)
    start = (float(ref_xy[0, 0]), float(ref_xy[0, 1]), float(ref_yaw[0]))
    T = robot_config.geometry.track_width_m
    g = log.source(gyro)
    rate = np.interp(t, g.t, g.z[:, 0])
    out = []

    def finish(label, parameter, pert, xy, yaw):
        pos = np.linalg.norm(xy - ref_xy, axis=1)
        yaw_err = np.degrees(np.abs(yaw - ref_yaw))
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
    """What ``run_paper`` produced: the groups of runs (E1-E3), E4, the summary numbers, and its settings.

    elapsed_s: seconds the experiments took; robot_config: the config they
    ran with; metadata: versions, platform and settings for results.json.
    """

    groups: list[GroupResult]
    sensitivity: list[OdometryRun]
    summary: dict[str, Any]
    elapsed_s: float
    robot_config: RobotConfig
    metadata: dict[str, Any]
    seeds: tuple[int, ...] = (0,)
    estimators: tuple[str, ...] = ("ekf", "smoother")
    quick: bool = False
    differences: Any = None  # compare.studies.differences.Differences with --ekf-vs-smoother, else None
    presets: tuple[str, ...] = ("ideal",)

    @property
    def cases(self) -> list[CaseResult]:
        return [c for g in self.groups for c in g.cases]

    def e3_reduction(self, estimator: str, seed: int = 0) -> float | None:
        """Drift reduction [%] of E3 for one estimator (and seed)."""
        row = self.summary["E3"].get(f"{estimator}@sim:{seed}")
        return None if row is None else row["reduction_pct"]


def realistic_log_spec(seed: int) -> str:
    """The log spec of the realistic world's main run of one seed."""
    return f"sim:{seed}:main:realistic"


def check_presets(presets: Sequence[str]) -> tuple[str, ...]:
    """The presets in canonical order; "ideal" is always in (E1-E4 run there)."""
    unknown = [p for p in presets if p not in PAPER_PRESETS]
    if unknown:
        raise ConfigError(f"paper: unknown simulator preset(s) {', '.join(map(repr, unknown))}; "
                          f"known: {', '.join(PAPER_PRESETS)}")
    return tuple(p for p in PAPER_PRESETS if p == "ideal" or p in presets)


def paper_groups(seeds: Sequence[int] = (0,), estimators: Sequence[str] = ("ekf", "smoother"),
                 quick: bool = False, robot_config: RobotConfig | None = None,
                 presets: Sequence[str] = ("ideal",)) -> list[GroupSpec]:
    """The run groups of E1, E2 and E3 (E4 needs no estimator); with "realistic" in presets, also E3 on the
    realistic world with every calibration subset (after the ideal groups, so those run as before)."""
    runs = comparison_runs(estimators, "both")
    groups: list[GroupSpec] = []
    for seed in seeds:
        spec = f"sim:{seed}"
        short: str | Log = spec
        if quick:
            from compare.open_log import open_log

            short = crop_log(open_log(spec, robot_config=robot_config), QUICK_CROP_S)
        # E3 first (the longest), then E1 and E2
        groups.append(GroupSpec(spec, builtin_scenario("e3_total_outage"), runs, "E3"))
        for name, _ in E1_SCENARIOS:
            groups.append(GroupSpec(short, builtin_scenario(name), runs, "E1"))
        nominal = dataclasses.replace(builtin_scenario("nominal"), name="e2_all_sources", experiment="E2",
                                      description="All sources fused (E2: coherency with and without estimation).")
        groups.append(GroupSpec(short, nominal, runs, "E2"))
    if "realistic" in check_presets(presets):
        ablation_runs = comparison_runs(estimators, "ablation")
        for seed in seeds:
            groups.append(GroupSpec(realistic_log_spec(seed), builtin_scenario("e3_total_outage"), ablation_runs,
                                    E3_REALISTIC))
    return groups


def _unchanged_input(scenario: Scenario) -> bool:
    """True when the scenario gives the estimators the log as it is (no operation, nothing withheld)."""
    return not scenario.operations and not scenario.withheld


def identical_groups(specs: Sequence[GroupSpec]) -> dict[int, int]:
    """{index of a group: index of an earlier group whose runs are the same computation}.

    Two groups are the same computation when they run the same runs on the
    same log through scenarios that leave it unchanged (E1 "both" and E2, all
    sources fused): same ticks, same configs, same scores (neither has an
    outage window or a withheld reference). The later one is then a relabelled
    copy, not a second run.
    """
    same: dict[int, int] = {}
    for i, g in enumerate(specs):
        if not _unchanged_input(g.scenario):
            continue
        for j in range(i):
            h = specs[j]
            same_log = h.log is g.log or (isinstance(h.log, str) and h.log == g.log)
            if j not in same and same_log and h.runs == g.runs and _unchanged_input(h.scenario):
                same[i] = j
                break
    return same


def relabelled(result: GroupResult, spec: GroupSpec) -> GroupResult:
    """The result of an identical group (``identical_groups``) under another group's spec and scenario name."""
    cases = [dataclasses.replace(c, scenario=spec.scenario.name, experiment=spec.experiment, same_run_as=c.scenario)
             for c in result.cases]
    return dataclasses.replace(result, spec=spec, scenario=spec.scenario, cases=cases)


def groups_of(groups: Sequence[GroupResult], experiment: str) -> list[GroupResult]:
    """The groups of one experiment (E1, E2, E3)."""
    return [g for g in groups if g.experiment == experiment]


def group_log_label(group: GroupResult) -> str:
    """The log a group ran on: its spec ("sim:0"), or the name of an in-memory (cropped) log."""
    return group.spec.log_label if not isinstance(group.spec.log, Log) else group.log_name


def e3_summary(groups: Sequence[GroupResult]) -> dict[str, Any]:
    """Per estimator and log: final drift with / without estimation and the reduction [%]."""
    out: dict[str, Any] = {}
    for g in groups_of(groups, "E3"):
        for est in dict.fromkeys(c.estimator for c in g.cases):
            on = next((c for c in g.cases if c.estimator == est and c.calibration and c.metrics), None)
            off = next((c for c in g.cases if c.estimator == est and not c.calibration and c.metrics), None)
            m_on, m_off = (None, None) if on is None or off is None else (on.metrics, off.metrics)
            if m_on is None or m_off is None or m_on.last_outage is None or m_off.last_outage is None:
                continue
            w_on, w_off = m_on.last_outage, m_off.last_outage
            d_on, d_off = m_on.last_outage_drift_m, m_off.last_outage_drift_m
            red = None if not d_off or d_on is None else 100.0 * (1.0 - d_on / d_off)
            out[f"{est}@{g.spec.log_label}"] = {
                "estimator": est, "log": g.spec.log_label, "distance_m": json_float(w_on.distance_m),
                "t0": json_float(w_on.t0), "t1": json_float(w_on.t1), "drift_with_m": d_on, "drift_without_m": d_off,
                "yaw_drift_with_deg": json_float(w_on.yaw_drift_deg),
                "yaw_drift_without_deg": json_float(w_off.yaw_drift_deg), "reduction_pct": red}
    return out


def e3_ablation_summary(groups: Sequence[GroupResult], experiment: str = E3_REALISTIC) -> list[dict[str, Any]]:
    """Per run of an E3 calibration ablation: drift at the end of the loss and its ratio to the same
    estimator's run without calibration (None where that run failed or has no loss window)."""
    rows: list[dict[str, Any]] = []
    for g in groups_of(groups, experiment):
        off = {c.estimator: c.metrics.last_outage_drift_m for c in g.cases
               if c.metrics is not None and not c.calibration and c.metrics.last_outage is not None}
        for c in g.cases:
            metrics = c.metrics
            window = None if metrics is None else metrics.last_outage
            drift = None if metrics is None or window is None else metrics.last_outage_drift_m
            base = off.get(c.estimator)
            rows.append({"estimator": c.estimator, "log": g.spec.log_label, "calibration": calibration_label(c.calibrate),
                         "drift_m": drift, "yaw_drift_deg": None if window is None else json_float(window.yaw_drift_deg),
                         "distance_m": None if window is None else json_float(window.distance_m),
                         "ratio_to_off": None if drift is None or not base else drift / base,
                         "error": c.error})
    return rows


def e2_checks(groups: Sequence[GroupResult], robot_config: RobotConfig, warmup_s: float = 5.0):
    """(group, case, CoherencyCheck) for every E2 run."""
    out = []
    for g in groups_of(groups, "E2"):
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
            "log": group_log_label(g), "estimator": c.estimator, "calibration": c.calibration,
            "final_distance_error_m": None if empty else coh.final_distance_error_m,
            "max_abs_distance_error_m": None if empty else float(np.max(np.abs(coh.distance_error_m))),
            "final_yaw_error_deg": None if empty else coh.final_yaw_error_deg,
            "max_abs_yaw_error_deg": None if empty else float(np.degrees(np.max(np.abs(coh.yaw_error_rad)))),
            "distance_m": None if empty else float(coh.s_pose_m[-1])})
    return rows


def run_paper(seeds: Sequence[int] = (0,), estimators: Sequence[str] = ("ekf", "smoother"),
              progress: Progress | None = None, *, quick: bool = False, workers: int | None = None,
              robot_config: RobotConfig | None = None, ekf_vs_smoother: bool = False,
              presets: Sequence[str] = ("ideal",)) -> PaperResult:
    """Run E1-E3 (every estimator with and without estimation) and E4 on the simulated robot.

    presets: with "realistic", also E3 on the realistic world for every calibration subset
    (``paper_groups``; summary ``E3_realistic``, rows of ``e3_ablation_summary``).

    ekf_vs_smoother: also run the "EKF against smoother" runs (lag trade-off, late measurements,
    multipath, unknown heading: ``compare.studies.differences.run_differences`` on the first seed's
    log), after E1-E4 and timed apart (``differences.elapsed_s``), so E1-E4 do not change.

    Nothing is written here: ``compare.report.paper.write_paper`` writes
    results.json, report.md, figures/ and config/ of the result.
    """
    from compare.io.config import load_robot_config
    from compare.open_log import open_log

    if not seeds:
        raise ConfigError("give at least one seed")
    estimators = check_estimator_names(estimators)
    presets = check_presets(presets)
    t_start = time.perf_counter()
    robot = robot_config or load_robot_config()
    # simulated once here, before the workers fork (they inherit the simulator's cache); E4 reuses them
    main_logs = {seed: open_log(f"sim:{seed}", robot_config=robot) for seed in seeds}
    if "realistic" in presets:
        for seed in seeds:
            open_log(realistic_log_spec(seed), robot_config=robot)
    specs = paper_groups(seeds, estimators, quick, robot, presets)
    workers = default_workers() if workers is None else workers
    same = identical_groups(specs)  # E2 is E1 "both" relabelled: run once
    run_specs = [g for i, g in enumerate(specs) if i not in same]
    ran = dict(zip([i for i in range(len(specs)) if i not in same],
                   run_groups(run_specs, robot, None, workers=workers, progress=progress)))
    groups = [ran[i] if i in ran else relabelled(ran[same[i]], specs[i]) for i in range(len(specs))]
    sensitivity: list[OdometryRun] = []
    for seed in seeds:
        sensitivity += odometry_sensitivity(main_logs[seed], robot)
    summary = {"E2": e2_summary(groups, robot), "E3": e3_summary(groups),
               "E4": [r.row() for r in sensitivity]}
    if "realistic" in presets:
        summary["E3_realistic"] = e3_ablation_summary(groups)
    elapsed = time.perf_counter() - t_start
    differences = None
    if ekf_vs_smoother:
        from compare.studies.differences import run_differences

        differences = run_differences(f"sim:{seeds[0]}", robot)
    meta = run_metadata()
    meta.update(command="paper", seeds=list(seeds), estimators=list(estimators), quick=quick, workers=workers,
                presets=list(presets),
                parallel=runs_in_parallel(run_specs, workers), shared_runs={specs[i].scenario.name:
                specs[j].scenario.name for i, j in same.items()}, paper=PAPER, ekf_vs_smoother=bool(ekf_vs_smoother),
                ekf_vs_smoother_s=None if differences is None else differences.elapsed_s)
    return PaperResult(groups, sensitivity, summary, elapsed, robot, meta,
                       tuple(seeds), tuple(estimators), quick, differences, presets)
