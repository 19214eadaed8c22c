"""The simulated Yape-like differential-drive robot with known truth.

``simulate(seed, run)`` drives a route (``compare.sim.route``: the main
sidewalk/courtyard tour, the mapping run, or the laps of the "long" run),
integrates the truth at 1 kHz with the TRUE wheel radii (exact arc
integration; it agrees with ``fusion.model.DiffDriveModel.f`` to ~1e-7 m per
step), and samples the sensors a real Yape carries, one function per sensor
(``compare.sim.sensors``), as ``TopicRows``: /joint_states (100 Hz),
/imu/data (100 Hz), /gnss/fix (10 Hz, a covered area over the last seconds of
the main run) and /map_pose (20 Hz, in the map frame, which is rotated and
shifted from ENU by ``frames.T_map_enu``).

Header stamps carry jitter; bag record times add a latency. The truth (map
frame, the estimators' working frame) is kept at 200 Hz together with the
true calibration [RR, RL, b]. ``simulated_log(seed, run)`` converts the rows
through the very same topic-map conversion a bag read goes through, so it
equals writing the bags (``compare.sim.bags``) and reading them back.

Everything is deterministic for a given seed (numpy Generators spawned from
``SeedSequence([seed, run])``, one per noise process).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.converters import Datum, TopicRows, ns_to_s
from compare.io.topicmap import TopicMap, log_from_rows, resolve_topic_map
from compare.log import CalibrationTruth, Log, Trajectory
from compare.sim.config import SimConfig, TruthConfig, load_sim_config
from compare.sim.route import (
    LONG_RUN_DEFAULT_S,
    LONG_RUN_LAP_S,
    ROUTES,
    RUNS,
    Route,
    commanded_twist,
    integrate_arcs,
    long_route,
)
from compare.sim.sensors import (
    SensorClock,
    TruthSamples,
    simulate_encoders,
    simulate_gnss,
    simulate_gyro,
    simulate_map_pose,
)
from fusion.angles import wrap_angle
from fusion.config import RobotConfig, Transform2D
from fusion.errors import ConfigError, LogError
from fusion.measurements import GnssModel
from fusion.model import DiffDriveModel, RobotGeometry
from fusion.state import STATE_DIM, S

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimRun:
    """One simulated recording.

    truth_ns (M,) int64 stamps [ns]; truth (M, n) true state [X, Y, psi, wR,
    wL, RR, RL, b] in the map frame at truth.output_rate_hz; topics: the
    messages as ``TopicRows`` by topic; T_map_enu, datum: the site's frames.
    """

    name: str
    seed: int
    run: str
    truth_ns: np.ndarray
    truth: np.ndarray
    topics: dict[str, TopicRows]
    T_map_enu: Transform2D
    datum: Datum
    true_radius_right_m: float
    true_radius_left_m: float
    gnss_degraded_from_ns: int | None
    config: SimConfig

    @property
    def t(self) -> np.ndarray:
        return ns_to_s(self.truth_ns)

    @property
    def reference(self) -> Trajectory:
        return Trajectory(self.t, self.truth[:, [S.X, S.Y]], wrap_angle(self.truth[:, S.PSI]))

    @property
    def calibration_truth(self) -> CalibrationTruth:
        return CalibrationTruth(self.t, self.truth[:, S.RR], self.truth[:, S.RL], self.truth[:, S.B])

    @property
    def duration_s(self) -> float:
        return float((self.truth_ns[-1] - self.truth_ns[0]) * 1e-9)

    @property
    def distance_m(self) -> float:
        return float(self.reference.path_length()[-1])

    def metadata(self) -> dict[str, Any]:
        return {
            "source": "sim",
            "seed": self.seed,
            "run": self.run,
            "true_T_work_enu": self.T_map_enu,
            "datum": (self.datum.lat_deg, self.datum.lon_deg, self.datum.alt_m),
            "true_wheel_radius_right_m": self.true_radius_right_m,
            "true_wheel_radius_left_m": self.true_radius_left_m,
            "true_gyro_bias_rad_s": float(self.truth[0, S.B]),
            "epoch_unix_s": float(ns_to_s(self.truth_ns[:1])[0]),
            "gnss_degraded_from_t": None if self.gnss_degraded_from_ns is None
            else float(ns_to_s([self.gnss_degraded_from_ns])[0]),
        }


def run_name(seed: int, run: str) -> str:
    return f"yape_{run}_seed{seed}"


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def simulate(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
             robot_config: RobotConfig | None = None, duration_s: float | None = None,
             lap_s: float | None = None) -> SimRun:
    """Simulate one run ("main" ~420 s, "mapping" ~120 s, or "long") for a seed.

    duration_s: only for run "long" (default ``LONG_RUN_DEFAULT_S``): the main
    route repeated in laps of lap_s (default ``LONG_RUN_LAP_S``; ``long_route``)
    and cut to this length [s]. Long runs are
    not cached (an hour is ~0.5 GB of messages).

    Nominal geometry (track width, nominal radii) and the GNSS lever arm come
    from robot_config (default: the built-in yape); everything else from
    sim_config (default: configs/sim/yape.yaml). Deterministic for a seed.
    """
    if (duration_s is not None or lap_s is not None) and run != "long":
        raise LogError(f"duration_s and lap_s are only for the 'long' simulated run, not {run!r}")
    if run == "long":
        return _simulate(int(seed), run, sim_config or load_sim_config(), robot_config or _default_robot(),
                         LONG_RUN_DEFAULT_S if duration_s is None else float(duration_s),
                         LONG_RUN_LAP_S if lap_s is None else float(lap_s))
    if sim_config is None and robot_config is None:
        return _simulate_default(int(seed), run)
    return _simulate(int(seed), run, sim_config or load_sim_config(), robot_config or _default_robot())


def _default_robot() -> RobotConfig:
    from compare.io.config import load_robot_config

    return load_robot_config()


@functools.lru_cache(maxsize=8)
def _simulate_default(seed: int, run: str) -> SimRun:
    return _simulate(seed, run, load_sim_config(), _default_robot())


def true_motion(route: Route, config: TruthConfig, geometry: RobotGeometry, epoch_ns: int, bias_rng: np.random.Generator,
                n_steps_max: int | None = None) -> tuple[TruthSamples, float, float]:
    """The route driven with the TRUE radii on the integration grid: (truth, true RR [m], true RL [m]).

    config: the sim config's ``truth`` section; geometry: the nominal one (the
    true radii are its radii times 1 + the configured errors); epoch_ns: stamp
    of the first grid point; bias_rng: the gyro bias random walk's generator;
    n_steps_max: cut the commanded twist to this many steps (the "long" run).
    """
    rate = config.integration_rate_hz
    dt = 1.0 / rate
    step_ns = int(round(1e9 / rate))
    RR = geometry.wheel_radius_right_m * (1.0 + config.wheel_radius_right_error)
    RL = geometry.wheel_radius_left_m * (1.0 + config.wheel_radius_left_error)
    T = geometry.track_width_m
    v, r = commanded_twist(route, rate, config.max_accel_m_s2, config.max_yaw_accel_rad_s2)
    if n_steps_max is not None:
        v, r = v[:n_steps_max], r[:n_steps_max]
    n_steps = v.size
    pose = integrate_arcs(route.start, v, r, dt)
    v_pts = np.append(v, v[-1])  # twist held from each point on (last one repeated)
    r_pts = np.append(r, r[-1])
    # the wheel speeds that drive this twist with the TRUE radii (the shared model's inverse of eq. 2)
    wR, wL = DiffDriveModel(RobotGeometry(T, RR, RL)).wheel_speeds_from_body(v_pts, r_pts)
    bias = config.gyro_bias_rad_s + np.concatenate(
        [[0.0], np.cumsum(bias_rng.normal(0.0, config.gyro_bias_walk_rad_s_sqrt_s * math.sqrt(dt), n_steps))])
    state = np.empty((n_steps + 1, STATE_DIM))
    state[:, S.X], state[:, S.Y], state[:, S.PSI] = pose.T
    state[:, S.WR], state[:, S.WL] = wR, wL
    state[:, S.RR], state[:, S.RL], state[:, S.B] = RR, RL, bias
    grid_ns = epoch_ns + step_ns * np.arange(n_steps + 1, dtype=np.int64)
    return TruthSamples(state, wR, wL, r_pts, bias, grid_ns, rate), RR, RL


def _simulate(seed: int, run: str, cfg: SimConfig, robot: RobotConfig, duration_s: float | None = None,
              lap_s: float | None = None) -> SimRun:
    if run not in ROUTES and run != "long":
        raise LogError(f"unknown simulated run {run!r}; runs: {', '.join(RUNS)}")
    if seed < 0:
        raise LogError(f"simulation seed must be >= 0, got {seed}")
    if "gnss" not in robot.sources or not isinstance(robot.sources["gnss"].model, GnssModel):
        raise ConfigError(f"robot config {robot.name}: the simulator needs a gnss source (for the lever arm)")
    route = long_route(duration_s or LONG_RUN_DEFAULT_S, lap_s or LONG_RUN_LAP_S) if run == "long" else ROUTES[run]
    tc = cfg.truth
    rngs = dict(zip(("bias", "encoders", "gyro", "gnss", "map_pose", "clock"),
                    (np.random.default_rng(s) for s in np.random.SeedSequence([seed, RUNS.index(run)]).spawn(6))))

    epoch_s = cfg.clock.epoch_unix_s + (cfg.clock.mapping_offset_s if run == "mapping" else 0.0)
    epoch_ns = int(round(epoch_s * 1e6)) * 1000
    n_long = int(round((duration_s or LONG_RUN_DEFAULT_S) * tc.integration_rate_hz)) if run == "long" else None
    truth, RR, RL = true_motion(route, tc, robot.geometry, epoch_ns, rngs["bias"], n_long)
    state, grid_ns, rate, dt, n_steps = truth.state, truth.grid_ns, truth.rate_hz, truth.dt, truth.n_steps
    clock = SensorClock(truth, cfg.clock, rngs["clock"])
    degraded_s = cfg.gnss.degraded_duration_s if run == "main" else 0.0
    # the order of the sensors is the order of the clock's draws
    topics = {rows.topic: rows for rows in (
        simulate_encoders(truth, cfg.encoders, clock, rngs["encoders"]),
        simulate_gyro(truth, cfg.gyro, clock, rngs["gyro"]),
        simulate_gnss(truth, cfg.gnss, robot.sources["gnss"].model, cfg.T_map_enu, cfg.datum, degraded_s, clock,
                      rngs["gnss"]),
        simulate_map_pose(truth, cfg.map_pose, clock, rngs["map_pose"]),
    )}

    # --- truth at the output rate
    every = int(round(rate / tc.output_rate_hz))
    keep = np.arange(0, n_steps + 1, every)
    truth_out = state[keep].copy()
    for rows in topics.values():
        for value in rows.columns.values():
            if isinstance(value, np.ndarray):
                _readonly(value)
    logger.debug("simulated %s: %.1f s, %d steps", run_name(seed, run), n_steps * dt, n_steps)
    return SimRun(
        name=run_name(seed, run), seed=seed, run=run, truth_ns=_readonly(grid_ns[keep]), truth=_readonly(truth_out),
        topics=topics, T_map_enu=cfg.T_map_enu, datum=cfg.datum, true_radius_right_m=RR, true_radius_left_m=RL,
        gnss_degraded_from_ns=int(epoch_ns + round((n_steps * dt - degraded_s) * 1e9)) if degraded_s > 0 else None, config=cfg)


def simulated_log(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
                  robot_config: RobotConfig | None = None,
                  topic_map: TopicMap | str | Path | None = None, duration_s: float | None = None,
                  lap_s: float | None = None) -> Log:
    """The simulated run as a Log, in memory, through the same conversion as a bag read.

    duration_s, lap_s: length of the "long" run and of its laps [s] (only for run "long";
    default one hour of 10-minute laps).

    Equal (to float precision) to ``compare.io.bags.read_log`` on the bags
    ``compare.io.bags.write_simulated_bags`` writes for the same seed and run, but for
    arrival: read from a bag, the record time (stamp + the clock's latency) is each
    sample's arrival; in memory every sample arrives at its stamp (t_arrival_s None).
    """
    sim = simulate(seed, run, sim_config, robot_config, duration_s=duration_s, lap_s=lap_s)
    robot = robot_config or _default_robot()
    tmap = resolve_topic_map(topic_map)
    return log_from_rows(sim.name, sim.topics, tmap, robot, where=f"sim:{seed}:{run}",
                         reference=sim.reference, calibration_truth=sim.calibration_truth, metadata=sim.metadata(),
                         record_time_is_arrival=False)
