"""compare.studies.calibration_selection: the calibration groups chosen by held-out outages in the tuning data."""

from __future__ import annotations

import contextlib
import io

import pytest
import yaml

from compare.cli.main import main
from compare.io.config import builtin_config, load_robot_config
from compare.studies.calibration_selection import choose_groups
from compare.studies.windows import Spread


def _st(median):
    return Spread(10, median, median, median, median, median)


def test_the_lowest_median_ratio_wins_when_it_gains_the_margin():
    ratios = {"radii": _st(0.80), "bias": _st(1.40), "radii+bias": _st(0.60), "track": _st(1.0)}
    assert choose_groups(ratios) == ("radii", "bias")
    # a gain smaller than the margin is a tie with calibration off: nothing calibrated
    assert choose_groups({"radii": _st(0.96), "bias": _st(2.0)}) == ()
    assert choose_groups({"radii": _st(0.94), "bias": _st(2.0)}) == ("radii",)
    assert choose_groups({"radii": _st(0.96)}, margin=0.0) == ("radii",)
    # fewer groups within the tie band of the best win (the simpler model)
    assert choose_groups({"radii": _st(0.61), "radii+bias": _st(0.60)}) == ("radii",)
    assert choose_groups({"radii": _st(0.61), "radii+bias": _st(0.60), "radii+bias+track": _st(0.55)}) == (
        "radii", "bias", "track")
    assert choose_groups({"radii": Spread.of([])}) == ()


@pytest.mark.slow
def test_tune_chooses_the_paper_calibration_in_the_ideal_world(tmp_path):
    """In the simulator's ideal world (the model's own), calibrating radii and bias pays on held-out outages
    of the first 220 s, and the written YAML is includable into a robot config."""
    out = tmp_path / "calibration.yaml"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["tune", "sim:0", "--window", "0:220", "--params", "none", "--no-offsets",
                   "--select-calibration", "60:30", "--calibration-output", str(out), "-q"])
    assert rc == 0
    doc = yaml.safe_load(out.read_text())
    chosen = doc["estimator"]["calibrate"]
    assert "radii" in chosen and "bias" in chosen
    ratios = {}
    for line in out.read_text().splitlines():
        if "median ratio" in line:
            label, _, rest = line.lstrip("# ").partition(" ")
            ratios[label] = float(rest.split("median ratio")[1].split()[0])
    assert set(ratios) == {"radii", "bias", "track", "radii+bias", "radii+track", "bias+track", "radii+bias+track"}
    assert ratios["+".join(chosen)] < 0.5 < ratios["track"]
    assert f"chose {'+'.join(chosen)}" in err.getvalue()
    robot = yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())
    robot["estimator"].pop("calibration", None)
    robot["include"] = [out.name]
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    assert load_robot_config(tmp_path / "robot.yaml").calibrate == tuple(chosen)


def test_calibration_output_needs_the_selection(tmp_path):
    with contextlib.redirect_stderr(io.StringIO()):
        rc = main(["tune", "sim:0", "--window", "0:60", "--params", "none", "--calibration-output",
                   str(tmp_path / "c.yaml"), "-q"])
    assert rc == 2
