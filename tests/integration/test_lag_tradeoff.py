"""locbench compare --lags: the smoother once per window, its table, figures/lag_tradeoff.png."""

from __future__ import annotations

import json

import pytest

from compare.cli.compare import parse_lags
from compare.cli.main import main
from compare.harness.comparison import comparison_runs
from compare.log import crop_log
from compare.open_log import open_log
from compare.report.comparison import comparison_markdown, write_comparison
from compare.report.lags import lag_rows
from compare.studies.compare_logs import run_comparison
from fusion.errors import ConfigError

SHORT_S = 15.0


def test_lags_give_every_fixed_lag_smoother_one_run_per_window_and_no_other_estimator():
    runs = comparison_runs(["ekf", "smoother", "smoother-offline"], "on", [2.0, 0.5, 2.0])
    assert [(r.estimator, dict(r.options).get("lag_s")) for r in runs] == [
        ("ekf", None), ("smoother", 0.5), ("smoother", 2.0), ("smoother-offline", None)]
    with pytest.raises(ConfigError, match="lags"):
        comparison_runs(["smoother"], "on", [0.0])
    assert parse_lags("0.5,1,2,5,10") == (0.5, 1.0, 2.0, 5.0, 10.0)


@pytest.fixture(scope="module")
def comparison():
    log = crop_log(open_log("sim:9"), SHORT_S)
    return run_comparison([log], ["ekf", "smoother"], calibration="on", lags=[0.5, 3.0])


def test_each_lag_is_run_and_its_smoothed_estimate_has_that_lag(comparison, tmp_path):
    smoother = [c for c in comparison.cases if c.estimator == "smoother"]
    assert [c.lag_s for c in smoother] == [0.5, 3.0]
    assert [c.metrics.smoothed.lag_s for c in smoother] == [0.5, 3.0]
    # a longer window is a different smoothed estimate (more later data per state)
    assert smoother[0].metrics.smoothed.position_rmse_m != smoother[1].metrics.smoothed.position_rmse_m
    rows = lag_rows(comparison.cases)
    assert [(r.estimator, r.lag_s) for r in rows] == [("smoother", 0.5), ("smoother", 3.0), ("ekf", None)]
    assert all(r.realtime_factor is not None and r.realtime_factor > 0 for r in rows)
    text = comparison_markdown(comparison)
    assert "Lag trade-off" in text and "| smoother (lag 0.5 s) | yes |" in text
    written = write_comparison(comparison, tmp_path / "out")
    assert (tmp_path / "out" / "figures" / "lag_tradeoff.png") in written.figures
    runs = json.loads(written.results.read_text())["runs"]
    # a comparison asks the smoothers for their innovations (the report's NIS table)
    assert [r["options"] for r in runs if r["estimator"] == "smoother"] == [
        {"lag_s": 0.5, "record_innovations": True}, {"lag_s": 3.0, "record_innovations": True}]


def test_the_cli_refuses_a_bad_lag(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "sim", "--lags", "1,x", "-o", "unused"])
    assert exc.value.code == 2
    assert "'x' is not a number" in capsys.readouterr().err
