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


def _drifts(ratios_by_label, starts=tuple(range(10, 100, 10))):
    """Window drifts of one log: off drifts 1 m everywhere, each label's ratio per window from its function."""
    from compare.studies.windows import WindowDrift

    out = [WindowDrift("log", float(s), "ekf", "off", 1.0, 10.0) for s in starts]
    for label, ratio in ratios_by_label.items():
        out += [WindowDrift("log", float(s), "ekf", label, float(ratio(s)), 10.0) for s in starts]
    return out


def test_fold_scores_are_the_mean_and_spread_of_contiguous_fold_medians():
    from compare.studies.calibration_selection import fold_scores

    # 9 windows, 3 folds of 3: radii 0.5 / 0.7 / 0.9 by fold
    scores = fold_scores(_drifts({"radii": lambda s: 0.5 if s < 40 else 0.7 if s < 70 else 0.9}), folds=3)
    assert set(scores) == {"radii"} and scores["radii"].groups == ("radii",)
    assert scores["radii"].fold_medians == pytest.approx((0.5, 0.7, 0.9))
    assert scores["radii"].score == pytest.approx(0.7) and scores["radii"].spread == pytest.approx(0.2)
    one = fold_scores(_drifts({"radii": lambda s: 0.5}), folds=1)["radii"]
    assert one.score == pytest.approx(0.5) and one.spread is None
    with pytest.raises(Exception, match="folds must be at least 1"):
        fold_scores(_drifts({}), folds=0)


def test_the_fold_rule_prefers_fewer_groups_unless_the_gain_exceeds_the_spread():
    from compare.studies.calibration_selection import SubsetScore, choose_groups_by_folds

    def sc(label, *medians):
        return SubsetScore(tuple(label.split("+")), medians)

    # a steady gain of 0.3 with spread 0.05: calibrate
    assert choose_groups_by_folds({"radii": sc("radii", 0.65, 0.7, 0.75), "bias": sc("bias", 1.2, 1.3, 1.4)}) == (
        "radii",)
    # the same mean gain, but the folds disagree (spread 0.4 > gain 0.3): nothing calibrated
    assert choose_groups_by_folds({"radii": sc("radii", 0.3, 0.7, 1.1)}) == ()
    # a gain below the margin: nothing calibrated, whatever the spread
    assert choose_groups_by_folds({"radii": sc("radii", 0.96, 0.96, 0.96)}) == ()
    # radii+track beats radii by 0.05 on average, less than its spread 0.1: the simpler radii
    assert choose_groups_by_folds({"radii": sc("radii", 0.6, 0.6, 0.6),
                                   "radii+track": sc("radii+track", 0.45, 0.55, 0.65)}) == ("radii",)
    # ... by 0.3 with spread 0.05: the richer subset
    assert choose_groups_by_folds({"radii": sc("radii", 0.6, 0.6, 0.6),
                                   "radii+track": sc("radii+track", 0.25, 0.3, 0.35)}) == ("radii", "track")
    # a spread that cannot be measured (one scored fold) is no evidence for calibrating
    assert choose_groups_by_folds({"radii": sc("radii", 0.2, None, None)}) == ()
    assert choose_groups_by_folds({"radii": sc("radii", None, None, None)}) == ()
    assert choose_groups_by_folds({}) == ()


def test_an_unsteady_subset_loses_to_a_steady_one_with_a_smaller_gain():
    """The all-windows median rule takes the lower median; the fold rule sees that its gain comes from one
    part of the window only."""
    from compare.studies.calibration_selection import choose_groups_by_folds, fold_scores
    from compare.studies.windows import summarize_windows

    drifts = _drifts({"track": lambda s: 0.2 if s < 70 else 2.0, "radii": lambda s: 0.8})
    (summary,) = summarize_windows(drifts, tuning_end_s=float("inf"))
    assert choose_groups(dict(summary.subsets["all"].ratio_to_off)) == ("track",)
    assert choose_groups_by_folds(fold_scores(drifts, 3)) == ("radii",)
