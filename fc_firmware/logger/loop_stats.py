"""The loop's wall-clock statistics (never in the log) and the rate limit of its log lines."""
from __future__ import annotations

from array import array
from typing import Iterator

from simlink.process import percentiles_us

STATS_WINDOW = 100_000          # samples kept per statistic (a bounded ring)


def report_due(count: int) -> bool:
    """Whether the ``count``-th occurrence of a repeated problem is logged: the first ten, then every 1000th."""
    return count <= 10 or count % 1000 == 0


class Ring:
    """The last ``size`` integers appended, in a buffer allocated once: its memory never grows.

    (A ``deque`` of Python ints grows by about 36 bytes a value until it is full: at 100 Hz, a
    statistic of 100 000 values takes 17 minutes to stop growing.)"""

    def __init__(self, size: int = STATS_WINDOW) -> None:
        self._buf = array("q", bytes(8 * size))
        self._size = size
        self._count = 0             # values ever appended

    def append(self, value: int) -> None:
        self._buf[self._count % self._size] = value
        self._count += 1

    def __len__(self) -> int:
        return min(self._count, self._size)

    def __iter__(self) -> Iterator[int]:
        return iter(self._buf[:len(self)])

    def __bool__(self) -> bool:
        return self._count > 0

    def total(self) -> int:
        return sum(self._buf[:len(self)])


class LoopStats:
    """Per-iteration compute time, hand-off and real-time figures, and input error counters."""

    def __init__(self) -> None:
        self.iterations = 0
        self.compute_ns = Ring()
        self.turnaround_ns = 0                  # sum over iterations: sample read -> answer sent
        self.bad_samples = 0
        self.overruns = 0                       # iterations whose compute took longer than T
        self.late_answers = 0                   # iterations whose sample read -> answer sent took longer than T
        self.stale_samples = 0                  # samples skipped: a newer one was already waiting (after a stall)
        self.period_error_ns = Ring()           # real time: |sample spacing - T|
        self.setpoint_latency_ns = Ring()       # GCS setpoint read -> answer sent

    def summary(self, counters: dict[str, int]) -> dict:
        """The figures, with ``counters`` (e.g. the time base's) merged in."""
        c = self.compute_ns
        return {"iterations": self.iterations, "compute_us_mean": (c.total() / len(c) / 1e3) if c else 0.0,
                **percentiles_us("compute_us", c), "bad_samples": self.bad_samples, **counters,
                "overruns": self.overruns, "late_answers": self.late_answers, "stale_samples": self.stale_samples,
                "turnaround_us_mean": self.turnaround_ns / 1e3 / max(self.iterations, 1),
                "setpoints_timed": len(self.setpoint_latency_ns),
                **percentiles_us("period_error_us", self.period_error_ns),
                **percentiles_us("setpoint_latency_us", self.setpoint_latency_ns)}
