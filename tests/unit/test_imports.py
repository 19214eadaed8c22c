"""`import fusion` works without gtsam; gtsam stays inside baselines/."""

import subprocess
import sys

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
