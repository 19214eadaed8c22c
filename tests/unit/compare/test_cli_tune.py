"""``locbench tune``'s outputs: the YAML and the JSON report put in place whole by the report layer."""

from __future__ import annotations

import json

import yaml

from compare.cli.main import main


def test_tune_writes_its_yaml_and_report_and_nothing_else(tmp_path, capsys):
    out, report = tmp_path / "tuned.yaml", tmp_path / "tune.json"
    assert main(["tune", "sim", "--window", "0:40", "--params", "none", "--no-offsets", "-q",
                 "-o", str(out), "--report", str(report)]) == 0
    text = out.read_text()
    assert text.startswith("# Produced by: locbench tune sim --window 0:40 --params none --no-offsets")
    assert set(yaml.safe_load(text)) >= {"process_noise"}
    assert json.loads(report.read_text())["window_s"] == [0.0, 40.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tune.json", "tuned.yaml"]  # no staging left behind
    assert f"wrote {out}" in capsys.readouterr().err


def test_a_folder_where_the_yaml_goes_is_refused_before_tuning(tmp_path, capsys):
    out = tmp_path / "tuned.yaml"
    out.mkdir()
    assert main(["tune", "sim", "--window", "0:40", "--params", "none", "--no-offsets", "-o", str(out)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("locbench tune: error: ") and str(out) in line


def test_the_yaml_says_which_parameter_moved_by_orders_of_magnitude():
    from compare.io.config import load_robot_config
    from compare.report.tune import tune_yaml
    from compare.studies.tune import TuneResult

    before = {"encoders.sigma_rad_s": 0.15, "gyro.sigma_rad_s": 0.01}
    after = {"encoders.sigma_rad_s": 4.3e-08, "gyro.sigma_rad_s": 0.02}
    result = TuneResult(load_robot_config(), (0.0, 60.0), [], before, after, 0.0, 0.0, {}, {})
    checks = [line for line in tune_yaml(result, "locbench tune x", "x").splitlines() if line.startswith("# CHECK")]
    assert checks == ["# CHECK before including: encoders.sigma_rad_s moved from 0.15 to 4.3e-08 (down 3.49e+06 "
                      "times); the source's data or units may be off"]
