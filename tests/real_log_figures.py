"""The regression figures of the real logs: how each is computed, what it means, its default tolerance.

``tests/regression/real_logs.yaml`` holds the reviewed values (and their tolerances);
``tests/integration/test_real_logs.py`` recomputes every figure and compares it with that file;
``python tests/update_baselines.py`` recomputes them and rewrites the file. A figure is
computed by one function of a group (one group: one set of runs on one log), so the test
and the update command cannot disagree on how.

Logs: ``husky_test1.bag`` (robot_localization's Husky, no ground truth: GNSS withheld
from 220 s for 130 s and scored against the withheld fixes) and UTIAS MRCLAM D6 robot 1
(motion-capture truth; the map pose withheld for the same window), both with the
committed configs (configs/robots/husky.yaml, configs/sources/husky.yaml,
configs/robots/mrclam.yaml and the scenarios husky_gnss_outage_130s, mrclam_pose_outage_130s).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from compare.estimators import make_estimator
from compare.harness.runner import RunResult, run_estimator
from compare.harness.time_offsets import apply_time_offsets
from compare.io.bags import read_log
from compare.io.config import builtin_config, load_robot_config
from compare.io.textlog import read_mrclam
from compare.log import Log
from compare.metrics.score import score_run
from compare.scenarios.scenario import builtin_scenario
from fusion.config import RobotConfig
from fusion.state import S

#: physical bound of the real-log tests: no estimator's error at the end of a 130 s outage reaches this
#: fraction of the distance travelled in it (the worst baseline figure, the Husky EKF with calibration: 14 %)
MAX_DRIFT_PER_DISTANCE = 0.25


@dataclass(frozen=True)
class Figure:
    """One computed figure: value, what it is, and the defaults a NEW baseline entry gets
    (better: lower | higher | none; tolerance: {"rel": r} or {"abs": a})."""

    value: float
    what: str
    better: str = "lower"
    tolerance: dict[str, float] | None = None

    def default_tolerance(self) -> dict[str, float]:
        return dict(self.tolerance or {"rel": 0.03})


# --------------------------------------------------------------------------- the logs (read once per process)


@cache
def husky_config() -> RobotConfig:
    return load_robot_config(builtin_config("robots", "husky.yaml"))


HUSKY_TOPICS = builtin_config("sources", "husky.yaml")


@cache
def husky_log_as_read() -> Log:
    """The bag as read, before the robot config's time offsets."""
    from tests.data_paths import require

    return read_log(require("husky_test1.bag"), HUSKY_TOPICS, husky_config())


@cache
def husky_log() -> Log:
    # the source time offsets of the robot config, as the harness applies them when it prepares a log
    return apply_time_offsets(husky_log_as_read(), husky_config())


@cache
def mrclam_config() -> RobotConfig:
    return load_robot_config(builtin_config("robots", "mrclam.yaml"))


@cache
def mrclam_log() -> Log:
    from tests.data_paths import data_dir, require

    require("mrclam", "D6_R1")
    return apply_time_offsets(read_mrclam(data_dir() / "mrclam" / "D6_R1", mrclam_config(), seed=0), mrclam_config())


def with_calibration(config: RobotConfig, calibration: bool) -> RobotConfig:
    """As ``locbench compare`` runs "cal on": the config's own groups (its estimator.calibrate, chosen by
    ``locbench tune --select-calibration``), or the paper's radii and bias when it calibrates none."""
    if calibration and config.calibrate:
        return config
    return config.with_calibration(calibration)


@dataclass(frozen=True)
class HuskyProtocol:
    """The input log (GNSS out in the window), the window, all fixes, and the fixes inside the window."""

    inputs: Log
    windows: list[tuple[float, float]]
    gnss: Any
    in_window: Any


@cache
def husky_protocol() -> HuskyProtocol:
    log = husky_log()
    scenario = builtin_scenario("husky_gnss_outage_130s")
    windows = scenario.outage_windows(log)
    gnss = log.source("gnss")
    ((t0, t1),) = windows
    return HuskyProtocol(scenario.apply(log), windows, gnss, gnss.select((gnss.t >= t0) & (gnss.t <= t1)))


def initialized_at(run: RunResult) -> float:
    """When the run's estimator knew its pose [s] (inf: never): where its scores start, as the harness does."""
    return math.inf if run.initialized_at_s is None else run.initialized_at_s


@dataclass(frozen=True)
class ProtocolRun:
    run: RunResult
    window: dict[str, Any]  # score_run against the fixes inside the window
    drift: dict[str, Any]  # the outage entry of score_run against all fixes


@cache
def husky_run(estimator: str, calibration: bool) -> ProtocolRun:
    config = with_calibration(husky_config(), calibration)
    p = husky_protocol()
    run = run_estimator(make_estimator(estimator, config), p.inputs, rate_hz=config.estimator.rate_hz)
    window = score_run(run, p.inputs, p.in_window, p.windows, config, initialized_at_s=initialized_at(run)).to_dict()
    drift = score_run(run, p.inputs, p.gnss, p.windows, config,
                      initialized_at_s=initialized_at(run)).to_dict()["outage"][0]
    return ProtocolRun(run, window, drift)


def pose_outage_run(log: Log, config: RobotConfig) -> tuple[RunResult, dict[str, Any]]:
    """The EKF with the map pose withheld 220-350 s (mrclam_pose_outage_130s), scored against the ground truth."""
    scenario = builtin_scenario("mrclam_pose_outage_130s")
    inputs = scenario.apply(log)
    run = run_estimator(make_estimator("ekf", config), inputs, rate_hz=config.estimator.rate_hz)
    return run, score_run(run, inputs, log.reference, scenario.outage_windows(log), config,
                          initialized_at_s=initialized_at(run)).to_dict()


@cache
def mrclam_run(calibration: bool) -> tuple[RunResult, dict[str, Any]]:
    return pose_outage_run(mrclam_log(), with_calibration(mrclam_config(), calibration))


@cache
def tuc_config() -> RobotConfig:
    return load_robot_config(builtin_config("robots", "tuc.yaml"))


@cache
def tuc_log() -> Log:
    from compare.open_log import open_log
    from tests.data_paths import data_dir, require

    require("tuc_slam", "Lecture_Hall_Input.txt")
    require("tuc_slam", "Lecture_Hall_GT.txt")
    log = open_log(str(data_dir() / "tuc_slam" / "Lecture_Hall"), tuc_config(),
                   builtin_config("sources", "tuc_lecture_hall.yaml"))
    return apply_time_offsets(log, tuc_config())


@cache
def tuc_run(calibration: bool) -> tuple[RunResult, dict[str, Any]]:
    """The EKF on the TUC Lecture Hall run, map pose withheld 220-350 s (the MRCLAM protocol's scenario)."""
    return pose_outage_run(tuc_log(), with_calibration(tuc_config(), calibration))


def husky_odometry_yaw_rate(log: Log, config: RobotConfig) -> np.ndarray:
    """Yaw rate [rad/s] of the odometry twist at the encoder stamps (the twist's own 1.0406 m track)."""
    enc = log.source("encoders")
    g = config.geometry
    return (enc.z[:, 0] * g.wheel_radius_right_m - enc.z[:, 1] * g.wheel_radius_left_m) / 1.0406


# --------------------------------------------------------------------------- the groups of figures

CAL = {True: "cal_on", False: "cal_off"}
ON_OFF = {True: "with calibration", False: "without calibration (radii and bias nominal)"}
HUSKY_WINDOW = "husky_test1.bag, GNSS withheld 220-350 s"


def husky_ekf() -> dict[str, Figure]:
    out = {}
    for cal in (True, False):
        r = husky_run("ekf", cal)
        key = f"husky.ekf.{CAL[cal]}"
        out[f"{key}.window_rmse_m"] = Figure(r.window["position_rmse_m"],
                                             f"EKF {ON_OFF[cal]}, {HUSKY_WINDOW}: position RMSE vs the withheld fixes [m]")
        out[f"{key}.window_max_m"] = Figure(r.window["position"]["max"],
                                            f"EKF {ON_OFF[cal]}, {HUSKY_WINDOW}: largest error vs a withheld fix [m]")
        out[f"{key}.drift_m"] = Figure(r.drift["drift_m"],
                                       f"EKF {ON_OFF[cal]}, {HUSKY_WINDOW}: error vs GNSS at the end of the window [m]")
    return out


def husky_smoother() -> dict[str, Figure]:
    r = husky_run("smoother", False)
    what = f"iSAM2 smoother without calibration, {HUSKY_WINDOW}"
    return {"husky.smoother.cal_off.window_rmse_m": Figure(r.window["position_rmse_m"],
                                                           f"{what}: position RMSE vs the withheld fixes [m]"),
            "husky.smoother.cal_off.drift_m": Figure(r.drift["drift_m"],
                                                     f"{what}: error vs GNSS at the end of the window [m]")}


def husky_references() -> dict[str, Figure]:
    return {f"husky.{name}.window_rmse_m": Figure(husky_run(name, True).window["position_rmse_m"],
                                                  f"{name} (reference estimator), {HUSKY_WINDOW}: position RMSE vs "
                                                  f"the withheld fixes [m]")
            for name in ("dead-reckoning", "generic-ekf")}


def husky_odometry() -> dict[str, Figure]:
    # the paper's calibration states (radii and bias, uncertain from their prior; never corrected without GNSS)
    log, config = husky_log(), with_calibration(husky_config(), True)
    odometry = log.with_sources({n: s for n, s in log.sources.items() if n != "gnss"})
    config = config.with_sources(["encoders", "gyro"])
    run = run_estimator(make_estimator("ekf", config), odometry, rate_hz=config.estimator.rate_hz)
    end = float(np.hypot(*run.x[-1, :2]))
    return {"husky.ekf.odometry_only.end_distance_m": Figure(
        end, "EKF on encoders + gyro only (no GNSS), husky_test1.bag: distance of the end point from the start [m] "
             "(the GNSS fixes end 13.5 m from the start)", better="none", tolerance={"abs": 0.5})}


def husky_track_fit() -> dict[str, Figure]:
    """k = IMU / odometry yaw rate (see configs/robots/husky.yaml, which derives the track from it)."""
    log, config = husky_log(), husky_config()
    enc, gyro = log.source("encoders"), log.source("gyro")
    wz_odom = husky_odometry_yaw_rate(log, config)

    def heading(t, w):
        return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])

    edges = np.arange(enc.t[0], enc.t[-1], 10.0)
    d_odom = np.diff(np.interp(edges, enc.t, heading(enc.t, wz_odom)))
    d_imu = np.diff(np.interp(edges, gyro.t, heading(gyro.t, gyro.z[:, 0])))
    turning = np.abs(d_odom) > 0.3
    k, _bias = np.linalg.lstsq(np.column_stack([d_odom[turning], np.full(turning.sum(), 10.0)]), d_imu[turning],
                               rcond=None)[0]
    total = heading(gyro.t, gyro.z[:, 0])[-1] / heading(enc.t, wz_odom)[-1]
    return {
        "husky.data.yaw_rate_ratio_turns": Figure(
            float(k), "husky_test1.bag data: IMU / odometry-twist yaw rate, LSQ with a bias over 10 s windows that "
                      "turn > 0.3 rad [-]", better="none", tolerance={"abs": 0.01}),
        "husky.data.yaw_rate_ratio_total": Figure(
            float(total), "husky_test1.bag data: IMU / odometry-twist total heading change over the bag [-]",
            better="none", tolerance={"abs": 0.01}),
    }


def mrclam_ekf() -> dict[str, Figure]:
    out = {}
    for cal in (True, False):
        run, score = mrclam_run(cal)
        outage = score["outage"][0]
        what = f"EKF {ON_OFF[cal]}, MRCLAM D6 robot 1, map pose withheld 220-350 s"
        key = f"mrclam.ekf.{CAL[cal]}"
        out[f"{key}.rmse_m"] = Figure(score["position_rmse_m"], f"{what}: position RMSE vs motion capture, whole run [m]")
        out[f"{key}.drift_m"] = Figure(outage["drift_m"], f"{what}: position error at the end of the window [m]")
        out[f"{key}.yaw_drift_deg"] = Figure(outage["yaw_drift_deg"], f"{what}: yaw error at the end of the window [deg]")
        groups = with_calibration(mrclam_config(), cal).calibrate if cal else ()
        if "radii" in groups:
            for side, index in (("right", S.RR), ("left", S.RL)):
                out[f"{key}.final_radius_{side}_m"] = Figure(
                    float(run.x[-1, index]), f"{what}: estimated {side} wheel radius at the end [m] (nominal 0.036 m; "
                                             "it absorbs the command-vs-real speed error)",
                    better="none", tolerance={"abs": 0.0005})
        if "track" in groups:
            out[f"{key}.final_track_m"] = Figure(
                float(run.x[-1, S.T]), f"{what}: estimated effective track at the end [m] (nominal 0.258 m; it "
                                       "absorbs the commanded-vs-real yaw rate)", better="none", tolerance={"abs": 0.005})
    return out


def tuc_ekf() -> dict[str, Figure]:
    out = {}
    for cal in (True, False):
        run, score = tuc_run(cal)
        outage = score["outage"][0]
        what = f"EKF {ON_OFF[cal]}, TUC Lecture Hall, map pose withheld 220-350 s"
        key = f"tuc.ekf.{CAL[cal]}"
        out[f"{key}.rmse_m"] = Figure(score["position_rmse_m"], f"{what}: position RMSE vs the ground truth, whole run [m]")
        out[f"{key}.drift_m"] = Figure(outage["drift_m"], f"{what}: position error at the end of the window [m]")
        out[f"{key}.yaw_drift_deg"] = Figure(outage["yaw_drift_deg"], f"{what}: yaw error at the end of the window [deg]")
    return out


#: group name -> function computing its figures (each group: one set of runs on one log)
GROUPS: dict[str, Callable[[], dict[str, Figure]]] = {
    "husky_ekf": husky_ekf,
    "husky_smoother": husky_smoother,
    "husky_references": husky_references,
    "husky_odometry": husky_odometry,
    "husky_track_fit": husky_track_fit,
    "mrclam_ekf": mrclam_ekf,
    "tuc_ekf": tuc_ekf,
}
