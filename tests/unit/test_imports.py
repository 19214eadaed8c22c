"""Import rules: `import fusion` works without gtsam; gtsam stays inside baselines/; fusion imports neither
baselines nor compare, baselines not compare; compare/ in layers, each
importing only the layers below it (README.md's table); compare/io imports only downwards, in the order its
package docstring states; no import cycle in fusion/, baselines/ or compare/."""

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
    return {name for _, name in import_lines(path, package)}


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
    """A cycle of {module: the modules it imports}, each module importing the next, or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        return exc.args[1][::-1]  # graphlib lists each dependency before its importer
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


# --------------------------------------------------------------------------- compare/ in layers, no cycles

#: compare's layers, top to bottom: each may import only the layers after it (README.md's layer table states
#: the same order). A layer is a subpackage (compare/cli/) or a module (compare/open_log.py).
COMPARE_LAYERS = ["cli", "report", "studies", "harness", "estimators", "metrics", "scenarios", "open_log", "sim",
                  "io", "log"]
#: the roots whose module import graph must have no cycle
ACYCLIC_ROOTS = ("fusion", "baselines", "compare")


def package_modules(repo: Path, roots: tuple[str, ...]) -> dict[str, Path]:
    """{dotted module name: its file} for every module under the roots (a package is its __init__.py)."""
    modules = {}
    for root in roots:
        for path in sorted((repo / root).rglob("*.py")):
            parts = path.relative_to(repo).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def own_package(module: str, path: Path) -> str:
    """The package a module's relative imports resolve against."""
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def import_statements(path: Path) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement of the file, wherever it stands (module level, in a function, under
    ``if TYPE_CHECKING``)."""
    return [node for node in ast.walk(ast.parse(path.read_text(), str(path)))
            if isinstance(node, (ast.Import, ast.ImportFrom))]


def import_lines(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, module named) of every import statement of the file, as ``imported_names`` counts them."""
    return [(node.lineno, name) for node in import_statements(path) for name in _names_of(node, package)]


def _names_of(node: ast.Import | ast.ImportFrom, package: str) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        parts = package.split(".")
        module = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
    else:
        module = node.module or ""
    return [module] + [f"{module}.{alias.name}" for alias in node.names]


def layer_of(module: str, package: str = "compare") -> str | None:
    """The layer a dotted name belongs to (``compare.harness.case`` -> harness), None outside the package's
    layers (the package itself, another package)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == package else None


def layer_violations(repo: Path, layers: list[str], package: str = "compare") -> list[str]:
    """'file:line: A imports B' for every import (module level, lazy or under TYPE_CHECKING: each one is a
    dependency) of a layer at or above the importer's own, and for every module of the package in no layer."""
    position = {layer: i for i, layer in enumerate(layers)}
    problems = []
    for module, path in package_modules(repo, (package,)).items():
        own = layer_of(module, package)
        if own is None:
            continue
        if own not in position:
            problems.append(f"{path.relative_to(repo)}: layer {own!r} is not in the stated order")
            continue
        seen = set()
        for line, name in import_lines(path, own_package(module, path)):
            other = layer_of(name, package)
            if other in position and other != own and position[other] < position[own] and line not in seen:
                seen.add(line)  # one message per statement
                problems.append(f"{path.relative_to(repo)}:{line}: {own} imports {name} ({other} sits above {own})")
    return sorted(problems)


def module_import_graph(repo: Path, roots: tuple[str, ...]) -> dict[str, set[str]]:
    """{module: the modules of the roots it imports}: every import counts, module-level, lazy (inside a
    function) and under TYPE_CHECKING alike, so a lazy import cannot hide a cycle; ``from a.b import c`` is an
    edge to a.b.c when that is a module, else to the package a.b."""
    modules = package_modules(repo, roots)

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    def targets(node: ast.Import | ast.ImportFrom, package: str) -> set[str | None]:
        names = _names_of(node, package)
        if isinstance(node, ast.Import):
            return {resolve(name) for name in names}
        # from a.b import c: the module a.b.c, else what a.b defines
        return {resolve(name) for name in names[1:]}

    graph = {}
    for module, path in modules.items():
        found = set().union(*(targets(node, own_package(module, path)) for node in import_statements(path)))
        graph[module] = {t for t in found if t is not None and t != module}
    return graph


def documented_layers(readme: Path) -> list[str]:
    """The first column of the README's ``| layer | holds |`` table, top to bottom, as layer names
    (`compare/cli/` -> cli, `compare/open_log.py` -> open_log)."""
    lines = readme.read_text().splitlines()
    start = lines.index("| layer | holds |") + 2
    layers = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        cell = line.split("|")[1].strip().strip("`")
        layers.append(cell.split("/")[1].removesuffix(".py"))
    return layers


def compare_layers_present(repo: Path, package: str = "compare") -> set[str]:
    return {p.stem for p in (repo / package).glob("*.py") if p.stem != "__init__"} | {
        p.parent.name for p in (repo / package).glob("*/__init__.py")}


def test_readme_states_the_layer_order_the_test_checks():
    assert documented_layers(REPO / "README.md") == COMPARE_LAYERS


def test_every_module_of_compare_is_in_a_layer():
    assert compare_layers_present(REPO) == set(COMPARE_LAYERS)


def test_compare_layers_import_only_the_layers_below_them():
    violations = layer_violations(REPO, COMPARE_LAYERS)
    assert violations == [], "\n".join(violations)


#: compare/harness/ is the core every study runs through; a study gets its own module in compare/studies/
HARNESS_MAX_MODULES = 6


def test_the_harness_holds_only_its_core():
    modules = sorted(p.name for p in (REPO / "compare" / "harness").glob("*.py"))
    assert len(modules) <= HARNESS_MAX_MODULES, f"compare/harness/ holds {len(modules)} modules: {modules}"


#: the import roots, top to bottom (DESIGN.md): compare uses baselines and fusion, baselines uses fusion
ROOT_LAYERS = ["compare", "baselines", "fusion"]


def root_violations(repo: Path, roots: list[str]) -> list[str]:
    """'file:line: A imports B' for every import (wherever it stands) of a root listed before the importer's."""
    position = {root: i for i, root in enumerate(roots)}
    problems = []
    for module, path in package_modules(repo, tuple(roots)).items():
        own = module.split(".")[0]
        for line, name in import_lines(path, own_package(module, path)):
            other = name.split(".")[0]
            if other in position and position[other] < position[own]:
                problems.append(f"{path.relative_to(repo)}:{line}: {own} imports {name}")
    return sorted(set(problems))


def test_fusion_imports_neither_baselines_nor_compare_and_baselines_not_compare():
    violations = root_violations(REPO, ROOT_LAYERS)
    assert violations == [], "\n".join(violations)


def test_the_root_check_on_made_up_roots(tmp_path):
    for root in ("top", "low"):
        (tmp_path / root).mkdir()
        (tmp_path / root / "__init__.py").write_text("")
    (tmp_path / "top" / "a.py").write_text("import low.b\n")
    (tmp_path / "low" / "b.py").write_text("def f():\n    from top import a\n")
    assert root_violations(tmp_path, ["top", "low"]) == ["low/b.py:2: low imports top", "low/b.py:2: low imports top.a"]


def test_fusion_baselines_compare_have_no_import_cycle():
    cycle = import_cycle(module_import_graph(REPO, ACYCLIC_ROOTS))
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_layer_checks_on_a_made_up_package(tmp_path):
    """The checks above on a made-up package ``pkg`` (layers top, mid, low): an upward import is found
    wherever it stands (module level, lazy, TYPE_CHECKING, relative), an unlisted layer is reported, a cycle
    through a lazy import is found, and the README's table is read in order."""
    pkg = tmp_path / "pkg"
    (pkg / "top").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "top" / "__init__.py").write_text("from pkg.top.view import show\n")
    (pkg / "top" / "view.py").write_text("from pkg import mid\nfrom ..low import base\n\ndef show():\n    pass\n")
    (pkg / "mid.py").write_text("from pkg.low import base\n\ndef f():\n    from .top import view\n")
    (pkg / "low.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.mid\n")
    (pkg / "extra.py").write_text("")
    assert layer_violations(tmp_path, ["top", "mid", "low"], "pkg") == [
        "pkg/extra.py: layer 'extra' is not in the stated order",
        "pkg/low.py:3: low imports pkg.mid (mid sits above low)",
        "pkg/mid.py:4: mid imports pkg.top (top sits above mid)",
    ]
    assert layer_violations(tmp_path, ["top", "mid", "low", "extra"], "pkg") != []
    (pkg / "mid.py").write_text("from pkg.low import base\n")
    (pkg / "low.py").write_text("base = 1\n")
    assert layer_violations(tmp_path, ["top", "mid", "low", "extra"], "pkg") == []
    graph = module_import_graph(tmp_path, ("pkg",))
    assert graph["pkg.top.view"] == {"pkg.mid", "pkg.low"} and graph["pkg.top"] == {"pkg.top.view"}
    assert import_cycle(graph) is None
    (pkg / "low.py").write_text("def later():\n    from pkg.top import view\n")
    cycle = import_cycle(module_import_graph(tmp_path, ("pkg",)))
    assert cycle is not None and {"pkg.low", "pkg.top.view"} <= set(cycle)
    readme = tmp_path / "README.md"
    readme.write_text("x\n\n| layer | holds |\n| --- | --- |\n| `pkg/top/` | a |\n| `pkg/low.py` | b |\n| `pkg/mid.py` | c |"
                      "\n\nmore | text |\n")
    assert documented_layers(readme) == ["top", "low", "mid"]
    assert compare_layers_present(tmp_path, "pkg") == {"top", "mid", "low", "extra"}
