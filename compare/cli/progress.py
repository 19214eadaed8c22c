"""Progress of long commands on stderr: a tqdm bar on a terminal, periodic lines otherwise.

Redirected to a file or a CI log, a bar is noise and no output at all looks
like a hang, so without a TTY a line (done / total, elapsed, ETA) is written
every ``LINE_INTERVAL_S`` seconds or every ``LINE_FRACTION`` of the work,
whichever comes first, and at the end. ``--quiet`` turns both off.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from typing import TextIO

#: Without a TTY: a progress line at least this often [s] ...
LINE_INTERVAL_S = 30.0
#: ... or each time this fraction of the work more is done.
LINE_FRACTION = 0.10


def _duration(seconds: float) -> str:
    """A duration as 42 s, 3 min 05 s or 1 h 02 min."""
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class ProgressLines:
    """A progress(done, total, label) callback that writes a line at a sane interval to a non-TTY stream.

    clock: seconds on a monotonic clock (injected in tests), started when the object is made. A line is
    written when ``interval_s`` has passed since the last one, when ``fraction`` more of the
    total is done, and once when done reaches total. A call with another total, or with done
    below the last, starts a new phase (a command's next batch of runs, e.g. compare's sliding
    windows after its scenarios): its own count and ETA, the elapsed time still the command's.
    """

    def __init__(self, desc: str, unit: str, stream: TextIO, clock: Callable[[], float] = time.monotonic,
                 interval_s: float = LINE_INTERVAL_S, fraction: float = LINE_FRACTION) -> None:
        self.desc, self.unit, self.stream, self.clock = desc, unit, stream, clock
        self.interval_s, self.fraction = interval_s, fraction
        self._t_start = self._t_phase = self._t_last_line = self._t_last_call = clock()
        self._done_last_line = self._done_last_call = 0
        self._total: int | None = None
        self._finished = False

    def __call__(self, done: int, total: int, label: str) -> None:
        now = self.clock()
        if total != self._total or done < self._done_last_call:  # a new phase, begun when the last call ended
            if self._total is not None:
                self._t_phase = self._t_last_call
            self._total, self._done_last_line, self._finished = total, 0, False
        self._done_last_call, self._t_last_call = done, now
        if self._finished:
            return
        finished = total > 0 and done >= total
        due_by_time = now - self._t_last_line >= self.interval_s
        due_by_work = total > 0 and done - self._done_last_line >= self.fraction * total
        if not (finished or ((due_by_time or due_by_work) and done > self._done_last_line)):
            return
        self._finished = finished
        self._t_last_line, self._done_last_line = now, done
        self.stream.write(self.line(done, total, label, now - self._t_start, now - self._t_phase) + "\n")
        self.stream.flush()

    def line(self, done: int, total: int, label: str, elapsed_s: float, phase_s: float | None = None) -> str:
        """``desc: done/total unit (pct %), elapsed ..., ETA ... [label]``; the ETA from the rate of the
        phase (phase_s: its time so far [s], default elapsed_s)."""
        phase_s = elapsed_s if phase_s is None else phase_s
        pct = 100.0 * done / total if total > 0 else 0.0
        text = f"{self.desc}: {done}/{total} {self.unit}s ({pct:.0f} %), elapsed {_duration(elapsed_s)}"
        if 0 < done < total:
            text += f", ETA {_duration(phase_s / done * (total - done))}"
        return text + (f" [{label[-60:]}]" if label else "")


@contextlib.contextmanager
def progress_bar(desc: str, quiet: bool = False, unit: str = "run", stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic):
    """Yield a callback progress(done, total, label) for the library functions, or None with quiet.

    stream: where progress goes (default stderr): a tqdm bar when it is a TTY, ``ProgressLines`` otherwise.
    """
    if quiet:
        yield None
        return
    stream = sys.stderr if stream is None else stream
    if not stream.isatty():
        yield ProgressLines(desc, unit, stream, clock)
        return
    from tqdm import tqdm

    bar = None

    def progress(done: int, total: int, label: str) -> None:
        nonlocal bar
        if bar is not None and (total != bar.total or done < bar.n):  # a new phase: a bar of its own
            bar.close()
            bar = None
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True)
        if label:
            bar.set_postfix_str(label[-60:], refresh=False)
        bar.update(done - bar.n)

    try:
        yield progress
    finally:
        if bar is not None:
            bar.close()
