"""What every quadsitl process shell shares: a stderr logger, SIGTERM as a clean stop, and the
percentiles of its wall-clock statistics."""
from __future__ import annotations

import gc
import signal
import sys
from typing import Callable, Iterable

import numpy as np


class Terminate(Exception):
    """Raised in the main thread on SIGTERM, so ``finally`` blocks close logs and links."""


_stopping = False


def _on_signal(signum, frame):
    """The first SIGTERM raises :class:`Terminate` (SIGINT: ``KeyboardInterrupt``); any later one is
    ignored, so a process group signalled at once (``kill -- -PGID``: the launcher then signals its
    children once more) or a second Ctrl-C cannot cut the cleanup and its summary short."""
    global _stopping
    if _stopping:
        return
    _stopping = True
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminate(signal.Signals(signum).name)


def stop_on_sigterm() -> None:
    """SIGTERM and SIGINT stop the process once, cleanly (see :func:`_on_signal`)."""
    global _stopping
    _stopping = False
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)


def stopping() -> None:
    """The process has begun its cleanup (e.g. after a normal end): a SIGTERM or SIGINT from now on
    is ignored instead of interrupting it. Call it first thing in the ``finally`` that closes."""
    global _stopping
    _stopping = True


def percentiles_us(name: str, values_ns: Iterable[int]) -> dict[str, float]:
    """``{name_p50, name_p99, name_max}`` of nanosecond values, in microseconds (0.0 when empty).

    Nearest rank (numpy's ``method="inverted_cdf"``): the pXX is the smallest sample with at least
    XX % of the samples at or below it, always a measured value, never an interpolation; for the
    values 1..100 p50 = 50 and p99 = 99.
    """
    v = np.fromiter(values_ns, dtype=np.int64)
    if v.size == 0:
        return {f"{name}_{k}": 0.0 for k in ("p50", "p99", "max")}
    p50, p99, top = np.percentile(v, [50.0, 99.0, 100.0], method="inverted_cdf")
    return {f"{name}_p50": float(p50) / 1e3, f"{name}_p99": float(p99) / 1e3, f"{name}_max": float(top) / 1e3}


def logger(prefix: str) -> Callable[[str], None]:
    """``log(msg)`` printing ``prefix: msg`` to stderr, flushed (progress is read live)."""
    def log(msg: str) -> None:      # one write per line: processes sharing a stderr pipe do not interleave
        sys.stderr.write(f"{prefix}: {msg}\n")
        sys.stderr.flush()
    return log


#: the loops allocate short-lived, acyclic objects (reference counting frees them at once); the
#: cyclic collector is only for stray cycles, so generation 0 is collected every 50 000
#: allocations instead of every 700
GC_THRESHOLDS = (50_000, 20, 20)


def quiet_gc() -> None:
    """Before a process's loop: start-up objects frozen out of the collector's way, and the
    collector run rarely (shorter, fewer pauses in the loop; measured in bench/rtf.py)."""
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLDS)
