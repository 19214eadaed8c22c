"""A fake clock for the tests of timing behaviour: time moves only when a test says so.

A test that measures with the wall clock fails on a loaded machine; one with this clock asserts
exact durations: the work it simulates calls ``advance``, and every read may cost ``read_cost_ns``
(a real clock never reads the same value twice around work).
"""

from __future__ import annotations


class FakeClock:
    """Integer nanoseconds since 0, as the standard library's nanosecond performance counter gives them;
    ``seconds()`` the same in seconds."""

    def __init__(self, read_cost_ns: int = 0) -> None:
        self.now_ns = 0
        self.reads = 0
        self.read_cost_ns = int(read_cost_ns)

    def __call__(self) -> int:
        now = self.now_ns
        self.now_ns += self.read_cost_ns
        self.reads += 1
        return now

    def seconds(self) -> float:
        return self() / 1e9

    def advance(self, ns: int) -> None:
        """Simulated work of ns nanoseconds."""
        self.now_ns += int(ns)
