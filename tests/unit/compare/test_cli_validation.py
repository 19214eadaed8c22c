"""Options that would do nothing, or nothing sensible, are a warning or a one-line exit-2 error naming the option.

Each case states the numbers that make it one (the log's span, the minimum, both values), so a user can
fix the command line without reading code.
"""

from __future__ import annotations

import logging
import re

import pytest

from compare.cli.main import main
from compare.io.config import load_robot_config
from compare.scenarios.scenario import OutageSpec, check_outages
from compare.studies.tune import MIN_SCORED_S, checked_window, warn_large_moves
from fusion.errors import ConfigError
from tests.synthetic import synthetic_log


@pytest.fixture(scope="module")
def log_60s():
    return synthetic_log(load_robot_config(), duration_s=60.0)


def one_error_line(capsys, command: str) -> str:
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()[-1:]
    assert line.startswith(f"locbench {command}: error: "), captured.err
    assert "Traceback" not in captured.err
    return line


# ------------------------------------------------------------------ usage errors, before anything runs


@pytest.mark.parametrize("argv, message", [
    (["compare", "sim", "--workers", "0", "-o", "x"], "--workers must be a positive integer, got '0'"),
    (["compare", "sim", "--workers", "-3", "-o", "x"], "--workers must be a positive integer, got '-3'"),
    (["compare", "sim", "--workers", "two", "-o", "x"], "--workers must be a positive integer, got 'two'"),
    (["sweep", "f.yaml", "--workers", "0"], "--workers must be a positive integer"),
    (["paper", "--workers", "0", "-o", "x"], "--workers must be a positive integer"),
    (["soak", "--workers", "0"], "--workers must be a positive integer"),
    (["bench", "--repeats", "0"], "--repeats must be a positive integer, got '0'"),
    (["compare", "sim", "--tuning-end", "-5", "-o", "x"], "--tuning-end must be a finite number of seconds, 0 or more"),
    (["compare", "sim", "--tuning-end", "nan", "-o", "x"], "--tuning-end must be a finite number of seconds"),
    (["soak", "--edge-window", "0"], "--edge-window must be a finite number of seconds, more than 0"),
    (["run", "sim", "--every", "0", "-o", "x"], "--every must be a positive integer"),
    (["tune", "sim", "--window", "0:60", "--max-lag", "-1"], "--max-lag must be a finite number of seconds, more than 0"),
    (["tune", "sim", "--window", "0:60", "--evaluations", "0"], "--evaluations must be a positive integer"),
    (["bench", "--batch-duration", "-1"], "--batch-duration must be a finite number of seconds, 0 or more"),
    (["run", "sim", "--rate", "0", "-o", "x"], "--rate must be a finite rate above 0 Hz, got '0'"),
    (["compare", "sim", "--rate", "nan", "-o", "x"], "--rate must be a finite rate above 0 Hz, got 'nan'"),
    (["compare", "sim", "--rate", "fast", "-o", "x"], "--rate must be a finite rate above 0 Hz, got 'fast'"),
    (["run", "sim", "--estimator", "smoother", "--lag", "0", "-o", "x"], "--lag must be a finite number of seconds, "
                                                                           "more than 0"),
])
def test_a_bad_number_is_a_usage_error_of_the_subcommand(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: locbench {argv[0]} ") and message in err


def test_workers_means_the_same_in_every_command():
    from compare.cli.main import build_parser

    parser = build_parser()
    for argv in (["compare", "sim", "-o", "x"], ["sweep", "f.yaml"], ["paper", "-o", "x"], ["soak"],
                 ["calibration-bound", "sim", "--robot", "r.yaml"]):
        assert parser.parse_args([*argv, "--workers", "3"]).workers == 3


# ------------------------------------------------------------------ errors from the library, one line


def test_an_outage_after_the_end_of_the_log_is_an_error_with_its_span(capsys):
    assert main(["run", "sim:0", "--outage", "gnss:1000:2000", "-q", "-o", "unused"]) == 2
    line = one_error_line(capsys, "run")
    assert re.search(r"--outage gnss:1000:2000: starts after the log ends \(log '\w+' spans 0:420\.\d s", line)


def test_an_outage_past_the_end_of_the_log_warns_with_both_spans(log_60s, caplog):
    with caplog.at_level(logging.WARNING):
        check_outages([OutageSpec("gnss", 10.0, 20.0), OutageSpec("gnss", 50.0, 90.0)], log_60s)
    (record,) = caplog.records
    assert "--outage gnss:50:90" in record.getMessage() and "the outage covers 50:60.0 s" in record.getMessage()
    with pytest.raises(ConfigError, match="--outage gnss:60:70: starts after the log ends"):
        check_outages([OutageSpec("gnss", 60.0, 70.0)], log_60s)


def test_sliding_windows_that_do_not_fit_are_an_error_before_any_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["compare", "sim:0", "--estimators", "dead-reckoning", "--sliding-windows", "500:20", "-q",
                 "-o", str(out)]) == 2
    line = one_error_line(capsys, "compare")
    assert re.search(r"sliding windows 500:20: no window on log '\w+': it spans 420\.\d s, .* would end at 520 s",
                     line)
    assert not out.exists()


def test_lags_without_a_fixed_lag_smoother_are_an_error(tmp_path, capsys):
    assert main(["compare", "sim:0", "--estimators", "ekf", "--lags", "1", "-q", "-o", str(tmp_path / "o")]) == 2
    assert "--lags applies to fixed-lag smoothers, and none is among the estimators (ekf)" in one_error_line(
        capsys, "compare")


def test_tuning_end_without_sliding_windows_warns(tmp_path, caplog):
    import compare.cli.compare as compare_command
    from compare.cli.main import build_parser

    args = build_parser().parse_args(["compare", "sim", "--tuning-end", "100", "--lags", "1", "--estimators",
                                      "ekf", "-q", "-o", str(tmp_path / "o")])
    with caplog.at_level(logging.WARNING, logger="locbench"), pytest.raises(ConfigError, match="--lags"):
        compare_command.run(args)
    assert any("--tuning-end applies to --sliding-windows only" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("window, pattern", [
    ("10:10.1", r"--window 10:10.1: 0.1 s of log '\w+' is too short to tune; give at least 30 s \(20 s for the "
                r"filter to settle"),
    ("400:500", r"--window 400:500: 20(\.\d)? s of log '\w+' is too short to tune; give at least 30 s"),
    ("500:600", r"--window 500:600: starts after the log ends \(log '\w+' spans 0:420\.\d s\)"),
])
def test_a_tune_window_too_short_or_outside_the_log_is_an_error(window, pattern, capsys):
    assert main(["tune", "sim:0", "--window", window, "-q"]) == 2
    assert re.search(pattern, one_error_line(capsys, "tune"))


def test_a_clipped_tune_window_warns_with_the_numbers(log_60s, caplog):
    with caplog.at_level(logging.WARNING):
        assert checked_window(log_60s, (10.0, 100.0), settle_s=20.0) == (10.0, pytest.approx(log_60s.duration_s))
    (record,) = caplog.records
    text = record.getMessage()
    assert "--window 10:100" in text and f"ends at {log_60s.duration_s:.1f} s" in text and "of the 90 s asked" in text
    assert checked_window(log_60s, (0.0, 20.0 + MIN_SCORED_S), settle_s=20.0) == (0.0, 30.0)


def test_a_noise_parameter_moved_by_orders_of_magnitude_warns_with_both_values(caplog):
    with caplog.at_level(logging.WARNING):
        moved = warn_large_moves({"encoders.sigma_rad_s": 0.15, "gyro.sigma_rad_s": 0.01},
                                 {"encoders.sigma_rad_s": 4.3e-08, "gyro.sigma_rad_s": 0.02})
    assert moved == ["encoders.sigma_rad_s"]
    (record,) = caplog.records
    assert "encoders.sigma_rad_s moved from 0.15 to 4.3e-08" in record.getMessage()
    assert "down 3.49e+06 times" in record.getMessage()


def test_a_soak_longer_than_a_run_may_be_is_one_line_before_any_allocation(capsys):
    assert main(["soak", "--duration", "1e9", "-q"]) == 2
    line = one_error_line(capsys, "soak")
    assert "--duration 1e+09 s is longer than a run may be" in line and "limits.max_span_s = 86400 s" in line


def test_a_soak_edge_window_longer_than_half_the_log_is_an_error(capsys):
    assert main(["soak", "--duration", "100", "--edge-window", "60", "-q"]) == 2
    assert ("--edge-window (60 s, the lap of the long run) must be at least 20 s and at most half the log (100 s)"
            in one_error_line(capsys, "soak"))
    assert main(["soak", "--duration", "100", "--edge-window", "10", "-q"]) == 2
    assert "--edge-window (10 s, the lap of the long run) must be at least 20 s" in one_error_line(capsys, "soak")


def test_sliding_windows_that_all_start_inside_the_tuning_data_warn(log_60s, caplog):
    from compare.studies.windows import WindowSpec, window_plan

    robot = load_robot_config()
    with caplog.at_level(logging.WARNING, logger="compare.studies.windows"):
        _, starts, _ = window_plan(log_60s, robot, WindowSpec(20.0, 10.0, tuning_end_s=220.0))
    (record,) = caplog.records
    assert starts and max(starts) < 220.0
    assert (f"every window of log {log_60s.name!r} starts before --tuning-end 220 s (the last at {max(starts):g} s)"
            in record.getMessage())
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="compare.studies.windows"):
        window_plan(log_60s, robot, WindowSpec(20.0, 10.0, tuning_end_s=max(starts)))
    assert caplog.records == []


@pytest.mark.parametrize("argv, flag", [(["--calibrated-only"], "--calibrated-only"),
                                        (["--calibrate", "bias"], "--calibrate bias"),
                                        (["--calibrate", "ablation"], "--calibrate ablation")])
def test_calibration_options_without_an_estimator_that_calibrates_are_an_error(argv, flag, tmp_path, capsys):
    assert main(["compare", "sim", "--estimators", "dead-reckoning,generic-ekf", *argv, "-q",
                 "-o", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys, "compare")
    assert f"{flag}: none of the estimators (dead-reckoning, generic-ekf) can calibrate" in line
    assert not (tmp_path / "out").exists()


def test_a_bench_duration_longer_than_the_log_warns_with_both(monkeypatch, caplog):
    import compare.studies.bench as bench_study

    monkeypatch.setattr(bench_study, "run_bench", lambda log, *args, **kwargs: log)  # the timing itself is not tested
    with caplog.at_level(logging.WARNING, logger="compare.studies.bench"):
        log = bench_study.bench("sim", duration_s=1000.0)
    (record,) = [r for r in caplog.records if r.name == "compare.studies.bench"]
    assert f"--duration 1000 s is longer than log {log.name!r} (420.2 s)" in record.getMessage()


@pytest.mark.parametrize("argv", [["bench", "--duration", "0"], ["soak", "--duration", "-5"]])
def test_a_duration_of_zero_or_less_is_a_usage_error(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "--duration must be a finite number of seconds, more than 0" in capsys.readouterr().err


def test_a_scenario_outage_after_the_end_of_the_log_warns(log_60s, caplog):
    from compare.scenarios.operations import Outage
    from compare.scenarios.scenario import Scenario

    late = Scenario(name="late", operations=(Outage(sources=("gnss",), start_s=220.0, duration_s=130.0),))
    with caplog.at_level(logging.WARNING, logger="compare.scenarios.operations"):
        late.apply(log_60s)
    (record,) = [r for r in caplog.records if r.name == "compare.scenarios.operations"]
    assert (f"outage' of gnss from 220 s: log {log_60s.name!r} ends at {log_60s.duration_s:.1f} s; it withholds "
            "nothing") in record.getMessage()
    caplog.clear()
    early = Scenario(name="early", operations=(Outage(sources=("gnss",), start_s=10.0, duration_s=130.0),))
    with caplog.at_level(logging.WARNING, logger="compare.scenarios.operations"):
        early.apply(log_60s)
    assert [r for r in caplog.records if r.name == "compare.scenarios.operations"] == []
