"""The ``locbench`` command: registered subcommands and exit codes as numbers.

0 success; 1 the command ran but part of its work failed (compare/paper cases, sweep cells, soak
checks); 2 a LocbenchError (one line on stderr) or a usage error (argparse); 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

import compare.cli as cli
import compare.commands.inspect as inspect_command
from compare.cli import COMMANDS, build_parser, main
from compare.io.config import builtin_config
from fusion.errors import ConfigError, LogError


def registered_commands(parser: argparse.ArgumentParser) -> list[str]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return list(sub.choices)


def test_registered_subcommands_are_the_commands():
    assert registered_commands(build_parser()) == list(COMMANDS)


def test_a_missing_command_module_is_an_error(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", (*COMMANDS, "teleport"))
    with pytest.raises(ModuleNotFoundError, match="compare.commands.teleport"):
        build_parser()


def test_a_command_module_that_fails_to_import_is_an_error(monkeypatch):
    monkeypatch.delitem(sys.modules, "compare.commands.inspect")
    monkeypatch.setitem(sys.modules, "compare.commands.inspect", None)  # import of it raises
    with pytest.raises(ImportError, match="compare.commands.inspect"):
        main(["inspect", "x"])


def test_exit_code_0_on_success(capsys):
    assert main(["sweep", str(builtin_config("sweeps", "quick.yaml")), "--list"]) == 0
    assert capsys.readouterr().out.strip()


def test_exit_code_1_when_a_case_fails(tmp_path, capsys):
    """At 0.4 Hz the smoother's 2 s lag is shorter than its state period: its case fails, dead reckoning runs."""
    out = tmp_path / "out"
    code = main(["compare", "sim:0:mapping", "--estimators", "dead-reckoning,smoother", "--calibration", "on",
                 "--rate", "0.4", "--no-figures", "-q", "--workers", "1", "-o", str(out)])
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
