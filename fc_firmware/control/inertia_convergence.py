"""Is the inertia estimate converged? A one-second window of Ĵx, Ĵy (pure, simulation time).

Converged: over the last second (at least 0.9 s of samples) both estimates moved less than
CONVERGED_REL, after at least CONVERGED_UPDATES estimator updates on each axis (an estimate
that never saw excitation is unchanged, not converged). Streamed as NAMED_VALUE_FLOAT EST_CONV.
"""
from __future__ import annotations

from collections import deque
from typing import NamedTuple

CONVERGED_REL = 0.01
CONVERGED_UPDATES = 50
WINDOW_US = 1_000_000
MIN_SPAN_US = 900_000


class InertiaSample(NamedTuple):
    time_us: int
    jx: float
    jy: float


class ConvergenceMonitor:
    def __init__(self) -> None:
        self._history: deque[InertiaSample] = deque()

    def add(self, now_us: int, jx: float, jy: float) -> None:
        h = self._history
        h.append(InertiaSample(now_us, jx, jy))
        while h and now_us - h[0].time_us > WINDOW_US:
            h.popleft()

    def converged(self, updates: int) -> bool:
        """``updates``: the fewer of the two axes' estimator update counts."""
        h = self._history
        if len(h) < 2 or h[-1].time_us - h[0].time_us < MIN_SPAN_US or updates < CONVERGED_UPDATES:
            return False
        first, last = h[0], h[-1]
        return abs(last.jx / first.jx - 1.0) < CONVERGED_REL and abs(last.jy / first.jy - 1.0) < CONVERGED_REL
