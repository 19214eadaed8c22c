"""How the EKF's kernels are compiled: numba, cached while this package and the shared model's kernels are unchanged.

Every kernel of the package takes its decorator from here. A kernel's cache entry holds the machine code
of the kernels it calls, from other files of the package too, so its entry must go stale when any of them
changes (``fusion.kernel_jit``). ``per_layout`` is for a function written once for both state layouts: a
closure over the layout's dimension n_x, which it may be the only variable to capture (numba keys a cache
entry on a closure's variables, and a captured dispatcher gives a new key in every process). The n_x
versions of the kernels such a function calls are chosen by module globals in branches on the constant
n_x, which numba prunes at compile time.
"""

from __future__ import annotations

from pathlib import Path

from ..kernel_jit import MODEL_SOURCES, kernel_jit
from ..kernel_jit import per_layout as _per_layout
from ..state import BASE_LAYOUT, TRACK_LAYOUT

EKF_SOURCES = MODEL_SOURCES + tuple(sorted(Path(__file__).resolve().parent.glob("*.py")))
# the state dimensions the kernels are compiled for (fusion.state's two layouts)
LAYOUT_DIMS = (BASE_LAYOUT.dim, TRACK_LAYOUT.dim)
BASE_DIM = BASE_LAYOUT.dim

jit = kernel_jit(EKF_SOURCES)
# a helper numba copies into its callers (no call, and no compile of its own per literal argument)
jit_inline = kernel_jit(EKF_SOURCES, inline="always")


def per_layout(n_x: int, inline: bool = False):
    """The decorator of a function written once for both layouts; inline: copied into its callers (a stage
    of a kernel, split out to be read, whose call would cost more than its work: a call passes every array
    as its fields, and a tick of ~10 us made ~40 such calls)."""
    return _per_layout(n_x, EKF_SOURCES, **({"inline": "always"} if inline else {}))
