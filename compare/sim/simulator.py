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
import json
import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from compare.io.assemble import log_from_rows
from compare.io.converters import Datum, TopicRows, ns_to_s
from compare.io.csvlog import CsvLogMap
from compare.io.topicmap import TopicMap, resolve_bag_topic_map
from compare.log import CalibrationTruth, Log, Trajectory
from compare.sim.config import IDEAL, SENSORS, RealismConfig, SimConfig, TruthConfig, load_sim_config, preset_config
from compare.sim.noise import gauss_markov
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
    TOPIC_GNSS,
    TOPIC_IMU,
    TOPIC_JOINTS,
    TOPIC_MAP_POSE,
    CorrelatedGnssError,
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

#: The noise processes' generators, spawned in this order from SeedSequence([seed, run index]). New
#: processes go at the END (an earlier one's draws must not change).
RNG_STREAMS = ("bias", "encoders", "gyro", "gnss", "map_pose", "clock", "radii", "gnss_correlated",
               *(f"transport_{sensor}" for sensor in SENSORS))
SENSOR_TOPICS = {"encoders": TOPIC_JOINTS, "gyro": TOPIC_IMU, "gnss": TOPIC_GNSS, "map_pose": TOPIC_MAP_POSE}


@dataclass(frozen=True)
class SimRun:
    """One simulated recording.

    truth_ns (M,) int64 stamps [ns]; truth (M, n) true state [X, Y, psi, wR,
    wL, RR, RL, b] in the map frame at truth.output_rate_hz; topics: the
    messages as ``TopicRows`` by topic; T_map_enu, datum: the site's frames;
    arrival_ns: for the topics with a transport delay, when each message
    (in row order) reached the robot [ns] (the others arrive at their stamps).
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
    arrival_ns: dict[str, np.ndarray] = field(default_factory=dict)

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
            **({"realism": list(self.config.realism.active)} if self.config.realism.active else {}),
            **({"transport": {k: [v.delay_s, v.jitter_s] for k, v in self.config.transport.items() if not v.on_time}}
               if any(not v.on_time for v in self.config.transport.values()) else {}),
        }


def run_name(seed: int, run: str, config: SimConfig | None = None) -> str:
    """yape_<run>_seed<seed>, with the config file's stem appended for a world that departs from the ideal
    (e.g. yape_main_seed3_realistic), so the two never share a bag name."""
    name = f"yape_{run}_seed{seed}"
    if config is not None and (config.realism.active or any(not v.on_time for v in config.transport.values())):
        name += f"_{Path(config.path).stem}"
    return name


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def simulate(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
             robot_config: RobotConfig | None = None, duration_s: float | None = None,
             lap_s: float | None = None, preset: str | None = None) -> SimRun:
    """Simulate one run ("main" ~420 s, "mapping" ~120 s, or "long") for a seed.

    duration_s: only for run "long" (default ``LONG_RUN_DEFAULT_S``): the main
    route repeated in laps of lap_s (default ``LONG_RUN_LAP_S``; ``long_route``)
    and cut to this length [s]. Long runs are
    not cached (an hour is ~0.5 GB of messages).

    Nominal geometry (track width, nominal radii) and the GNSS lever arm come
    from robot_config (default: the built-in yape); everything else from
    sim_config, or from a built-in preset: "ideal" (configs/sim/yape.yaml, the
    default: the estimators' own model) or "realistic" (configs/sim/realistic.yaml:
    slip, a turn-rate-dependent effective track, varying radii, a gyro scale
    factor, correlated GNSS errors and GNSS transport latency). Deterministic
    for a seed.
    """
    if (duration_s is not None or lap_s is not None) and run != "long":
        raise LogError(f"duration_s and lap_s are only for the 'long' simulated run, not {run!r}")
    if preset is not None and sim_config is not None:
        raise ConfigError(f"simulate: give a preset ({preset!r}) or a sim config ({sim_config.path}), not both")
    if run == "long":
        cfg = sim_config or (preset_config(preset) if preset is not None else load_sim_config())
        return _simulate(int(seed), run, cfg, robot_config or _default_robot(),
                         LONG_RUN_DEFAULT_S if duration_s is None else float(duration_s),
                         LONG_RUN_LAP_S if lap_s is None else float(lap_s))
    if sim_config is None:
        if robot_config is None:
            return _simulate_preset(int(seed), run, preset or "ideal")
        return _simulate_for_robot(int(seed), run, robot_config, preset or "ideal")
    return _simulate(int(seed), run, sim_config, robot_config or _default_robot())


#: Runs simulated for a given robot config, by (seed, run, the config's content); at most 8 kept.
_RUNS_FOR_ROBOT: dict[tuple[int, str, str, str], SimRun] = {}


def _simulate_for_robot(seed: int, run: str, robot_config: RobotConfig, preset: str) -> SimRun:
    """``_simulate`` with a preset's sim config, cached by the robot config's CONTENT (every case of a
    comparison opens "sim:SEED" with its own copy of the same config; the arrays are read-only)."""
    from compare.io.config import robot_config_mapping

    key = (seed, run, preset, json.dumps(robot_config_mapping(robot_config), sort_keys=True, default=repr))
    found = _RUNS_FOR_ROBOT.get(key)
    if found is None:
        if len(_RUNS_FOR_ROBOT) >= 8:
            _RUNS_FOR_ROBOT.pop(next(iter(_RUNS_FOR_ROBOT)))
        found = _RUNS_FOR_ROBOT[key] = _simulate(seed, run, preset_config(preset), robot_config)
    return found


def _default_robot() -> RobotConfig:
    from compare.io.config import load_robot_config

    return load_robot_config()


@functools.lru_cache(maxsize=8)
def _simulate_preset(seed: int, run: str, preset: str) -> SimRun:
    return _simulate(seed, run, preset_config(preset), _default_robot())


def true_motion(route: Route, config: TruthConfig, geometry: RobotGeometry, epoch_ns: int, bias_rng: np.random.Generator,
                n_steps_max: int | None = None, realism: RealismConfig = IDEAL,
                radius_rng: np.random.Generator | None = None) -> tuple[TruthSamples, float, float]:
    """The route driven with the TRUE radii on the integration grid: (truth, true RR [m], true RL [m]).

    config: the sim config's ``truth`` section; geometry: the nominal one (the
    true radii are its radii times 1 + the configured errors); epoch_ns: stamp
    of the first grid point; bias_rng: the gyro bias random walk's generator;
    n_steps_max: cut the commanded twist to this many steps (the "long" run);
    realism: the effects that make the wheels disagree with the ideal
    kinematics (``RealismConfig``: slip, effective track, ICR offset, varying
    radii; the radii's variation draws from radius_rng). The returned radii
    are the constant true ones; with varying radii the state's RR, RL columns
    hold R(t).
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
    v_pts = np.append(v, v[-1])  # twist held from each point on (last one repeated)
    r_pts = np.append(r, r[-1])
    RR_t: float | np.ndarray = RR
    RL_t: float | np.ndarray = RL
    if not realism.moves_differently:
        pose = integrate_arcs(route.start, v, r, dt)
        # the wheel speeds that drive this twist with the TRUE radii (the shared model's inverse of eq. 2)
        wR, wL = DiffDriveModel(RobotGeometry(T, RR, RL)).wheel_speeds_from_body(v_pts, r_pts)
    else:
        pose, wR, wL, RR_t, RL_t = _slipping_motion(route, v, r, v_pts, r_pts, dt, T, RR, RL, realism, radius_rng)
    bias = config.gyro_bias_rad_s + np.concatenate(
        [[0.0], np.cumsum(bias_rng.normal(0.0, config.gyro_bias_walk_rad_s_sqrt_s * math.sqrt(dt), n_steps))])
    state = np.empty((n_steps + 1, STATE_DIM))
    state[:, S.X], state[:, S.Y], state[:, S.PSI] = pose.T
    state[:, S.WR], state[:, S.WL] = wR, wL
    state[:, S.RR], state[:, S.RL], state[:, S.B] = RR_t, RL_t, bias
    grid_ns = epoch_ns + step_ns * np.arange(n_steps + 1, dtype=np.int64)
    return TruthSamples(state, wR, wL, r_pts, bias, grid_ns, rate), RR, RL


def _slipping_motion(route: Route, v: np.ndarray, r: np.ndarray, v_pts: np.ndarray, r_pts: np.ndarray, dt: float,
                     T: float, RR: float, RL: float, realism: RealismConfig, radius_rng: np.random.Generator | None):
    """The body twist driven by wheels that slip: (pose (N+1, 3), wR, wL, RR(t), RL(t)), each (N+1,).

    Our own kinematics, not ``fusion``'s model: the body follows the commanded
    twist (plus a lateral velocity when the ICR sits off the axle); the wheels
    turn as a skid-steer's do for that twist, with an effective track growing
    with the turn rate, a longitudinal slip growing with the acceleration, and
    radii that vary slowly.
    """
    v_lat = -realism.icr_offset_m * r if realism.icr_offset_m != 0.0 else None
    pose = integrate_arcs(route.start, v, r, dt, v_lat)
    n = v_pts.size
    if realism.radius_variation_sigma > 0:
        if radius_rng is None:
            raise ConfigError("sim realism.radius_variation_sigma needs a random generator for the radii")
        e = gauss_markov(n, realism.radius_variation_sigma, realism.radius_variation_tau_s, dt, radius_rng, dim=2)
        RR_t, RL_t = RR * (1.0 + e[:, 0]), RL * (1.0 + e[:, 1])
    else:
        RR_t, RL_t = np.full(n, RR), np.full(n, RL)
    accel = np.diff(v_pts, prepend=v_pts[0]) / dt  # the rate-limited command's acceleration at each point
    slip = 1.0 + realism.longitudinal_slip_per_accel_s2_m * accel
    track = effective_track_m(realism, T, r_pts)
    wR = (v_pts + 0.5 * track * r_pts) * slip / RR_t
    wL = (v_pts - 0.5 * track * r_pts) * slip / RL_t
    return pose, wR, wL, RR_t, RL_t


def effective_track_m(realism: RealismConfig, track_width_m: float, yaw_rate_rad_s) -> np.ndarray:
    """The track [m] the wheels turn the body with at a yaw rate [rad/s] (the skid-steer effect)."""
    return track_width_m * (1.0 + realism.track_excess + realism.track_excess_per_rad_s * np.abs(yaw_rate_rad_s))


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
    # one generator per noise process; the realistic world's come after the ideal ones, so (SeedSequence
    # children being independent of how many are spawned) the ideal draws stay exactly as they were
    rngs = dict(zip(RNG_STREAMS, (np.random.default_rng(s) for s in
                                  np.random.SeedSequence([seed, RUNS.index(run)]).spawn(len(RNG_STREAMS)))))
    realism = cfg.realism

    epoch_s = cfg.clock.epoch_unix_s + (cfg.clock.mapping_offset_s if run == "mapping" else 0.0)
    epoch_ns = int(round(epoch_s * 1e6)) * 1000
    n_long = int(round((duration_s or LONG_RUN_DEFAULT_S) * tc.integration_rate_hz)) if run == "long" else None
    truth, RR, RL = true_motion(route, tc, robot.geometry, epoch_ns, rngs["bias"], n_long, realism, rngs["radii"])
    state, grid_ns, rate, dt, n_steps = truth.state, truth.grid_ns, truth.rate_hz, truth.dt, truth.n_steps
    clock = SensorClock(truth, cfg.clock, rngs["clock"])
    degraded_s = cfg.gnss.degraded_duration_s if run == "main" else 0.0
    # the order of the sensors is the order of the clock's draws
    correlated = None
    if realism.gnss_correlated_sigma_m > 0 or realism.gnss_solution_latency_s > 0:
        correlated = CorrelatedGnssError(realism.gnss_correlated_sigma_m, realism.gnss_correlated_tau_s,
                                         rngs["gnss_correlated"], int(round(realism.gnss_solution_latency_s * rate)))
    topics = {rows.topic: rows for rows in (
        simulate_encoders(truth, cfg.encoders, clock, rngs["encoders"]),
        simulate_gyro(truth, cfg.gyro, clock, rngs["gyro"], realism.gyro_scale_factor_error),
        simulate_gnss(truth, cfg.gnss, robot.sources["gnss"].model, cfg.T_map_enu, cfg.datum, degraded_s, clock,
                      rngs["gnss"], correlated),
        simulate_map_pose(truth, cfg.map_pose, clock, rngs["map_pose"]),
    )}
    arrival_ns = {}
    for sensor, topic in SENSOR_TOPICS.items():
        transport = cfg.transport_of(sensor)
        if transport.on_time:
            continue
        rows = topics[topic]
        delay = transport.delay_s + rngs[f"transport_{sensor}"].uniform(0.0, 1.0, len(rows)) * transport.jitter_s
        delay_ns = np.round(delay * 1e9).astype(np.int64)
        arrival_ns[topic] = _readonly(np.asarray(rows.header_ns) + delay_ns)
        # the bag records a message when it arrives: its record time moves by the same delay
        topics[topic] = replace(rows, receive_ns=np.asarray(rows.receive_ns) + delay_ns)

    # --- truth at the output rate
    every = int(round(rate / tc.output_rate_hz))
    keep = np.arange(0, n_steps + 1, every)
    truth_out = state[keep].copy()
    for rows in topics.values():
        for value in rows.columns.values():
            if isinstance(value, np.ndarray):
                _readonly(value)
    logger.debug("simulated %s: %.1f s, %d steps", run_name(seed, run, cfg), n_steps * dt, n_steps)
    return SimRun(
        name=run_name(seed, run, cfg), seed=seed, run=run, truth_ns=_readonly(grid_ns[keep]), truth=_readonly(truth_out),
        topics=topics, T_map_enu=cfg.T_map_enu, datum=cfg.datum, true_radius_right_m=RR, true_radius_left_m=RL,
        gnss_degraded_from_ns=int(epoch_ns + round((n_steps * dt - degraded_s) * 1e9)) if degraded_s > 0 else None, config=cfg,
        arrival_ns=arrival_ns)


def simulated_log(seed: int = 0, run: str = "main", sim_config: SimConfig | None = None,
                  robot_config: RobotConfig | None = None,
                  topic_map: TopicMap | CsvLogMap | str | Path | None = None, duration_s: float | None = None,
                  lap_s: float | None = None, preset: str | None = None) -> Log:
    """The simulated run as a Log, in memory, through the same conversion as a bag read.

    preset: "ideal" (the default) or "realistic" (see ``simulate``), e.g.
    ``simulated_log(3, preset="realistic")``; or give sim_config.
    duration_s, lap_s: length of the "long" run and of its laps [s] (only for run "long";
    default one hour of 10-minute laps).

    Arrival: a source with a transport delay (the sim config's ``transport``)
    gets its per-sample arrival times (stamp + delay + jitter; the stamps stay
    true); the others arrive at their stamps (t_arrival_s None: the recorder's
    own few-ms latency is not a transport delay).

    Equal (to float precision) to ``compare.io.bags.read_log`` on the bags
    ``compare.io.bags.write_simulated_bags`` writes for the same seed and run, but for
    arrival: read from a bag, the record time (stamp + the clock's latency) is each
    sample's arrival.
    """
    where = f"sim:{seed}:{run}"
    tmap = resolve_bag_topic_map(topic_map, where)
    sim = simulate(seed, run, sim_config, robot_config, duration_s=duration_s, lap_s=lap_s, preset=preset)
    robot = robot_config or _default_robot()
    log = log_from_rows(sim.name, sim.topics, tmap, robot, where=where,
                        reference=sim.reference, calibration_truth=sim.calibration_truth, metadata=sim.metadata(),
                        record_time_is_arrival=False)
    if not sim.arrival_ns:
        return log
    sources = dict(log.sources)
    for spec in tmap.sources.values():
        # stamped by the record time (stamp: receive), a sample's stamp already is its arrival
        if spec.topic in sim.arrival_ns and spec.name in sources and spec.stamp == "header":
            sources[spec.name] = _with_arrival(sources[spec.name], sim.topics[spec.topic], sim.arrival_ns[spec.topic],
                                               where)
    return log.with_sources(sources)


def _with_arrival(series, rows: TopicRows, arrival_ns: np.ndarray, where: str):
    """The series with the arrival of each of its samples, found by its header stamp among the rows'."""
    stamps_ns = np.asarray(rows.header_ns)
    order = np.argsort(stamps_ns, kind="stable")
    stamps_s = ns_to_s(stamps_ns[order])
    idx = np.searchsorted(stamps_s, series.t)
    if np.any(idx >= stamps_s.size) or not np.array_equal(stamps_s[np.minimum(idx, stamps_s.size - 1)], series.t):
        raise LogError(f"{where}: source {series.name}: samples whose stamps are not the topic's")  # pragma: no cover
    return series.with_arrival(ns_to_s(arrival_ns[order][idx]))
