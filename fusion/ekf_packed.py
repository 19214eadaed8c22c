"""The compiled EKF's state in two flat buffers, laid out for ``fusion._ekf_kernels``.

The online step passes the whole filter to one compiled call as two arrays
(``fbuf`` float64, ``ibuf`` int64): numba's per-argument dispatch cost would
otherwise be most of a 5 us step. ``PackedState`` lays the regions out (their
offsets and capacities sit in ``ibuf``'s header, slots ``I_*``), gives numpy
views of them to the Python side, and grows them (copying what must survive)
when a tick reports that a capacity is short.

Regions: x (n), P (n, n), model params, the source table, the gain masks,
scratch, the tick workspace (for ticks of up to ``ws_meas`` measurements),
the history ring (``hr`` ticks: time, posterior x and P, first row and row
count in the row store), the row store (``ms`` rows), this tick's input rows
(``inp`` rows), the last tick's innovation records (``rec`` records, ``nu``
and ``S`` entries), the online step's raw packed measurements (``raw``
floats, written through ``raw_bytes``), the per-source gate counters.
"""

from __future__ import annotations

import numpy as np


class PackedState:
    """fbuf/ibuf of one compiled filter: n states, n_src sources, and growable capacities."""

    def __init__(self, kernels, n: int, sources: np.ndarray, model_params: np.ndarray, masks: np.ndarray,
                 policy: int, history_s: float, hist_ticks: int, hist_max: int) -> None:
        self.k = kernels
        self.n = int(n)
        self.n_src = int(sources.shape[0])
        # raw: 16 measurements of the largest packing (3 header floats, 3 values, a 3 x 3 covariance)
        self.caps = {"ws": 16, "inp": 16, "rec": 0, "nu": 0, "S": 0, "hr": max(1, int(hist_ticks)), "ms": 0,
                     "raw": 16 * 15}
        self.caps["rec"], self.caps["nu"], self.caps["S"] = kernels.record_capacity(16)
        self.caps["ms"] = 8 * self.caps["hr"] if hist_max > 1 else 1
        self._constants = (sources, model_params, masks, int(policy), float(history_s), int(hist_max))
        self.fbuf = np.zeros(0)
        self.ibuf = np.zeros(0, dtype=np.int64)
        self._allocate(None)

    # -- layout ---------------------------------------------------------------------------------------

    def _sizes(self):
        k, n, c = self.k, self.n, self.caps
        ws_f, ws_i = k.workspace_size(c["ws"], n)
        f_regions = [("X", n), ("P", n * n), ("PARAMS", 1 + n), ("SOURCES", self.n_src * k.SRC_COLS),
                     ("MASKS", 2 * n), ("SCR", 3 * n * n + n), ("WS", ws_f), ("HR_T", c["hr"]),
                     ("HR_X", c["hr"] * n), ("HR_P", c["hr"] * n * n), ("MS", c["ms"] * k.MEAS_COLS),
                     ("IN", c["inp"] * k.MEAS_COLS), ("REC", 2 * c["rec"]), ("NU", c["nu"]), ("S", c["S"]),
                     ("RAW", c["raw"])]
        i_regions = [("WSI", ws_i), ("HR_LO", c["hr"]), ("HR_CNT", c["hr"]), ("MS_SRC", c["ms"]),
                     ("IN_SRC", c["inp"]), ("REC_I", k.REC_ICOLS * c["rec"]), ("GATED", self.n_src), ("ISCR", 16)]
        return f_regions, i_regions

    def _allocate(self, old):
        """(Re)build fbuf/ibuf for the current capacities; with ``old`` (the previous PackedState buffers and
        views), copy the state, counters, history and row store across."""
        k, n = self.k, self.n
        f_regions, i_regions = self._sizes()
        f_off, o = {}, k.F_HEADER
        for name, size in f_regions:
            f_off[name] = o
            o += size
        fbuf = np.zeros(o)
        i_off, o = {}, k.I_HEADER
        for name, size in i_regions:
            i_off[name] = o
            o += size
        ibuf = np.zeros(o, dtype=np.int64)
        if old is not None:
            ibuf[: k.I_HEADER] = old["ibuf"][: k.I_HEADER]
            fbuf[: k.F_HEADER] = old["fbuf"][: k.F_HEADER]
        for name, off in f_off.items():
            ibuf[getattr(k, f"I_F_{name}")] = off
        for name, off in i_off.items():
            ibuf[getattr(k, f"I_O_{name}")] = off
        c = self.caps
        ibuf[k.I_NX], ibuf[k.I_NSRC] = n, self.n_src
        ibuf[k.I_WS_MEAS], ibuf[k.I_IN_CAP] = c["ws"], c["inp"]
        ibuf[k.I_REC_CAP], ibuf[k.I_NU_CAP], ibuf[k.I_S_CAP] = c["rec"], c["nu"], c["S"]
        ibuf[k.I_HR_CAP], ibuf[k.I_MS_CAP] = c["hr"], c["ms"]
        ibuf[k.I_RAW_CAP] = c["raw"]
        sources, model_params, masks, policy, history_s, hist_max = self._constants
        ibuf[k.I_POLICY], ibuf[k.I_HR_MAX] = policy, hist_max
        self.fbuf, self.ibuf = fbuf, ibuf
        self._views(f_off, i_off)
        self.sources[:] = sources
        self.model_params[:] = model_params
        self.masks[:] = masks
        if old is None:
            fbuf[k.F_HISTORY_S] = history_s
            return
        self.x[:] = old["x"]
        self.P[:] = old["P"]
        self.gated[:] = old["gated"]
        # the history ring from its head to position 0, the live rows of the store to row 0
        head, count = int(old["ibuf"][k.I_HR_HEAD]), int(old["ibuf"][k.I_HR_COUNT])
        base, end = int(old["ibuf"][k.I_MS_BASE]), int(old["ibuf"][k.I_MS_END])
        order = (head + np.arange(count)) % old["hr_t"].size
        self.hr_t[:count] = old["hr_t"][order]
        self.hr_x[:count] = old["hr_x"][order]
        self.hr_P[:count] = old["hr_P"][order]
        self.hr_lo[:count] = old["hr_lo"][order] - base
        self.hr_cnt[:count] = old["hr_cnt"][order]
        self.ms_src[: end - base] = old["ms_src"][base:end]
        self.ms_f[: end - base] = old["ms_f"][base:end]
        ibuf[k.I_HR_HEAD], ibuf[k.I_HR_COUNT] = 0, count
        ibuf[k.I_MS_BASE], ibuf[k.I_MS_END] = 0, end - base

    def _views(self, f_off, i_off):
        k, n, c = self.k, self.n, self.caps
        f, i = self.fbuf, self.ibuf

        def fv(name, size, shape=None):
            v = f[f_off[name] : f_off[name] + size]
            return v.reshape(shape) if shape is not None else v

        def iv(name, size, shape=None):
            v = i[i_off[name] : i_off[name] + size]
            return v.reshape(shape) if shape is not None else v

        self.x = fv("X", n)
        self.P = fv("P", n * n, (n, n))
        self.model_params = fv("PARAMS", 1 + n)
        self.sources = fv("SOURCES", self.n_src * k.SRC_COLS, (self.n_src, k.SRC_COLS))
        self.masks = fv("MASKS", 2 * n, (2, n))
        scr = fv("SCR", 3 * n * n + n)
        self.xn, self.F, self.tmp = scr[:n], scr[n : n + n * n].reshape(n, n), scr[n + n * n : n + 2 * n * n].reshape(n, n)
        ws_f, ws_i = k.workspace_size(c["ws"], n)
        self.ws = fv("WS", ws_f)
        self.wsi = iv("WSI", ws_i)
        self.hr_t = fv("HR_T", c["hr"])
        self.hr_x = fv("HR_X", c["hr"] * n, (c["hr"], n))
        self.hr_P = fv("HR_P", c["hr"] * n * n, (c["hr"], n, n))
        self.hr_lo = iv("HR_LO", c["hr"])
        self.hr_cnt = iv("HR_CNT", c["hr"])
        self.ms_src = iv("MS_SRC", c["ms"])
        self.ms_f = fv("MS", c["ms"] * k.MEAS_COLS, (c["ms"], k.MEAS_COLS))
        self.in_src = iv("IN_SRC", c["inp"])
        self.in_f = fv("IN", c["inp"] * k.MEAS_COLS, (c["inp"], k.MEAS_COLS))
        self.rec_i = iv("REC_I", k.REC_ICOLS * c["rec"], (c["rec"], k.REC_ICOLS))
        self.rec_f = fv("REC", 2 * c["rec"], (c["rec"], 2))
        self.rec_nu = fv("NU", c["nu"])
        self.rec_S = fv("S", c["S"])
        self.raw = fv("RAW", c["raw"])
        self.raw_bytes = memoryview(self.raw).cast("B")  # the online step copies its packed bytes here
        self.gated = iv("GATED", self.n_src)
        self.counts = iv("ISCR", 16)[:8]

    def _old(self):
        return {"fbuf": self.fbuf, "ibuf": self.ibuf, "x": self.x, "P": self.P, "gated": self.gated,
                "hr_t": self.hr_t, "hr_x": self.hr_x, "hr_P": self.hr_P, "hr_lo": self.hr_lo, "hr_cnt": self.hr_cnt,
                "ms_src": self.ms_src, "ms_f": self.ms_f}

    # -- growth ---------------------------------------------------------------------------------------

    def grow(self, ws: int = 0, inp: int = 0, rec: tuple[int, int, int] | None = None, ms: int = 0,
             hr: int = 0, raw: int = 0) -> None:
        """Make room for ticks of ws measurements, inp input rows, (records, nu, S) records, ms stored rows,
        hr remembered ticks, raw packed floats (each at least doubled when it grows, so that growth is rare)."""
        c = self.caps
        changed = False
        for key, want in (("ws", ws), ("inp", inp), ("ms", ms), ("hr", hr), ("raw", raw)):
            if want > c[key]:
                c[key] = max(int(want), 2 * c[key]) if key != "hr" else int(want)
                changed = True
        if rec is not None:
            for key, want in zip(("rec", "nu", "S"), rec, strict=True):
                if want > c[key]:
                    c[key] = max(int(want), 2 * c[key])
                    changed = True
        if changed:
            self._allocate(self._old())

    def grow_from_needs(self) -> None:
        """Grow what the last tick said was short (its I_NEED_* slots)."""
        k, i = self.k, self.ibuf
        rec = None
        if i[k.I_NEED_REC] > 0:
            rec = (int(i[k.I_NEED_REC]), int(i[k.I_NEED_NU]), int(i[k.I_NEED_S]))
        self.grow(ws=int(i[k.I_NEED_WS]), inp=int(i[k.I_NEED_IN]), rec=rec, ms=int(i[k.I_NEED_STORE]),
                  hr=int(i[k.I_NEED_HIST]))
        for slot in (k.I_NEED_WS, k.I_NEED_IN, k.I_NEED_REC, k.I_NEED_NU, k.I_NEED_S, k.I_NEED_STORE, k.I_NEED_HIST):
            self.ibuf[slot] = 0

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        k, i = self.k, self.ibuf
        self.x[:] = x0
        self.P[:] = P0
        self.gated[:] = 0
        for slot in range(k.I_HISTORY_ON, k.I_FAILED + 1):
            i[slot] = 0
        for slot in (k.I_HR_HEAD, k.I_HR_COUNT, k.I_MS_BASE, k.I_MS_END, k.I_REC_N, k.I_EVENTS):
            i[slot] = 0
        for slot in range(k.I_C_NONFINITE, k.I_C_IRLS + 1):
            i[slot] = 0
        self.fbuf[k.F_T_PREV] = 0.0

    def counter(self, slot: int) -> int:
        return int(self.ibuf[slot])
