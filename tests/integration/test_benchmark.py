"""``locbench benchmark``: a suite of two short simulated logs end to end, its resume, a missing log, bad keys;
a late start whose early window is dropped and whose figures a numpy check reproduces."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from compare.cli.main import main
from compare.io.config import builtin_config
from compare.studies.benchmark import BenchmarkSuite, load_suite, run_benchmark, spread_starts
from fusion.errors import ConfigError

YAPE = str(builtin_config("robots", "yape.yaml"))


def _suite(tmp_path, **over):
    doc = {"name": "two-sims", "estimators": ["ekf", "dead-reckoning"], "calibrations": ["none", "paper"],
           "windows": {"duration_s": 10, "step_s": 10, "margin_s": 3, "tuning_end_s": 20},
           "logs": [{"name": "sim0", "log": "sim:0", "robot": YAPE, "duration_s": 40},
                    {"name": "sim1", "log": "sim:1", "robot": YAPE, "duration_s": 40},
                    {"name": "absent", "log": "nowhere/robot.bag", "robot": YAPE,
                     "get": "from the robot's owner"}]}
    doc.update(over)
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("benchmark")
    out = tmp / "out"
    first = run_benchmark(_suite(tmp), out, data_dir=tmp / "data")
    again = run_benchmark(_suite(tmp), out, data_dir=tmp / "data")
    return tmp, out, first, again


def test_a_suite_runs_every_log_estimator_and_calibration_on_its_windows(ran):
    _, _, result, _ = ran
    assert [log.name for log in result.logs] == ["sim0", "sim1"]
    for log in result.logs:
        assert log.starts_s == (10.0, 20.0)
        rows = {(r.estimator, r.calibration): r for r in log.rows}
        assert set(rows) == {("ekf", "none"), ("ekf", "paper"), ("dead-reckoning", "none")}
        for r in rows.values():
            assert r.drift_m.n == 2 and r.drift_m.median > 0
            assert r.nominal.error is None and r.nominal.rmse_m > 0
            assert 0 < r.nominal.initialized_after_s < 5  # a GNSS fix 1 m from the first (map pose: at once)
        paper = rows[("ekf", "paper")]
        assert paper.ratio_to_none.n == 2 and 0 <= paper.better_fraction <= 1
        assert log.verdict.startswith(("calibration helps here: ", "calibration does not help here: "))
        assert "% of 2 windows (ekf, paper (radii+bias) / off)" in log.verdict
    assert result.failed_cells == 0 and result.cells == 2 * 3 * 3


def test_a_log_missing_from_the_data_folder_is_skipped_with_where_to_get_it(ran):
    tmp, _, result, _ = ran
    (skipped,) = result.skipped
    assert skipped.name == "absent"
    assert str(tmp / "data" / "nowhere" / "robot.bag") in skipped.message
    assert "LOCBENCH_DATA" in skipped.message and "README.md" in skipped.message
    assert "from the robot's owner" in skipped.message


def test_a_rerun_resumes_every_cell_and_reports_the_same(ran):
    _, _, first, again = ran
    assert first.computed == first.cells and again.computed == 0
    assert [log.to_dict() for log in again.logs] == [log.to_dict() for log in first.logs]


def test_the_cli_writes_the_report_with_verdicts(ran, capsys):
    tmp, out, result, _ = ran
    code = main(["benchmark", str(_suite(tmp)), "-o", str(out), "--data", str(tmp / "data"), "-q"])
    assert code == 0
    printed = capsys.readouterr()
    assert "18 runs (0 computed, 18 resumed, 0 failed)" in printed.out
    assert f"sim0: {result.logs[0].verdict}" in printed.out
    assert "absent: skipped" in printed.err
    md = (out / "benchmark.md").read_text()
    assert "## Verdicts" in md and "## Skipped logs" in md and "## sim1" in md
    assert "| ekf | paper (radii+bias) |" in md and "ekf: 2 of 2 windows scored." in md
    assert "one every 10 s: 2 of 2 possible windows run (starts 10, 20 s)." in md
    doc = json.loads((out / "benchmark.json").read_text())
    assert [log["name"] for log in doc["logs"]] == ["sim0", "sim1"]
    assert doc["skipped"][0]["name"] == "absent"


def test_max_windows_spreads_the_windows_it_keeps():
    assert spread_starts([10.0, 20.0, 30.0, 40.0, 50.0], 3) == [10.0, 30.0, 50.0]
    assert spread_starts([10.0, 20.0], 3) == [10.0, 20.0]


@pytest.mark.parametrize("change, message", [
    ({"colour": "red"}, r"suite.yaml: unknown key\(s\) colour"),
    ({"estimators": ["ekf", "kalman"]}, r"suite.yaml: estimators: unknown 'kalman'"),
    ({"calibrations": ["none", "always"]}, r"suite.yaml: calibrations: unknown 'always'"),
    ({"windows": {"step_s": -1}}, r"suite.yaml: logs\[0\].windows.step_s must be a positive number"),
    ({"windows": {"max_windows": 0}}, r"logs\[0\].windows.max_windows must be a positive integer"),
    ({"windows": {"length": 3}}, r"suite.yaml: windows: unknown key\(s\) length"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "topic": "x"}]}, r"logs\[0\]: unknown key\(s\) topic"),
    ({"logs": [{"name": "a", "log": "sim"}]}, r"logs\[0\]: missing required key\(s\) robot"),
    ({"logs": [{"name": "a", "log": "sim", "robot": "nope.yaml"}]}, r"logs\[0\].robot: no such robot config"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE}] * 2}, r"logs: a name is given twice"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "duration_s": "long"}]},
     r"logs\[0\].duration_s must be a positive number"),
    ({"logs": []}, r"logs must be a non-empty list"),
    ({"logs": [{"name": "a", "log": "sim", "robot": YAPE, "estimators": ["ekf", "ukf"]}]},
     r"logs\[0\].estimators: unknown 'ukf'"),
])
def test_bad_suite_keys_are_errors_naming_the_key(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message):
        load_suite(_suite(tmp_path, **change))


def test_a_missing_suite_file_is_a_user_error(tmp_path, capsys):
    assert main(["benchmark", str(tmp_path / "none.yaml"), "-o", str(tmp_path / "o")]) == 2
    assert "no such benchmark suite file" in capsys.readouterr().err


def test_the_committed_real_suite_is_valid():
    suite = load_suite(builtin_config("benchmarks", "real.yaml"))
    assert isinstance(suite, BenchmarkSuite)
    assert [log.name for log in suite.logs] == ["husky", "mrclam_D6_R1", "tuc_lecture_hall"]


# --------------------------------------------------------------------------- a late start, checked by hand

LATE_FIX_S = 6.0  # the suite's scenario withholds every absolute source for the first 6 s
LATE = {"duration_s": 10.0, "step_s": 4.0, "margin_s": 3.0, "max_windows": 3}  # windows at 4, 16 and 28 s


@pytest.fixture(scope="module")
def late(tmp_path_factory):
    """sim:0 (40 s) with no absolute source before 6 s: the window at 4 s starts before the EKF is initialized."""
    tmp = tmp_path_factory.mktemp("late")
    (tmp / "late_fix.yaml").write_text(yaml.safe_dump({"name": "late_fix", "operations": [
        {"outage": {"sources": ["gnss", "map_pose"], "start_s": 0.0, "duration_s": LATE_FIX_S}}]}))
    path = tmp / "suite.yaml"
    path.write_text(yaml.safe_dump({"name": "late", "estimators": ["ekf"], "calibrations": ["none", "paper"],
                                    "windows": LATE, "logs": [{"name": "sim0", "log": "sim:0", "robot": YAPE,
                                                               "duration_s": 40, "scenario": "late_fix.yaml"}]}))
    return run_benchmark(path, tmp / "out", data_dir=tmp / "data"), tmp


def _numpy_run(log, robot, scenario, calibration):
    """The EKF on the log and scenario, as (tick times, xy, when it initialized)."""
    from compare.harness.case import prepare_case, run_case

    done = run_case("ekf", prepare_case(log, robot, scenario), robot, calibration=calibration, score=False)
    return done.run.t, done.run.x[:, :2], done.run.initialized_at_s


def _truth_at(log, t):
    ref = log.reference
    return np.column_stack([np.interp(t, ref.t, ref.xy[:, 0]), np.interp(t, ref.t, ref.xy[:, 1])])


def test_a_window_before_the_initialization_is_dropped_and_the_rest_match_numpy(late):
    from compare.io.config import load_robot_config
    from compare.log import crop_log
    from compare.open_log import open_log
    from compare.scenarios.scenario import load_scenario
    from compare.studies.windows import window_scenario

    result, tmp = late
    (log_result,) = result.logs
    assert log_result.starts_s == (4.0, 16.0, 28.0)
    (summary,) = log_result.summaries
    assert summary.dropped_starts_s == (4.0,) and summary.scored_windows == 2
    rows = {r.calibration: r for r in log_result.rows}
    robot = load_robot_config(YAPE)
    log = crop_log(open_log("sim:0"), 40.0)
    base = load_scenario(tmp / "late_fix.yaml")
    spec = log_result.spec
    drift = {}
    for setting, groups in (("none", ()), ("paper", ("radii", "bias"))):
        # the nominal run: RMSE from the initialization (a map pose just after 6 s) on, at the EKF's ticks
        t, xy, init = _numpy_run(log, robot, base, groups)
        assert LATE_FIX_S <= init - log.t_start < LATE_FIX_S + 0.1
        keep = t >= max(init, log.t_start + 5.0)
        rmse = float(np.sqrt(np.mean(np.sum((xy[keep] - _truth_at(log, t[keep])) ** 2, axis=1))))
        nominal = rows[setting].nominal
        assert nominal.initialized_after_s == pytest.approx(init - log.t_start, abs=1e-9)
        assert nominal.rmse_m == pytest.approx(rmse, rel=1e-9)
        # each scored window: the error at its last tick, the log cropped a margin after its end
        for start in (16.0, 28.0):
            window = window_scenario(start, spec, ["gnss", "map_pose"])
            scenario = base.__class__(name=window.name, operations=base.operations + window.operations)
            t, xy, _ = _numpy_run(crop_log(log, start + spec.duration_s + spec.margin_s), robot, scenario, groups)
            k = np.flatnonzero(t <= log.t_start + start + spec.duration_s)[-1]
            drift[(setting, start)] = float(np.hypot(*(xy[k] - _truth_at(log, t[k : k + 1])[0])))
    for setting in ("none", "paper"):
        expected = [drift[(setting, s)] for s in (16.0, 28.0)]
        assert rows[setting].drift_m.n == 2
        assert rows[setting].drift_m.median == pytest.approx(float(np.median(expected)), rel=1e-9)
    runs = {(w.calibration, w.start_s): w for w in log_result.windows}
    assert runs[("off", 4.0)].status == "before_initialization" and runs[("off", 4.0)].drift_m is None
    assert runs[("paper (radii+bias)", 16.0)].drift_m == pytest.approx(drift[("paper", 16.0)], rel=1e-9)
    ratios = [drift[("paper", s)] / drift[("none", s)] for s in (16.0, 28.0)]
    assert rows["paper"].ratio_to_none.median == pytest.approx(float(np.median(ratios)), rel=1e-9)
    assert rows["paper"].better_fraction == sum(r < 1 for r in ratios) / 2
    assert f"{float(np.median(ratios)):.2f}, better in" in log_result.verdict
    assert "of 2 windows" in log_result.verdict


def test_the_report_counts_the_dropped_window(late, tmp_path):
    from compare.report.benchmark import benchmark_markdown

    result, _ = late
    md = benchmark_markdown(result)
    assert ("ekf: 2 of 3 windows scored; 1 dropped, starting before the estimator was initialized "
            "(starts 4 s).") in md
    doc = result.to_dict()
    assert doc["logs"][0]["window_summaries"]["ekf"]["dropped_before_initialization_s"] == [4.0]
    statuses = sorted((w["start_s"], w["calibration"], w["status"]) for w in doc["logs"][0]["window_runs"])
    assert statuses == [(4.0, "off", "before_initialization"), (4.0, "paper (radii+bias)", "before_initialization"),
                        (16.0, "off", "scored"), (16.0, "paper (radii+bias)", "scored"),
                        (28.0, "off", "scored"), (28.0, "paper (radii+bias)", "scored")]


def test_a_scenario_file_is_relative_to_the_suite_and_checked(tmp_path):
    for scenario, message in (("nope.yaml", r"logs\[0\].scenario: no such scenario file .*nope.yaml"),
                              ("no_such_name", r"logs\[0\].scenario: 'no_such_name' is neither a YAML file nor")):
        with pytest.raises(ConfigError, match=message):
            load_suite(_suite(tmp_path, logs=[{"name": "a", "log": "sim", "robot": YAPE, "scenario": scenario}]))
