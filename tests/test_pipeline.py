"""compare.pipeline: one case -> the results.json schema; identical ticks; resolved config."""

from __future__ import annotations

import json

import pytest
import yaml

from compare.config import load_robot_config
from compare.logio import open_log
from compare.pipeline import (
    GroupSpec,
    RunSpec,
    calibration_modes,
    check_results_entry,
    crop_log,
    resolve_scenario,
    results_document,
    robot_config_mapping,
    run_groups,
    scenario_mapping,
)
from compare.scenarios import Scenario
from fusion.config import RobotConfig
from fusion.errors import ConfigError

SHORT_S = 60.0


@pytest.fixture(scope="module")
def short_log():
    return crop_log(open_log("sim:0"), SHORT_S)


@pytest.fixture(scope="module")
def groups(short_log):
    outage = Scenario.from_mapping({"name": "short_outage", "experiment": "E3", "operations": [
        {"outage": {"sources": ["gnss", "map_pose"], "start_s": 30.0, "duration_s": 20.0}}]})
    e1 = resolve_scenario("e1_gnss_only")
    runs = (RunSpec("ekf", True), RunSpec("ekf", False), RunSpec("dead-reckoning", True))
    return run_groups([GroupSpec(short_log, outage, runs, "E3"), GroupSpec(short_log, e1, runs[:2], "E1")])


def test_schema_of_every_entry(groups):
    doc = json.loads(json.dumps(results_document(groups, {"versions": {}}), allow_nan=False))
    assert len(doc["runs"]) == 5
    for entry in doc["runs"]:
        check_results_entry(entry)
        assert isinstance(entry["log"], str) and isinstance(entry["scenario"], str)
        assert isinstance(entry["estimator"], str) and isinstance(entry["calibration"], bool)
        assert entry["experiment"] in ("E1", "E3")
        m = entry["metrics"]
        for key in ("position_rmse_m", "position_final_m", "yaw_rmse_deg", "yaw_final_deg", "nees_mean",
                    "realtime_factor"):
            assert isinstance(m[key], float), key
        assert set(m["step_time_us"]) >= {"mean", "p50", "p99", "max"}
        assert all(isinstance(v, float) for v in m["step_time_us"].values())
        assert isinstance(m["outage"], list)
        for w in m["outage"]:
            for key in ("t0", "t1", "distance_m", "drift_m", "yaw_drift_deg"):
                assert isinstance(w[key], float), key
        assert m["reference"] == "ground_truth"
        assert "vs_gnss" in m and "vs_map_pose" in m
    e3 = [e for e in doc["runs"] if e["experiment"] == "E3"]
    assert all(len(e["metrics"]["outage"]) == 1 and e["metrics"]["outage"][0]["t0"] == pytest.approx(30.0)
               for e in e3)


def test_every_estimator_of_a_group_gets_the_identical_ticks(groups):
    for g in groups:
        assert len({c.ticks_sha1 for c in g.cases}) == 1
        assert all(c.ticks_sha1 == g.ticks_sha1 and c.t.size == g.ticks for c in g.cases)


def test_withheld_source_is_not_fused_and_is_a_reference(groups):
    g = groups[1]
    assert "map_pose" not in g.cases[0].fused
    ekf = g.cases[0]
    # GNSS only: the estimator initializes from GNSS and tracks the truth closely
    assert ekf.metrics["position_rmse_m"] < 0.5
    assert ekf.metrics["vs_map_pose"]["yaw_deg"]["median"] < 5.0


def test_parallel_results_equal_sequential(short_log):
    scen = resolve_scenario("nominal")
    specs = [GroupSpec("sim:0", scen, (RunSpec("dead-reckoning", True),)),
             GroupSpec("sim:0", resolve_scenario("e1_map_only"), (RunSpec("dead-reckoning", True),))]
    seq = run_groups(specs, workers=1)
    par = run_groups(specs, workers=2)
    for a, b in zip(seq, par):
        assert a.scenario.name == b.scenario.name
        assert a.cases[0].metrics["position_rmse_m"] == b.cases[0].metrics["position_rmse_m"]


def test_resolved_config_round_trips(tmp_path):
    robot = load_robot_config()
    again = RobotConfig.from_mapping(yaml.safe_load(yaml.safe_dump(robot_config_mapping(robot))), "resolved")
    assert again.geometry == robot.geometry and again.T_work_enu == robot.T_work_enu
    assert set(again.sources) == set(robot.sources)
    scen = resolve_scenario("e3_total_outage")
    back = Scenario.from_mapping(yaml.safe_load(yaml.safe_dump(scenario_mapping(scen))))
    assert back.operations == scen.operations and back.name == scen.name


def test_bad_inputs_raise():
    with pytest.raises(ConfigError):
        resolve_scenario("no_such_scenario")
    with pytest.raises(ConfigError):
        calibration_modes("sometimes")
    assert calibration_modes("both") == (True, False)
