"""The README's quick start and Python examples stay true."""

import logging
import re

import pytest

from tests.data_paths import REPO

README = (REPO / "README.md").read_text()


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_quick_start_has_exactly_two_commands():
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1
    commands = [line for line in blocks[0].splitlines() if line.strip()]
    assert len(commands) == 2
    assert "locbench paper" in commands[0] and "pip install" in commands[0]
    assert "pytest" in commands[1]


def test_the_quick_start_test_command_is_what_ci_runs():
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    readme_command = re.findall(r"```sh\n(.*?)```", section, flags=re.S)[0].splitlines()[1]
    ci_commands = [line for line in (REPO / ".ci" / "run").read_text().splitlines() if line.startswith("python -m pytest")]
    assert readme_command.split("-m pytest", 1)[1] == ci_commands[0].split("-m pytest", 1)[1]


@pytest.mark.slow
def test_python_examples_run(capsys):
    blocks = python_blocks()
    assert len(blocks) >= 2
    logging.disable(logging.WARNING)
    try:
        for code in blocks:
            exec(compile(code, "README.md", "exec"), {"__name__": "readme_example"})
    finally:
        logging.disable(logging.NOTSET)
    printed = capsys.readouterr().out
    assert "ekf" in printed and "smoother" in printed
