"""Issue 14's table of bad inputs, rebuilt: every case through `locbench run` with three estimators.

The bags are made as the issue made them: `locbench simulate --seed 1` (main run), its first 40 s,
messages edited and written back with rosbags (``compare.io.bags.write_bag``), the cropped truth
(`.tum`) beside each bag. Every case must end either in exit 0 with finite outputs and physical
estimates (radii 0.05-0.5 m, |X|, |Y| < 1e4 m) or in exit 2 with a one-line message and no
traceback; each case also states which of the two it must be, and what the message or warning says.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from compare.cli.main import main
from compare.io.bags import read_topic_rows, write_bag
from compare.io.config import builtin_config
from compare.io.converters import TopicRows
from compare.io.tum import read_tum, write_tum
from compare.log import Trajectory

pytestmark = [pytest.mark.slow]

ESTIMATORS = ("ekf", "smoother", "generic-ekf")
CROP_S = 40.0
WINDOW_S = (15.0, 17.0)  # "for 2 s"


@pytest.fixture(scope="module")
def seed1(tmp_path_factory):
    """(rows by topic of the first 40 s, their truth, t0 [ns]) of `locbench simulate --seed 1`."""
    folder = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--seed", "1", "--run", "main", "-o", str(folder)]) == 0
    bag = folder / "yape_main_seed1"
    rows = read_topic_rows(bag)
    t0 = min(int(np.min(r.header_ns)) for r in rows.values())
    end = t0 + int(CROP_S * 1e9)
    cropped = {topic: r.take(np.flatnonzero(np.asarray(r.header_ns) <= end)) for topic, r in rows.items()}
    truth = read_tum(folder / "yape_main_seed1.tum")
    keep = truth.t <= t0 * 1e-9 + CROP_S
    return cropped, Trajectory(truth.t[keep], truth.xy[keep], truth.yaw[keep]), t0


def _window(rows: TopicRows, t0: int) -> np.ndarray:
    t = (np.asarray(rows.header_ns) - t0) * 1e-9
    return np.flatnonzero((t >= WINDOW_S[0]) & (t < WINDOW_S[1]))


def _set_columns(rows, topic, **columns):
    out = dict(rows)
    out[topic] = replace(rows[topic], columns={**rows[topic].columns, **columns})
    return out


# ------------------------------------------------------------------ edits (rows, t0) -> rows


def joint_velocity(value):
    def edit(rows, t0):
        r = rows["/joint_states"]
        vel = [np.array(v, dtype=float) for v in r.columns["velocity"]]
        for i in _window(r, t0):
            vel[i][:] = value
        return _set_columns(rows, "/joint_states", velocity=vel)
    return edit


def imu_yaw_rate(value):
    def edit(rows, t0):
        r = rows["/imu/data"]
        w = np.array(r.columns["angular_velocity"], dtype=float)
        w[_window(r, t0), 2] = value
        return _set_columns(rows, "/imu/data", angular_velocity=w)
    return edit


def pose_x(value):
    def edit(rows, t0):
        r = rows["/map_pose"]
        p = np.array(r.columns["position"], dtype=float)
        p[_window(r, t0), 0] = value
        return _set_columns(rows, "/map_pose", position=p)
    return edit


def navsat(lat, lon):
    def edit(rows, t0):
        r = rows["/gnss/fix"]
        la, lo = np.array(r.columns["latitude"], dtype=float), np.array(r.columns["longitude"], dtype=float)
        w = _window(r, t0)
        half = w[: w.size // 2]
        la[half] = lat  # the first second latitude, the second longitude
        lo[w[w.size // 2:]] = lon
        return _set_columns(rows, "/gnss/fix", latitude=la, longitude=lo)
    return edit


def zero_quaternion(whole_topic: bool):
    def edit(rows, t0):
        r = rows["/map_pose"]
        q = np.array(r.columns["orientation"], dtype=float)
        q[slice(None) if whole_topic else _window(r, t0)] = 0.0
        return _set_columns(rows, "/map_pose", orientation=q)
    return edit


def imu_stamp_zero(which: str):
    def edit(rows, t0):
        r = rows["/imu/data"]
        header = np.array(r.header_ns)
        header[0 if which == "first" else len(r) // 2] = 0
        return {**rows, "/imu/data": replace(r, header_ns=header)}
    return edit


def unchanged(rows, t0):
    return rows


# ------------------------------------------------------------------ config files


def robot_without(section: str, key: str, source: str | None = None):
    def write(folder: Path) -> list[str]:
        data = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
        del (data["sources"][source] if source else data[section])[key]
        path = folder / "robot.yaml"
        path.write_text(yaml.safe_dump(data))
        return ["--robot", str(path)]
    return write


#: the line of yape.yaml's track width (the duplicate is inserted right after it)
_TRACK_LINE = builtin_config("robots", "yape.yaml").read_text().splitlines().index("  track_width_m: 0.50") + 1


def robot_with_duplicate_key(folder: Path) -> list[str]:
    text = builtin_config("robots", "yape.yaml").read_text()
    text = text.replace("  track_width_m: 0.50\n", "  track_width_m: 0.50\n  track_width_m: 5.0\n", 1)
    path = folder / "robot.yaml"
    path.write_text(text)
    return ["--robot", str(path)]


def topic_map_with_extra_source(folder: Path) -> list[str]:
    data = yaml.safe_load(builtin_config("sources", "yape.yaml").read_text())
    data["sources"]["wheel_odom"] = {"topic": "/odom", "type": "nav_msgs/msg/Odometry"}
    path = folder / "topics.yaml"
    path.write_text(yaml.safe_dump(data))
    return ["--topics", str(path)]


def rate(value: str):
    def args(folder: Path) -> list[str]:
        return ["--rate", value]
    return args


@dataclass(frozen=True)
class Case:
    """One row of the issue's table: how the bag (or its config) is made, and what must happen."""

    name: str
    edit: Callable = unchanged
    options: Callable[[Path], list[str]] | None = None
    bag: str = "edited"  # edited | no_metadata | empty
    exit_code: int = 0
    says: str = ""  # exit 2: in the error line; exit 0: in a warning


CASES = [
    Case("joint velocity 1e308 for 2 s", joint_velocity(1e308), says="wheel speed beyond"),
    Case("encoder speed 1e6 rad/s for 2 s", joint_velocity(1e6), says="wheel speed beyond"),
    Case("imu angular_velocity 1e308 for 2 s", imu_yaw_rate(1e308), says="yaw rate beyond"),
    Case("pose x 1e308 for 2 s", pose_x(1e308), says="position beyond"),
    Case("navsatfix latitude 95 / longitude 400 for 2 s", navsat(95.0, 400.0), says="beyond +-90 deg"),
    Case("pose quaternion zero for 2 s", zero_quaternion(False), says="quaternion norm"),
    Case("pose quaternion all zero", zero_quaternion(True), exit_code=2, says="quaternion norm not 1"),
    Case("first imu header stamp 0", imu_stamp_zero("first"), says="field header.stamp: dropped 1 of"),
    Case("one imu header stamp 0 mid-bag", imu_stamp_zero("middle"), says="field header.stamp: dropped 1 of"),
    Case("--rate 0.1", options=rate("0.1"), exit_code=2, says="outside the sane band 1 to 1000 Hz"),
    Case("--rate 1e7", options=rate("1e7"), exit_code=2, says="outside the sane band 1 to 1000 Hz"),
    Case("robot config without gnss.sigma_m", options=robot_without("sources", "sigma_m", "gnss"), exit_code=2,
         says="sources.gnss: missing required key(s) sigma_m"),
    Case("robot config without process_noise.b", options=robot_without("process_noise", "b"), exit_code=2,
         says="process_noise: missing required key(s) b"),
    Case("duplicate YAML key", options=robot_with_duplicate_key, exit_code=2,
         says=f"line {_TRACK_LINE + 1}: duplicate key 'track_width_m' (first given at line {_TRACK_LINE})"),
    Case("topic map source the robot lacks", options=topic_map_with_extra_source,
         says="topic-map source wheel_odom (topic /odom) is not configured for robot yape"),
    Case("folder without metadata.yaml", bag="no_metadata", exit_code=2, says="metadata.yaml: no such file"),
    Case("empty bag with no topics", bag="empty", exit_code=2, says="the bag is empty: it has no topics"),
]


@pytest.fixture(scope="module")
def case_bags(seed1, tmp_path_factory):
    """Make each case's bag once (for all three estimators): {case name: (bag path, extra CLI options)}."""
    rows, truth, t0 = seed1
    made: dict[str, tuple[Path, list[str]]] = {}

    def make(case: Case) -> tuple[Path, list[str]]:
        if case.name not in made:
            folder = tmp_path_factory.mktemp("case")
            bag = folder / "case"
            if case.bag == "empty":
                write_bag(bag, [], "ros2")
            else:
                write_bag(bag, case.edit(rows, t0).values(), "ros2")
                if case.bag == "no_metadata":
                    (bag / "metadata.yaml").unlink()
            write_tum(folder / "case.tum", truth)
            made[case.name] = (bag, case.options(folder) if case.options else [])
        return made[case.name]

    return make


@pytest.fixture(autouse=True)
def fresh_warning_filters():
    """The CLI shows each warning once per process (a filter on the root handlers); each case here is a
    fresh command, so that filter must not hide a case's warning because an earlier case gave it."""
    from compare.cli.main import _OncePerMessage

    def strip():
        for handler in logging.getLogger().handlers:
            for f in [f for f in handler.filters if isinstance(f, _OncePerMessage)]:
                handler.removeFilter(f)

    strip()
    yield
    strip()


def check_outcome(code: int, out: Path, err: str) -> None:
    """The issue's acceptance rule: exit 0 with finite, physical outputs, or exit 2 with one line."""
    assert "Traceback" not in err
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("locbench run: error: "), err
        return
    assert code == 0
    (csv,) = out.glob("*.csv")
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape[0] > 2000 and np.all(np.isfinite(table))
    assert np.all(np.abs(table[:, 1:3]) < 1e4)  # X, Y [m]
    assert np.all((table[:, 6:8] > 0.05) & (table[:, 6:8] < 0.5))  # RR, RL [m]
    (tum,) = out.glob("*[!d].tum")  # the causal trajectory (not .smoothed.tum)
    assert np.all(np.isfinite(read_tum(tum).xy))


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_case(case, estimator, case_bags, tmp_path, capsys, caplog):
    bag, options = case_bags(case)
    out = tmp_path / "out"
    with caplog.at_level(logging.WARNING):
        code = main(["run", str(bag), "--estimator", estimator, "--quiet", "-o", str(out), *options])
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    captured = capsys.readouterr()
    check_outcome(code, out, captured.err)
    assert code == case.exit_code, captured.err
    if code == 2:
        assert case.says in captured.err
        assert not out.exists() or not any(out.iterdir())  # nothing written
    else:
        if case.says:
            assert any(case.says in w for w in warnings), warnings
        assert "position RMSE" in captured.out  # scored against the truth beside the bag


def test_compare_on_a_bag_with_absurd_wheel_speeds(case_bags, tmp_path):
    """`compare` with the truth beside the bag: every estimator is scored on finite estimates."""
    import json

    bag, _ = case_bags(CASES[0])
    out = tmp_path / "cmp"
    assert main(["compare", str(bag), "--estimators", ",".join(ESTIMATORS), "--quiet", "--no-figures",
                 "--calibrated-only", "--workers", "1", "-o", str(out)]) == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert {r["estimator"] for r in runs} >= set(ESTIMATORS)
    for r in runs:
        assert r["metrics"]["position_rmse_m"] is not None and r["metrics"]["position_rmse_m"] < 1.0


def test_no_metadata_names_the_file_in_inspect(case_bags, capsys):
    bag, _ = case_bags(CASES[-2])
    assert main(["inspect", str(bag)]) == 2
    assert f"{bag / 'metadata.yaml'}: no such file" in capsys.readouterr().err


def test_a_bag_folder_copy_without_metadata_is_not_misread(case_bags, tmp_path):
    """The check is on the file, not the folder: the same folder with metadata.yaml reads."""
    bag, _ = case_bags(CASES[0])
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)
    assert main(["inspect", str(copy)]) == 0
