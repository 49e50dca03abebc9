"""When the in-process real-time engine runs its next round of samples (pure: times in, decisions out).

Round k (every vehicle's sample k, its firmware's answer, its physics step) is due at
``start + k * period`` on the wall clock, as the real-time plant's sample k is. The engine sleeps
to the due time, runs the round, and tells the pacer when it finished:

* a round that finished after the next one was due was **late**: in the two-process real time it
  is a sample whose command did not reach the plant in time (the plant holds the last one); here
  the command is always the sample's own, and the vehicles' clocks fall behind the wall clock;
* a late round's successors are due at once (no sleep) until the schedule is caught up, so a short
  stall costs no simulation time;
* a stall longer than ``RESYNC_NS`` (the process stopped, the machine swapping) is not caught up:
  the schedule skips ahead on its own grid to the first due time not yet past, and the rounds it
  passes over are counted as **skipped** (time as the vehicles see it simply paused, as a stopped
  SITL's does). On its own grid, so that the phase it was started at stays (a fleet's processes
  are started at staggered phases).
"""
from __future__ import annotations

from typing import NamedTuple

RESYNC_NS = 500_000_000     # behind by more than this: restart the schedule from now instead of catching up


class PacerCounts(NamedTuple):
    rounds: int             # rounds finished
    late: int               # of them, finished after the next round was due
    resyncs: int            # times the schedule skipped ahead after a stall
    skipped: int            # rounds passed over then (periods the vehicles did not see)


class Pacer:
    """The due times of a real-time engine's rounds, from a start time and a period (nanoseconds)."""

    def __init__(self, period_ns: int, start_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be positive, got {period_ns} ns")
        self.period_ns = period_ns
        self._origin_ns = start_ns        # round k is due at origin + k * period
        self._k = 0
        self._rounds = self._late = self._resyncs = self._skipped = 0

    @property
    def due_ns(self) -> int:
        """When the next round is due."""
        return self._origin_ns + self._k * self.period_ns

    def wait_ns(self, now_ns: int) -> int:
        """How long to sleep before the next round (0: run it now). A schedule that fell more than
        ``RESYNC_NS`` behind skips to its first due time at or after ``now_ns``."""
        behind = now_ns - self.due_ns
        if behind > RESYNC_NS:
            passed = -(-behind // self.period_ns)       # whole periods, up to a due time not yet past
            self._resyncs += 1
            self._skipped += passed
            self._k += passed
            return self.due_ns - now_ns
        return max(0, -behind)

    def finished(self, now_ns: int) -> bool:
        """The round due at :attr:`due_ns` finished at ``now_ns``; whether it was late."""
        self._k += 1
        self._rounds += 1
        late = now_ns > self.due_ns
        self._late += late
        return late

    @property
    def counts(self) -> PacerCounts:
        return PacerCounts(self._rounds, self._late, self._resyncs, self._skipped)
