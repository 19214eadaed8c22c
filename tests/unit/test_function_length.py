"""No function over 80 lines in the folders the rule is checked on (tools/long_functions.py lists them)."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from tests.data_paths import REPO


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("locbench_long_functions_tool", REPO / "tools" / "long_functions.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_no_function_is_longer_than_80_lines(tool):
    found = tool.long_functions()
    assert found == [], "; ".join(f"{rel}:{line} {name} ({n} lines)" for rel, line, name, n in found)


def test_the_lister_counts_from_def_to_last_line_and_sees_methods(tool, tmp_path):
    short_body = "\n".join(f"    x{i} = {i}" for i in range(79))  # def + 79 lines: 80, allowed
    long_body = "\n".join(f"        x{i} = {i}" for i in range(80))  # def + 80 lines: 81
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(f"def short():\n{short_body}\n\n\nclass C:\n    def long(self):\n{long_body}\n")
    assert tool.long_functions(("pkg",), 80, tmp_path) == [("pkg/m.py", 84, "long", 81)]


def test_the_rule_covers_fusion_baselines_and_compare_whole(tool):
    assert set(tool.FOLDERS) == {"fusion", "baselines", "compare"}


def test_every_left_out_file_exists_and_says_why(tool):
    for rel, why in tool.EXCLUDED.items():
        assert (REPO / rel).is_file(), f"{rel} is left out of the rule but no longer exists: drop its entry"
        assert len(why) > 10, f"{rel} is left out without a reason"
