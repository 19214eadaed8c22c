"""numba's ``njit(cache=True)`` for the compiled kernels, with a cache that knows every file a kernel compiles in.

numba keys a cached kernel on its own source file only, but a kernel keeps the machine code of every
kernel it calls (and the values of the module constants it reads) in its own cache entry: after an edit
of a callee's file alone, the caller would go on running the old callee. The kernels of ``fusion`` are
compiled with ``kernel_jit(sources)`` instead, whose cache entries are stale as soon as the content of
any of ``sources`` changes, so an edit anywhere in a kernel's files recompiles it in the next process.
``per_layout`` compiles a function written once for both state layouts (``fusion.state``) into one cache
entry per layout.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Iterable
from pathlib import Path

from numba import njit
from numba.core.caching import FunctionCache, IndexDataCacheFile

FUSION_DIR = Path(__file__).resolve().parent
# what every compiled kernel of fusion compiles in: the model's kernels and the layout constants they read
MODEL_SOURCES = (FUSION_DIR / "model_kernels.py", FUSION_DIR / "state.py")


def source_digest(paths: Iterable[Path]) -> str:
    """sha256 of the files' names and contents (a missing file counts as empty, so it still changes the digest)."""
    return _digest(tuple(sorted({Path(p) for p in paths})))


@functools.cache
def _digest(paths: tuple[Path, ...]) -> str:
    h = hashlib.sha256()
    for path in paths:
        h.update(path.name.encode() + b"\0")
        h.update(path.read_bytes() if path.is_file() else b"")
        h.update(b"\0")
    return h.hexdigest()


class _SourcesCache(FunctionCache):
    """numba's per-function cache, whose index is also stale when the digest of the kernel's sources changes."""

    def __init__(self, py_func, digest: str) -> None:
        super().__init__(py_func)
        stamp = (self._impl.locator.get_source_stamp(), digest)
        self._cache_file = IndexDataCacheFile(cache_path=self._cache_path, filename_base=self._impl.filename_base,
                                              source_stamp=stamp)


def kernel_jit(sources: Iterable[Path], **options):
    """A decorator: ``njit(cache=True, **options)`` whose cache entries hold while the files ``sources`` are
    unchanged (the function's own file is always one of them)."""
    sources = tuple(sources)

    def decorate(fn):
        dispatcher = njit(cache=True, **options)(fn)
        # what Dispatcher.enable_caching does, with a cache that also checks the sources
        dispatcher._cache = _SourcesCache(fn, source_digest(sources + (Path(fn.__code__.co_filename),)))
        return dispatcher

    return decorate


def per_layout(n_x: int, sources: Iterable[Path], **options):
    """``kernel_jit(sources, **options)`` for a function written once per layout (a closure over n_x): its name
    gets the layout's size, so the two layouts' machine code go to two cache entries (numba names a cache
    entry by the function's qualified name and line, not by the constants a closure captures: with one
    entry, a cache written by one layout was loaded for the other)."""
    jit = kernel_jit(sources, **options)

    def decorate(fn):
        fn.__qualname__ = f"{fn.__qualname__}_n{n_x}"
        return jit(fn)

    return decorate
