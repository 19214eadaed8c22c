"""Import rules: `import fusion` works without gtsam; gtsam stays inside baselines/; compare/io imports
only downwards, in the order its package docstring states, and nothing of compare above it."""

import ast
import graphlib
import subprocess
import sys
from pathlib import Path

import pytest

from tests.data_paths import REPO

HIDE_GTSAM = """
import sys

from tests.data_paths import REPO
class _HideGtsam:
    def find_spec(self, name, path=None, target=None):
        if name == "gtsam" or name.startswith("gtsam."):
            raise ImportError("gtsam hidden by test")
        return None
sys.meta_path.insert(0, _HideGtsam())
import fusion, fusion.ekf, fusion.alignment, fusion.initialization
import baselines
from tests.data_paths import REPO
try:
    import gtsam
except ImportError:
    pass
else:
    raise SystemExit("gtsam was importable")
assert "gtsam" not in sys.modules
print("ok")
"""


def test_fusion_imports_without_gtsam():
    out = subprocess.run([sys.executable, "-c", HIDE_GTSAM], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_only_baselines_imports_gtsam():
    offenders = []
    for path in REPO.glob("*/**/*.py"):
        rel = path.relative_to(REPO)
        # mutants/: mutmut's working copy of the tree (tools are run by hand, see README)
        if rel.parts[0] in ("tests", ".git", "venv", ".venv", "mutants") or rel.parts[0].startswith("."):
            continue
        text = path.read_text()
        if "import gtsam" in text or "from gtsam" in text:
            offenders.append(str(rel))
    assert set(offenders) <= {"baselines/gtsam_graph.py"}, offenders


# --------------------------------------------------------------------------- compare/io in one direction

IO_DIR = REPO / "compare" / "io"
#: what io may import of compare: itself and the Log types (all else of compare sits above io:
#: compare.sim, scenarios, harness, studies, metrics, report, cli, open_log, estimators)
IO_MAY_IMPORT = ("compare.io", "compare.log")


def imported_names(path: Path, package: str) -> set[str]:
    """Every module an import statement of the file names, wherever the statement stands (module level,
    inside a function, under ``if TYPE_CHECKING``); ``from a.b import c`` gives ``a.b`` and ``a.b.c``
    (c may be a module), relative imports resolved against ``package``."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def io_modules() -> list[str]:
    return sorted(p.stem for p in IO_DIR.glob("*.py") if p.stem != "__init__")


def documented_io_order() -> list[str]:
    """The order stated in compare/io/__init__.py: the docstring's indented lines, comma-separated."""
    doc = ast.get_docstring(ast.parse((IO_DIR / "__init__.py").read_text()), clean=False) or ""
    listed = " ".join(line.strip() for line in doc.splitlines() if line.startswith("    "))
    return [name.strip() for name in listed.split(",") if name.strip()]


def io_graph(io_dir: Path = IO_DIR) -> dict[str, set[str]]:
    """{io module: the io modules it imports}."""
    modules = {p.stem for p in io_dir.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for m in modules:
        names = imported_names(io_dir / f"{m}.py", "compare.io")
        graph[m] = {n.split(".")[2] for n in names if n.startswith("compare.io.") and n.split(".")[2] in modules}
    return graph


def order_violations(graph: dict[str, set[str]], order: list[str]) -> list[str]:
    """'a imports b' for every import of a module not listed before the importer in ``order``."""
    position = {m: i for i, m in enumerate(order)}
    return [f"{m} imports {d}, listed {'at' if d == m else 'after'} it" for m in order for d in sorted(graph[m])
            if position[d] >= position[m]]


def import_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        return exc.args[1]
    return None


def test_io_order_lists_every_io_module_once():
    order = documented_io_order()
    assert len(order) == len(set(order)), order
    assert sorted(order) == io_modules(), "compare/io/__init__.py must list every module of compare/io"


def test_io_modules_import_only_modules_before_them():
    violations = order_violations(io_graph(), documented_io_order())
    assert violations == [], "; ".join(violations)


def test_io_import_graph_has_no_cycle():
    cycle = import_cycle(io_graph())
    assert cycle is None, "import cycle in compare/io: " + " -> ".join(cycle or [])


def test_io_imports_nothing_of_compare_above_it():
    offenders = []
    for path in sorted(IO_DIR.glob("*.py")):
        for name in sorted(imported_names(path, "compare.io")):
            inside = name == "compare" or any(name == a or name.startswith(a + ".") for a in IO_MAY_IMPORT)
            if name.startswith("compare.") and not inside:
                offenders.append(f"{path.name} imports {name}")
    assert offenders == [], "; ".join(offenders)


def test_the_io_checks_see_every_kind_of_import(tmp_path):
    """The checks above on a made-up package: lazy, TYPE_CHECKING and relative imports are seen, an import
    of a module listed later is a violation, and a cycle is found."""
    (tmp_path / "low.py").write_text("def f():\n    from compare.io import high\n")
    (tmp_path / "mid.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import low\n")
    (tmp_path / "high.py").write_text("import compare.io.mid\nfrom .low import f\nfrom compare.sim import x\n")
    graph = io_graph(tmp_path)
    assert graph == {"low": {"high"}, "mid": {"low"}, "high": {"mid", "low"}}
    assert order_violations(graph, ["low", "mid", "high"]) == ["low imports high, listed after it"]
    cycle = import_cycle(graph)
    assert cycle is not None and set(cycle) >= {"low", "high"}
    assert "compare.sim" in imported_names(tmp_path / "high.py", "compare.io")
    assert import_cycle({"low": set(), "mid": {"low"}, "high": {"mid", "low"}}) is None


@pytest.mark.parametrize("package, level, module, expected", [
    ("compare.io", 1, "bags", "compare.io.bags"),
    ("compare.io", 2, "sim", "compare.sim"),
    ("compare.io", 1, None, "compare.io"),
])
def test_relative_imports_resolve_against_the_package(tmp_path, package, level, module, expected):
    path = tmp_path / "m.py"
    path.write_text(f"from {'.' * level}{module or ''} import name\n")
    assert expected in imported_names(path, package)
