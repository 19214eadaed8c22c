"""Compiled (numba) kernels of the paper's EKF: one tick, late measurements, and a whole log of ticks.

This package is imported lazily by ``fusion.ekf`` (numba costs ~0.5 s to import and compiles on first use;
numba's cache keeps the machine code in ``__pycache__`` so later processes only load it, ``jit`` says how
it stays fresh; ``fusion.ekf.load_kernels`` measures that warm-up).

The model maths is not here: it is the shared model's own compiled definition in ``fusion.model_kernels``
(which ``fusion.model`` and ``fusion.measurements`` call too, and ``tests/test_model.py`` checks against
finite differences). A source whose model is not one of the four built-in classes makes ``fusion.ekf.Ekf``
use its reference numpy path (``fusion.ekf_reference``), which does the same inference on the model
classes' methods.

Every kernel works on either state layout (``fusion.state``): n = 8 states, or 9 with the effective track
T. Their bodies are written once and compiled per layout with n a compile-time constant (``jit``), so the
loops are as fast as fixed-size ones; ``LAYOUT_KERNELS[n]`` are the entry points of layout n.

What one tick does (``tick.tick_n``; ``fusion.ekf`` documents the policies), stage by stage:

1. ``validation``: the tick's measurements by ``fusion.plausibility``'s rules: a non-finite value or
   covariance is dropped and counted; a non-finite stamp, a finite but absurd value (beyond the source's
   limits) or a covariance that is not symmetric positive definite stops the tick with an error code
   before anything changed;
2. ``late``: with ``late_measurements: drop`` or ``replay``, the late ones (stamp not after the previous
   tick) are classified, then dropped, or inserted into the remembered tick their stamp belongs to
   (``history``: each tick's posterior and measurements for ``history_s``); ``replay`` rolls back to the
   tick before the earliest one and re-runs the ticks from there;
3. ``step``: ``predict`` to the tick, then ``correct`` with the rest: each measurement linearized at the
   prediction, gated on its own NIS, all stacked into one update (``stack``), reweighted by its robust
   loss (``robust``: iteratively reweighted least squares that inflates R); the ``update``: the gain with
   masked rows (``gain``; a tick of more than CHUNK_MEASUREMENTS measurements in chunks whose sequential
   optimal gains make up the same stacked gain, memory linear in the tick's size: ``chunked_gain``), then
   the Joseph form (``joseph``);
4. the guard: x and P are finite; the tick is remembered for replays.

A tick never allocates: it first checks the capacities it needs (workspace, history, records) and returns
a NEED_* status, changing nothing, when one is short; the caller grows the buffers and calls again. The
packed layouts of the buffers are ``layout``'s; ``views`` unpacks them. ``entry`` holds what Python calls.
"""

from __future__ import annotations

from ..model_kernels import measure
from .correct import correct_dim8, correct_dim9
from .entry import online_dim8, online_dim9, run_dim8, run_dim9
from .history import remember_dim8, remember_dim9
from .jit import LAYOUT_DIMS
from .layout import *  # noqa: F403 (the packed layouts' constants, for fusion.ekf and fusion.ekf_packed)
from .layout import __all__ as _layout_names
from .predict import predict_dim8, predict_dim9, wrap_heading
from .robust import robust_weight
from .tick import tick_dim8, tick_dim9
from .update import update_dim8, update_dim9

# (predict, correct, update, tick, online, run, remember) per state dimension; fusion.ekf calls those of its layout
LAYOUT_KERNELS = dict(zip(LAYOUT_DIMS, (
    (predict_dim8, correct_dim8, update_dim8, tick_dim8, online_dim8, run_dim8, remember_dim8),
    (predict_dim9, correct_dim9, update_dim9, tick_dim9, online_dim9, run_dim9, remember_dim9))))

__all__ = [*_layout_names, "LAYOUT_KERNELS", "measure", "robust_weight", "wrap_heading"]
