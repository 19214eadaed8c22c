"""tools/mutants.py (the curated mutation command): its text replacement, classification and report.

The mutants themselves are run by the command, not by the suite; here we only check that every curated
mutant still applies to the sources exactly once, so the list cannot rot silently.
"""

from __future__ import annotations

import importlib.util
import sys

import pytest

from tests.data_paths import REPO

ROOT = REPO


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("locbench_mutants_tool", ROOT / "tools" / "mutants.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_every_curated_mutant_applies_exactly_once(tool):
    tool.check_mutants(tool.MUTANTS, ROOT)
    assert len(tool.MUTANTS) >= 30
    covered = {m.path for m in tool.MUTANTS}
    assert {"fusion/_ekf_kernels.py", "fusion/model_kernels.py", "fusion/ekf.py", "baselines/smoother.py",
            "baselines/gtsam_graph.py", "baselines/dead_reckoning.py", "baselines/generic_ekf.py"} <= covered


def test_text_replacement_needs_exactly_one_match(tool):
    mutant = tool.Mutant("m", "f.py", "a + b", "a - b", ("tests/x.py",), "sign")
    assert tool.mutate_text("x = a + b\n", mutant) == "x = a - b\n"
    with pytest.raises(tool.MutantError, match="occurs 0 times"):
        tool.mutate_text("x = a * b\n", mutant)
    with pytest.raises(tool.MutantError, match="occurs 2 times"):
        tool.mutate_text("x = a + b\ny = a + b\n", mutant)


def test_apply_and_copy(tool, tmp_path):
    source = tmp_path / "src"
    (source / "pkg").mkdir(parents=True)
    (source / "pkg" / "m.py").write_text("def f(a, b):\n    return a + b\n")
    for skipped in (".venv", ".git", "pkg/__pycache__"):
        (source / skipped).mkdir(parents=True)
        (source / skipped / "junk").write_text("x")
    copy = tool.copy_repository(tmp_path / "copy", source)
    assert (copy / "pkg" / "m.py").is_file()
    assert not any((copy / s).exists() for s in (".venv", ".git", "pkg/__pycache__"))
    tool.apply_mutant(copy, tool.Mutant("m", "pkg/m.py", "a + b", "a - b", (), ""))
    assert "a - b" in (copy / "pkg" / "m.py").read_text()
    assert "a + b" in (source / "pkg" / "m.py").read_text()  # the original is untouched
    with pytest.raises(tool.MutantError, match="no file"):
        tool.apply_mutant(copy, tool.Mutant("m", "pkg/none.py", "a", "b", (), ""))


def test_classification_score_and_report(tool):
    assert [tool.classify(rc) for rc in (1, 0, None, 2, 4)] == ["killed", "survived", "timeout", "error", "error"]
    outcomes = [tool.Outcome("a", "killed", 1.0), tool.Outcome("b", "survived", 2.0),
                tool.Outcome("c", "timeout", 3.0), tool.Outcome("d", "error", 1.0, "import failed")]
    assert tool.mutation_score(outcomes) == pytest.approx(2 / 3)
    assert tool.mutation_score([]) == 1.0
    report = tool.format_report(outcomes, [])
    assert "4 mutants: 1 killed, 1 survived, 1 timeout, 1 errors; mutation score 66.7 %" in report
    assert "survived: b" in report and "[import failed]" in report
    assert tool.module_name("fusion/_ekf_kernels.py") == "fusion._ekf_kernels"


def test_list_and_unknown_names(tool, capsys):
    assert tool.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert f"{len(tool.MUTANTS)} mutants" in out and "kernel-joseph-simple-form" in out
    with pytest.raises(SystemExit) as exc:
        tool.main(["--only", "no-such-mutant"])
    assert exc.value.code == 2
