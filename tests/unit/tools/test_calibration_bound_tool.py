"""tools/calibration_bound.py: its options reach the grid, and bad ones are errors naming the option."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from tests.data_paths import REPO


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("locbench_calibration_bound_tool",
                                                  REPO / "tools" / "calibration_bound.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_a_grid_without_the_nominal_is_refused_naming_the_axis(tool, capsys):
    robot = str(REPO / "configs" / "robots" / "yape.yaml")
    assert tool.main(["sim", "--robot", robot, "--radius-scales", "0.99,1.01"]) == 2
    assert "radius_scales" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tool.main(["sim", "--robot", robot, "--track-scales", "1,x"])
    assert "comma list of numbers" in capsys.readouterr().err
    assert tool.main(["sim", "--robot", robot, "-o", str(REPO / "no-such-folder" / "bound.json")]) == 2
    assert "no-such-folder" in capsys.readouterr().err


def test_a_run_writes_every_point_with_the_offsets_in_rad_s(tool, tmp_path, capsys):
    robot = str(REPO / "configs" / "robots" / "yape.yaml")
    out = tmp_path / "bound.json"
    assert tool.main(["sim", "--robot", robot, "--windows", "120:140", "--bias-offsets-mrad", "0,-1",
                      "--radius-scales", "1", "--asymmetries", "0", "--workers", "1", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert [p["bias_offset_rad_s"] for p in d["points"]] == [0.0, -1e-3]
    assert d["points"][0]["ratio_median"] == 1.0
    # sim:0's gyro bias is about -1 mrad/s against a nominal 0: the -1 mrad/s point is the better one
    assert d["best"]["bias_offset_rad_s"] == -1e-3 and d["best"]["ratio_median"] < 1.0
    printed = capsys.readouterr().out
    assert "bias  -1.00 mrad/s" in printed and str(out) in printed
