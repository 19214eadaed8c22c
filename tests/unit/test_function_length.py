"""No function of fusion/ (its compiled kernels included) is longer than 80 lines: a long kernel is split by stage."""

import ast

import pytest

from tests.data_paths import REPO

MAX_LINES = 80
STRICT = ("fusion",)


def long_functions(root, limit=MAX_LINES):
    """(file relative to root, qualified name, lines) of every def under root longer than limit lines."""
    found = []
    for path in sorted(root.rglob("*.py")):
        stack = [((), ast.parse(path.read_text(), filename=str(path)))]
        while stack:
            scope, node = stack.pop()
            for child in ast.iter_child_nodes(node):
                name = (*scope, child.name) if isinstance(child, (ast.FunctionDef, ast.ClassDef)) else scope
                if isinstance(child, ast.FunctionDef) and child.end_lineno - child.lineno + 1 > limit:
                    found.append((str(path.relative_to(root)), ".".join(name), child.end_lineno - child.lineno + 1))
                stack.append((name, child))
    return sorted(found)


@pytest.mark.parametrize("package", STRICT)
def test_no_function_is_longer_than_80_lines(package):
    assert long_functions(REPO / package) == []


def test_the_check_sees_a_long_nested_function(tmp_path):
    body = "\n".join(f"        x{i} = {i}" for i in range(80))
    (tmp_path / "k.py").write_text(f"def outer(n):\n    def inner():\n{body}\n    return inner\n\ndef short():\n    pass\n")
    assert long_functions(tmp_path) == [("k.py", "outer", 83), ("k.py", "outer.inner", 81)]
    assert long_functions(tmp_path, limit=83) == []
