"""Views of the filter's two flat buffers, and of a kernel's workspace, without reference counting.

A tick works on views of the filter's two buffers. numba's ndarray.reshape goes through a runtime helper
(numba_attempt_nocopy_reshape) and a shape normalization on every call, and every view, and every array
passed to another kernel, increments and decrements its buffer's reference count with an atomic
operation: together about half of a tick's time. Here the entry points (``online_n``, ``run_n``) first
*borrow* their array arguments: a view without a reference count (NULL meminfo, so numba's reference
counting of it and of everything sliced from it returns at once), valid while the call runs because the
caller holds the arrays. A borrowed view must never outlive the call (none is stored or returned).

The region helpers read a region's offset from its ``ibuf`` header slot (``layout.I_F_*``, ``I_O_*``) and
are the one place a region is unpacked; ``take`` and ``take2d`` carve a kernel's workspace front to back.
They are inlined into their callers (``jit_inline``), so a view costs what the slicing costs.
"""

from __future__ import annotations

from typing import Any

from numba import types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from .jit import jit_inline
from .layout import (
    I_F_HR_P,
    I_F_HR_T,
    I_F_HR_X,
    I_F_IN,
    I_F_MS,
    I_F_NU,
    I_F_P,
    I_F_REC,
    I_F_S,
    I_F_SCR,
    I_F_SOURCES,
    I_F_WS,
    I_F_X,
    I_HR_CAP,
    I_IN_CAP,
    I_MS_CAP,
    I_NSRC,
    I_NU_CAP,
    I_O_HR_CNT,
    I_O_HR_LO,
    I_O_IN_SRC,
    I_O_MS_SRC,
    I_O_REC_I,
    I_O_WSI,
    I_REC_CAP,
    I_S_CAP,
    I_WS_MEAS,
    MEAS_COLS,
    REC_ICOLS,
    SRC_COLS,
    workspace_lengths,
)


def _view_codegen(context, builder, signature, args):
    """A borrowed C-contiguous view of the 1D C-contiguous array args[0], with shape args[1:] (the array's
    own shape when there are none)."""
    aryty = signature.args[0]
    ary = make_array(aryty)(context, builder, args[0])
    if len(args) > 1:
        shape = [context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], signature.args[1:], strict=True)]
    else:
        shape = [ary.nitems]
    strides = [ary.itemsize]
    for dim in reversed(shape[1:]):
        strides.insert(0, builder.mul(strides[0], dim))
    out = make_array(signature.return_type)(context, builder)
    populate_array(out, data=ary.data, shape=shape, strides=strides, itemsize=ary.itemsize, meminfo=None,
                   parent=None)
    return out._getvalue()


def _flat_c(a):
    return isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"


# The intrinsics' typing functions; called from a kernel without the typing context (hence Any: numba's
# annotations give the call the typing function's own signature).


def _borrow(typingctx, flat):
    if not _flat_c(flat):
        return None
    return flat(flat), _view_codegen


def _view2d(typingctx, flat, rows, cols):
    if not _flat_c(flat):
        return None
    return flat.copy(ndim=2, layout="C")(flat, rows, cols), _view_codegen


def _view3d(typingctx, flat, a, b, c):
    if not _flat_c(flat):
        return None
    return flat.copy(ndim=3, layout="C")(flat, a, b, c), _view_codegen


borrow: Any = intrinsic(_borrow)  # borrow(flat): a borrowed view of the 1D C-contiguous array flat (see above)
_view2d_unchecked: Any = intrinsic(_view2d)
_view3d_unchecked: Any = intrinsic(_view3d)


@jit_inline
def as2d(flat, rows, cols):
    """flat.reshape(rows, cols), borrowed, for a 1D C-contiguous flat (a slice of a buffer) of rows * cols items."""
    if rows < 0 or cols < 0 or flat.size != rows * cols:
        raise ValueError("view: size does not match the shape")
    return _view2d_unchecked(flat, rows, cols)


@jit_inline
def as3d(flat, a, b, c):
    """flat.reshape(a, b, c), borrowed, for a 1D C-contiguous flat of a * b * c items."""
    if a < 0 or b < 0 or c < 0 or flat.size != a * b * c:
        raise ValueError("view: size does not match the shape")
    return _view3d_unchecked(flat, a, b, c)


# -- regions of the filter's buffers ------------------------------------------------------------------


@jit_inline
def region(buf, ibuf, slot, size):
    """The first size items of buf's region whose offset is in ibuf[slot] (buf: fbuf, or ibuf itself)."""
    return buf[ibuf[slot] : ibuf[slot] + size]


@jit_inline
def region2d(buf, ibuf, slot, rows, cols):
    """The region of ``region`` as (rows, cols)."""
    return as2d(buf[ibuf[slot] : ibuf[slot] + rows * cols], rows, cols)


@jit_inline
def state_views(fbuf, ibuf, n_x):
    """x (n_x,) and P (n_x, n_x): the filter's estimate."""
    return region(fbuf, ibuf, I_F_X, n_x), region2d(fbuf, ibuf, I_F_P, n_x, n_x)


@jit_inline
def sources_view(fbuf, ibuf):
    """The source table (n_src, SRC_COLS)."""
    return region2d(fbuf, ibuf, I_F_SOURCES, ibuf[I_NSRC], SRC_COLS)


@jit_inline
def scratch_views(fbuf, ibuf, n_x):
    """The tick's scratch: xn (n_x,), F and tmp (n_x, n_x), C3 and L3 (3, 3)."""
    scr = region(fbuf, ibuf, I_F_SCR, 3 * n_x * n_x + n_x)
    o = n_x + 2 * n_x * n_x
    return (scr[0:n_x], as2d(scr[n_x : n_x + n_x * n_x], n_x, n_x), as2d(scr[n_x + n_x * n_x : o], n_x, n_x),
            as2d(scr[o : o + 9], 3, 3), as2d(scr[o + 9 : o + 18], 3, 3))


@jit_inline
def workspace_views(fbuf, ibuf, n_x):
    """ws (float) and wsi (int64): the correction's workspace, for ticks of up to ibuf[I_WS_MEAS] measurements."""
    ws_n, wsi_n = workspace_lengths(ibuf[I_WS_MEAS], n_x)
    return region(fbuf, ibuf, I_F_WS, ws_n), region(ibuf, ibuf, I_O_WSI, wsi_n)


@jit_inline
def history_views(fbuf, ibuf, n_x):
    """The history ring (hr_t, hr_x, hr_P: time, posterior x and P of each remembered tick; hr_lo, hr_cnt:
    its rows in the row store) and the row store (ms_src, ms_f)."""
    hr_cap = ibuf[I_HR_CAP]
    ms_cap = ibuf[I_MS_CAP]
    return (region(fbuf, ibuf, I_F_HR_T, hr_cap), region2d(fbuf, ibuf, I_F_HR_X, hr_cap, n_x),
            as3d(region(fbuf, ibuf, I_F_HR_P, hr_cap * n_x * n_x), hr_cap, n_x, n_x),
            region(ibuf, ibuf, I_O_HR_LO, hr_cap), region(ibuf, ibuf, I_O_HR_CNT, hr_cap),
            region(ibuf, ibuf, I_O_MS_SRC, ms_cap), region2d(fbuf, ibuf, I_F_MS, ms_cap, MEAS_COLS))


@jit_inline
def input_views(fbuf, ibuf):
    """This tick's input rows: in_src (in_cap,), in_f (in_cap, MEAS_COLS)."""
    in_cap = ibuf[I_IN_CAP]
    return region(ibuf, ibuf, I_O_IN_SRC, in_cap), region2d(fbuf, ibuf, I_F_IN, in_cap, MEAS_COLS)


@jit_inline
def record_views(fbuf, ibuf):
    """The last tick's innovation records: rec_i, rec_f, rec_nu, rec_S."""
    rec_cap = ibuf[I_REC_CAP]
    return (region2d(ibuf, ibuf, I_O_REC_I, rec_cap, REC_ICOLS), region2d(fbuf, ibuf, I_F_REC, rec_cap, 2),
            region(fbuf, ibuf, I_F_NU, ibuf[I_NU_CAP]), region(fbuf, ibuf, I_F_S, ibuf[I_S_CAP]))


# -- a kernel's workspace, carved front to back -------------------------------------------------------


@jit_inline
def take(ws, o, size):
    """ws[o : o + size] and the offset after it."""
    return ws[o : o + size], o + size


@jit_inline
def take2d(ws, o, rows, cols):
    """ws[o : o + rows * cols] as (rows, cols), and the offset after it."""
    return as2d(ws[o : o + rows * cols], rows, cols), o + rows * cols


@jit_inline
def take3d(ws, o, a, b, c):
    """ws[o : o + a * b * c] as (a, b, c), and the offset after it."""
    return as3d(ws[o : o + a * b * c], a, b, c), o + a * b * c
