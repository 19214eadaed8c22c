"""The one-line calibration verdict of a benchmark log and the calibration settings' groups."""

from __future__ import annotations

import pytest

from compare.studies.benchmark import BenchmarkRow, calibration_groups, calibration_text, verdict
from compare.studies.windows import Spread


def _row(setting: str, groups: tuple[str, ...], ratios: list[float] | None, better: float | None,
         estimator: str = "ekf") -> BenchmarkRow:
    ratio = None if ratios is None else Spread.of(ratios)
    return BenchmarkRow("log", estimator, setting, groups, None, Spread.of([1.0]), ratio, better)


def test_the_committed_selection_decides_when_there_is_one():
    rows = [_row("none", (), None, None), _row("selected", ("radii",), [0.3, 0.4, 0.5, 1.2], 0.75),
            _row("paper", ("radii", "bias"), [1.5, 1.6, 1.7], 0.0)]
    assert verdict(rows, ("radii",)) == ("calibration helps here: 0.45, better in 75 % of 4 windows "
                                         "(ekf, selected (radii) / off)")


def test_the_papers_radii_and_bias_decide_when_the_selection_is_none():
    rows = [_row("none", (), None, None), _row("paper", ("radii", "bias"), [1.2, 1.4, 0.9], 1 / 3)]
    assert verdict(rows, ()) == ("calibration does not help here: 1.20, better in 33 % of 3 windows "
                                 "(ekf, paper (radii+bias) / off)")


def test_a_median_below_one_but_better_in_half_or_fewer_windows_does_not_help():
    rows = [_row("paper", ("radii", "bias"), [0.5, 0.9, 1.1, 1.3], 0.5)]
    assert verdict(rows, ()).startswith("calibration does not help here: 1.00")
    rows = [_row("paper", ("radii", "bias"), [0.5, 0.9, 1.1], 0.5)]
    assert verdict(rows, ()).startswith("calibration does not help here: 0.90, better in 50 %")


def test_only_the_ekf_gives_the_verdict_and_no_pair_is_said():
    rows = [_row("paper", ("radii", "bias"), [0.2], 1.0, estimator="smoother")]
    assert verdict(rows, ()) == "no verdict: no window scored for the ekf with and without calibration"
    assert verdict([_row("paper", ("radii", "bias"), [], None)], ()).startswith("no verdict")


def test_calibration_settings_name_their_groups():
    assert calibration_groups("none", ("track",)) == ()
    assert calibration_groups("selected", ("track",)) == ("track",)
    assert calibration_groups("paper", ("track",)) == ("radii", "bias")
    assert calibration_text("none", ()) == "off"
    assert calibration_text("selected", ("track",)) == "selected (track)"
    assert calibration_text("selected", ()) == "selected (none)"


def _window_metrics(start_s: float | None, drift_m: float, rmse_m: float = 0.5) -> dict:
    from compare.metrics.accuracy import OutageDrift
    from compare.metrics.result import RunMetrics, StepTimes

    outage = () if start_s is None else (OutageDrift(start_s, start_s + 10.0, start_s + 10.0, 8.0, drift_m, 1.0,
                                                     0.0, None),)
    return {"metrics": RunMetrics("ekf", "l", "ground_truth", StepTimes.from_dict({}), None, None, 0, position_rmse_m=rmse_m,
                                  initialized_after_s=0.5, outage=outage).to_dict()}


def test_a_selection_of_no_group_is_the_off_runs_and_gets_no_ratio(tmp_path):
    from compare.studies.benchmark import PreparedLog, SuiteCell, SuiteLog, SuiteWindows, log_result
    from compare.studies.sweep import Cell
    from compare.studies.windows import WindowSpec

    spec = WindowSpec(duration_s=10.0, step_s=10.0)
    entry = SuiteLog("l", "l.bag", tmp_path / "robot.yaml", SuiteWindows(spec))
    info = PreparedLog(entry, "l.bag", (), (10.0, 20.0), 2)
    off = {None: 0.0, 10.0: 2.0, 20.0: 4.0}
    paper = {None: 0.0, 10.0: 1.0, 20.0: 6.0}
    cells, records = [], {}
    for start in (None, 10.0, 20.0):
        for calibrations, drift in ((("none", "selected"), off[start]), (("paper",), paper[start])):
            cell = Cell(len(cells), f"c{len(cells)}", {})
            cells.append(SuiteCell(cell, "l", "ekf", calibrations, start))
            records[cell.id] = _window_metrics(start, drift)
    result = log_result(info, cells, records)
    rows = {r.calibration: r for r in result.rows}
    assert rows["selected"].drift_m == rows["none"].drift_m and rows["none"].drift_m.median == 3.0
    assert rows["selected"].ratio_to_none is None and rows["selected"].better_fraction is None
    assert rows["paper"].ratio_to_none.median == pytest.approx((0.5 + 1.5) / 2)
    assert rows["paper"].better_fraction == 0.5 and rows["paper"].nominal.rmse_m == 0.5
    assert result.verdict == ("calibration does not help here: 1.00, better in 50 % of 2 windows "
                              "(ekf, paper (radii+bias) / off)")
