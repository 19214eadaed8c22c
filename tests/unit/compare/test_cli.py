"""The ``locbench`` command: registered subcommands and exit codes as numbers.

0 success; 1 the command ran but part of its work failed (compare/paper cases, sweep cells, soak
checks); 2 a LocbenchError (one line on stderr) or a usage error (argparse); 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys

import pytest

import compare.cli.inspect_log as inspect_command
import compare.cli.main as cli
from compare.cli.main import COMMANDS, build_parser, main
from compare.io.config import builtin_config
from fusion.errors import ConfigError, LogError


def registered_commands(parser: argparse.ArgumentParser) -> list[str]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return list(sub.choices)


def test_registered_subcommands_are_the_commands():
    assert registered_commands(build_parser()) == list(COMMANDS)


def test_a_missing_command_module_is_an_error(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", (*COMMANDS, "teleport"))
    with pytest.raises(ModuleNotFoundError, match="compare.cli.teleport"):
        build_parser()


def test_a_command_module_that_fails_to_import_is_an_error(monkeypatch):
    monkeypatch.delitem(sys.modules, "compare.cli.inspect_log")
    monkeypatch.setitem(sys.modules, "compare.cli.inspect_log", None)  # import of it raises
    with pytest.raises(ImportError, match="compare.cli.inspect_log"):
        main(["inspect", "x"])


def test_exit_code_0_on_success(capsys):
    assert main(["sweep", str(builtin_config("sweeps", "quick.yaml")), "--list"]) == 0
    assert capsys.readouterr().out.strip()


def test_exit_code_1_when_a_case_fails(tmp_path, capsys):
    """At 0.4 Hz the smoother's 2 s lag is shorter than its state period: its case fails, dead reckoning runs.
    (0.4 Hz is below the default sane band of tick rates, so the robot config widens it: limits.min_rate_hz.)"""
    out = tmp_path / "out"
    robot = tmp_path / "robot.yaml"
    robot.write_text(builtin_config("robots", "yape.yaml").read_text().replace(
        "limits:\n", "limits:\n  min_rate_hz: 0.1\n"))
    code = main(["compare", "sim:0:mapping", "--estimators", "dead-reckoning,smoother", "--calibrated-only",
                 "--rate", "0.4", "--robot", str(robot), "--no-figures", "-q", "--workers", "1", "-o", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "FAILED sim:0:mapping / nominal / smoother cal=on: ConfigError: smoother: lag_s" in err
    ok, failed = json.loads((out / "results.json").read_text())["runs"]
    assert ok["estimator"] == "dead-reckoning" and ok["metrics"]["position_rmse_m"] > 0
    assert failed["estimator"] == "smoother" and failed["metrics"] is None and "lag_s" in failed["error"]


def test_exit_code_2_on_a_library_error_with_one_line(tmp_path, capsys):
    missing = tmp_path / "no_such.bag"
    assert main(["inspect", str(missing)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.splitlines()
    assert line.startswith("locbench inspect: error: ") and str(missing) in line


def test_a_multi_line_error_message_is_printed_on_one_line(monkeypatch, capsys):
    def fails(args):
        raise LogError("first line\n  second line\n")

    monkeypatch.setattr(inspect_command, "run", fails)
    assert main(["inspect", "x"]) == 2
    assert capsys.readouterr().err == "locbench inspect: error: first line; second line\n"


@pytest.mark.parametrize("argv", [[], ["nope"], ["run", "sim"],
                                  ["compare", "sim", "--calibration", "sometimes", "-o", "x"]])
def test_exit_code_2_on_a_usage_error(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "usage: locbench" in capsys.readouterr().err


def test_exit_code_0_for_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in COMMANDS)


def test_exit_code_130_on_interrupt(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(inspect_command, "run", interrupted)
    assert main(["inspect", "x"]) == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_a_command_returning_1_exits_1(monkeypatch):
    monkeypatch.setattr(inspect_command, "run", lambda args: 1)
    assert main(["inspect", "x"]) == 1


def test_a_bug_is_not_turned_into_an_exit_code(monkeypatch):
    """Anything but a LocbenchError is a bug: it propagates with its traceback."""
    def buggy(args):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(inspect_command, "run", buggy)
    with pytest.raises(ZeroDivisionError):
        main(["inspect", "x"])


def test_config_errors_are_library_errors_too(tmp_path, capsys):
    bad = tmp_path / "robot.yaml"
    bad.write_text("name: [unclosed\n")
    assert main(["run", "sim", "--robot", str(bad), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("locbench run: error: ") and "robot.yaml" in line
    assert issubclass(ConfigError, cli.LocbenchError)


def test_process_exit_codes(tmp_path):
    """The codes reach the shell: ``python -m compare.cli`` (what the ``locbench`` script runs) exits with them."""
    def run(*argv):
        return subprocess.run([sys.executable, "-m", "compare.cli", *argv], capture_output=True, text=True, timeout=120)

    ok = run("sweep", str(builtin_config("sweeps", "quick.yaml")), "--list")
    assert ok.returncode == 0 and ok.stdout.strip(), ok.stderr
    error = run("inspect", str(tmp_path / "no_such.bag"))
    assert error.returncode == 2 and error.stderr.startswith("locbench inspect: error: ")
    usage = run("nope")
    assert usage.returncode == 2 and "invalid choice" in usage.stderr


# -- one vocabulary: -o/--output, -q/--quiet, --estimators a,b; the old spellings warn -----------------------

WRITING = ("run", "compare", "paper", "bench", "soak", "sweep", "simulate", "align", "convert", "tune",
           "calibration-bound", "benchmark")
SEVERAL_ESTIMATORS = ("compare", "paper", "bench", "soak")


def help_of(command: str, capsys) -> str:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_the_shared_vocabulary(command, capsys):
    text = help_of(command, capsys)
    assert "-q, --quiet" in text
    assert ("-o " in text and "--output" in text) == (command in WRITING)
    assert ("--estimators NAME[,NAME...]" in text) == (command in SEVERAL_ESTIMATORS)
    assert "--out " not in text and "--out\n" not in text  # deprecated spellings are not advertised


def test_estimators_is_a_comma_list_checked_against_the_registry():
    args = build_parser().parse_args(["compare", "sim", "--estimators", "ekf,dead-reckoning", "-o", "x"])
    assert args.estimators == ("ekf", "dead-reckoning") and args.deprecations == ()
    # one value: a positional after it is not taken for an estimator
    args = build_parser().parse_args(["compare", "--estimators", "ekf", "sim", "sim:1", "-o", "x"])
    assert args.estimators == ("ekf",) and args.logs == ["sim", "sim:1"]


def test_an_unknown_estimator_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["compare", "sim", "--estimators", "ekf,kalman", "-o", "x"])
    assert info.value.code == 2
    assert "invalid choice: 'kalman'" in capsys.readouterr().err


@pytest.mark.parametrize("argv, dest, value, old", [
    (["run", "sim", "--out", "d"], "output", "d", "--out is deprecated; use -o/--output"),
    (["sweep", "f.yaml", "--out", "d"], "output", "d", "--out is deprecated; use -o/--output"),
    (["soak", "--out", "s.json"], "output", "s.json", "--out is deprecated; use -o/--output"),
    (["soak", "--estimator", "ekf", "--estimator", "smoother"], "estimators", ("ekf", "smoother"),
     "--estimator NAME is deprecated; use --estimators a,b"),
    (["bench", "--estimators", "ekf", "generic-ekf"], "estimators", ("ekf", "generic-ekf"),
     "--estimators ekf generic-ekf is deprecated; use --estimators ekf,generic-ekf"),
    (["convert", "in.bag", "out.bag"], "positional_output", "out.bag",
     "OUT as a positional argument is deprecated; use -o/--output OUT"),
])
def test_old_spellings_still_work_and_are_noted(argv, dest, value, old):
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    (note,) = args.deprecations
    assert note.startswith(old) and "removed in the next release" in note


def test_new_spellings_are_not_noted():
    for argv in (["run", "sim", "-o", "d"], ["soak", "--estimators", "ekf,smoother", "--output", "s.json"],
                 ["bench", "--estimators", "ekf,generic-ekf"], ["convert", "in.bag", "-o", "out.bag"]):
        assert build_parser().parse_args(argv).deprecations == ()


def test_a_deprecated_spelling_warns_on_stderr_when_run(tmp_path, capsys, caplog):
    """main logs the note (a WARNING of the ``locbench`` logger, on stderr) before the command runs."""
    missing = tmp_path / "no_such.bag"
    with caplog.at_level("WARNING", logger="locbench"):
        assert main(["convert", str(missing), str(tmp_path / "out.bag")]) == 2  # the input is missing
    (record,) = [r for r in caplog.records if r.name == "locbench"]
    assert record.levelname == "WARNING" and "positional argument is deprecated" in record.getMessage()
    assert str(missing) in capsys.readouterr().err


def test_old_and_new_output_spellings_together_are_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "sim", "-o", "a", "--out", "b"])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_dask_logs_only_warnings_unless_verbose(monkeypatch):
    monkeypatch.delenv(cli.DASK_LOG_LEVEL_ENV, raising=False)
    cli.quiet_dask_logging(verbose=True)
    assert cli.DASK_LOG_LEVEL_ENV not in os.environ
    distributed = logging.getLogger("distributed")
    monkeypatch.setattr(distributed, "level", logging.INFO)  # what distributed sets itself at import
    monkeypatch.setitem(sys.modules, "distributed", sys.modules.get("distributed", object()))
    cli.quiet_dask_logging(verbose=False)
    assert os.environ[cli.DASK_LOG_LEVEL_ENV] == "warning"  # what dask reads, in the driver and its workers
    assert distributed.level == logging.WARNING
    monkeypatch.setenv(cli.DASK_LOG_LEVEL_ENV, "error")  # the user's own setting is kept
    cli.quiet_dask_logging(verbose=False)
    assert distributed.level == logging.ERROR


# ------------------------------------------------------------------ the calibration vocabulary


@pytest.mark.parametrize("argv, plan, note", [
    ([], ("both", None), None),
    (["--calibrate", "radii,track"], ("both", ("radii", "track")), None),
    (["--calibrate", "all", "--calibrated-only"], ("on", ("radii", "bias", "track")), None),
    (["--calibrate", "none"], ("off", None), None),
    (["--calibrate", "ablation"], ("ablation", None), None),
    (["--calibration", "on"], ("on", None), "--calibration on is deprecated; use --calibrated-only"),
    (["--calibration", "off"], ("off", None), "--calibration off is deprecated; use --calibrate none"),
    (["--calibration", "both"], ("both", None), "--calibration both is deprecated; use the default"),
    (["--calibration", "ablation"], ("ablation", None), "--calibration ablation is deprecated; use --calibrate "
                                                        "ablation"),
    (["--calibration", "on", "--calibrate", "bias"], ("on", ("bias",)), "--calibration on is deprecated"),
])
def test_compare_calibration_options_map_to_the_runs(argv, plan, note):
    from compare.cli.compare import calibration_plan

    args = build_parser().parse_args(["compare", "sim", "-o", "x", *argv])
    assert calibration_plan(args.calibrate, args.calibrated_only, args.calibration) == plan
    if note is None:
        assert args.deprecations == ()
    else:
        (noted,) = args.deprecations
        assert noted.startswith(note)


@pytest.mark.parametrize("argv, message", [
    (["--calibrate", "none", "--calibrated-only"], "--calibrate none and --calibrated-only contradict"),
    (["--calibration", "off", "--calibrate", "radii"], "--calibration off and --calibrate radii contradict"),
    (["--calibration", "ablation", "--calibrate", "bias"], "drop --calibrate bias"),
    (["--calibrate", "ablation", "--calibrated-only"], "drop --calibrated-only"),
    (["--calibrate", "wheels"], "unknown calibration group 'wheels'"),
])
def test_contradictory_calibration_options_are_errors(argv, message):
    from compare.cli.compare import calibration_plan

    args = build_parser().parse_args(["compare", "sim", "-o", "x", *argv])
    with pytest.raises(ConfigError, match=message):
        calibration_plan(args.calibrate, args.calibrated_only, args.calibration)


def test_run_no_calibration_is_a_deprecated_calibrate_none():
    args = build_parser().parse_args(["run", "sim", "--no-calibration", "-o", "d"])
    assert args.no_calibration is True
    (note,) = args.deprecations
    assert note.startswith("--no-calibration is deprecated; use --calibrate none")


def test_soak_window_is_a_deprecated_edge_window():
    args = build_parser().parse_args(["soak", "--window", "30"])
    assert args.edge_window == 30.0 and args.deprecations[0].startswith("--window is deprecated; use --edge-window")
    assert build_parser().parse_args(["soak", "--edge-window", "30"]).deprecations == ()


# ------------------------------------------------------------------ the shape of the help texts


def subparsers_of(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_has_help_and_no_rest_markup(command, capsys):
    sub = subparsers_of(build_parser())[command]
    for action in sub._actions:
        if action.help == argparse.SUPPRESS:
            continue
        assert action.help and action.help.strip(), f"{command} {action.option_strings or action.dest}: no help"
    text = help_of(command, capsys)
    assert "``" not in text, f"{command} --help shows reST markup"
    assert "%%" not in text
    assert sub.description and not sub.description.startswith("``")


@pytest.mark.parametrize("command", COMMANDS)
def test_defaults_are_shown(command, capsys):
    """An option with a default (not None or a flag's False) says it in its help, once."""
    sub = subparsers_of(build_parser())[command]
    formatter = sub._get_formatter()
    for action in sub._actions:
        if (not action.option_strings or action.help == argparse.SUPPRESS
                or action.default in (None, False, (), [], argparse.SUPPRESS)):
            continue
        text = formatter._expand_help(action)
        assert text.count("default") == 1, f"{command} {action.option_strings[0]}: {text!r}"


def test_one_metavar_per_kind():
    kinds = {"--robot": "ROBOT_YAML", "--topics": "TOPIC_MAP_YAML", "--workers": "N"}
    for name, sub in subparsers_of(build_parser()).items():
        for action in sub._actions:
            for option, metavar in kinds.items():
                if option in action.option_strings:
                    assert action.metavar == metavar, f"{name} {option}: {action.metavar}"


def test_every_positional_names_its_kind_in_capitals():
    for name, sub in subparsers_of(build_parser()).items():
        for action in sub._actions:
            if not action.option_strings and action.help != argparse.SUPPRESS:
                assert action.metavar and action.metavar == action.metavar.upper(), f"{name} {action.dest}"


@pytest.mark.parametrize("command", ["run", "compare", "tune", "align", "calibration-bound"])
def test_log_help_names_every_kind_of_log(command):
    (log,) = [a for a in subparsers_of(build_parser())[command]._actions if a.metavar == "LOG"]
    for kind in (".bag", "ROS 2", "text or CSV", "sim:SEED"):
        assert kind in log.help


def test_a_typo_in_a_subcommand_option_prints_the_subcommand_usage(capsys):
    with pytest.raises(SystemExit) as info:
        main(["compare", "sim", "--estimatorz", "ekf", "-o", "x"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: locbench compare ") and "unrecognized arguments: --estimatorz ekf" in err


def test_top_level_help_is_not_a_module_docstring(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and "argument parsing and printing only" not in out


def test_version_comes_from_the_package_metadata(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"locbench {metadata.version('locbench')}"


def test_the_quick_sweep_says_how_many_cells_it_lists(capsys):
    path = builtin_config("sweeps", "quick.yaml")
    assert main(["sweep", str(path), "--list"]) == 0
    cells = capsys.readouterr().out.strip().splitlines()
    assert f"= {len(cells)} cells" in path.read_text()


@pytest.mark.parametrize("verbose", [False, True])
def test_library_info_lines_are_quiet_unless_verbose(verbose, capsys):
    # distributed sets its loggers to INFO when imported; its records reach the CLI's one handler
    root, dask_log = logging.getLogger(), logging.getLogger("distributed.scheduler")
    saved = (list(root.handlers), root.level, dask_log.level)
    root.handlers = []
    try:
        cli.configure_logging(verbose)
        dask_log.setLevel(logging.INFO)
        dask_log.info("State start")
        logging.getLogger("locbench").warning("a warning")
    finally:
        root.handlers = saved[0]
        root.setLevel(saved[1])
        dask_log.setLevel(saved[2])
    err = capsys.readouterr().err
    assert "WARNING locbench: a warning" in err
    assert ("INFO distributed.scheduler: State start" in err) == verbose


@pytest.mark.parametrize("argv, verbose", [(["-v", "sweep", "s.yaml"], True), (["sweep", "s.yaml", "-v"], True),
                                           (["sweep", "s.yaml", "--verbose"], True), (["sweep", "s.yaml"], False)])
def test_verbose_goes_before_or_after_the_command(argv, verbose):
    assert build_parser().parse_args(argv).verbose is verbose
