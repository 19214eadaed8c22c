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
