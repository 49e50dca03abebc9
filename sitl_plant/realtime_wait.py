"""How the real-time plant waits for the end of its period: the next wait, from the time left (pure).

Each period the plant sends its sample, then needs the firmware's answer by the deadline of the
next sample, not before: so it sleeps, and reads what its socket holds when it wakes. It neither
waits on the socket (the firmware's answer would wake it for nothing: a wake-up costs tens of
microseconds of CPU on a virtual machine, and a plant woken on the core of the firmware that is
still sending takes that core from it) nor polls (a poll keeps a core busy for nothing on a
machine where every core is shared: a fleet of vehicles, a busy neighbour). The waits of a period:

* **coarse**: more than ``FINE_WAIT_NS`` left: sleep until ``FINE_WAIT_NS`` before the deadline,
  then read what came (the answer, a heartbeat, an injection). The margin absorbs how late a long
  sleep ends: on a virtual machine a vCPU idle for milliseconds now and then wakes milliseconds
  late (measured here: a 9 ms sleep ended 3.4 ms late at p99, a 1.3 ms one 0.1 ms late);
* **fine**: ``FINE_WAIT_NS`` or less left: one short sleep to the deadline, then read again (an
  answer that came before the deadline counts);
* **step**: the deadline has come.

Two wake-ups per period, whatever the firmware sends. A short sleep ends some tens of microseconds
late, about the same every period, so the spacing of the samples (what the firmware's period error
measures) hardly moves. Before, the plant waited on its socket (three wake-ups a period: the
answer, the coarse wait's end, the short sleep's end) and polled the last 0.2 ms (2 % of a core).
"""
from __future__ import annotations

from enum import Enum
from typing import NamedTuple

FINE_WAIT_NS = 1_500_000      # the last stretch before a deadline: one short sleep


class WaitKind(Enum):
    SLEEP = "sleep"         # sleep ns, then read what the socket holds without waiting
    STEP = "step"           # the deadline has come: step the physics, send the next sample


class Wait(NamedTuple):
    kind: WaitKind
    ns: int


def next_wait(remaining_ns: int) -> Wait:
    """The next wait with ``remaining_ns`` to the deadline."""
    if remaining_ns <= 0:
        return Wait(WaitKind.STEP, 0)
    if remaining_ns > FINE_WAIT_NS:
        return Wait(WaitKind.SLEEP, remaining_ns - FINE_WAIT_NS)
    return Wait(WaitKind.SLEEP, remaining_ns)
