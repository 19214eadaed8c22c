"""``locbench calibration-bound``: its options reach the grid, and bad ones are errors naming the option."""

from __future__ import annotations

import json

import pytest

from compare.cli.main import main
from tests.data_paths import REPO

ROBOT = str(REPO / "configs" / "robots" / "yape.yaml")


def test_a_grid_without_the_nominal_is_refused_naming_the_axis(capsys):
    assert main(["calibration-bound", "sim", "--robot", ROBOT, "--radius-scales", "0.99,1.01"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("locbench calibration-bound: error: ") and "radius_scales" in line


@pytest.mark.parametrize("option, value, message", [("--track-scales", "1,x", "comma list of numbers"),
                                                    ("--workers", "0", "--workers must be a positive integer")])
def test_a_bad_option_is_a_usage_error_of_the_subcommand(option, value, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(["calibration-bound", "sim", "--robot", ROBOT, option, value])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: locbench calibration-bound") and message in err


def test_a_run_writes_every_point_with_the_offsets_in_rad_s(tmp_path, capsys):
    out = tmp_path / "new" / "bound.json"
    assert main(["calibration-bound", "sim", "--robot", ROBOT, "--windows", "120:140", "--bias-offsets-mrad", "0,-1",
                 "--radius-scales", "1", "--asymmetries", "0", "--workers", "1", "-q", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert [p["bias_offset_rad_s"] for p in d["points"]] == [0.0, -1e-3]
    assert d["points"][0]["ratio_median"] == 1.0
    # sim:0's gyro bias is about -1 mrad/s against a nominal 0: the -1 mrad/s point is the better one
    assert d["best"]["bias_offset_rad_s"] == -1e-3 and d["best"]["ratio_median"] < 1.0
    printed = capsys.readouterr().out
    assert "bias  -1.00 mrad/s" in printed and str(out) in printed



def test_the_output_is_checked_before_the_grid_runs(tmp_path, capsys):
    out = tmp_path / "bound.json"
    out.mkdir()  # a folder where the JSON goes: refused before any point runs
    assert main(["calibration-bound", "sim", "--robot", ROBOT, "--workers", "1", "-q", "-o", str(out)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("locbench calibration-bound: error: ") and str(out) in line


def test_the_old_tool_is_gone():
    assert not (REPO / "tools" / "calibration_bound.py").exists()
