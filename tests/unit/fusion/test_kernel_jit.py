"""fusion.kernel_jit: a compiled kernel's cache entry holds while its own file and the files it names are
unchanged, and goes stale (a recompile in the next process) as soon as one of them changes."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from fusion.kernel_jit import source_digest

KERNEL = textwrap.dedent("""\
    from pathlib import Path

    from fusion.kernel_jit import kernel_jit

    @kernel_jit([Path(__file__).with_name("callee.py")])
    def f(x):
        return x + 1.0
    """)
RUN = ("import sys; sys.path.insert(0, sys.argv[1]); import kernel; assert kernel.f(1.0) == 2.0; "
       "print(sum(kernel.f.stats.cache_hits.values()), sum(kernel.f.stats.cache_misses.values()))")


def _hits_and_misses(folder) -> tuple[int, int]:
    """(cache hits, cache misses) of the kernel's first call in a new process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(folder / "cache"))
    done = subprocess.run([sys.executable, "-c", RUN, str(folder)], env=env, capture_output=True, text=True,
                          check=True)
    hits, misses = done.stdout.split()
    return int(hits), int(misses)


def test_the_cache_goes_stale_when_a_named_source_changes(tmp_path):
    (tmp_path / "kernel.py").write_text(KERNEL)
    (tmp_path / "callee.py").write_text("A = 1\n")
    assert _hits_and_misses(tmp_path) == (0, 1)  # compiled
    assert _hits_and_misses(tmp_path) == (1, 0)  # loaded
    (tmp_path / "callee.py").write_text("A = 2\n")
    assert _hits_and_misses(tmp_path) == (0, 1)  # a named source changed: compiled again
    assert _hits_and_misses(tmp_path) == (1, 0)


def test_source_digest(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 1\n")
    first = source_digest([a, b])
    assert source_digest([b, a, a]) == first  # the set of files, in no particular order
    assert source_digest([a]) != first
    assert source_digest([a, tmp_path / "missing.py"]) == source_digest([a, tmp_path / "missing.py"])
