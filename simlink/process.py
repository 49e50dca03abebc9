"""What every quadsitl process shell shares: a stderr logger, SIGTERM as a clean stop, and the
percentiles of its wall-clock statistics."""
from __future__ import annotations

import gc
import signal
import sys
from typing import Any, Callable, Iterable

import numpy as np


class Terminate(Exception):
    """Raised in the main thread on SIGTERM, so ``finally`` blocks close logs and links."""


_stopping = False


def _ignore_further_signals() -> None:
    """From now on SIGTERM and SIGINT are ignored by the kernel (SIG_IGN), not by a Python handler:
    the interpreter removes its handlers when it shuts down, and a signal in that window (the
    launcher's own SIGTERM reaching a child that has just written its summary) would kill the
    process with -15 after a clean stop."""
    global _stopping
    _stopping = True
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _on_signal(signum, frame):
    """The first SIGTERM raises :class:`Terminate` (SIGINT: ``KeyboardInterrupt``); any later one is
    ignored, so a process group signalled at once (``kill -- -PGID``: the launcher then signals its
    children once more) or a second Ctrl-C cannot cut the cleanup and its summary short."""
    if _stopping:
        return
    _ignore_further_signals()
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminate(signal.Signals(signum).name)


#: a process's SIGTERM and SIGINT handlers, as :func:`signal.getsignal` gives them
Handlers = tuple[Any, Any]


def stop_on_sigterm() -> Handlers:
    """SIGTERM and SIGINT stop the process once, cleanly (see :func:`_on_signal`); returns the
    handlers they had, for :func:`restore_handlers`."""
    global _stopping
    old = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    _stopping = False
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    return old


def restore_handlers(old: Handlers) -> None:
    """SIGTERM and SIGINT as before :func:`stop_on_sigterm`: for a command's ``main`` called in a
    process that goes on (a test), whose later children must not inherit SIG_IGN."""
    signal.signal(signal.SIGTERM, old[0])
    signal.signal(signal.SIGINT, old[1])


def stopping() -> None:
    """The process has begun its cleanup (e.g. after a normal end): a SIGTERM or SIGINT from now on
    is ignored instead of interrupting it. Call it first thing in the ``finally`` that closes (a
    caller that goes on afterwards, such as a test calling a command's ``main``, restores the
    handlers it had)."""
    _ignore_further_signals()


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
