"""The cyclic garbage collector run in a loop's slack time, never inside its computation.

Reference counting frees the loops' short-lived objects at once; the cyclic collector only finds
stray cycles (in the loops' steady state it finds none). Left automatic, it runs inside whatever
allocation crosses its threshold, i.e. in the middle of a control step: a generation-0 pass costs
~0.1 ms, a generation-1 pass ~1 ms, a full pass over every unfrozen object 30-100 ms (measured in
both processes of ``quadsitl run``; docs/benchmarks.md). So the loops turn the automatic collector
off (:func:`start`) and call :meth:`SlackCollector.collect` where they have slack, just after
their answer or sample is sent (lockstep: while the peer computes; real time: before the wait for
the next deadline):

* generation 0 when as many objects were allocated (net) as the automatic threshold allowed;
* every ``GEN1_EVERY``-th time generation 1 instead, and what survives it is frozen
  (``gc.freeze``), as the start-up objects are: objects that outlived two collections are
  long-lived, and a full collection, the long pass, never runs in the loop.

The decision (:func:`due`) is pure: fed the collector's counts.
"""
from __future__ import annotations

import gc
import time

from simlink.process import GC_THRESHOLDS

GEN0_THRESHOLD = GC_THRESHOLDS[0]     # net allocations between two generation-0 passes
GEN1_EVERY = 10                       # generation-0 passes per generation-1 pass


def due(counts: tuple[int, int, int]) -> int | None:
    """The generation to collect now for ``gc.get_count()`` = ``counts``, or None."""
    allocated, gen0_passes, _ = counts
    if allocated < GEN0_THRESHOLD:
        return None
    return 1 if gen0_passes + 1 >= GEN1_EVERY else 0


def start() -> None:
    """Before a loop: start-up objects frozen out of the collector's way, the automatic collector off."""
    gc.freeze()
    gc.disable()


def stop() -> None:
    """After a loop that shares its process (the in-process engine): the automatic collector back on,
    rarely (``simlink.process.quiet_gc``'s thresholds)."""
    gc.set_threshold(*GC_THRESHOLDS)
    gc.enable()


class SlackCollector:
    """Collects as :func:`due` says when its loop calls :meth:`collect`; times each pass."""

    def __init__(self) -> None:
        self.passes = [0, 0]
        self.max_ns = 0
        self.total_ns = 0

    def collect(self) -> None:
        gen = due(gc.get_count())
        if gen is None:
            return
        t0 = time.perf_counter_ns()
        gc.collect(gen)
        if gen == 1:
            gc.freeze()
        dt = time.perf_counter_ns() - t0
        self.passes[gen] += 1
        self.max_ns = max(self.max_ns, dt)
        self.total_ns += dt

    def report(self) -> dict[str, float | int]:
        """The statistics files' fields."""
        return {"gc_gen0_passes": self.passes[0], "gc_gen1_passes": self.passes[1],
                "gc_us_max": self.max_ns / 1e3, "gc_us_total": self.total_ns / 1e3,
                "gc_frozen": gc.get_freeze_count()}
