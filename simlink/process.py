"""What every quadsitl process shell shares: a stderr logger, SIGTERM as a clean stop, and the
percentiles of its wall-clock statistics."""
from __future__ import annotations

import signal
import sys
from typing import Callable, Iterable


class Terminate(Exception):
    """Raised in the main thread on SIGTERM, so ``finally`` blocks close logs and links."""


def _on_signal(signum, frame):
    raise Terminate(signal.Signals(signum).name)


def stop_on_sigterm() -> None:
    signal.signal(signal.SIGTERM, _on_signal)


def percentiles_us(name: str, values_ns: Iterable[int]) -> dict[str, float]:
    """``{name_p50, name_p99, name_max}`` of nanosecond values, in microseconds (0.0 when empty)."""
    v = sorted(values_ns)
    return {f"{name}_{k}": (v[min(len(v) - 1, int(q * len(v)))] / 1e3 if v else 0.0)
            for k, q in (("p50", 0.5), ("p99", 0.99), ("max", 1.0))}


def logger(prefix: str) -> Callable[[str], None]:
    """``log(msg)`` printing ``prefix: msg`` to stderr, flushed (progress is read live)."""
    def log(msg: str) -> None:      # one write per line: processes sharing a stderr pipe do not interleave
        sys.stderr.write(f"{prefix}: {msg}\n")
        sys.stderr.flush()
    return log
