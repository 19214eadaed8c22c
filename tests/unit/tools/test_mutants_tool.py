"""tools/mutants.py (the curated mutation command): its anchoring and replacement, classification and report.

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
    assert {"fusion/model_kernels.py", "fusion/ekf.py", "baselines/smoother.py", "baselines/gtsam_graph.py",
            "baselines/dead_reckoning.py", "baselines/generic_ekf.py"} <= covered
    # every stage of the EKF's compiled kernels has a mutant
    stages = {"validation", "late", "replay", "predict", "stack", "gain", "chunked_gain", "joseph", "robust",
              "correct", "records", "tick"}
    assert {f"fusion/_ekf_kernels/{stage}.py" for stage in stages} <= covered


SOURCE = """\
def f(a, b):
    return a + b


def g(a, b):
    x = a + b
    y = (a +
         b)
    return x + y


class C:
    def f(self, a, b):
        if a > b:
            return a + b
        return b
"""


def test_anchor_matches_the_code_however_it_is_laid_out(tool):
    pattern = tool.anchor_pattern("x = foo(a, b[1:2])  ")
    for layout in ("x = foo(a, b[1:2])", "x=foo( a,b[1 : 2] )", "x = foo(\n    a,\n    b[1:2]\n)"):
        assert pattern.search(layout), layout
    for other in ("x = foo(a, b[1:3])", "x = fooa(a, b[1:2])", "xx = foo(a, b[1:2])", "x = foo(a, b[1:2]x)"):
        assert not pattern.search(other), other
    assert not tool.anchor_pattern("return x").search("returnx")  # two words stay two words
    with pytest.raises(tool.MutantError, match="empty anchor"):
        tool.anchor_pattern("  \n ")


def test_replacement_within_the_named_function_only(tool):
    mutant = tool.Mutant("m", "f.py", "g", "return x + y", "return x - y", ("tests/x.py",), "sign")
    out = tool.mutate_text(SOURCE, mutant)
    assert out.splitlines()[8] == "    return x - y"
    assert out.replace("x - y", "x + y") == SOURCE
    # the same code in f and in C.f: a dotted name picks the method (the module's f is in no class)
    method = tool.Mutant("m", "f.py", "C.f", "return a + b", "return a * b", (), "")
    assert "            return a * b\n" in tool.mutate_text(SOURCE, method)


def test_anchor_must_match_once_in_a_function_found_once(tool):
    def mutate(function, old):
        return tool.mutate_text(SOURCE, tool.Mutant("m", "f.py", function, old, "pass", (), ""))

    with pytest.raises(tool.MutantError, match="function nowhere found 0 times"):
        mutate("nowhere", "a + b")
    with pytest.raises(tool.MutantError, match="function f found 2 times"):
        mutate("f", "return a + b")  # the module's f and C.f
    with pytest.raises(tool.MutantError, match="matches 0 times in g"):
        mutate("g", "a * b")
    with pytest.raises(tool.MutantError, match="matches 2 times in g"):
        mutate("g", "a + b")  # x = a + b, and the wrapped (a + b)
    with pytest.raises(tool.MutantError, match="not Python"):
        tool.function_span("def f(:\n", "f", "f.py")


def test_reformatted_source_takes_the_same_mutant(tool):
    mutant = tool.Mutant("m", "f.py", "g", "y = (a + b)", "y = (a - b)", (), "")
    wrapped = tool.mutate_text(SOURCE, mutant)
    one_line = tool.mutate_text(SOURCE.replace("(a +\n         b)", "(a + b)"), mutant)
    assert "    y = (a - b)\n" in wrapped and "    y = (a - b)\n" in one_line
    assert wrapped == one_line


def test_multi_line_replacement_takes_the_matched_line_indentation(tool):
    mutant = tool.Mutant("m", "f.py", "C.f", "if a > b:\n    return a + b\n",
                         "        if a < b:\n            return a - b\n", (), "")
    out = tool.mutate_text(SOURCE, mutant)
    assert "        if a < b:\n            return a - b\n        return b\n" in out
    deleted = tool.mutate_text(SOURCE, tool.Mutant("m", "f.py", "C.f", "if a > b: return a + b", "", (), ""))
    assert "return a + b" not in deleted.split("class C")[1]
    tool.check_mutants([], ROOT)  # nothing to check is fine
    # a later line less indented than the first keeps its offset (a match starting inside a block)
    dedented = tool.mutate_text(SOURCE, tool.Mutant("m", "f.py", "C.f", "return a + b\n        return b",
                                                    "    return a * b\nreturn 0", (), ""))
    assert "            return a * b\n        return 0\n" in dedented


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
    tool.apply_mutant(copy, tool.Mutant("m", "pkg/m.py", "f", "a + b", "a - b", (), ""))
    assert "a - b" in (copy / "pkg" / "m.py").read_text()
    assert "a + b" in (source / "pkg" / "m.py").read_text()  # the original is untouched
    with pytest.raises(tool.MutantError, match="no file"):
        tool.apply_mutant(copy, tool.Mutant("m", "pkg/none.py", "f", "a", "b", (), ""))


def test_classification_score_and_report(tool):
    assert [tool.classify(rc) for rc in (1, 0, None, 2, 4)] == ["killed", "survived", "timeout", "error", "error"]
    outcomes = [tool.Outcome("a", "killed", 1.0), tool.Outcome("b", "survived", 2.0),
                tool.Outcome("c", "timeout", 3.0), tool.Outcome("d", "error", 1.0, "import failed")]
    assert tool.mutation_score(outcomes) == pytest.approx(2 / 3)
    assert tool.mutation_score([]) == 1.0
    report = tool.format_report(outcomes, [])
    assert "4 mutants: 1 killed, 1 survived, 1 timeout, 1 errors; mutation score 66.7 %" in report
    assert "survived: b" in report and "[import failed]" in report
    assert tool.module_name("fusion/_ekf_kernels/tick.py") == "fusion._ekf_kernels.tick"
    assert "tick" in tool.numba_dependents("fusion/_ekf_kernels/late.py")
    assert {"tick", "_smoother_kernels", "model_kernels"} <= set(tool.numba_dependents("fusion/model_kernels.py"))
    assert tool.numba_dependents("fusion/ekf.py") == ()


def test_list_and_unknown_names(tool, capsys):
    assert tool.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert f"{len(tool.MUTANTS)} mutants" in out and "kernel-joseph-simple-form" in out
    with pytest.raises(SystemExit) as exc:
        tool.main(["--only", "no-such-mutant"])
    assert exc.value.code == 2
