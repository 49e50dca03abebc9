"""What every quadsitl process shell shares: a stderr logger and SIGTERM as a clean stop."""
from __future__ import annotations

import signal
import sys
from typing import Callable


class Terminate(Exception):
    """Raised in the main thread on SIGTERM, so ``finally`` blocks close logs and links."""


def _on_signal(signum, frame):
    raise Terminate(signal.Signals(signum).name)


def stop_on_sigterm() -> None:
    signal.signal(signal.SIGTERM, _on_signal)


def logger(prefix: str) -> Callable[[str], None]:
    """``log(msg)`` printing ``prefix: msg`` to stderr, flushed (progress is read live)."""
    def log(msg: str) -> None:
        print(f"{prefix}: {msg}", file=sys.stderr, flush=True)
    return log
