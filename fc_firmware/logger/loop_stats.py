"""The loop's wall-clock statistics (never in the log) and the rate limit of its log lines."""
from __future__ import annotations

from simlink.process import STATS_WINDOW, Ring, percentiles_us, slow_tail

__all__ = ["STATS_WINDOW", "LoopStats", "Ring", "report_due"]


def report_due(count: int) -> bool:
    """Whether the ``count``-th occurrence of a repeated problem is logged: the first ten, then every 1000th."""
    return count <= 10 or count % 1000 == 0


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
        self.caught_up_samples = 0              # of those, fed to the state input (the estimator) all the same
        self.catch_up_ns_max = 0                # the longest such batch: its time, its samples
        self.catch_up_max_samples = 0
        self.period_error_ns = Ring()           # real time: |sample spacing - T|
        self.setpoint_latency_ns = Ring()       # GCS setpoint read -> answer sent

    def caught_up(self, samples: int, ns: int) -> None:
        """``samples`` queued behind a newer one of the same read fed to the state input in ``ns``."""
        self.caught_up_samples += samples
        if ns > self.catch_up_ns_max:
            self.catch_up_ns_max, self.catch_up_max_samples = ns, samples

    def summary(self, counters: dict[str, int]) -> dict:
        """The figures, with ``counters`` (e.g. the time base's) merged in."""
        c = self.compute_ns
        return {"iterations": self.iterations, "compute_us_mean": (c.total() / len(c) / 1e3) if c else 0.0,
                **percentiles_us("compute_us", c), **slow_tail("compute", c), "bad_samples": self.bad_samples, **counters,
                "overruns": self.overruns, "late_answers": self.late_answers, "stale_samples": self.stale_samples,
                "caught_up_samples": self.caught_up_samples, "catch_up_us_max": self.catch_up_ns_max / 1e3,
                "catch_up_max_samples": self.catch_up_max_samples,
                "turnaround_us_mean": self.turnaround_ns / 1e3 / max(self.iterations, 1),
                "setpoints_timed": len(self.setpoint_latency_ns),
                **percentiles_us("period_error_us", self.period_error_ns),
                **percentiles_us("setpoint_latency_us", self.setpoint_latency_ns)}
