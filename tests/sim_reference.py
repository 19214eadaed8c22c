"""Recorded numbers of the ideal simulator's outputs, and the tolerances they are held to.

The ideal preset must stay the simulator it was before the realistic world
existed. Floating-point bits are not portable (numpy dispatches other sin, cos
and exp kernels on other CPUs), so what is recorded in
``tests/regression/sim_ideal.yaml`` is numbers: integer stamps and counts
exactly, and for every float column (each component) its mean, standard
deviation and three samples, each compared with a tolerance of its unit
(``TOLERANCE``) that lies far above float rounding and far below the smallest
noise the simulator adds.

    python tests/sim_reference.py      # rewrite the file (only when the ideal simulator changes on purpose)
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REFERENCE_FILE = Path(__file__).resolve().parent / "regression" / "sim_ideal.yaml"
#: the recorded runs: (seed, run) of the in-memory tests and the one written as a ROS 1 bag
RECORDED_RUNS = ((0, "main"), (3, "mapping"), (1, "mapping"))

# Absolute tolerance by unit; every comparison also allows 1e-12 of the recorded value's size. The float
# rounding they must absorb: a few ulps of a result (a position of 40 m: 7e-15 m), of the Earth-centred
# coordinates the geodetic conversion passes through (6.4e6 m: 1e-9 m per ulp) and of a latitude (45 deg:
# 7e-15 deg). The changes they must catch: the smallest noise the simulator adds (2 cm RTK, 1 cm map pose,
# 1e-3 rad/s gyro, one encoder count) and a 1 % gyro scale factor, many orders of magnitude above each.
M, RAD = 1e-9, 1e-12  # metres and radians (and rad/s) computed without a geodetic conversion
M_GEODETIC = 1e-7  # metres through the Earth-centred frame (altitude, GNSS east/north)
DEG_GEODETIC = 1e-12  # latitude, longitude [deg]: 0.1 um
S_STAMP = 1e-6  # float seconds near 1.7e9 s (ulp 2.4e-7 s), made from integer nanoseconds
REL = 1e-12
#: the absolute tolerance of each recorded column, by "topic.column", "source.column" or name; a tuple: per component
TOLERANCE: dict[str, float | tuple[float, ...]] = {
    "truth": (M, M, RAD, RAD, RAD, RAD, RAD, RAD),  # X, Y [m], psi [rad], wR, wL [rad/s], RR, RL [m], b [rad/s]
    "/joint_states.position": M,  # wheel angles [rad], up to ~1e4 rad
    "/joint_states.velocity": RAD,
    "/imu/data.angular_velocity": RAD,
    "/imu/data.angular_velocity_covariance": RAD,
    "/gnss/fix.latitude": DEG_GEODETIC,
    "/gnss/fix.longitude": DEG_GEODETIC,
    "/gnss/fix.altitude": M_GEODETIC,
    "/gnss/fix.position_covariance": RAD,  # [m^2], ~4e-4
    "/map_pose.position": M,
    "/map_pose.orientation": RAD,
    "encoders.z": RAD,
    "gyro.z": RAD,
    "gnss.z": M_GEODETIC,
    "gnss.cov": RAD,
    "map_pose.z": (M, M, RAD),
    "reference.xy": M,
    "reference.yaw": RAD,
    "calibration.RR": RAD,
    "calibration.RL": RAD,
    "calibration.b": RAD,
}
#: a trajectory read back from its TUM file: positions written with 9 decimals (a last-digit flip is 1e-9 m),
#: yaw from a quaternion written with 12
TUM_TOLERANCE = TOLERANCE | {"reference.xy": 2e-9, "reference.yaw": 1e-11}


# --------------------------------------------------------------------------- summaries


def stamps_summary(ns: np.ndarray) -> dict[str, int]:
    """Integer stamps [ns], exactly: how many, the first, the last and the sum of offsets from the first."""
    ns = np.asarray(ns, dtype=np.int64)
    return {"count": int(ns.size), "first": int(ns[0]), "last": int(ns[-1]),
            "sum_offsets": int(np.sum(ns - ns[0]))}  # offsets < 1e13 ns: an int64 sum is exact


def column_summary(values: np.ndarray) -> list[list[float]] | list[int]:
    """Per component of an (N,) or (N, m) column: [mean, std, value at N/4, N/2, 3N/4] (NaN ignored in the
    statistics); integer columns: the sum of each component, exactly."""
    a = np.asarray(values)
    a = a.reshape(a.shape[0], -1)
    if np.issubdtype(a.dtype, np.integer):
        return [int(v) for v in a.sum(axis=0)]
    n = a.shape[0]
    picks = (n // 4, n // 2, (3 * n) // 4)
    return [[float(np.nanmean(c)), float(np.nanstd(c)), *(float(c[i]) for i in picks)] for c in a.T]


def rows_summary(topics: Mapping[str, Any]) -> dict[str, Any]:
    """What a run's topics hold: per topic its message type, stamps and columns."""
    out: dict[str, Any] = {}
    for topic in sorted(topics):
        r = topics[topic]
        entry: dict[str, Any] = {"msgtype": r.msgtype, "header_ns": stamps_summary(r.header_ns),
                                 "receive_ns": stamps_summary(r.receive_ns)}
        for key in sorted(r.columns):
            value = r.columns[key]
            if isinstance(value, list) and value and isinstance(value[0], np.ndarray):
                value = np.stack(value)  # per-message arrays (JointState read from a bag): one row each
            if isinstance(value, np.ndarray):
                entry[key] = column_summary(value)
                if np.issubdtype(value.dtype, np.floating):
                    entry[f"{key}.nan"] = int(np.count_nonzero(np.isnan(value)))
            else:  # joint names: one tuple per message
                entry[key] = [list(v) for v in sorted({tuple(v) for v in value})]
        out[topic] = entry
    return out


def sim_summary(sim) -> dict[str, Any]:
    """A ``SimRun``'s message-level outputs (its bag's content) and its truth."""
    return {"topics": rows_summary(sim.topics), "truth_ns": stamps_summary(sim.truth_ns),
            "truth": column_summary(sim.truth)}


def log_summary(log) -> dict[str, Any]:
    """A simulated ``Log`` as the estimators see it: per source its stamps and values, the reference and the
    calibration truth."""
    sources: dict[str, Any] = {}
    for name in sorted(log.sources):
        s = log.sources[name]
        sources[name] = {"count": int(s.t.size), "t": [float(s.t[0]), float(s.t[-1])], "z": column_summary(s.z)}
        if s.cov is not None:
            sources[name]["cov"] = column_summary(s.cov)
    ref, cal = log.reference, log.calibration_truth
    return {"sources": sources,
            "reference": {"count": int(ref.t.size), "t": [float(ref.t[0]), float(ref.t[-1])],
                          "xy": column_summary(ref.xy), "yaw": column_summary(ref.yaw)},
            "calibration": {"count": int(cal.t.size), "RR": column_summary(cal.RR), "RL": column_summary(cal.RL),
                            "b": column_summary(cal.b)}}


def trajectory_summary(trajectory) -> dict[str, Any]:
    """A trajectory read back from a file (the TUM beside a bag)."""
    return {"count": int(trajectory.t.size), "t": [float(trajectory.t[0]), float(trajectory.t[-1])],
            "xy": column_summary(trajectory.xy), "yaw": column_summary(trajectory.yaw)}


def calibration_summary(calibration) -> dict[str, Any]:
    return {"count": int(calibration.t.size), "RR": column_summary(calibration.RR),
            "RL": column_summary(calibration.RL), "b": column_summary(calibration.b)}


# --------------------------------------------------------------------------- comparison


def tolerance_of(path: tuple[str, ...], tolerance: Mapping[str, float | tuple[float, ...]]) -> np.ndarray:
    """The absolute tolerance of a recorded column, (components, 1), by the last two names of its path."""
    for key in (".".join(path[-2:]), path[-1]):
        if key in tolerance:
            return np.reshape(np.asarray(tolerance[key], dtype=float), (-1, 1))
    raise KeyError(f"no tolerance for {'.'.join(path)}: add its unit to tests/sim_reference.py TOLERANCE")


STATISTICS = ("mean", "std", "sample N/4", "sample N/2", "sample 3N/4")


def _walk(measured: Any, recorded: Any, path: tuple[str, ...], tolerance) -> Iterator[str]:
    where = ".".join(path)
    if isinstance(recorded, dict):
        if not isinstance(measured, dict) or set(measured) != set(recorded):
            found = sorted(measured) if isinstance(measured, dict) else measured
            yield f"{where}: keys {found!r}, recorded {sorted(recorded)}"
            return
        for key in recorded:
            yield from _walk(measured[key], recorded[key], (*path, str(key)), tolerance)
    elif isinstance(recorded, list) and recorded and all(isinstance(v, list) and len(v) == len(STATISTICS)
                                                         and all(isinstance(x, float) for x in v) for v in recorded):
        got, want = np.asarray(measured, dtype=float), np.asarray(recorded, dtype=float)
        if got.shape != want.shape:
            yield f"{where}: shape {got.shape}, recorded {want.shape}"
            return
        atol = tolerance_of(path, tolerance)
        bad = ~(np.abs(got - want) <= atol + REL * np.abs(want)) & ~(np.isnan(got) & np.isnan(want))
        for i, j in zip(*np.nonzero(bad)):
            yield (f"{where}[{i}] {STATISTICS[j]}: {got[i, j]!r}, recorded {want[i, j]!r} "
                   f"(tolerance {atol[min(i, atol.shape[0] - 1), 0]:g})")
    elif isinstance(recorded, list) and len(recorded) == 2 and all(isinstance(v, float) for v in recorded):
        got = np.asarray(measured, dtype=float)  # a first and a last stamp [s]
        if got.shape != (2,) or not np.all(np.abs(got - recorded) <= S_STAMP):
            yield f"{where}: {measured!r}, recorded {recorded!r} (tolerance {S_STAMP:g} s)"
    elif _plain(measured) != _plain(recorded):  # integers, strings, joint names: exactly
        yield f"{where}: {measured!r}, recorded {recorded!r} (exactly)"


def _plain(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def mismatches(measured: Mapping[str, Any], recorded: Mapping[str, Any], name: str = "",
               tolerance: Mapping[str, float | tuple[float, ...]] = TOLERANCE) -> list[str]:
    """Every recorded number the measured summary misses beyond its tolerance, one line each."""
    return list(_walk(measured, recorded, (name,) if name else (), tolerance))


# --------------------------------------------------------------------------- the file


def load_reference(path: Path = REFERENCE_FILE) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


def run_key(seed: int, run: str) -> str:
    return f"seed{seed}_{run}"


HEADER = """\
# The ideal simulator's outputs as numbers (tests/sim_reference.py says what each holds and the tolerance of
# each unit; tests/unit/compare/test_sim_realistic.py compares them). Recorded with the simulator of commit
# 0997498, before the realistic world and transport delays existed (the simulator of today gave the same
# numbers bit for bit on the machine that recorded them). Rewrite it only when the ideal simulator changes on
# purpose:  python tests/sim_reference.py
"""


def record() -> dict[str, Any]:
    """The summaries of every recorded run, computed by the simulator of this checkout."""
    from compare.sim.simulator import simulate, simulated_log

    out = {}
    for seed, run in RECORDED_RUNS:
        sim = simulate(seed, run)
        log = simulated_log(seed, run)
        out[run_key(seed, run)] = {"rows": sim_summary(sim), "log": log_summary(log)}
    return out


def main() -> int:
    REFERENCE_FILE.write_text(HEADER + yaml.safe_dump(record(), default_flow_style=None, sort_keys=True, width=120))
    print(f"wrote {REFERENCE_FILE}; review the diff before committing")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
