"""What every quadsitl process shell shares: a stderr logger, SIGTERM as a clean stop, and the
percentiles of its wall-clock statistics."""
from __future__ import annotations

import gc
import signal
import sys
from array import array
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np


STATS_WINDOW = 100_000          # samples kept per wall-clock statistic (a bounded ring)


class Terminate(BaseException):
    """Raised in the main thread on SIGTERM, so ``finally`` blocks close logs and links. A
    ``BaseException``, as ``KeyboardInterrupt`` (SIGINT's) is: the loops' fault barriers (``except
    Exception``: a GCS message that trips a handler is counted and the flight goes on) must not
    swallow the stop, which would leave the process flying with the signal already spent."""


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


#: the percentiles reported, as exact fractions (``p999`` is p99.9: the slow tail, 1 in 1000)
PERCENTILES = {"p50": (1, 2), "p99": (99, 100), "p999": (999, 1000), "max": (1, 1)}
#: the slow tail's histogram: how many values exceed each bound (us)
SLOW_TAIL_US = (500, 1000, 2000, 5000)


def percentiles_us(name: str, values_ns: Iterable[int]) -> dict[str, float]:
    """``{name_p50, name_p99, name_p999, name_max}`` of nanosecond values, in microseconds (0.0 when
    empty); ``p999`` is p99.9.

    Nearest rank: the pXX is the smallest sample with at least XX % of the samples at or below it
    (rank ceil(XX % of n), in integers: no rounding at the boundaries), always a measured value,
    never an interpolation; for the values 1..100 p50 = 50 and p99 = 99.
    """
    v = np.sort(np.fromiter(values_ns, dtype=np.int64))
    n = int(v.size)
    if n == 0:
        return {f"{name}_{k}": 0.0 for k in PERCENTILES}
    return {f"{name}_{k}": float(v[max(1, -(-num * n // den)) - 1]) / 1e3 for k, (num, den) in PERCENTILES.items()}


def slow_tail(name: str, values_ns: Iterable[int]) -> dict[str, int]:
    """``{name_over_500us: n, ...}``: how many of the nanosecond values exceed each of ``SLOW_TAIL_US``."""
    v = np.fromiter(values_ns, dtype=np.int64)
    return {f"{name}_over_{b}us": int(np.count_nonzero(v > b * 1000)) for b in SLOW_TAIL_US}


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


def logger(prefix: str) -> Callable[[str], None]:
    """``log(msg)`` printing ``prefix: msg`` to stderr, flushed (progress is read live)."""
    def log(msg: str) -> None:      # one write per line: processes sharing a stderr pipe do not interleave
        sys.stderr.write(f"{prefix}: {msg}\n")
        sys.stderr.flush()
    return log


def done_text(stats: Mapping[str, object], vehicle: int | None = None) -> str:
    """A process's closing line of statistics: ``done: [vehicle=N, ]name=value, ...`` (floats to 4
    significant digits); ``vehicle`` named when the process is one of a fleet's."""
    items = ([f"vehicle={vehicle}"] if vehicle is not None else []) + [
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in stats.items()]
    return "done: " + ", ".join(items)


#: the loops allocate short-lived, acyclic objects (reference counting frees them at once); the
#: cyclic collector is only for stray cycles, so generation 0 is collected every 50 000
#: allocations instead of every 700
GC_THRESHOLDS = (50_000, 20, 20)


def quiet_gc() -> None:
    """Before a process's loop: start-up objects frozen out of the collector's way, and the
    collector run rarely (shorter, fewer pauses in the loop; measured in bench/rtf.py)."""
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLDS)
