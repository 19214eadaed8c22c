"""Progress without a terminal: lines at a sane interval (done / total / ETA), checked with a fake clock."""

from __future__ import annotations

import io

from compare.cli.progress import ProgressLines, progress_bar


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def _lines(stream: io.StringIO) -> list[str]:
    return stream.getvalue().splitlines()


def test_a_non_tty_stream_gets_lines_not_a_bar_and_quiet_gets_nothing():
    stream = io.StringIO()  # isatty() is False
    with progress_bar("paper", stream=stream, clock=FakeClock()) as progress:
        assert isinstance(progress, ProgressLines)
        progress(0, 4, "")
        progress(4, 4, "E3")
    assert _lines(stream) == ["paper: 4/4 runs (100 %), elapsed 0 s [E3]"]
    with progress_bar("paper", quiet=True, stream=stream) as progress:
        assert progress is None


def test_a_line_every_ten_percent_with_elapsed_and_eta():
    stream, clock = io.StringIO(), FakeClock()
    progress = ProgressLines("sweep", "run", stream, clock)
    progress(0, 100, "")
    for done in range(1, 101):
        clock.now_s += 2.0  # 2 s a run: 10 runs (10 %) take 20 s, under the 30 s interval
        progress(done, 100, "")
    lines = _lines(stream)
    assert len(lines) == 10
    assert lines[0] == "sweep: 10/100 runs (10 %), elapsed 20 s, ETA 3 min 00 s"
    assert lines[4] == "sweep: 50/100 runs (50 %), elapsed 1 min 40 s, ETA 1 min 40 s"
    assert lines[-1] == "sweep: 100/100 runs (100 %), elapsed 3 min 20 s"


def test_a_line_every_30_s_when_the_work_is_slow_and_one_final_line():
    stream, clock = io.StringIO(), FakeClock()
    progress = ProgressLines("run", "tick", stream, clock)
    progress(0, 1000, "ekf")
    for done in range(1, 51):  # 50 ticks of 1000 (5 %), 12 s each: a line every 30 s, none by fraction
        clock.now_s += 12.0
        progress(done, 1000, "ekf")
    lines = _lines(stream)
    # calls every 12 s: the first at or past 30 s since the last line is every third (36 s, 72 s, ...)
    assert [line.split("/")[0] for line in lines] == [f"run: {d}" for d in range(3, 51, 3)]
    assert lines[0] == "run: 3/1000 ticks (0 %), elapsed 36 s, ETA 3 h 19 min [ekf]"
    progress(1000, 1000, "ekf")
    progress(1000, 1000, "ekf")  # a repeated end is written once
    assert _lines(stream)[-1] == "run: 1000/1000 ticks (100 %), elapsed 10 min 00 s [ekf]"
    assert len(_lines(stream)) == 17


def test_no_line_without_new_work():
    stream, clock = io.StringIO(), FakeClock()
    progress = ProgressLines("paper", "run", stream, clock)
    progress(0, 10, "")
    clock.now_s += 300.0
    progress(0, 10, "")  # nothing done yet: an ETA cannot be given, and a line would say nothing
    assert _lines(stream) == []


def test_a_second_phase_of_work_gets_its_own_lines_and_eta():
    """compare runs its scenarios, then the sliding windows: a new total (or done starting over) is a new phase,
    not a finished bar that swallows the rest."""
    stream, clock = io.StringIO(), FakeClock()
    progress = ProgressLines("compare", "run", stream, clock)
    for done in range(1, 5):
        clock.now_s += 10.0
        progress(done, 4, "nominal")
    for done in range(1, 9):  # 8 window runs of 40 s each
        clock.now_s += 40.0
        progress(done, 8, "slide_100s")
    lines = _lines(stream)
    # the clock starts with the command (the object), the second phase at the first phase's last call
    assert lines[3] == "compare: 4/4 runs (100 %), elapsed 40 s [nominal]"
    assert lines[4] == "compare: 1/8 runs (12 %), elapsed 1 min 20 s, ETA 4 min 40 s [slide_100s]"
    assert lines[-1] == "compare: 8/8 runs (100 %), elapsed 6 min 00 s [slide_100s]"
    assert len(lines) == 4 + 8
    progress(1, 8, "slide_200s")  # done below the last: a new phase of the same size
    assert _lines(stream)[-1].startswith("compare: 1/8 runs (12 %)")
