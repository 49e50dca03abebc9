"""The loop's wall-clock statistics (never in the log) and the rate limit of its log lines."""
from __future__ import annotations

from collections import deque

from simlink.process import percentiles_us

STATS_WINDOW = 100_000          # samples kept per statistic (a bounded ring)


def report_due(count: int) -> bool:
    """Whether the ``count``-th occurrence of a repeated problem is logged: the first ten, then every 1000th."""
    return count <= 10 or count % 1000 == 0


class LoopStats:
    """Per-iteration compute time, hand-off and real-time figures, and input error counters."""

    def __init__(self) -> None:
        self.iterations = 0
        self.compute_ns: deque[int] = deque(maxlen=STATS_WINDOW)
        self.turnaround_ns = 0                  # sum over iterations: sample read -> answer sent
        self.bad_samples = 0
        self.overruns = 0                       # iterations whose compute took longer than T
        self.period_error_ns: deque[int] = deque(maxlen=STATS_WINDOW)      # real time: |sample spacing - T|
        self.setpoint_latency_ns: deque[int] = deque(maxlen=STATS_WINDOW)  # GCS setpoint read -> answer sent

    def summary(self, counters: dict[str, int]) -> dict:
        """The figures, with ``counters`` (e.g. the time base's) merged in."""
        c = self.compute_ns
        return {"iterations": self.iterations, "compute_us_mean": (sum(c) / len(c) / 1e3) if c else 0.0,
                **percentiles_us("compute_us", c), "bad_samples": self.bad_samples, **counters,
                "overruns": self.overruns,
                "turnaround_us_mean": self.turnaround_ns / 1e3 / max(self.iterations, 1),
                "setpoints_timed": len(self.setpoint_latency_ns),
                **percentiles_us("period_error_us", self.period_error_ns),
                **percentiles_us("setpoint_latency_us", self.setpoint_latency_ns)}
