"""The plant's start gate (``--start-gate``): held after the firmware connected, until the supervisor
writes ``GO`` on stdin; a fleet's vehicles are all built before any plant starts its clock.

Reads only the stream it is given (the shell passes stdin); logs through ``log``.
"""
from __future__ import annotations

from typing import Callable, TextIO

GO = "GO"
HELD = "held at the start gate: the firmware is connected, waiting for GO on stdin (no sample sent yet)"


def hold(stream: TextIO, log: Callable[[str], None]) -> bool:
    """Wait for a line ``GO`` on ``stream``: True when it came, False at end of file (the supervisor is
    gone: the caller stops). Other lines are reported and ignored."""
    for line in stream:
        if line.strip() == GO:
            return True
        log(f"start gate: ignored {line.strip()[:40]!r} on stdin (waiting for {GO})")
    log("start gate: stdin closed before GO (the supervisor is gone): stopping without flying")
    return False
